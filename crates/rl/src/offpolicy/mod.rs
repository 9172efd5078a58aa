//! The off-policy learners of docs/model.md §8: HMCA, MASAC, SAL (soft actor-critic family) and
//! MADDPG.
//!
//! They differ only in the critic and the actor head:
//! * `hmca`: self-attention critic (twin), tanh-Gaussian actors (gravity exploration is the
//!   policy's business, see [`crate::policy`]);
//! * `masac`: MLP centralised critic Q_m(s, a_1..a_N) (twin);
//! * `sal`: independent critics Q_m(s, a_m) (twin);
//! * `maddpg`: deterministic tanh actors, one MLP centralised critic, target actors.
//!
//! One update (Eqs. (25)–(28)): soft target y = r + γ (min_j Q̄_j(s', ā') − α log π̄(ā'|s')) with
//! ā' from the TARGET actors, bootstrapping through the time limit (episode_end is no terminal);
//! critic MSE; policy loss of agent m with its own fresh action and the others' replayed ones,
//! through a detached critic (no critic weight gradients are computed); Polyak targets.

use std::path::Path;

use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::RlError;
use crate::api::{Learner, PolicyWeights, TransitionLayout, UpdateStats};
use crate::config::{Algo, AttentionInput, NextActions, RunConfig, TrainConfig};
use crate::fused::FusedEngine;
use crate::nets::{self, AttentionCriticArch, MlpCriticArch, ParamSet, TanhActorArch};
use crate::optim::{Adam, polyak};
use crate::replay::{Batch, Replay};

mod engine;
pub use engine::{Engine, Params};

/// The critic architecture of an algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CriticArch {
    Attention(AttentionCriticArch),
    Mlp(MlpCriticArch),
}

impl CriticArch {
    pub fn for_algo(cfg: &TrainConfig, layout: TransitionLayout) -> Result<Self, RlError> {
        let twins = cfg.critic_count();
        let mlp = |centralised| {
            CriticArch::Mlp(MlpCriticArch {
                agents: layout.agents,
                state_dim: layout.state_dim,
                action_dim: layout.action_dim,
                hidden: cfg.hidden,
                twins,
                centralised,
            })
        };
        match cfg.algo {
            Algo::Hmca => Ok(CriticArch::Attention(AttentionCriticArch {
                agents: layout.agents,
                state_dim: layout.state_dim,
                action_dim: layout.action_dim,
                hidden: cfg.hidden,
                attention_dim: cfg.attention_dim,
                twins,
                kv_from_embeddings: cfg.attention_input == AttentionInput::Embeddings,
            })),
            Algo::Masac | Algo::Maddpg => Ok(mlp(true)),
            Algo::Sal => Ok(mlp(false)),
            other => Err(RlError::Config(format!(
                "{other} is not an off-policy actor-critic"
            ))),
        }
    }

    pub fn shapes(&self) -> nets::Shapes {
        match self {
            CriticArch::Attention(a) => a.shapes(),
            CriticArch::Mlp(m) => m.shapes(),
        }
    }

    pub fn twins(&self) -> usize {
        match self {
            CriticArch::Attention(a) => a.twins,
            CriticArch::Mlp(m) => m.twins,
        }
    }

    pub fn agents(&self) -> usize {
        match self {
            CriticArch::Attention(a) => a.agents,
            CriticArch::Mlp(m) => m.agents,
        }
    }

    /// Q `[twins, agents, B]`; `same` when `own` and `others` are the same tensor.
    pub fn q(
        &self,
        p: &[Tensor],
        s: &Tensor,
        own: &Tensor,
        others: &Tensor,
        same: bool,
    ) -> candle_core::Result<Tensor> {
        match self {
            CriticArch::Attention(a) => Ok(a.forward(p, s, own, others)?.0),
            CriticArch::Mlp(m) => m.forward(p, s, own, others, same),
        }
    }

    /// min over twins → `[agents, B]`.
    pub fn min_q(
        &self,
        p: &[Tensor],
        s: &Tensor,
        own: &Tensor,
        others: &Tensor,
        same: bool,
    ) -> candle_core::Result<Tensor> {
        let q = self.q(p, s, own, others, same)?;
        let mut m = q.get(0)?;
        for j in 1..self.twins() {
            m = m.minimum(&q.get(j)?)?;
        }
        Ok(m)
    }
}

/// Per-agent temperature: fixed, or tuned towards entropy −action_dim (SAC v2).
#[derive(Debug, Clone)]
struct Temperature {
    log_alpha: Vec<f32>,
    auto: bool,
    target_entropy: f32,
    lr: f32,
    m: Vec<f32>,
    v: Vec<f32>,
    step: u64,
}

impl Temperature {
    fn new(cfg: &TrainConfig, agents: usize, action_dim: usize) -> Self {
        Self {
            log_alpha: vec![(cfg.alpha.max(1e-12) as f32).ln(); agents],
            auto: cfg.auto_alpha,
            target_entropy: -(action_dim as f32),
            lr: cfg.learning_rate() as f32,
            m: vec![0.0; agents],
            v: vec![0.0; agents],
            step: 0,
        }
    }

    fn alphas(&self) -> Vec<f32> {
        self.log_alpha.iter().map(|l| l.exp()).collect()
    }

    /// One Adam step on L(log α_m) = −log α_m · mean_b(log π_m + H̄); gradient −mean(log π + H̄).
    fn update(&mut self, mean_logp: &[f32]) {
        if !self.auto {
            return;
        }
        self.step += 1;
        let (b1, b2) = (0.9f32, 0.999f32);
        let t = self.step as i32;
        for (i, lp) in mean_logp.iter().enumerate() {
            let g = -(lp + self.target_entropy);
            self.m[i] = b1 * self.m[i] + (1.0 - b1) * g;
            self.v[i] = b2 * self.v[i] + (1.0 - b2) * g * g;
            let mh = self.m[i] / (1.0 - b1.powi(t));
            let vh = self.v[i] / (1.0 - b2.powi(t));
            self.log_alpha[i] -= self.lr * mh / (vh.sqrt() + 1e-8);
        }
    }

    fn to_flat(&self) -> Vec<f32> {
        let mut out = self.log_alpha.clone();
        out.extend_from_slice(&self.m);
        out.extend_from_slice(&self.v);
        out.push(self.step as f32);
        out
    }

    fn load_flat(&mut self, flat: &[f32]) -> Result<(), RlError> {
        let a = self.log_alpha.len();
        if flat.len() != 3 * a + 1 {
            return Err(RlError::Shape(
                "temperature state has the wrong size".into(),
            ));
        }
        self.log_alpha.copy_from_slice(&flat[..a]);
        self.m.copy_from_slice(&flat[a..2 * a]);
        self.v.copy_from_slice(&flat[2 * a..3 * a]);
        self.step = flat[3 * a] as u64;
        Ok(())
    }
}

/// The networks and optimiser state of an off-policy learner (everything but the replay).
pub struct ActorCritic {
    pub algo: Algo,
    pub cfg: TrainConfig,
    pub layout: TransitionLayout,
    pub actor_arch: TanhActorArch,
    pub critic_arch: CriticArch,
    /// The networks and what updates them; the `ParamSet`s behind syncing accessors.
    engine: Engine,
    pub actor_opt: Adam,
    pub critic_opt: Adam,
    temperature: Temperature,
    rng: ChaCha8Rng,
    pub updates: u64,
}

/// A mini-batch as tensors: agent-major actions `[A, B, act]`, rewards `[A, B]`.
pub struct BatchTensors {
    pub s: Tensor,
    pub a: Tensor,
    pub r: Tensor,
    pub s2: Tensor,
}

impl BatchTensors {
    pub fn from_batch(b: &Batch, l: TransitionLayout) -> Result<Self, RlError> {
        let dev = Device::Cpu;
        let n = b.size;
        let s = Tensor::from_slice(&b.states, (n, l.state_dim), &dev)?;
        let s2 = Tensor::from_slice(&b.next_states, (n, l.state_dim), &dev)?;
        let a = Tensor::from_slice(&b.actions, (n, l.agents, l.action_dim), &dev)?
            .transpose(0, 1)?
            .contiguous()?;
        let r = Tensor::from_slice(&b.rewards, (n, l.agents), &dev)?
            .t()?
            .contiguous()?;
        Ok(Self { s, a, r, s2 })
    }
}

impl ActorCritic {
    pub fn new(cfg: &RunConfig, layout: TransitionLayout) -> Result<Self, RlError> {
        let t = &cfg.train;
        let actor_arch = crate::policy::actor_arch(cfg, layout);
        let critic_arch = CriticArch::for_algo(t, layout)?;
        // Same seed as the policy's init, so version 0 of both agree.
        let actor = crate::policy::init_actor(cfg, actor_arch)?;
        let critic = ParamSet::init(&critic_arch.shapes(), t.seed.wrapping_add(1))?;
        // What the fused engine does not implement (more agents than it holds) runs on
        // candle.
        let fused = if t.fused_update && FusedEngine::supports(actor_arch, &critic_arch) {
            let mut f = FusedEngine::new(actor_arch, &critic_arch, t.batch)?;
            f.next_from_current = t.next_actions == NextActions::Current;
            f.action_reg = t.maddpg_action_reg;
            f.set_precision(t.precision);
            Some(f)
        } else {
            None
        };
        let (actor_opt, critic_opt) = (
            Adam::new(&actor, t.learning_rate()),
            Adam::new(&critic, t.learning_rate()),
        );
        let params = Params {
            actor_target: actor.deep_clone()?,
            critic_target: critic.deep_clone()?,
            actor,
            critic,
        };
        Ok(Self {
            algo: t.algo,
            cfg: t.clone(),
            layout,
            actor_arch,
            critic_arch,
            engine: Engine::new(params, fused)?,
            actor_opt,
            critic_opt,
            temperature: Temperature::new(t, layout.agents, layout.action_dim),
            rng: ChaCha8Rng::seed_from_u64(t.seed ^ 0x1ea2_0002),
            updates: 0,
        })
    }

    /// True when updates run on the fused engine.
    pub fn is_fused(&self) -> bool {
        self.engine.is_fused()
    }

    /// The fused engine, if any (phase timings, GEMM kernel).
    pub fn fused(&self) -> Option<&FusedEngine> {
        self.engine.fused()
    }

    /// The fused engine to configure (the tests choose its GEMM kernel and threads).
    #[cfg(test)]
    pub fn fused_mut(&mut self) -> Option<&mut FusedEngine> {
        self.engine.fused_config()
    }

    /// The actor, up to date with the engine.
    pub fn actor(&self) -> Result<&ParamSet, RlError> {
        self.engine.actor()
    }

    /// The target actor, up to date with the engine.
    pub fn actor_target(&self) -> Result<&ParamSet, RlError> {
        self.engine.actor_target()
    }

    /// The critic, up to date with the engine.
    pub fn critic(&self) -> Result<&ParamSet, RlError> {
        self.engine.critic()
    }

    /// The target critic, up to date with the engine.
    pub fn critic_target(&self) -> Result<&ParamSet, RlError> {
        self.engine.critic_target()
    }

    /// Bring all four `ParamSet`s up to date now (the accessors do it lazily; `bench`
    /// times it).
    pub fn sync(&self) -> Result<(), RlError> {
        self.engine.params().map(|_| ())
    }

    /// One fused update on the engine's batch (already loaded).
    fn update_fused(&mut self) -> Result<UpdateStats, RlError> {
        let actors_learn = self.actors_learn();
        let alphas = self.temperature.alphas();
        let (gamma, tau) = (self.cfg.bootstrap_discount() as f32, self.cfg.tau as f32);
        let f = self
            .engine
            .fused_mut()?
            .ok_or_else(|| RlError::Config("no fused engine".into()))?;
        let st = f.update(
            &mut self.rng,
            &alphas,
            gamma,
            tau,
            &mut self.actor_opt,
            &mut self.critic_opt,
            actors_learn,
        );
        if actors_learn {
            self.temperature.update(&st.mean_logp);
        }
        self.updates += 1;
        let alphas = self.temperature.alphas();
        Ok(UpdateStats {
            critic_loss: st.critic_loss,
            actor_loss: st.actor_loss,
            alpha: alphas.iter().sum::<f32>() / alphas.len() as f32,
            mean_q: st.mean_q,
        })
    }

    /// One update on a replay batch (the learner's path): fused, or candle's.
    pub fn update_on_batch(&mut self, b: &Batch) -> Result<UpdateStats, RlError> {
        let Some(f) = self.engine.fused_mut()? else {
            let bt = BatchTensors::from_batch(b, self.layout)?;
            return self.update_on(&bt);
        };
        if f.batch_size != b.size {
            f.resize(b.size);
        }
        f.load_batch(b)?;
        self.update_fused()
    }

    fn sac(&self) -> bool {
        self.actor_arch.stochastic
    }

    /// False during the first `train.actor_delay` updates: the critics learn the behaviour's
    /// value before the actors follow their gradient.
    fn actors_learn(&self) -> bool {
        self.updates >= self.cfg.actor_delay
    }

    /// The end of a critic-only update on candle's path: the policy noise drawn all the same
    /// (so the random stream matches the fused engine's), the critic's Polyak step, no actor
    /// or temperature step.
    fn critic_only_tail(
        &mut self,
        bt: &BatchTensors,
        critic_loss: f32,
        mean_q: f32,
    ) -> Result<UpdateStats, RlError> {
        if self.sac() {
            self.noise(bt.s.dim(0)?)?;
        }
        let p = self.engine.params_mut()?;
        polyak(&p.critic_target, &p.critic, self.cfg.tau as f32)?;
        self.updates += 1;
        let alphas = self.temperature.alphas();
        Ok(UpdateStats {
            critic_loss,
            actor_loss: 0.0,
            alpha: alphas.iter().sum::<f32>() / alphas.len() as f32,
            mean_q,
        })
    }

    fn noise(&mut self, b: usize) -> Result<Tensor, RlError> {
        let l = self.layout;
        nets::normal_tensor(&mut self.rng, &[l.agents, b, l.action_dim])
    }

    /// Alphas as a `[A, 1]` tensor for broadcasting against `[A, B]`.
    fn alpha_tensor(&self) -> Result<Tensor, RlError> {
        let a = self.temperature.alphas();
        Ok(Tensor::from_vec(a, (self.layout.agents, 1), &Device::Cpu)?)
    }

    /// The soft (or, MADDPG, plain) TD target `[A, B]`; computed on detached targets.
    pub fn td_target(&mut self, bt: &BatchTensors) -> Result<Tensor, RlError> {
        let b = bt.s.dim(0)?;
        let pa = match self.cfg.next_actions {
            NextActions::Target => self.actor_target()?.detached(),
            NextActions::Current => self.actor()?.detached(),
        };
        let pc = self.critic_target()?.detached();
        let gamma = self.cfg.bootstrap_discount();
        let next_v = if self.sac() {
            let (mean, log_std) = self.actor_arch.mean_log_std(&pa, &bt.s2)?;
            let eps = self.noise(b)?;
            let (a2, logp2) = nets::tanh_gaussian_sample(&mean, &log_std, &eps)?;
            let q2 = self.critic_arch.min_q(&pc, &bt.s2, &a2, &a2, true)?;
            (q2 - logp2.broadcast_mul(&self.alpha_tensor()?)?)?
        } else {
            let a2 = self.actor_arch.deterministic(&pa, &bt.s2)?;
            self.critic_arch.min_q(&pc, &bt.s2, &a2, &a2, true)?
        };
        // No (1 − done): the slot-T end is a time limit, so we bootstrap through it. With
        // n-step rows (`crate::nstep`) r is already the discounted n-reward sum and gamma γⁿ.
        Ok((&bt.r + (next_v * gamma)?)?.detach())
    }

    /// Critic loss Σ_twins Σ_m mean_b (Q − y)², gradient step. Returns (loss, mean Q).
    pub fn critic_step(&mut self, bt: &BatchTensors, y: &Tensor) -> Result<(f32, f32), RlError> {
        let b = bt.s.dim(0)? as f64;
        let critic = &self.engine.params_mut()?.critic;
        let q = self
            .critic_arch
            .q(&critic.tensors(), &bt.s, &bt.a, &bt.a, true)?;
        let loss = (q.broadcast_sub(&y.unsqueeze(0)?)?.sqr()?.sum_all()? / b)?;
        let grads = loss.backward()?;
        self.critic_opt.step(critic, &grads)?;
        let mean_q = q.mean_all()?.to_scalar::<f32>()?;
        Ok((loss.to_scalar::<f32>()?, mean_q))
    }

    /// The policy loss of each agent `[A]` (Eq. (27)) and mean log π per agent. Agent m's loss
    /// uses its own fresh action and the others' replayed actions; critic weights are detached,
    /// so only the actors get gradients.
    pub fn actor_loss_per_agent(
        &mut self,
        bt: &BatchTensors,
    ) -> Result<(Tensor, Vec<f32>), RlError> {
        let b = bt.s.dim(0)? as f64;
        let pa = self.actor()?.tensors();
        let pc = self.critic()?.detached();
        if self.sac() {
            let (mean, log_std) = self.actor_arch.mean_log_std(&pa, &bt.s)?;
            let eps = self.noise(bt.s.dim(0)?)?;
            let (a_new, logp) = nets::tanh_gaussian_sample(&mean, &log_std, &eps)?;
            let q = self.critic_arch.min_q(&pc, &bt.s, &a_new, &bt.a, false)?;
            let per_agent = ((logp.broadcast_mul(&self.alpha_tensor()?)? - q)?.sum(1)? / b)?;
            let mean_logp = logp.mean(1)?.to_vec1::<f32>()?;
            Ok((per_agent, mean_logp))
        } else {
            let head = self.actor_arch.head(&pa, &bt.s)?;
            let a_new = head.tanh()?;
            let q = self.critic_arch.min_q(&pc, &bt.s, &a_new, &bt.a, false)?;
            // A small pre-activation penalty keeps MADDPG's Q from diverging (openai/maddpg #19).
            let d = (head.dim(1)? * head.dim(2)?) as f64;
            let reg = (head.sqr()?.sum((1, 2))? * (self.cfg.maddpg_action_reg / d))?;
            let per_agent = ((q.sum(1)? / (-b))? + reg)?;
            Ok((per_agent, vec![0.0; self.layout.agents]))
        }
    }

    /// One full update of all agents on one batch: critics, actors, temperature, targets.
    pub fn update_on(&mut self, bt: &BatchTensors) -> Result<UpdateStats, RlError> {
        if let Some(f) = self.engine.fused_mut()? {
            let b = bt.s.dim(0)?;
            if f.batch_size != b {
                f.resize(b);
            }
            let fb = &mut f.batch;
            for (dst, src) in [
                (&mut fb.s, &bt.s),
                (&mut fb.s2, &bt.s2),
                (&mut fb.a, &bt.a),
                (&mut fb.r, &bt.r),
            ] {
                dst.copy_from_slice(&src.flatten_all()?.to_vec1::<f32>()?);
            }
            return self.update_fused();
        }
        let y = self.td_target(bt)?;
        let (critic_loss, mean_q) = self.critic_step(bt, &y)?;
        if !self.actors_learn() {
            return self.critic_only_tail(bt, critic_loss, mean_q);
        }
        let (per_agent, mean_logp) = self.actor_loss_per_agent(bt)?;
        let loss = per_agent.sum_all()?;
        let grads = loss.backward()?;
        let p = self.engine.params_mut()?;
        self.actor_opt.step(&p.actor, &grads)?;
        self.temperature.update(&mean_logp);
        let tau = self.cfg.tau as f32;
        polyak(&p.critic_target, &p.critic, tau)?;
        polyak(&p.actor_target, &p.actor, tau)?;
        self.updates += 1;
        let alphas = self.temperature.alphas();
        Ok(UpdateStats {
            critic_loss,
            actor_loss: loss.to_scalar::<f32>()?,
            alpha: alphas.iter().sum::<f32>() / alphas.len() as f32,
            mean_q,
        })
    }

    pub fn export_policy(&self) -> Result<PolicyWeights, RlError> {
        let meta = [
            ("algo".to_string(), self.algo.name().to_string()),
            ("version".to_string(), self.updates.to_string()),
        ]
        .into_iter()
        .collect();
        Ok(PolicyWeights {
            version: self.updates,
            algo: self.algo.name().to_string(),
            bytes: self.actor()?.to_safetensors(Some(meta))?,
        })
    }

    /// Networks as safetensors files, optimiser and temperature state in `optim.safetensors`.
    pub fn save(&self, dir: &Path) -> Result<(), RlError> {
        let p = self.engine.params()?;
        for (name, p) in p.named() {
            std::fs::write(
                dir.join(format!("{name}.safetensors")),
                p.to_safetensors(None)?,
            )?;
        }
        let flat = [
            ("actor_adam", self.actor_opt.to_flat()),
            ("critic_adam", self.critic_opt.to_flat()),
            ("temperature", self.temperature.to_flat()),
        ];
        std::fs::write(
            dir.join("optim.safetensors"),
            crate::checkpoint::flat_to_safetensors(&flat)?,
        )?;
        Ok(())
    }

    pub fn load(&mut self, dir: &Path) -> Result<(), RlError> {
        let ck = |e: RlError| RlError::Checkpoint {
            path: dir.display().to_string(),
            reason: e.to_string(),
        };
        // Overwritten in place: the fused engine takes them before its next update.
        let p = self.engine.params_mut()?;
        for (name, p) in p.named() {
            let bytes = std::fs::read(dir.join(format!("{name}.safetensors")))?;
            p.load_safetensors(&bytes).map_err(ck)?;
        }
        let bytes = std::fs::read(dir.join("optim.safetensors"))?;
        let flat = crate::checkpoint::flat_from_safetensors(&bytes).map_err(ck)?;
        let get = |name: &str| {
            flat.iter()
                .find(|(n, _)| n == name)
                .map(|(_, v)| v.as_slice())
                .ok_or_else(|| ck(RlError::Shape(format!("optim state lacks '{name}'"))))
        };
        self.actor_opt.load_flat(get("actor_adam")?).map_err(ck)?;
        self.critic_opt.load_flat(get("critic_adam")?).map_err(ck)?;
        self.temperature.load_flat(get("temperature")?).map_err(ck)
    }
}

/// Replay + [`ActorCritic`]: the [`Learner`] of `hmca`, `masac`, `maddpg` and `sal`.
pub struct OffPolicyLearner {
    pub net: ActorCritic,
    replay: Replay,
    batch: Batch,
    rng: ChaCha8Rng,
}

impl OffPolicyLearner {
    pub fn new(cfg: &RunConfig, layout: TransitionLayout) -> Result<Self, RlError> {
        cfg.train.validate()?;
        check_layout(layout)?;
        Ok(Self {
            net: ActorCritic::new(cfg, layout)?,
            replay: Replay::new(layout, cfg.train.replay_capacity)?,
            batch: Batch::new(layout, cfg.train.batch),
            rng: ChaCha8Rng::seed_from_u64(cfg.train.seed ^ 0x5a3_0003),
        })
    }

    #[cfg(test)]
    pub fn replay(&self) -> &Replay {
        &self.replay
    }
}

/// A layout must have at least one agent, a state and an action.
pub fn check_layout(layout: TransitionLayout) -> Result<(), RlError> {
    if layout.agents == 0 || layout.state_dim == 0 || layout.action_dim == 0 {
        return Err(RlError::Shape(format!(
            "degenerate transition layout {layout:?}"
        )));
    }
    Ok(())
}

impl Learner for OffPolicyLearner {
    fn layout(&self) -> TransitionLayout {
        self.net.layout
    }
    fn on_policy(&self) -> bool {
        false
    }
    fn insert(&mut self, rows: &[f32], _policy_version: u64) -> Result<usize, RlError> {
        self.replay.insert(rows)
    }
    fn stored(&self) -> usize {
        self.replay.len()
    }
    fn ready(&self) -> bool {
        self.replay.len() >= self.net.cfg.learning_starts.max(1)
    }
    fn update(&mut self) -> Result<Option<UpdateStats>, RlError> {
        if !self.ready() {
            return Ok(None);
        }
        self.replay.sample(&mut self.rng, &mut self.batch)?;
        self.net.update_on_batch(&self.batch).map(Some)
    }
    fn updates(&self) -> u64 {
        self.net.updates
    }
    fn export_policy(&self) -> Result<PolicyWeights, RlError> {
        self.net.export_policy()
    }
    fn save(&self, dir: &Path, with_replay: bool) -> Result<(), RlError> {
        std::fs::create_dir_all(dir)?;
        self.net.save(dir)?;
        if with_replay {
            self.replay.save(&dir.join("replay.bin"))?;
        }
        crate::checkpoint::write_counters(
            dir,
            self.net.algo,
            self.net.updates,
            self.replay.inserted(),
        )
    }
    fn load(&mut self, dir: &Path) -> Result<(), RlError> {
        let c = crate::checkpoint::read_counters(dir)?;
        if c.algo != self.net.algo.name() {
            return Err(RlError::Checkpoint {
                path: dir.display().to_string(),
                reason: format!("checkpoint is for '{}', not '{}'", c.algo, self.net.algo),
            });
        }
        self.net.load(dir)?;
        self.net.updates = c.updates;
        let replay = dir.join("replay.bin");
        if replay.exists() {
            self.replay.load(&replay)?;
        }
        Ok(())
    }
}
