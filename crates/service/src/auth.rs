//! The shared-token check: every call to the learner carries `authorization: Bearer TOKEN`.
//!
//! Without it anyone who reaches the gRPC port can feed data, end the run and download the
//! policy. The token comes from a file (`--auth-token-file`, on the learner and every
//! worker), never from a flag, so it does not show in `ps`.

use crate::ServiceError;
use std::path::Path;
use std::sync::Arc;
use tonic::metadata::{AsciiMetadataValue, MetadataValue};
use tonic::service::Interceptor;
use tonic::{Request, Status};

/// Shortest token accepted (bytes): 16 random hex digits are 64 bits.
pub const MIN_TOKEN_BYTES: usize = 16;

/// Reads a token file: its contents without surrounding whitespace, at least
/// [`MIN_TOKEN_BYTES`] of visible ASCII.
pub fn read_token(path: &Path) -> Result<String, ServiceError> {
    let text = std::fs::read_to_string(path).map_err(|e| ServiceError::io(path, e))?;
    let token = text.trim();
    if token.len() < MIN_TOKEN_BYTES || !token.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(ServiceError::Config(format!(
            "{}: a token is at least {MIN_TOKEN_BYTES} visible ASCII characters (make one with \
             `openssl rand -hex 32`)",
            path.display()
        )));
    }
    Ok(token.to_string())
}

/// Client side: adds the token to every request (nothing when there is none).
#[derive(Clone, Default)]
pub struct AttachToken(Option<AsciiMetadataValue>);

impl AttachToken {
    pub fn new(token: Option<&str>) -> Result<Self, ServiceError> {
        token
            .map(|t| MetadataValue::try_from(format!("Bearer {t}")))
            .transpose()
            .map(Self)
            .map_err(|_| ServiceError::Config("the token is not valid ASCII".into()))
    }
}

impl Interceptor for AttachToken {
    fn call(&mut self, mut req: Request<()>) -> Result<Request<()>, Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

/// Server side: refuses requests without the token (accepts all when there is none).
#[derive(Clone, Default)]
pub struct RequireToken(Option<Arc<[u8]>>);

impl RequireToken {
    pub fn new(token: Option<&str>) -> Self {
        Self(token.map(|t| Arc::from(t.as_bytes())))
    }
}

impl Interceptor for RequireToken {
    fn call(&mut self, req: Request<()>) -> Result<Request<()>, Status> {
        let Some(want) = &self.0 else {
            return Ok(req);
        };
        let given = req
            .metadata()
            .get("authorization")
            .and_then(|v| v.as_bytes().strip_prefix(b"Bearer "));
        if given.is_some_and(|g| constant_time_eq(g, want)) {
            Ok(req)
        } else {
            Err(Status::unauthenticated(
                "missing or wrong token: give this program the learner's --auth-token-file",
            ))
        }
    }
}

/// Equality whose time depends on the length only, not on where the bytes differ.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(auth: Option<&str>) -> Request<()> {
        let mut r = Request::new(());
        if let Some(a) = auth {
            r.metadata_mut().insert("authorization", a.parse().unwrap());
        }
        r
    }

    #[test]
    fn the_token_is_required_and_compared_exactly() {
        let mut check = RequireToken::new(Some("0123456789abcdef"));
        assert!(check.call(request(Some("Bearer 0123456789abcdef"))).is_ok());
        for bad in [
            None,
            Some("Bearer 0123456789abcdeF"),
            Some("0123456789abcdef"),
            Some("Bearer "),
        ] {
            let err = check.call(request(bad)).unwrap_err();
            assert_eq!(err.code(), tonic::Code::Unauthenticated, "{bad:?}");
        }
        assert!(RequireToken::new(None).call(request(None)).is_ok());
        let mut attach = AttachToken::new(Some("0123456789abcdef")).unwrap();
        let sent = attach.call(Request::new(())).unwrap();
        assert!(check.call(sent).is_ok());
    }

    #[test]
    fn short_or_odd_tokens_are_refused() {
        let dir = std::env::temp_dir().join(format!("uavirs-token-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t");
        for (text, ok) in [
            ("short", false),
            ("has a space inside!", false),
            ("0123456789abcdef\n", true),
        ] {
            std::fs::write(&path, text).unwrap();
            assert_eq!(read_token(&path).is_ok(), ok, "{text:?}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
