//! Typed errors of the learning crate.

#[derive(Debug, thiserror::Error)]
pub enum RlError {
    #[error("invalid training config: {0}")]
    Config(String),
    #[error("shape mismatch: {0}")]
    Shape(String),
    #[error("policy weights rejected: {0}")]
    Weights(String),
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: String, reason: String },
    /// The simulator refused (e.g. actions of the wrong shape), with its own error kept.
    #[error("environment: {0}")]
    Env(#[from] uavirs_env::EnvError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// An I/O error on a named file of the run directory.
    #[error("i/o on {path}: {source}")]
    File {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// The learner's state holds a NaN or an infinity (in the file named): it is not saved.
    #[error("non-finite learner state in {0}")]
    NonFinite(String),
}
