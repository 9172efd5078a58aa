//! TLS for the gRPC port: the learner presents a certificate, workers (and the health probe)
//! check it against a CA file. rustls with ring, certificates and keys as PEM files.
//!
//! TLS keeps the link private and the learner authentic; the shared token
//! ([`crate::auth`]) says who may join. Use both beyond a trusted network. How to make the
//! files is in `docs/notes/deploy.md`.

use crate::ServiceError;
use std::path::Path;
use std::time::Duration;
use tonic::transport::{Certificate, ClientTlsConfig, Endpoint, Identity, ServerTlsConfig};

fn read(path: &Path, what: &str) -> Result<Vec<u8>, ServiceError> {
    let bytes = std::fs::read(path).map_err(|e| ServiceError::io(path, e))?;
    if !bytes.windows(11).any(|w| w == b"-----BEGIN ") {
        return Err(ServiceError::Config(format!(
            "{}: not a PEM file (expected the {what})",
            path.display()
        )));
    }
    Ok(bytes)
}

/// The learner's certificate chain and private key.
#[derive(Clone)]
pub struct ServerTls {
    identity: Identity,
}

impl std::fmt::Debug for ServerTls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ServerTls { .. }")
    }
}

impl ServerTls {
    /// Reads `cert` (PEM chain, leaf first) and `key` (PEM private key).
    pub fn from_files(cert: &Path, key: &Path) -> Result<Self, ServiceError> {
        let cert = read(cert, "certificate chain")?;
        let key = read(key, "private key")?;
        Ok(Self {
            identity: Identity::from_pem(cert, key),
        })
    }

    pub(crate) fn config(&self) -> ServerTlsConfig {
        ServerTlsConfig::new().identity(self.identity.clone())
    }
}

/// What a client trusts: a CA (or the learner's self-signed certificate), and the name the
/// learner's certificate must carry.
#[derive(Clone)]
pub struct ClientTls {
    ca: Certificate,
    domain: Option<String>,
}

impl std::fmt::Debug for ClientTls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClientTls")
            .field("domain", &self.domain)
            .finish_non_exhaustive()
    }
}

impl ClientTls {
    /// Reads the CA certificate(s) from `ca`. `domain`: the name to check the learner's
    /// certificate against; by default the host of the address connected to.
    pub fn from_file(ca: &Path, domain: Option<String>) -> Result<Self, ServiceError> {
        Ok(Self {
            ca: Certificate::from_pem(read(ca, "CA certificate")?),
            domain,
        })
    }

    fn config(&self) -> ClientTlsConfig {
        let config = ClientTlsConfig::new().ca_certificate(self.ca.clone());
        match &self.domain {
            Some(d) => config.domain_name(d.clone()),
            None => config,
        }
    }
}

/// An endpoint for `addr` (`host:port`, or a URL): `https` with `tls`, `http` without.
pub fn endpoint(
    addr: &str,
    tls: Option<&ClientTls>,
    connect_timeout: Duration,
) -> Result<Endpoint, ServiceError> {
    let url = match (addr.split_once("://"), tls) {
        (Some(_), _) => addr.to_string(),
        (None, Some(_)) => format!("https://{addr}"),
        (None, None) => format!("http://{addr}"),
    };
    if tls.is_none() && url.starts_with("https://") {
        return Err(ServiceError::Config(format!(
            "{addr}: an https address needs --tls-ca (the certificate that signed the learner's)"
        )));
    }
    let endpoint = Endpoint::from_shared(url)
        .map_err(|e| ServiceError::Config(format!("learner address {addr:?}: {e}")))?
        .connect_timeout(connect_timeout);
    match tls {
        Some(t) => endpoint
            .tls_config(t.config())
            .map_err(|e| ServiceError::Config(format!("TLS: {e}"))),
        None => Ok(endpoint),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_that_are_not_pem_are_refused_clearly() {
        let dir = std::env::temp_dir().join(format!("uavirs-tls-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let junk = dir.join("junk");
        std::fs::write(&junk, "hello").unwrap();
        let err = ClientTls::from_file(&junk, None).unwrap_err().to_string();
        assert!(err.contains("not a PEM file"), "{err}");
        let err = ServerTls::from_files(&junk, &junk).unwrap_err().to_string();
        assert!(err.contains("not a PEM file"), "{err}");
        let err = ClientTls::from_file(&dir.join("missing"), None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_scheme_follows_the_tls_setting() {
        let d = Duration::from_secs(1);
        assert_eq!(
            endpoint("127.0.0.1:1", None, d).unwrap().uri().scheme_str(),
            Some("http")
        );
        assert!(endpoint("https://x:1", None, d).is_err());
    }
}
