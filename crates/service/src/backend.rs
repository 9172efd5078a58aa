//! What the service needs from the simulator and the learning crate, behind one factory.
//!
//! The service moves packed rows and weight bytes; it never looks inside them. A [`Backend`]
//! builds the three things it drives — the learner, the rollout policy and the vectorised
//! environment — from the run's [`RunConfig`], so the same server and worker code runs the
//! real HMCA stack and the deterministic stand-in used by protocol tests and benchmarks.

use crate::ServiceError;
use std::sync::Arc;
pub use uavirs_env::EpisodeMetrics;
use uavirs_rl::api::{Learner, Policy, TransitionLayout};
use uavirs_rl::config::RunConfig;

/// Output buffers of one vectorised step, reused across steps (no allocation per slot).
#[derive(Debug, Clone, Default)]
pub struct RolloutStep {
    /// `[copies * agents]`.
    pub rewards: Vec<f32>,
    /// `[copies * state_dim]`, the observation after the step and before any auto-reset.
    pub next_obs: Vec<f32>,
    /// `[copies]`, true on the last slot of an episode (a time limit).
    pub episode_end: Vec<bool>,
    /// Episodes that ended in this step (at most one per copy); cleared by `step`.
    pub finished: Vec<EpisodeMetrics>,
}

impl RolloutStep {
    pub fn new(layout: TransitionLayout, copies: usize) -> Self {
        Self {
            rewards: vec![0.0; copies * layout.agents],
            next_obs: vec![0.0; copies * layout.state_dim],
            episode_end: vec![false; copies],
            finished: Vec::with_capacity(copies),
        }
    }
}

/// K environment copies stepped together; copies auto-reset after their last slot.
pub trait RolloutEnv: Send {
    fn copies(&self) -> usize;
    /// Current (normalised) observations, `[copies * state_dim]`.
    fn observe(&mut self, obs: &mut [f32]);
    /// Apply `actions` `[copies * agents * action_dim]` in [-1, 1].
    fn step(&mut self, actions: &[f32], out: &mut RolloutStep) -> Result<(), ServiceError>;
}

/// Builds the learner, the policy and the environment of a run.
pub trait Backend: Send + Sync + 'static {
    fn layout(&self, cfg: &RunConfig) -> Result<TransitionLayout, ServiceError>;
    fn learner(&self, cfg: &RunConfig) -> Result<Box<dyn Learner>, ServiceError>;
    fn policy(&self, cfg: &RunConfig) -> Result<Box<dyn Policy>, ServiceError>;
    /// Slots of one episode (the longest episode a worker can report).
    fn episode_slots(&self, cfg: &RunConfig) -> u64;
    /// `copies` copies whose global indices start at `first_copy`, seeded from `seed`.
    fn env(
        &self,
        cfg: &RunConfig,
        seed: u64,
        first_copy: u64,
        copies: usize,
    ) -> Result<Box<dyn RolloutEnv>, ServiceError>;
}

// The backends a binary can select by name (`--backend`).

/// Names accepted by [`by_name`].
pub const NAMES: &[&str] = &["real", "stand-in"];

/// The default backend of the binaries.
pub const DEFAULT: &str = "real";

/// Looks a backend up by name.
pub fn by_name(name: &str) -> Result<Arc<dyn Backend>, ServiceError> {
    match name {
        "real" => Ok(Arc::new(crate::real::Real)),
        "stand-in" => Ok(Arc::new(crate::stand_in::StandIn::default())),
        other => Err(ServiceError::Config(format!(
            "unknown backend '{other}' (expected one of {})",
            NAMES.join(", ")
        ))),
    }
}
