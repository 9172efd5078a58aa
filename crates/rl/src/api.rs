//! The learning interface shared by the single-process trainer and the training service.
//!
//! Data crosses this boundary as flat `f32` rows described by a [`TransitionLayout`], so the
//! service can carry it without knowing what is inside.

use serde::{Deserialize, Serialize};

/// Shape of one packed joint transition (all agents of one environment copy, one slot).
///
/// Row layout, in this order:
/// `state[state_dim] | actions[agents*action_dim] | rewards[agents] | next_state[state_dim]
///  | behaviour_logp[agents] | episode_end[1] | progress[1]`
///
/// * actions are the normalised [-1, 1] actions actually applied (after gravity exploration);
/// * `behaviour_logp` is the log-probability of each agent's action under the policy that made
///   it (MAPPO's importance ratio); algorithms that do not need it ignore it;
/// * `episode_end` is 1.0 on the last slot of an episode. It is a time limit, not a terminal:
///   off-policy algorithms bootstrap through it; MAPPO uses it to cut GAE segments;
/// * `progress` is the training progress ζ = n / N_E the worker used (gravity exploration).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TransitionLayout {
    pub state_dim: usize,
    pub agents: usize,
    pub action_dim: usize,
}

impl TransitionLayout {
    pub fn width(&self) -> usize {
        2 * self.state_dim + self.agents * self.action_dim + 2 * self.agents + 2
    }
    pub fn state(&self) -> std::ops::Range<usize> {
        0..self.state_dim
    }
    pub fn actions(&self) -> std::ops::Range<usize> {
        let s = self.state().end;
        s..s + self.agents * self.action_dim
    }
    pub fn rewards(&self) -> std::ops::Range<usize> {
        let s = self.actions().end;
        s..s + self.agents
    }
    pub fn next_state(&self) -> std::ops::Range<usize> {
        let s = self.rewards().end;
        s..s + self.state_dim
    }
    pub fn behaviour_logp(&self) -> std::ops::Range<usize> {
        let s = self.next_state().end;
        s..s + self.agents
    }
    pub fn episode_end(&self) -> usize {
        self.behaviour_logp().end
    }
    pub fn progress(&self) -> usize {
        self.episode_end() + 1
    }
}

/// Actor weights as shipped to rollout workers: safetensors bytes plus a version.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyWeights {
    /// Monotonically increasing; 0 means "untrained": act uniformly at random (warm-up).
    pub version: u64,
    /// Algorithm name (`hmca`, `masac`, ...), so a worker never loads the wrong architecture.
    pub algo: String,
    /// safetensors-encoded actor parameters.
    pub bytes: Vec<u8>,
}

/// How a policy chooses actions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActMode {
    /// Training: sample (SAC family, MAPPO), add noise (MADDPG), apply gravity exploration
    /// (HMCA) with training progress `progress` = n / N_E in [0, 1].
    Explore { progress: f32 },
    /// Evaluation: the deterministic action (tanh of the mean, or the deterministic actor).
    Deterministic,
}

/// Scalars reported by one learner update (for logs, metrics and progress bars).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Critic (off-policy) or value (MAPPO) loss.
    pub critic_loss: f32,
    pub actor_loss: f32,
    /// SAC family: the temperature α; MAPPO: its entropy coefficient. (The field names are
    /// kept: they are keys of logs and `--json` outputs.)
    pub alpha: f32,
    /// Off-policy: the batch's mean Q; MAPPO: the mean value estimate V.
    pub mean_q: f32,
}

/// A rollout-side policy: actor networks only. Cheap to construct; `Send` so a worker can
/// own it on its stepping thread.
pub trait Policy: Send {
    fn version(&self) -> u64;
    /// `obs` is `[n, state_dim]` (normalised). Writes `actions` `[n, agents, action_dim]` in
    /// [-1, 1] and `logp` `[n, agents]` (log-probability of each written action under this
    /// policy; 0 where undefined, e.g. deterministic mode or MADDPG).
    fn act(
        &mut self,
        obs: &[f32],
        n: usize,
        mode: ActMode,
        actions: &mut [f32],
        logp: &mut [f32],
    ) -> Result<(), crate::RlError>;
    /// Replace the weights. Refuses weights of another algorithm or shape.
    fn load(&mut self, weights: &PolicyWeights) -> Result<(), crate::RlError>;
    /// Reseed the exploration RNG (e.g. run seed mixed with a worker / stream id).
    fn set_seed(&mut self, _seed: u64) {}
}

/// The learning side: replay (or rollout storage), networks, optimisers.
pub trait Learner: Send {
    fn layout(&self) -> TransitionLayout;
    /// True for on-policy algorithms (MAPPO): the service then tags and bounds staleness.
    fn on_policy(&self) -> bool;
    /// Insert packed rows (`rows.len()` a multiple of `layout().width()`), produced by the
    /// policy of version `policy_version`. On-policy learners may drop stale rows; returns
    /// how many rows were kept.
    ///
    /// On-policy ordering contract (MAPPO's GAE needs each copy's trajectory):
    /// * one environment copy's rows must arrive in time order (within a call and across
    ///   calls); rows of different copies and workers may interleave arbitrarily, e.g. each
    ///   worker's K copies as time-major blocks of K rows per slot;
    /// * `next_state` of a slot must be bit-identical to `state` of the same copy's next slot
    ///   (write the same normalised observation twice): that is how the learner finds a
    ///   row's successor, without a copy id;
    /// * `behaviour_logp` must be the log-probability under the actor of `policy_version`,
    ///   also at version 0 (no uniform warm-up for on-policy algorithms); rows whose
    ///   `behaviour_logp` are all exactly 0 are dropped.
    ///
    /// A row whose successor never arrives (rollout cut, stale successor) is bootstrapped
    /// from V(next_state), so losing rows costs accuracy, never correctness.
    fn insert(&mut self, rows: &[f32], policy_version: u64) -> Result<usize, crate::RlError>;
    /// Rows refused by `insert` so far (stale, no behaviour log-prob, non-finite); 0 for
    /// learners that keep everything.
    fn dropped(&self) -> u64 {
        0
    }
    /// Transitions currently held (replay size, or the on-policy rollout length).
    fn stored(&self) -> usize;
    /// Whether an update can run now (replay past `learning_starts`, or a full rollout).
    fn ready(&self) -> bool;
    /// One update of all agents (critics, actors, targets). For MAPPO one call consumes the
    /// current rollout (all epochs). `None` when not ready.
    fn update(&mut self) -> Result<Option<UpdateStats>, crate::RlError>;
    /// Updates done so far (persisted across checkpoints).
    fn updates(&self) -> u64;
    /// Current actor weights; `version` is the number of updates they reflect.
    fn export_policy(&self) -> Result<PolicyWeights, crate::RlError>;
    /// Write networks, optimiser state and counters (and the replay buffer if
    /// `with_replay`) into `dir`; `load` restores them.
    fn save(&self, dir: &std::path::Path, with_replay: bool) -> Result<(), crate::RlError>;
    fn load(&mut self, dir: &std::path::Path) -> Result<(), crate::RlError>;
    /// A population-based learner (`es`) that learns from whole episodes: the trainer asks
    /// it for members and tells it their fitness instead of inserting transitions.
    fn evolution(&mut self) -> Option<&mut dyn crate::es::Evolution> {
        None
    }
}
