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
//!   agent). PPO value clipping around the pre-update values is off: nothing sets it, and
//!   the checkpoint field that could (`value_clip`) is kept so existing checkpoints load.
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

use crate::RlError;
use crate::api::{Learner, PolicyWeights, TransitionLayout, UpdateStats};
use crate::config::RunConfig;
use crate::gae::{GaeInput, gae};
use crate::nets::{GaussianActorArch, ParamSet, gaussian_entropy, gaussian_logp};
use crate::optim::Adam;

mod checkpoint;
mod state;
#[cfg(test)]
mod tests;

pub use state::{DropCounts, MappoDiagnostics};
use state::{Minibatch, Rollout, RolloutTensors, StepStats, Targets, ValueArch, ValueNorm};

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
            actor_opt: Adam::new(&actor, t.learning_rate()),
            value_opt: Adam::new(&value, t.learning_rate()),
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

    #[cfg(test)]
    pub fn drop_counts(&self) -> DropCounts {
        self.dropped
    }

    /// Diagnostics of the last update (zeros before the first).
    #[cfg(test)]
    pub fn diagnostics(&self) -> MappoDiagnostics {
        self.last
    }

    /// The actor architecture (the rollout policy must use the same one).
    #[cfg(test)]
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
        self.save_to(dir, with_replay)
    }

    fn load(&mut self, dir: &Path) -> Result<(), RlError> {
        self.load_from(dir)
    }
}
