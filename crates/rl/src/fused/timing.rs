//! Wall time per phase of the fused update.

use std::time::Instant;

/// Wall time of each phase of the updates so far, milliseconds (summed over updates).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct PhaseTimes {
    pub updates: u64,
    /// Target actors + target critics + TD target.
    pub target: f64,
    pub critic_fwd: f64,
    pub critic_bwd: f64,
    pub critic_adam: f64,
    pub actor_fwd: f64,
    /// Critic forward with the fresh actions (updated weights).
    pub actor_critic_fwd: f64,
    /// Backward through the critic to the actions.
    pub actor_critic_bwd: f64,
    pub actor_bwd: f64,
    pub actor_adam: f64,
    pub polyak: f64,
}

/// Adds the time since the last lap to a phase slot.
pub(super) struct Lap(pub(super) Instant);

impl Lap {
    pub(super) fn lap(&mut self, slot: &mut f64) {
        let now = Instant::now();
        *slot += (now - self.0).as_secs_f64() * 1e3;
        self.0 = now;
    }
}
