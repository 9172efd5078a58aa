//! The distributed actor/learner training service of uavirs.
//!
//! * [`learner`]: `learner serve` — gRPC server, training thread with the replay-ratio rate
//!   limiter, weight publication, checkpoints, `/metrics`.
//! * [`worker`]: `worker --learner-addr` — K environment copies, local actor inference on the
//!   latest weights, an acknowledged, re-sendable outbox, reconnect with backoff.
//! * [`backend`]: what the service needs from the simulator and the learning crate, and the
//!   backends a binary selects by name ([`backend::by_name`]).
//!
//! The protocol is `proto/uavirs/v1/learner.proto` (crate `uavirs-proto`).

pub mod auth;
pub mod backend;
pub mod bench;
pub mod error;
pub mod health;
pub mod learner;
pub mod limits;
pub mod metrics;
pub mod real;
pub mod stand_in;
pub mod state;
pub mod tls;
pub mod wire;
pub mod worker;

pub use error::ServiceError;
