//! MAPPO (Yu et al. 2022; reference `marlbenchmark/on-policy`), the on-policy baseline of
//! docs/model.md §8: per-agent Gaussian actors with a state-independent log σ
//! ([`GaussianActorArch`], the reference's `DiagGaussian`; the environment clips the raw samples
//! into the action box), one shared centralised value network with normalised targets, GAE, clipped
//! surrogate.
//!
//! Data flow. Workers sample with the actor of some version `v` and send rows tagged with `v`;
//! [`MappoLearner::insert`] keeps rows with `updates − v ≤ mappo_max_staleness` (the importance
//! ratio against the stored `behaviour_logp` corrects for the lag) and links each row to its
//! copy's next row ([`crate::gae::SegmentLinker`]: `next_state` of one slot is bit-identical
//! to `state` of the next). Once `mappo_rollout` rows are held, [`MappoLearner::update`] runs
//! `mappo_epochs` passes of shuffled minibatches over everything held, then clears it.
//!
//! Value function. The state is global (docs/model.md §7), so one centralised V(s) serves every
//! agent, but rewards are per agent (the incentive b_m and the constraint penalties differ by UAV),
//! so the value network has one output per agent: V(s) ∈ R^agents, a shared trunk with per-agent
//! heads. A single scalar V would be a wrong baseline for every agent whose reward differs
//! from the mean.
//!
//! Losses per minibatch, all agents at once:
//! * policy: −mean(min(ρ A, clip(ρ, 1 ± ε) A)), ρ = exp(log π_θ(a|s) − behaviour_logp) with
//!   the exact Gaussian log-density of the stored raw (unclipped) sample, and advantages
//!   normalised over the rollout (mean/std of all agents' advantages, as the reference);
//! * entropy bonus: the closed-form Gaussian entropy Σ_d (log σ_d + ½ log 2πe), averaged over
//!   agents (it only acts on log σ);
//! * value: MSE to the λ-returns in [`ValueNorm`] units (running mean/std of the returns, per
//!   agent), optionally PPO-clipped around the pre-update values
//!   ([`MappoLearner::set_value_clip`]; off by default, see research notes §7.3).
//!
//! Actor and value have separate Adam optimisers over disjoint parameters, so one backward pass
//! of the summed loss serves both and a value-loss coefficient would be a no-op under Adam's
//! scale invariance; none is used.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::RlError;
use crate::api::{Learner, PolicyWeights, TransitionLayout, UpdateStats};
use crate::checkpoint::{flat_from_safetensors, flat_to_safetensors, write_counters};
use crate::config::{Algo, RunConfig};
use crate::gae::{GaeInput, SegmentLinker, gae};
use crate::nets::{GaussianActorArch, ParamSet, Shapes, gaussian_entropy, gaussian_logp};
use crate::optim::Adam;

/// Name written into [`PolicyWeights::algo`].
pub const ALGO: &str = "mappo";

/// Added to the advantage standard deviation before dividing (as the reference).
const ADV_STD_EPS: f32 = 1e-5;

/// MAPPO's hyper-parameters, taken from [`crate::config::TrainConfig`] once.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Hyper {
    gamma: f32,
    lambda: f32,
    clip: f32,
    entropy: f32,
    epochs: usize,
    minibatch: usize,
    rollout: usize,
    max_staleness: u64,
}

/// Why rows were refused by [`MappoLearner::insert`].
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

/// Diagnostics of the last update beyond [`UpdateStats`].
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
struct ValueArch {
    state_dim: usize,
    hidden: usize,
    agents: usize,
}

impl ValueArch {
    fn shapes(&self) -> Shapes {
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
    fn forward(&self, p: &[Tensor], obs: &Tensor) -> candle_core::Result<Tensor> {
        let layer = |x: &Tensor, i: usize| x.broadcast_matmul(&p[i])?.broadcast_add(&p[i + 1]);
        let h = layer(obs, 0)?.relu()?;
        let h = layer(&h, 2)?.relu()?;
        layer(&h, 4)?.squeeze(0)
    }
}

/// β of [`ValueNorm`]'s running moments (the reference's 0.99999: close to a plain average of
/// every rollout seen, debiased).
const VALUE_NORM_BETA: f64 = 0.99999;
/// Floor of [`ValueNorm`]'s variance (the reference's 1e-2).
const VALUE_NORM_MIN_VAR: f64 = 1e-2;

/// Running per-agent mean and variance of the λ-returns (the reference's `ValueNorm`). The
/// value network predicts returns in these normalised units, so its targets are O(1) whatever
/// the reward scale (here a return is about −40 with γ = 0.95, and a freshly initialised
/// network outputs ≈ 0: without it the value, and so every advantage, is dominated for many
/// updates by that offset). GAE runs on denormalised predictions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct ValueNorm {
    mean: Vec<f64>,
    mean_sq: Vec<f64>,
    debias: f64,
}

impl ValueNorm {
    fn new(agents: usize) -> Self {
        Self {
            mean: vec![0.0; agents],
            mean_sq: vec![0.0; agents],
            debias: 0.0,
        }
    }

    /// (mean, std) of agent `k`; the identity before the first update.
    fn stats(&self, k: usize) -> (f64, f64) {
        if self.debias <= 0.0 {
            return (0.0, 1.0);
        }
        let mean = self.mean[k] / self.debias;
        let var = (self.mean_sq[k] / self.debias - mean * mean).max(VALUE_NORM_MIN_VAR);
        (mean, var.sqrt())
    }

    /// Fold in a batch of returns `[n, agents]`.
    fn update(&mut self, returns: &[f32]) {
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
    fn denormalise(&self, x: &mut [f32]) {
        let m = self.mean.len();
        for (i, v) in x.iter_mut().enumerate() {
            let (mean, std) = self.stats(i % m);
            *v = (f64::from(*v) * std + mean) as f32;
        }
    }

    /// In place, `[n, agents]`: return units → normalised.
    fn normalise(&self, x: &mut [f32]) {
        let m = self.mean.len();
        for (i, v) in x.iter_mut().enumerate() {
            let (mean, std) = self.stats(i % m);
            *v = ((f64::from(*v) - mean) / std) as f32;
        }
    }
}

/// The rows held for the next update, in arrival order, with their successor links.
#[derive(Debug, Clone)]
struct Rollout {
    layout: TransitionLayout,
    rows: Vec<f32>,
    linker: SegmentLinker,
}

impl Rollout {
    fn new(layout: TransitionLayout, capacity_rows: usize) -> Self {
        Self {
            layout,
            rows: Vec::with_capacity(capacity_rows * layout.width()),
            linker: SegmentLinker::new(),
        }
    }

    fn len(&self) -> usize {
        self.linker.len()
    }

    fn row(&self, i: usize) -> &[f32] {
        let w = self.layout.width();
        &self.rows[i * w..(i + 1) * w]
    }

    fn push(&mut self, row: &[f32]) {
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

    fn clear(&mut self) {
        self.rows.clear();
        self.linker.clear();
    }
}

/// One rollout as tensors, agent-major where the actor's outputs are (`[agents, n, ..]`).
struct RolloutTensors {
    states: Tensor,      // [n, S]
    next_states: Tensor, // [n, S]
    actions: Tensor,     // [agents, n, A]
    behaviour: Tensor,   // [agents, n]
    rewards: Vec<f32>,   // [n, agents]
}

/// One minibatch: the rollout tensors and the derived targets at the sampled rows.
struct Minibatch {
    states: Tensor,     // [b, S]
    actions: Tensor,    // [agents, b, A]
    behaviour: Tensor,  // [agents, b]
    advantage: Tensor,  // [agents, b]
    returns: Tensor,    // [b, agents]
    old_values: Tensor, // [b, agents]
}

/// What [`MappoLearner::targets`] derives from a rollout.
struct Targets {
    /// Normalised advantages `[agents, n]`.
    advantage: Tensor,
    /// λ-returns `[n, agents]`, in [`ValueNorm`] units.
    returns: Tensor,
    /// The pre-update predictions `[n, agents]`, in the same units.
    old_values: Tensor,
    /// Fraction of rows whose successor was found.
    linked: f32,
    /// Mean pre-update value in return units.
    mean_value: f32,
}

/// Scalars of one minibatch step (host values).
#[derive(Default, Clone, Copy)]
struct StepStats {
    policy_loss: f32,
    value_loss: f32,
    entropy: f32,
    clip_fraction: f32,
    approx_kl: f32,
}

/// Counters persisted beside the networks.
#[derive(Debug, Serialize, Deserialize)]
struct SavedState {
    algo: String,
    layout: TransitionLayout,
    updates: u64,
    inserted: u64,
    dropped: DropCounts,
    rng_seed: [u8; 32],
    /// `u128` as a decimal string (JSON numbers are not 128-bit safe).
    rng_word_pos: String,
    value_clip: Option<f32>,
    /// Absent in checkpoints written before value normalisation (then: fresh statistics).
    #[serde(default)]
    value_norm: Option<ValueNorm>,
}

const STATE_FILE: &str = "mappo.state.json";
const ACTOR_FILE: &str = "mappo.actor.safetensors";
const VALUE_FILE: &str = "mappo.value.safetensors";
const OPTIM_FILE: &str = "mappo.optim.safetensors";
const ROLLOUT_FILE: &str = "mappo.rollout.safetensors";

/// Multi-agent PPO learner (see the module docs).
pub struct MappoLearner {
    layout: TransitionLayout,
    hp: Hyper,
    actor_arch: GaussianActorArch,
    value_arch: ValueArch,
    actor: ParamSet,
    value: ParamSet,
    actor_opt: Adam,
    value_opt: Adam,
    rollout: Rollout,
    updates: u64,
    /// Rows accepted over the learner's life.
    inserted: u64,
    dropped: DropCounts,
    value_clip: Option<f32>,
    value_norm: ValueNorm,
    rng: ChaCha8Rng,
    last: MappoDiagnostics,
}

impl MappoLearner {
    pub fn new(cfg: &RunConfig, layout: TransitionLayout) -> Result<Self, RlError> {
        let t = &cfg.train;
        t.validate()?;
        if layout.state_dim == 0 || layout.agents == 0 || layout.action_dim == 0 {
            return Err(RlError::Shape(format!(
                "mappo needs positive layout dimensions, got {layout:?}"
            )));
        }
        let hp = Hyper {
            gamma: t.gamma as f32,
            lambda: t.mappo_gae_lambda as f32,
            clip: t.mappo_clip as f32,
            entropy: t.mappo_entropy as f32,
            epochs: t.mappo_epochs,
            minibatch: t.mappo_minibatch,
            rollout: t.mappo_rollout,
            max_staleness: t.mappo_max_staleness,
        };
        if !(0.0..=1.0).contains(&hp.lambda) {
            return Err(RlError::Config(format!(
                "mappo_gae_lambda must lie in [0, 1], got {}",
                hp.lambda
            )));
        }
        let actor_arch = GaussianActorArch {
            agents: layout.agents,
            state_dim: layout.state_dim,
            hidden: t.hidden,
            action_dim: layout.action_dim,
        };
        let value_arch = ValueArch {
            state_dim: layout.state_dim,
            hidden: t.hidden,
            agents: layout.agents,
        };
        // The actor takes the run seed, as `policy::ActorPolicy` does: a worker that samples
        // before its first weight download already acts with version 0 of this actor, so its
        // behaviour_logp is right. The value init and the minibatch/entropy noise get streams
        // of their own.
        let actor = actor_arch.init(t.seed)?;
        let value = ParamSet::init(&value_arch.shapes(), t.seed ^ 0x3a99_0001)?;
        let rng = ChaCha8Rng::seed_from_u64(t.seed ^ 0x3a99_0002);
        Ok(Self {
            layout,
            hp,
            actor_arch,
            value_arch,
            actor_opt: Adam::new(&actor, t.lr),
            value_opt: Adam::new(&value, t.lr),
            actor,
            value,
            rollout: Rollout::new(layout, hp.rollout),
            updates: 0,
            inserted: 0,
            dropped: DropCounts::default(),
            value_clip: None,
            value_norm: ValueNorm::new(layout.agents),
            rng,
            last: MappoDiagnostics::default(),
        })
    }

    pub fn drop_counts(&self) -> DropCounts {
        self.dropped
    }

    /// Diagnostics of the last update (zeros before the first).
    pub fn diagnostics(&self) -> MappoDiagnostics {
        self.last
    }

    /// Clip the value prediction to within `clip` of its pre-update value (PPO2 value
    /// clipping); `None` (the default) is plain MSE.
    pub fn set_value_clip(&mut self, clip: Option<f32>) {
        self.value_clip = clip.filter(|c| c.is_finite() && *c > 0.0);
    }

    /// The actor architecture (the rollout policy must use the same one).
    pub fn actor_arch(&self) -> GaussianActorArch {
        self.actor_arch
    }

    /// Whether rows sampled by policy `version` are fresh enough to train on now.
    fn accepts(&self, version: u64) -> bool {
        version <= self.updates && self.updates - version <= self.hp.max_staleness
    }

    /// Copy the held rows into tensors (with atanh-able actions kept as stored).
    fn rollout_tensors(&self) -> Result<RolloutTensors, RlError> {
        let l = self.layout;
        let (n, m, s, a) = (self.rollout.len(), l.agents, l.state_dim, l.action_dim);
        let mut states = Vec::with_capacity(n * s);
        let mut next_states = Vec::with_capacity(n * s);
        let mut actions = vec![0.0f32; m * n * a];
        let mut behaviour = vec![0.0f32; m * n];
        let mut rewards = Vec::with_capacity(n * m);
        for t in 0..n {
            let row = self.rollout.row(t);
            states.extend_from_slice(&row[l.state()]);
            next_states.extend_from_slice(&row[l.next_state()]);
            rewards.extend_from_slice(&row[l.rewards()]);
            let acts = &row[l.actions()];
            let logp = &row[l.behaviour_logp()];
            for k in 0..m {
                actions[(k * n + t) * a..(k * n + t + 1) * a]
                    .copy_from_slice(&acts[k * a..(k + 1) * a]);
                behaviour[k * n + t] = logp[k];
            }
        }
        let dev = &Device::Cpu;
        Ok(RolloutTensors {
            states: Tensor::from_vec(states, (n, s), dev)?,
            next_states: Tensor::from_vec(next_states, (n, s), dev)?,
            actions: Tensor::from_vec(actions, (m, n, a), dev)?,
            behaviour: Tensor::from_vec(behaviour, (m, n), dev)?,
            rewards,
        })
    }

    /// V(s) of a batch as a host vector `[n, agents]` (no graph).
    fn values_of(&self, states: &Tensor) -> Result<Vec<f32>, RlError> {
        let v = self.value_arch.forward(&self.value.detached(), states)?;
        Ok(v.flatten_all()?.to_vec1::<f32>()?)
    }

    /// One clipped-surrogate + value + entropy step on a minibatch; steps both optimisers.
    fn step(&mut self, mb: &Minibatch) -> Result<StepStats, RlError> {
        let actor = self.actor.tensors();
        let mean = self.actor_arch.mean(&actor, &mb.states)?; // [m, b, A]
        let log_std = self.actor_arch.log_std(&actor)?; // [m, 1, A]
        let logp = gaussian_logp(&mb.actions, &mean, &log_std)?; // [m, b]
        let log_ratio = (&logp - &mb.behaviour)?;
        let ratio = log_ratio.exp()?;
        let policy_loss = clipped_surrogate_loss(&ratio, &mb.advantage, self.hp.clip)?;
        // Closed form per agent, averaged over agents.
        let entropy = gaussian_entropy(&log_std)?.mean_all()?;

        let v = self.value_arch.forward(&self.value.tensors(), &mb.states)?; // [b, m]
        let value_loss = self.value_loss(&v, mb)?;

        let total = ((&policy_loss - (&entropy * f64::from(self.hp.entropy))?)? + &value_loss)?;
        let grads = total.backward()?;
        self.actor_opt.step(&self.actor, &grads)?;
        self.value_opt.step(&self.value, &grads)?;

        let r = ratio.detach();
        let outside = r
            .affine(1.0, -1.0)?
            .abs()?
            .gt(f64::from(self.hp.clip))?
            .to_dtype(DType::F32)?
            .mean_all()?;
        let lr = log_ratio.detach();
        let kl = ((r - 1.0)? - lr)?.mean_all()?;
        Ok(StepStats {
            policy_loss: policy_loss.to_scalar::<f32>()?,
            value_loss: value_loss.to_scalar::<f32>()?,
            entropy: entropy.to_scalar::<f32>()?,
            clip_fraction: outside.to_scalar::<f32>()?,
            approx_kl: kl.to_scalar::<f32>()?,
        })
    }

    fn value_loss(&self, v: &Tensor, mb: &Minibatch) -> Result<Tensor, RlError> {
        let err = (v - &mb.returns)?.sqr()?;
        let loss = match self.value_clip {
            None => err,
            Some(c) => {
                let c = f64::from(c);
                let clipped = (&mb.old_values + (v - &mb.old_values)?.clamp(-c, c)?)?;
                err.maximum(&(clipped - &mb.returns)?.sqr()?)?
            }
        };
        Ok(loss.mean_all()?)
    }

    /// GAE over the held rollout: normalised advantages `[agents, n]`, returns and values
    /// `[n, agents]`, and the fraction of linked rows.
    fn targets(&mut self, data: &RolloutTensors) -> Result<Targets, RlError> {
        let (n, m) = (self.rollout.len(), self.layout.agents);
        let mut values = self.values_of(&data.states)?;
        let mut next_values = self.values_of(&data.next_states)?;
        self.value_norm.denormalise(&mut values);
        self.value_norm.denormalise(&mut next_values);
        let successors = self.rollout.linker.successors();
        let mut adv = vec![0.0f32; n * m];
        let mut ret = vec![0.0f32; n * m];
        let input = GaeInput {
            agents: m,
            rewards: &data.rewards,
            values: &values,
            next_values: &next_values,
            successors,
        };
        gae(input, self.hp.gamma, self.hp.lambda, &mut adv, &mut ret)?;
        normalise(&mut adv);
        // The value targets (and the pre-update values, for value clipping) in the units of
        // the statistics that include this rollout.
        let mean_value = values.iter().sum::<f32>() / values.len().max(1) as f32;
        self.value_norm.update(&ret);
        self.value_norm.normalise(&mut ret);
        self.value_norm.normalise(&mut values);
        // [n, m] → [m, n] to match the actor's agent-major log-probs.
        let mut adv_mn = vec![0.0f32; n * m];
        for t in 0..n {
            for k in 0..m {
                adv_mn[k * n + t] = adv[t * m + k];
            }
        }
        let linked = successors.iter().filter(|s| s.is_some()).count() as f32 / n.max(1) as f32;
        let dev = &Device::Cpu;
        Ok(Targets {
            advantage: Tensor::from_vec(adv_mn, (m, n), dev)?,
            returns: Tensor::from_vec(ret, (n, m), dev)?,
            old_values: Tensor::from_vec(values, (n, m), dev)?,
            linked,
            mean_value,
        })
    }

    fn save_state(&self, dir: &Path) -> Result<(), RlError> {
        let state = SavedState {
            algo: ALGO.into(),
            layout: self.layout,
            updates: self.updates,
            inserted: self.inserted,
            dropped: self.dropped,
            rng_seed: self.rng.get_seed(),
            rng_word_pos: self.rng.get_word_pos().to_string(),
            value_clip: self.value_clip,
            value_norm: Some(self.value_norm.clone()),
        };
        let json = serde_json::to_string_pretty(&state).map_err(|e| checkpoint(dir, e))?;
        std::fs::write(dir.join(STATE_FILE), json)?;
        Ok(())
    }

    fn load_state(&mut self, dir: &Path) -> Result<(), RlError> {
        let text = std::fs::read_to_string(dir.join(STATE_FILE))?;
        let state: SavedState = serde_json::from_str(&text).map_err(|e| checkpoint(dir, e))?;
        if state.algo != ALGO || state.layout != self.layout {
            return Err(checkpoint(
                dir,
                format!(
                    "holds {} with layout {:?}, this learner is {ALGO} with {:?}",
                    state.algo, state.layout, self.layout
                ),
            ));
        }
        let word_pos: u128 = state
            .rng_word_pos
            .parse()
            .map_err(|e| checkpoint(dir, format!("rng_word_pos: {e}")))?;
        self.updates = state.updates;
        self.inserted = state.inserted;
        self.dropped = state.dropped;
        self.value_clip = state.value_clip;
        self.value_norm = match state.value_norm {
            Some(v) if v.mean.len() == self.layout.agents && v.mean_sq.len() == v.mean.len() => v,
            Some(_) => return Err(checkpoint(dir, "value_norm does not match the layout")),
            None => ValueNorm::new(self.layout.agents),
        };
        self.rng = ChaCha8Rng::from_seed(state.rng_seed);
        self.rng.set_word_pos(word_pos);
        Ok(())
    }
}

fn checkpoint(dir: &Path, reason: impl std::fmt::Display) -> RlError {
    RlError::Checkpoint {
        path: dir.display().to_string(),
        reason: reason.to_string(),
    }
}

/// In place: subtract the mean, divide by (std + ε).
fn normalise(x: &mut [f32]) {
    if x.is_empty() {
        return;
    }
    let n = x.len() as f64;
    let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = x
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    let scale = 1.0 / (var.sqrt() as f32 + ADV_STD_EPS);
    for v in x {
        *v = (*v - mean as f32) * scale;
    }
}

/// PPO's clipped surrogate, as a loss: −mean(min(ρ A, clip(ρ, 1 − ε, 1 + ε) A)).
///
/// The gradient w.r.t. ρ vanishes wherever the clipped term is the minimum, i.e. for ρ > 1 + ε
/// with A > 0 and ρ < 1 − ε with A < 0: the update cannot push the ratio further out.
pub fn clipped_surrogate_loss(
    ratio: &Tensor,
    advantage: &Tensor,
    clip: f32,
) -> candle_core::Result<Tensor> {
    let c = f64::from(clip);
    let unclipped = (ratio * advantage)?;
    let clipped = (ratio.clamp(1.0 - c, 1.0 + c)? * advantage)?;
    unclipped.minimum(&clipped)?.mean_all()?.neg()
}

/// Build the index tensor of one minibatch.
fn index_tensor(idx: &[u32]) -> Result<Tensor, RlError> {
    Ok(Tensor::from_slice(idx, idx.len(), &Device::Cpu)?)
}

impl Learner for MappoLearner {
    fn layout(&self) -> TransitionLayout {
        self.layout
    }

    fn on_policy(&self) -> bool {
        true
    }

    /// Rows of one call may interleave any number of environment copies, as long as each
    /// copy's rows arrive in time order (see [`crate::gae::SegmentLinker`]).
    fn insert(&mut self, rows: &[f32], policy_version: u64) -> Result<usize, RlError> {
        let l = self.layout;
        let w = l.width();
        if !rows.len().is_multiple_of(w) {
            return Err(RlError::Shape(format!(
                "{} values is not a multiple of the row width {w}",
                rows.len()
            )));
        }
        let n = rows.len() / w;
        if !self.accepts(policy_version) {
            self.dropped.stale += n as u64;
            return Ok(0);
        }
        let mut kept = 0;
        for row in rows.chunks_exact(w) {
            if row.iter().any(|x| !x.is_finite()) {
                self.dropped.non_finite += 1;
            } else if row[l.behaviour_logp()].iter().all(|&x| x == 0.0) {
                self.dropped.no_logp += 1;
            } else {
                self.rollout.push(row);
                kept += 1;
            }
        }
        self.inserted += kept as u64;
        Ok(kept)
    }

    /// Rows refused so far (all reasons); see [`MappoLearner::drop_counts`].
    fn dropped(&self) -> u64 {
        self.dropped.total()
    }

    fn stored(&self) -> usize {
        self.rollout.len()
    }

    fn ready(&self) -> bool {
        self.rollout.len() >= self.hp.rollout
    }

    fn update(&mut self) -> Result<Option<UpdateStats>, RlError> {
        if !self.ready() {
            return Ok(None);
        }
        let data = self.rollout_tensors()?;
        let Targets {
            advantage,
            returns,
            old_values,
            linked,
            mean_value,
        } = self.targets(&data)?;
        let n = self.rollout.len();
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut sum = StepStats::default();
        let mut steps = 0usize;
        for _ in 0..self.hp.epochs {
            order.shuffle(&mut self.rng);
            for chunk in order.chunks(self.hp.minibatch) {
                let idx = index_tensor(chunk)?;
                let mb = Minibatch {
                    states: data.states.index_select(&idx, 0)?,
                    actions: data.actions.index_select(&idx, 1)?,
                    behaviour: data.behaviour.index_select(&idx, 1)?,
                    advantage: advantage.index_select(&idx, 1)?,
                    returns: returns.index_select(&idx, 0)?,
                    old_values: old_values.index_select(&idx, 0)?,
                };
                let s = self.step(&mb)?;
                sum.policy_loss += s.policy_loss;
                sum.value_loss += s.value_loss;
                sum.entropy += s.entropy;
                sum.clip_fraction += s.clip_fraction;
                sum.approx_kl += s.approx_kl;
                steps += 1;
            }
        }
        let k = 1.0 / steps.max(1) as f32;
        let detached = self.actor.detached();
        let mean_std = self
            .actor_arch
            .log_std(&detached)?
            .exp()?
            .mean_all()?
            .to_scalar::<f32>()?;
        let mean_abs_mean = self
            .actor_arch
            .mean(&detached, &data.states)?
            .abs()?
            .mean_all()?
            .to_scalar::<f32>()?;
        self.last = MappoDiagnostics {
            rows: n,
            linked,
            entropy: sum.entropy * k,
            clip_fraction: sum.clip_fraction * k,
            approx_kl: sum.approx_kl * k,
            mean_std,
            mean_abs_mean,
            value_loss: sum.value_loss * k,
            mean_reward: data.rewards.iter().sum::<f32>() / data.rewards.len().max(1) as f32,
        };
        tracing::debug!(update = self.updates, diagnostics = ?self.last, "mappo update");
        self.rollout.clear();
        self.updates += 1;
        Ok(Some(UpdateStats {
            critic_loss: sum.value_loss * k,
            actor_loss: sum.policy_loss * k,
            alpha: self.hp.entropy,
            mean_q: mean_value,
        }))
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn export_policy(&self) -> Result<PolicyWeights, RlError> {
        let meta = HashMap::from([
            ("algo".to_string(), ALGO.to_string()),
            ("version".to_string(), self.updates.to_string()),
        ]);
        Ok(PolicyWeights {
            version: self.updates,
            algo: ALGO.into(),
            bytes: self.actor.to_safetensors(Some(meta))?,
        })
    }

    fn save(&self, dir: &Path, with_replay: bool) -> Result<(), RlError> {
        std::fs::create_dir_all(dir)?;
        std::fs::write(dir.join(ACTOR_FILE), self.actor.to_safetensors(None)?)?;
        std::fs::write(dir.join(VALUE_FILE), self.value.to_safetensors(None)?)?;
        let optim = [
            ("actor_adam", self.actor_opt.to_flat()),
            ("value_adam", self.value_opt.to_flat()),
        ];
        std::fs::write(dir.join(OPTIM_FILE), flat_to_safetensors(&optim)?)?;
        let rollout_path = dir.join(ROLLOUT_FILE);
        if with_replay && self.rollout.len() > 0 {
            let rows = [("rows", self.rollout.rows.clone())];
            std::fs::write(&rollout_path, flat_to_safetensors(&rows)?)?;
        } else if rollout_path.exists() {
            // A stale rollout from an earlier save must not be resurrected by `load`.
            std::fs::remove_file(&rollout_path)?;
        }
        // The trainer reads (and extends) the counters every learner writes.
        write_counters(dir, Algo::Mappo, self.updates, self.inserted)?;
        self.save_state(dir)
    }

    fn load(&mut self, dir: &Path) -> Result<(), RlError> {
        self.load_state(dir)?;
        self.actor
            .load_safetensors(&std::fs::read(dir.join(ACTOR_FILE))?)?;
        self.value
            .load_safetensors(&std::fs::read(dir.join(VALUE_FILE))?)?;
        let optim = flat_from_safetensors(&std::fs::read(dir.join(OPTIM_FILE))?)?;
        for (name, opt) in [
            ("actor_adam", &mut self.actor_opt),
            ("value_adam", &mut self.value_opt),
        ] {
            let flat = flat_named(&optim, name)
                .ok_or_else(|| checkpoint(dir, format!("{OPTIM_FILE} lacks {name}")))?;
            opt.load_flat(flat)?;
        }
        self.rollout.clear();
        let rollout_path = dir.join(ROLLOUT_FILE);
        if rollout_path.exists() {
            let saved = flat_from_safetensors(&std::fs::read(&rollout_path)?)?;
            let rows = flat_named(&saved, "rows")
                .ok_or_else(|| checkpoint(dir, format!("{ROLLOUT_FILE} lacks rows")))?;
            if !rows.len().is_multiple_of(self.layout.width()) {
                return Err(checkpoint(dir, "rollout rows do not match the layout"));
            }
            for row in rows.chunks_exact(self.layout.width()) {
                self.rollout.push(row);
            }
        }
        Ok(())
    }
}

fn flat_named<'a>(items: &'a [(String, Vec<f32>)], name: &str) -> Option<&'a [f32]> {
    items
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, v)| v.as_slice())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::normal_tensor;
    use candle_core::Var;
    use rand::Rng;

    const LAYOUT: TransitionLayout = TransitionLayout {
        state_dim: 3,
        agents: 2,
        action_dim: 2,
    };
    const TARGET: [[f32; 2]; 2] = [[0.5, -0.3], [-0.6, 0.2]];

    fn small_config(rollout: usize) -> RunConfig {
        let mut cfg = RunConfig::default();
        cfg.train.algo = crate::config::Algo::Mappo;
        cfg.train.hidden = 32;
        cfg.train.mappo_rollout = rollout;
        cfg.train.mappo_minibatch = 64;
        cfg.train.mappo_epochs = 5;
        cfg.train.seed = 7;
        cfg
    }

    /// Samples `n` one-slot bandit episodes from exported weights: reward of agent k is
    /// −‖a_k − TARGET_k‖², states are noise (the best action does not depend on them).
    fn bandit_rows(weights: &PolicyWeights, n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
        let l = LAYOUT;
        let arch = GaussianActorArch {
            agents: l.agents,
            state_dim: l.state_dim,
            hidden: 32,
            action_dim: l.action_dim,
        };
        let params = arch.init(0).unwrap();
        params.load_safetensors(&weights.bytes).unwrap();
        let states: Vec<f32> = (0..n * l.state_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let obs = Tensor::from_vec(states.clone(), (n, l.state_dim), &Device::Cpu).unwrap();
        let p = params.tensors();
        let mean = arch.mean(&p, &obs).unwrap();
        let log_std = arch.log_std(&p).unwrap();
        let eps = normal_tensor(rng, mean.dims()).unwrap();
        let act = (&mean + eps.broadcast_mul(&log_std.exp().unwrap()).unwrap()).unwrap();
        let logp = gaussian_logp(&act, &mean, &log_std).unwrap();
        let act = act.to_vec3::<f32>().unwrap(); // [m][n][a]
        let logp = logp.to_vec2::<f32>().unwrap(); // [m][n]
        let mut rows = Vec::with_capacity(n * l.width());
        for t in 0..n {
            rows.extend_from_slice(&states[t * l.state_dim..(t + 1) * l.state_dim]);
            for a in &act {
                rows.extend_from_slice(&a[t]);
            }
            for (k, a) in act.iter().enumerate() {
                // The environment clips the raw sample into the action box.
                let d: f32 = a[t]
                    .iter()
                    .zip(TARGET[k])
                    .map(|(x, y)| (x.clamp(-1.0, 1.0) - y).powi(2))
                    .sum();
                rows.push(-d);
            }
            rows.extend((0..l.state_dim).map(|_| rng.random_range(-1.0f32..1.0)));
            rows.extend(logp.iter().map(|lp| lp[t]));
            rows.push(1.0); // episode end: every slot is a one-step episode
            rows.push(0.0);
        }
        rows
    }

    fn deterministic_error(learner: &MappoLearner) -> f32 {
        let obs = Tensor::zeros((1, LAYOUT.state_dim), DType::F32, &Device::Cpu).unwrap();
        let a = learner
            .actor_arch
            .deterministic(&learner.actor.tensors(), &obs)
            .unwrap()
            .to_vec3::<f32>()
            .unwrap();
        let mut worst = 0.0f32;
        for (k, target) in TARGET.iter().enumerate() {
            let d: f32 = a[k][0]
                .iter()
                .zip(target)
                .map(|(x, y)| (x - y).powi(2))
                .sum();
            worst = worst.max(d.sqrt());
        }
        worst
    }

    #[test]
    fn clipped_surrogate_has_no_gradient_outside_the_clip_range() {
        let ratio = Var::from_vec(vec![1.5f32, 1.1, 0.5, 0.5, 1.5], 5, &Device::Cpu).unwrap();
        let adv = Tensor::from_vec(vec![1.0f32, 1.0, -1.0, 1.0, -1.0], 5, &Device::Cpu).unwrap();
        let loss = clipped_surrogate_loss(ratio.as_tensor(), &adv, 0.2).unwrap();
        let grad = loss.backward().unwrap();
        let g = grad
            .get(ratio.as_tensor())
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        // Clipped (no gradient): ρ=1.5 with A>0, ρ=0.5 with A<0. Elsewhere dL/dρ = −A/n.
        let expected = [0.0, -0.2, 0.0, -0.2, 0.2];
        for (g, e) in g.iter().zip(expected) {
            assert!((g - e).abs() < 1e-6, "{g} vs {e}");
        }
    }

    #[test]
    fn staleness_filter_drops_and_counts_old_rows() {
        let mut cfg = small_config(8);
        cfg.train.mappo_epochs = 1;
        let mut learner = MappoLearner::new(&cfg, LAYOUT).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let rows = bandit_rows(&learner.export_policy().unwrap(), 8, &mut rng);
        assert_eq!(
            learner.insert(&rows, 1).unwrap(),
            0,
            "newer than the learner"
        );
        assert_eq!(learner.insert(&rows, 0).unwrap(), 8);
        assert!(learner.ready());
        learner.update().unwrap().unwrap();
        assert_eq!((learner.updates(), learner.stored()), (1, 0));
        assert_eq!(learner.insert(&rows, 0).unwrap(), 8, "one update old: kept");
        learner.update().unwrap().unwrap();
        assert_eq!(
            learner.insert(&rows, 0).unwrap(),
            0,
            "two updates old: dropped"
        );
        assert_eq!(learner.insert(&rows, 2).unwrap(), 8);
        assert_eq!(learner.drop_counts().stale, 16);
        assert_eq!(learner.dropped(), 16);
    }

    #[test]
    fn insert_refuses_rows_without_logp_or_with_nan_and_bad_lengths() {
        let mut learner = MappoLearner::new(&small_config(8), LAYOUT).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut rows = bandit_rows(&learner.export_policy().unwrap(), 3, &mut rng);
        let w = LAYOUT.width();
        for i in LAYOUT.behaviour_logp() {
            rows[i] = 0.0; // row 0: no behaviour log-prob
        }
        rows[w] = f32::NAN; // row 1
        assert_eq!(learner.insert(&rows, 0).unwrap(), 1);
        let counts = learner.drop_counts();
        assert_eq!((counts.no_logp, counts.non_finite), (1, 1));
        assert!(learner.insert(&rows[..w - 1], 0).is_err());
        assert!(learner.update().unwrap().is_none(), "not ready");
    }

    #[test]
    fn mappo_learns_a_multi_agent_bandit() {
        let mut cfg = small_config(256);
        // lr 3e-3: at 3e-4 the σ = 1 start leaves the signal-to-noise ratio of this bandit so
        // low that 40 updates only reach an error of 0.6 (0.4 at 1e-3). 3e-3 is safe because log σ
        // is state-independent: it stays at σ ≈ 0.1 here, where a state-dependent log σ (a
        // tanh-Gaussian head) collapses σ at this rate and blows up the ratios (clip fraction 0.6).
        cfg.train.lr = 3e-3;
        let mut learner = MappoLearner::new(&cfg, LAYOUT).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let before = deterministic_error(&learner);
        for _ in 0..40 {
            let weights = learner.export_policy().unwrap();
            let rows = bandit_rows(&weights, 256, &mut rng);
            assert_eq!(learner.insert(&rows, weights.version).unwrap(), 256);
            let stats = learner.update().unwrap().unwrap();
            assert!(stats.actor_loss.is_finite() && stats.critic_loss.is_finite());
        }
        let after = deterministic_error(&learner);
        let diag = learner.diagnostics();
        assert!(diag.entropy.is_finite() && diag.approx_kl >= -1e-4);
        assert!(diag.mean_std > 0.02 && diag.clip_fraction < 0.5, "{diag:?}");
        assert_eq!(learner.updates(), 40);
        assert!(after < 0.1 && after < before / 4.0, "{before} -> {after}");
    }

    #[test]
    fn gae_uses_linked_successors_of_interleaved_copies() {
        // Two copies, time-major, 4 slots: every row but the last of each copy links.
        let mut learner = MappoLearner::new(&small_config(8), LAYOUT).unwrap();
        let w = LAYOUT.width();
        let mut rows = Vec::new();
        for t in 0..4 {
            for c in 0..2 {
                let mut row = vec![0.1f32; w];
                let s = |t: usize| [c as f32, t as f32, 0.0];
                row[LAYOUT.state()].copy_from_slice(&s(t));
                row[LAYOUT.next_state()].copy_from_slice(&s(t + 1));
                row[LAYOUT.episode_end()] = 0.0;
                rows.extend(row);
            }
        }
        assert_eq!(learner.insert(&rows, 0).unwrap(), 8);
        let succ = learner.rollout.linker.successors().to_vec();
        assert_eq!(
            succ,
            [
                Some(2),
                Some(3),
                Some(4),
                Some(5),
                Some(6),
                Some(7),
                None,
                None
            ]
        );
        learner.update().unwrap().unwrap();
        assert!((learner.diagnostics().linked - 0.75).abs() < 1e-6);
    }

    #[test]
    fn export_loads_into_the_gaussian_actor_and_carries_the_version() {
        let learner = MappoLearner::new(&small_config(8), LAYOUT).unwrap();
        let weights = learner.export_policy().unwrap();
        assert_eq!((weights.version, weights.algo.as_str()), (0, ALGO));
        let params = ParamSet::init(&learner.actor_arch().shapes(), 99).unwrap();
        params.load_safetensors(&weights.bytes).unwrap();
        for (a, b) in params.vars.iter().zip(&learner.actor.vars) {
            let d = (a.as_tensor() - b.as_tensor()).unwrap().abs().unwrap();
            assert_eq!(d.max_all().unwrap().to_scalar::<f32>().unwrap(), 0.0);
        }
    }

    /// The rollout side is `ActorPolicy`, a separate implementation of the same actor: loading
    /// our export must make its behaviour log-probs agree with ours on its own samples
    /// (importance ratio 1), or every importance ratio would be off by the difference.
    #[test]
    fn actor_policy_loads_export_and_its_logp_matches_ours() {
        let mut cfg = small_config(64);
        let mut learner = MappoLearner::new(&cfg, LAYOUT).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        // Train a little so the exported actor is not the shared version-0 init.
        let rows = bandit_rows(&learner.export_policy().unwrap(), 64, &mut rng);
        learner.insert(&rows, 0).unwrap();
        learner.update().unwrap().unwrap();
        cfg.train.seed = 999; // the policy's own init differs: only the load makes them agree
        let mut policy = crate::make_policy(&cfg, LAYOUT).unwrap();
        policy.load(&learner.export_policy().unwrap()).unwrap();
        assert_eq!(policy.version(), 1);

        let n = 256;
        let obs: Vec<f32> = (0..n * LAYOUT.state_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let mut actions = vec![0.0; n * LAYOUT.agents * LAYOUT.action_dim];
        let mut logp = vec![0.0; n * LAYOUT.agents];
        let explore = crate::api::ActMode::Explore { progress: 1.0 };
        policy
            .act(&obs, n, explore, &mut actions, &mut logp)
            .unwrap();

        let x = Tensor::from_vec(obs, (n, LAYOUT.state_dim), &Device::Cpu).unwrap();
        let p = learner.actor.tensors();
        let mean = learner.actor_arch.mean(&p, &x).unwrap();
        let log_std = learner.actor_arch.log_std(&p).unwrap();
        // [n, agents, A] → [agents, n, A]
        let a = Tensor::from_vec(actions, (n, LAYOUT.agents, LAYOUT.action_dim), &Device::Cpu)
            .unwrap()
            .transpose(0, 1)
            .unwrap()
            .contiguous()
            .unwrap();
        let ours = gaussian_logp(&a, &mean, &log_std).unwrap();
        let theirs = Tensor::from_vec(logp, (n, LAYOUT.agents), &Device::Cpu)
            .unwrap()
            .t()
            .unwrap();
        let worst = (ours - theirs)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        // Exact Gaussian log-densities of the raw samples on both sides: only rounding differs.
        assert!(worst < 1e-4, "max |log ratio| = {worst}");
    }

    #[test]
    fn save_and_load_resume_identically() {
        let dir = std::env::temp_dir().join(format!("uavirs-mappo-ckpt-{}", std::process::id()));
        let cfg = small_config(64);
        let mut a = MappoLearner::new(&cfg, LAYOUT).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let rows = bandit_rows(&a.export_policy().unwrap(), 64, &mut rng);
        a.insert(&rows, 0).unwrap();
        a.update().unwrap().unwrap();
        let more = bandit_rows(&a.export_policy().unwrap(), 64, &mut rng);
        a.insert(&more, 1).unwrap();
        a.save(&dir, true).unwrap();

        let mut other = cfg.clone();
        other.train.seed = 123;
        let mut b = MappoLearner::new(&other, LAYOUT).unwrap();
        b.load(&dir).unwrap();
        assert_eq!((b.updates(), b.stored()), (1, 64));
        let (sa, sb) = (a.update().unwrap().unwrap(), b.update().unwrap().unwrap());
        assert_eq!(sa, sb, "same networks, optimiser state, rollout and rng");
        for (x, y) in a.actor.vars.iter().zip(&b.actor.vars) {
            let d = (x.as_tensor() - y.as_tensor()).unwrap().abs().unwrap();
            assert_eq!(d.max_all().unwrap().to_scalar::<f32>().unwrap(), 0.0);
        }
        let counters = crate::checkpoint::read_counters(&dir).unwrap();
        assert_eq!((counters.algo.as_str(), counters.updates), (ALGO, 1));
        assert_eq!(counters.inserted, 128);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn env_config(rollout: usize) -> RunConfig {
        let text = format!(
            "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 25\n\
             [train]\nalgo = \"mappo\"\nhidden = 32\nmappo_rollout = {rollout}\n\
             mappo_minibatch = 30\nmappo_epochs = 2\nseed = 11\n"
        );
        RunConfig::from_toml_str(&text).unwrap()
    }

    /// Against the real environment and the trainer's row packing: every row but each copy's
    /// episode end and its last row of the rollout finds its successor, i.e. `next_obs` of a
    /// slot is bit-identical to the next `observe`.
    #[test]
    fn real_env_rows_link_into_per_copy_trajectories() {
        let cfg = env_config(60);
        let layout = crate::layout_of(&cfg.scenario);
        let copies = 2;
        let mut env = uavirs_env::vec_env::VecEnv::new(&cfg.scenario, 5, copies).unwrap();
        let mut out = uavirs_env::vec_env::StepOut::new(&env);
        let mut learner = MappoLearner::new(&cfg, layout).unwrap();
        let mut policy = crate::make_policy(&cfg, layout).unwrap();
        policy.load(&learner.export_policy().unwrap()).unwrap();
        let mut obs = vec![0.0; copies * layout.state_dim];
        let mut actions = vec![0.0; copies * layout.agents * layout.action_dim];
        let mut logp = vec![0.0; copies * layout.agents];
        let mut rows = vec![0.0; copies * layout.width()];
        env.reset();
        while !learner.ready() {
            env.observe(&mut obs);
            let mode = crate::api::ActMode::Explore { progress: 0.0 };
            policy
                .act(&obs, copies, mode, &mut actions, &mut logp)
                .unwrap();
            env.step(&actions, &mut out).unwrap();
            crate::trainer::pack_rows(layout, &obs, &actions, &out, &logp, 0.0, &mut rows);
            assert_eq!(learner.insert(&rows, policy.version()).unwrap(), copies);
        }
        // 30 slots per copy: the episode end at slot 25 and the rollout's last row are cut.
        let linked = learner.rollout.linker.successors().iter().flatten().count();
        assert_eq!(linked, 60 - 2 * copies);
        let stats = learner.update().unwrap().unwrap();
        assert!(stats.critic_loss.is_finite() && stats.actor_loss.is_finite());
        assert_eq!(learner.dropped(), 0);
    }

    /// Paper-size update time (8 UAVs, state 28, hidden 256, rollout 2000, minibatch 500, 5
    /// epochs). A measurement, not a check: run with
    /// `cargo test --release -p uavirs-rl mappo_paper_size_update_time -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn mappo_paper_size_update_time() {
        let mut cfg = RunConfig::default();
        cfg.train.algo = crate::config::Algo::Mappo;
        let layout = crate::layout_of(&cfg.scenario);
        let mut learner = MappoLearner::new(&cfg, layout).unwrap();
        let rows = crate::bench::random_rows(layout, cfg.train.mappo_rollout, 1);
        let mut times = Vec::new();
        for i in 0..6 {
            learner.insert(&rows, learner.updates()).unwrap();
            let t = std::time::Instant::now();
            learner.update().unwrap().unwrap();
            if i > 0 {
                times.push(t.elapsed().as_secs_f64());
            }
        }
        times.sort_by(f64::total_cmp);
        let steps = cfg.train.mappo_epochs * cfg.train.mappo_rollout / cfg.train.mappo_minibatch;
        let median = times[times.len() / 2];
        println!(
            "mappo update ({} agents, state {}, hidden {}, rollout {}, {} minibatch steps): \
             {:.0} ms median, {:.1} ms per minibatch step",
            layout.agents,
            layout.state_dim,
            cfg.train.hidden,
            cfg.train.mappo_rollout,
            steps,
            median * 1e3,
            median * 1e3 / steps as f64
        );
    }

    /// The trainer end to end on the small scenario of `tests/learns.rs` (2 UAVs, 25-slot
    /// episodes, 4 copies, 1200 episodes = 150 updates of 200 rows): MAPPO's deterministic
    /// policy must beat uniform random by a margin. Measured (seed 3): −2.25 against −3.11
    /// (seeds 1–7: margins 0.60–1.25); about 3–4 s in release. The test scores the deterministic
    /// policy because a good stochastic training reward alone does not imply it: a tanh-Gaussian
    /// actor with a state-dependent log σ scored −3.67 here at a training reward of −2.05 (see
    /// docs/notes/mappo.md).
    #[test]
    fn mappo_beats_random_on_a_small_scenario() {
        use crate::trainer::{MeanMetrics, Trainer, TrainerOptions, evaluate};
        let text = "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 25\n\
             [train]\nalgo = \"mappo\"\nepisodes = 1200\nhidden = 32\nlr = 0.0003\n\
             mappo_rollout = 200\nmappo_minibatch = 50\nmappo_epochs = 5\nseed = 3\n";
        let cfg = RunConfig::from_toml_str(text).unwrap();
        let opts = TrainerOptions {
            copies: 4,
            ..Default::default()
        };
        let mut trainer = Trainer::new(cfg.clone(), opts).unwrap();
        let mut train_rewards = Vec::new();
        trainer
            .run(&mut |r, _| train_rewards.push(r.mean_reward))
            .unwrap();
        let tenth = (train_rewards.len() / 10).max(1);
        let avg = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let layout = crate::layout_of(&cfg.scenario);
        let mut policy = crate::make_policy(&cfg, layout).unwrap();
        policy
            .load(&trainer.learner().export_policy().unwrap())
            .unwrap();
        let reward = |p: &mut dyn crate::api::Policy| {
            MeanMetrics::of(&evaluate(&cfg, p, 8, 999, 4).unwrap()).mean_reward
        };
        let learned = reward(policy.as_mut());
        let mut random_cfg = cfg.clone();
        random_cfg.train.algo = crate::config::Algo::Random;
        let mut random = crate::make_policy(&random_cfg, layout).unwrap();
        let baseline = reward(random.as_mut());
        let msg = format!(
            "mappo: {} updates; training reward first/last 10 %: {:.3} / {:.3}; \
             deterministic eval {learned:.3} vs random {baseline:.3}",
            trainer.learner().updates(),
            avg(&train_rewards[..tenth]),
            avg(&train_rewards[train_rewards.len() - tenth..]),
        );
        println!("{msg}");
        assert!(learned.is_finite() && baseline.is_finite());
        assert!(learned > baseline + 0.3, "{msg}");
    }
}
