//! Typed errors of the training service.

use tonic::Status;

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Rl(#[from] uavirs_rl::RlError),
    #[error("environment: {0}")]
    Env(#[from] uavirs_env::EnvError),
    /// The stand-in environment's refusals (it has no `EnvError` of its own).
    #[error("stand-in environment: {0}")]
    StandIn(String),
    #[error("config: {0}")]
    Config(String),
    #[error("i/o on {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("the learner refused this worker: {0}")]
    Refused(String),
    #[error("worker name in use: {0}")]
    NameInUse(String),
    #[error("gRPC: {0}")]
    Rpc(#[from] Status),
    #[error("transport: {0}")]
    Transport(#[from] tonic::transport::Error),
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    #[error("{0}")]
    Other(String),
}

impl ServiceError {
    /// This error and its sources, outermost first, each said once.
    pub fn chain(&self) -> String {
        let mut text = self.to_string();
        let mut source = std::error::Error::source(self);
        while let Some(s) = source {
            let more = s.to_string();
            if !text.contains(&more) {
                text.push_str(": ");
                text.push_str(&more);
            }
            source = s.source();
        }
        text
    }

    pub(crate) fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        ServiceError::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }
}
