//! Flag parsers and signal handling shared by the three programs.
//!
//! A bad value must be a usage error (clap prints it and exits 2), never a panic later on:
//! `Duration::from_secs_f64` panics on negative, NaN and huge values, and a channel sized by
//! a flag panics on zero or on sizes it cannot allocate.

use std::future::Future;

/// Longest duration a flag may give (one day).
const MAX_SECONDS: f64 = 86_400.0;

/// A duration in seconds: finite, in [0, one day].
pub fn seconds(text: &str) -> Result<f64, String> {
    let s: f64 = text
        .parse()
        .map_err(|_| format!("{text:?} is not a number of seconds"))?;
    if !(0.0..=MAX_SECONDS).contains(&s) {
        return Err(format!("{text} s is outside 0..={MAX_SECONDS} s"));
    }
    Ok(s)
}

/// A positive duration in seconds: finite, in (0, one day].
pub fn positive_seconds(text: &str) -> Result<f64, String> {
    let s = seconds(text)?;
    if s == 0.0 {
        return Err("must be more than 0 s".into());
    }
    Ok(s)
}

/// Resolves on SIGTERM or SIGINT. The handlers are installed when this is called, not when
/// the future is first polled: a `docker stop` during a slow start (loading a checkpoint)
/// must still end in a clean stop, not in the default action of the signal.
pub fn stop_signal() -> std::io::Result<impl Future<Output = ()> + Send + 'static> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    Ok(async move {
        tokio::select! {
            _ = term.recv() => {}
            _ = int.recv() => {}
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_refuse_what_would_panic_later() {
        assert_eq!(seconds("0.5"), Ok(0.5));
        assert_eq!(seconds("0"), Ok(0.0));
        for bad in ["-1", "NaN", "inf", "1e300", "x", ""] {
            assert!(seconds(bad).is_err(), "{bad}");
        }
        assert!(positive_seconds("0").is_err());
        assert_eq!(positive_seconds("2"), Ok(2.0));
    }
}

/// How a client (worker, health probe) reaches a learner that serves TLS.
#[derive(Debug, Clone, clap::Args)]
pub struct TlsClientArgs {
    /// Connect with TLS, trusting the CA certificate (PEM) in this file: the one that signed
    /// the learner's `--tls-cert`, or that certificate itself when it is self-signed.
    #[arg(long, env = "UAVIRS_TLS_CA")]
    pub tls_ca: Option<std::path::PathBuf>,
    /// The name the learner's certificate must carry (default: the host of the address).
    #[arg(long, requires = "tls_ca")]
    pub tls_domain: Option<String>,
}

impl TlsClientArgs {
    pub fn load(&self) -> anyhow::Result<Option<uavirs_service::tls::ClientTls>> {
        Ok(self
            .tls_ca
            .as_deref()
            .map(|ca| uavirs_service::tls::ClientTls::from_file(ca, self.tls_domain.clone()))
            .transpose()?)
    }
}
