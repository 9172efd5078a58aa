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
}
