//! The one error type of the environment crate.

/// Everything that can go wrong in the environment: bad configuration, bad input to the
/// physics functions, malformed actions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// A scenario setting is out of range; the message names the field.
    #[error("invalid scenario config: {0}")]
    Config(String),
    /// The TOML text could not be parsed into a scenario config.
    #[error("cannot parse scenario config: {0}")]
    Parse(String),
    /// Input to a physics function (a snapshot, a swarm) is unusable; the message says why.
    #[error("invalid input: {0}")]
    Input(String),
    /// `VecEnv::step` got an action buffer of the wrong size.
    #[error("action buffer has {got} values, expected {expected} (copies x agents x 4)")]
    ActionLength { expected: usize, got: usize },
    /// `VecEnv::step` got a NaN or infinite action value.
    #[error("action value {index} is not finite")]
    NonFiniteAction { index: usize },
}
