//! MAPPO's state beside the networks: drop counts and diagnostics, the value network's
//! shape, the return normaliser, the held rollout and the tensors of one update.

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use crate::api::TransitionLayout;
use crate::gae::SegmentLinker;
use crate::nets::Shapes;

/// Why rows were refused by [`MappoLearner::insert`](super::MappoLearner::insert).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DropCounts {
    /// Sampled by a policy more than `mappo_max_staleness` updates old (or newer than ours:
    /// rows from before a rollback to an older checkpoint).
    pub stale: u64,
    /// All `behaviour_logp` exactly 0: not sampled from a Gaussian actor (deterministic mode or
    /// a uniform warm-up policy), so no importance ratio exists.
    pub no_logp: u64,
    /// A NaN or infinite entry.
    pub non_finite: u64,
}

impl DropCounts {
    pub fn total(&self) -> u64 {
        self.stale + self.no_logp + self.non_finite
    }
}

/// Diagnostics of the last update beyond [`UpdateStats`](crate::api::UpdateStats).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MappoDiagnostics {
    /// Rows consumed.
    pub rows: usize,
    /// Fraction of rows whose successor was found (the rest bootstrap after one step).
    pub linked: f32,
    /// Mean entropy estimate (nats per agent) over all minibatches.
    pub entropy: f32,
    /// Fraction of (row, agent) ratios outside 1 ± ε.
    pub clip_fraction: f32,
    /// Mean of (ρ − 1) − log ρ, an unbiased, non-negative KL(behaviour ‖ current) estimate.
    pub approx_kl: f32,
    /// σ of the actor after the update, averaged over agents and action dimensions.
    pub mean_std: f32,
    /// |mean action| of the actor after the update over the rollout's states (pre-clip).
    pub mean_abs_mean: f32,
    /// Mean value loss over the minibatches (in normalised-return units).
    pub value_loss: f32,
    /// Mean reward per agent and row of the rollout.
    pub mean_reward: f32,
}

/// Centralised value network: state → hidden → hidden → one value per agent, ReLU. Stored as a
/// single stacked copy (`[1, in, out]`) so it shares the actor's init and optimiser code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct ValueArch {
    pub(super) state_dim: usize,
    pub(super) hidden: usize,
    pub(super) agents: usize,
}

impl ValueArch {
    pub(super) fn shapes(&self) -> Shapes {
        let (s, h, m) = (self.state_dim, self.hidden, self.agents);
        vec![
            ("value.l1.w".into(), vec![1, s, h]),
            ("value.l1.b".into(), vec![1, 1, h]),
            ("value.l2.w".into(), vec![1, h, h]),
            ("value.l2.b".into(), vec![1, 1, h]),
            ("value.out.w".into(), vec![1, h, m]),
            ("value.out.b".into(), vec![1, 1, m]),
        ]
    }

    /// `obs` `[B, state_dim]` → `[B, agents]`.
    pub(super) fn forward(&self, p: &[Tensor], obs: &Tensor) -> candle_core::Result<Tensor> {
        let layer = |x: &Tensor, i: usize| x.broadcast_matmul(&p[i])?.broadcast_add(&p[i + 1]);
        let h = layer(obs, 0)?.relu()?;
        let h = layer(&h, 2)?.relu()?;
        layer(&h, 4)?.squeeze(0)
    }
}

/// β of [`ValueNorm`]'s running moments (the reference's 0.99999: close to a plain average of
/// every rollout seen, debiased).
pub(super) const VALUE_NORM_BETA: f64 = 0.99999;
/// Floor of [`ValueNorm`]'s variance (the reference's 1e-2).
pub(super) const VALUE_NORM_MIN_VAR: f64 = 1e-2;

/// Running per-agent mean and variance of the λ-returns (the reference's `ValueNorm`). The
/// value network predicts returns in these normalised units, so its targets are O(1) whatever
/// the reward scale (here a return is about −40 with γ = 0.95, and a freshly initialised
/// network outputs ≈ 0: without it the value, and so every advantage, is dominated for many
/// updates by that offset). GAE runs on denormalised predictions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct ValueNorm {
    pub(super) mean: Vec<f64>,
    pub(super) mean_sq: Vec<f64>,
    pub(super) debias: f64,
}

impl ValueNorm {
    pub(super) fn new(agents: usize) -> Self {
        Self {
            mean: vec![0.0; agents],
            mean_sq: vec![0.0; agents],
            debias: 0.0,
        }
    }

    /// (mean, std) of agent `k`; the identity before the first update.
    pub(super) fn stats(&self, k: usize) -> (f64, f64) {
        if self.debias <= 0.0 {
            return (0.0, 1.0);
        }
        let mean = self.mean[k] / self.debias;
        let var = (self.mean_sq[k] / self.debias - mean * mean).max(VALUE_NORM_MIN_VAR);
        (mean, var.sqrt())
    }

    /// Fold in a batch of returns `[n, agents]`.
    pub(super) fn update(&mut self, returns: &[f32]) {
        let m = self.mean.len();
        let n = returns.len() / m.max(1);
        if n == 0 {
            return;
        }
        let b = VALUE_NORM_BETA;
        for k in 0..m {
            let (mut s, mut s2) = (0.0f64, 0.0f64);
            for t in 0..n {
                let x = f64::from(returns[t * m + k]);
                s += x;
                s2 += x * x;
            }
            self.mean[k] = b * self.mean[k] + (1.0 - b) * s / n as f64;
            self.mean_sq[k] = b * self.mean_sq[k] + (1.0 - b) * s2 / n as f64;
        }
        self.debias = b * self.debias + (1.0 - b);
    }

    /// In place, `[n, agents]`: normalised → return units.
    pub(super) fn denormalise(&self, x: &mut [f32]) {
        let m = self.mean.len();
        for (i, v) in x.iter_mut().enumerate() {
            let (mean, std) = self.stats(i % m);
            *v = (f64::from(*v) * std + mean) as f32;
        }
    }

    /// In place, `[n, agents]`: return units → normalised.
    pub(super) fn normalise(&self, x: &mut [f32]) {
        let m = self.mean.len();
        for (i, v) in x.iter_mut().enumerate() {
            let (mean, std) = self.stats(i % m);
            *v = ((f64::from(*v) - mean) / std) as f32;
        }
    }
}

/// The rows held for the next update, in arrival order, with their successor links.
#[derive(Debug, Clone)]
pub(super) struct Rollout {
    pub(super) layout: TransitionLayout,
    pub(super) rows: Vec<f32>,
    pub(super) linker: SegmentLinker,
}

impl Rollout {
    pub(super) fn new(layout: TransitionLayout, capacity_rows: usize) -> Self {
        Self {
            layout,
            rows: Vec::with_capacity(capacity_rows * layout.width()),
            linker: SegmentLinker::new(),
        }
    }

    pub(super) fn len(&self) -> usize {
        self.linker.len()
    }

    pub(super) fn row(&self, i: usize) -> &[f32] {
        let w = self.layout.width();
        &self.rows[i * w..(i + 1) * w]
    }

    pub(super) fn push(&mut self, row: &[f32]) {
        let l = self.layout;
        let w = l.width();
        let i = self.len();
        self.rows.extend_from_slice(row);
        let rows = &self.rows;
        let states = |j: usize| {
            let r = &rows[j * w..(j + 1) * w];
            (&r[l.state()], &r[l.next_state()])
        };
        let (state, next_state) = states(i);
        let end = rows[i * w + l.episode_end()] > 0.5;
        self.linker.push(state, next_state, end, states);
    }

    pub(super) fn clear(&mut self) {
        self.rows.clear();
        self.linker.clear();
    }
}

/// One rollout as tensors, agent-major where the actor's outputs are (`[agents, n, ..]`).
pub(super) struct RolloutTensors {
    pub(super) states: Tensor,      // [n, S]
    pub(super) next_states: Tensor, // [n, S]
    pub(super) actions: Tensor,     // [agents, n, A]
    pub(super) behaviour: Tensor,   // [agents, n]
    pub(super) rewards: Vec<f32>,   // [n, agents]
}

/// One minibatch: the rollout tensors and the derived targets at the sampled rows.
pub(super) struct Minibatch {
    pub(super) states: Tensor,     // [b, S]
    pub(super) actions: Tensor,    // [agents, b, A]
    pub(super) behaviour: Tensor,  // [agents, b]
    pub(super) advantage: Tensor,  // [agents, b]
    pub(super) returns: Tensor,    // [b, agents]
    pub(super) old_values: Tensor, // [b, agents]
}

/// What `MappoLearner::targets` derives from a rollout.
pub(super) struct Targets {
    /// Normalised advantages `[agents, n]`.
    pub(super) advantage: Tensor,
    /// λ-returns `[n, agents]`, in [`ValueNorm`] units.
    pub(super) returns: Tensor,
    /// The pre-update predictions `[n, agents]`, in the same units.
    pub(super) old_values: Tensor,
    /// Fraction of rows whose successor was found.
    pub(super) linked: f32,
    /// Mean pre-update value in return units.
    pub(super) mean_value: f32,
}

/// Scalars of one minibatch step (host values).
#[derive(Default, Clone, Copy)]
pub(super) struct StepStats {
    pub(super) policy_loss: f32,
    pub(super) value_loss: f32,
    pub(super) entropy: f32,
    pub(super) clip_fraction: f32,
    pub(super) approx_kl: f32,
}
