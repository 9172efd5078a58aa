//! Learning for uavirs: networks, replay, and the multi-agent algorithms of SPEC §8.
//!
//! The crate knows nothing of networking. Its boundary is [`api`]: a [`api::Learner`] eats
//! packed joint transitions and produces [`api::PolicyWeights`]; a [`api::Policy`] turns
//! observations into actions. The single-process trainer and the distributed learner service
//! drive exactly these two traits, so every algorithm is written once.

pub mod api;
pub mod config;
pub mod error;
pub mod nets;
pub mod optim;
pub mod replay;
pub mod gae;

pub use error::RlError;
