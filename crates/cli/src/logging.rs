//! Structured logging set-up shared by the three binaries.

use tracing_subscriber::EnvFilter;

/// Logs go to stderr (stdout is reserved for results such as `--json` output). The level comes
/// from `RUST_LOG` (default `info`); `UAVIRS_LOG_FORMAT=json` switches to JSON lines.
pub fn init() {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    if std::env::var("UAVIRS_LOG_FORMAT").as_deref() == Ok("json") {
        builder.json().init();
    } else {
        builder.init();
    }
}
