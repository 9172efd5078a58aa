//! Physics and decision process of the UAV-swarm VAA + IRS secure-communication scenario
//! (docs/model.md §1–7 and the `physics` snapshot of §10). No learning, no networking.
//!
//! * [`config`]: every scenario default in one serde struct ([`ScenarioConfig`]).
//! * [`vaa`]: array factor, radiated-power integral, main-lobe width, max side-lobe level.
//! * [`channel`], [`irs`]: IRS response, channels, gains, rates, IRS phase policies.
//! * [`power`], [`mobility`]: propulsion energy, UAV motion, Gauss-Markov ground mobility.
//! * [`mdp`], [`vec_env`]: one environment copy and K copies stepped together ([`VecEnv`]).
//! * [`heuristic`]: the scripted controller every learner must beat.
//! * [`physics_io`]: one JSON snapshot in, every model quantity out (docs/model.md §10).

// Numeric kernels walk several parallel arrays by index; iterator zips would obscure them.
#![allow(clippy::needless_range_loop)]

pub mod channel;
pub mod config;
mod error;
pub mod heuristic;
pub mod irs;
pub mod math;
pub mod mdp;
pub mod mobility;
pub mod physics_io;
pub mod power;
pub mod vaa;
pub mod vec_env;

pub use config::ScenarioConfig;
pub use error::EnvError;
pub use heuristic::Heuristic;
pub use mdp::{EpisodeMetrics, SlotMetrics};
pub use vec_env::{StepOut, VecEnv};
