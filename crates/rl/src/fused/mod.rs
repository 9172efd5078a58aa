//! The off-policy learner update by hand: forward and backward of the tanh-squashed actors
//! (Gaussian, or deterministic for MADDPG) and the twin critics (self-attention for HMCA, MLP
//! for MASAC, SAL and MADDPG; [`critics::CriticNet`]) over flat `f32` buffers, GEMMs from the
//! `gemm` crate, every activation and gradient in a preallocated workspace (no allocation per
//! update).
//!
//! The maths is exactly [`crate::offpolicy::ActorCritic::update_on`] (the candle autograd
//! path is the reference; tests below compare the two): TD target from the target actors and
//! twin target critics (soft with a Gaussian actor), critic MSE step, policy step through the
//! updated critic (own fresh action, others' replayed actions, no critic weight gradients;
//! MADDPG's pre-activation penalty), Adam, then the caller's temperature update and Polyak
//! averaging. One update loop serves every critic.
//!
//! Parameter buffers hold the tensors of `TanhActorArch::shapes()` and the critic's
//! `shapes()` back to back in that order ([`layout::Layout`]); every kernel finds its weights
//! by tensor name, and syncing with the candle `ParamSet`s is one copy per tensor.

// Index-heavy numeric kernels: explicit index loops and long argument lists read best here.
#![allow(clippy::needless_range_loop, clippy::too_many_arguments)]

pub mod actor;
pub mod adam;
pub mod bf16;
pub mod critic;
pub mod critics;
pub mod gemm;
pub mod layout;
pub mod mlp_critic;
pub mod simd;
mod timing;
pub mod twins;

use timing::Lap;
pub use timing::PhaseTimes;

/// The attention kernels keep per-agent scores on the stack: at most this many agents.
pub const MAX_AGENTS: usize = 64;

#[cfg(test)]
mod tests;

use std::time::Instant;

use rand::Rng;

use crate::RlError;
use crate::nets::{ParamSet, TanhActorArch};
use crate::offpolicy::CriticArch;
use crate::optim::Adam;
use actor::{ActorAct, ActorDims};
use critics::{CriticNet, CriticWs};
use gemm::Parallelism;
use layout::{Layout, MlpLayout, flat_to_params, params_to_flat};

/// What one fused update reports (the caller adds the temperature).
#[derive(Debug, Clone)]
pub struct FusedStats {
    pub critic_loss: f32,
    pub actor_loss: f32,
    pub mean_q: f32,
    /// Mean log π per agent (for the temperature update).
    pub mean_logp: Vec<f32>,
}

/// The mini-batch in the engine's (agent-major) layout.
pub struct FusedBatch {
    /// `[B, S]`
    pub s: Vec<f32>,
    /// `[B, S]`
    pub s2: Vec<f32>,
    /// `[A, B, D]`
    pub a: Vec<f32>,
    /// `[A, B]`
    pub r: Vec<f32>,
}

/// Flat parameters, targets, gradients and the workspace of the fused update.
pub struct FusedEngine {
    pub ad: ActorDims,
    pub cn: CriticNet,
    pub batch_size: usize,
    /// Where each named tensor of the actor's (critic's) `shapes()` lies in its buffers.
    pub actor_layout: Layout,
    pub critic_layout: Layout,
    al: MlpLayout,
    /// The live parameters (the learner's `ParamSet`s are copies, see
    /// [`crate::offpolicy::Engine`]).
    actor: Vec<f32>,
    actor_target: Vec<f32>,
    /// The soft target's next actions come from the current actor, not the target one.
    pub next_from_current: bool,
    /// MADDPG's pre-activation penalty: `action_reg` × mean over (sample, action) of head²
    /// per agent (deterministic actors only).
    pub action_reg: f64,
    critic: Vec<f32>,
    critic_target: Vec<f32>,
    g_actor: Vec<f32>,
    g_critic: Vec<f32>,
    pub batch: FusedBatch,
    aw: ActorAct,
    cw: CriticWs,
    /// Workspace and noise of the target pass (separate so it can overlap the critic pass).
    aw_t: ActorAct,
    cw_t: CriticWs,
    eps_t: Vec<f32>,
    eps: Vec<f32>,
    y: Vec<f32>,
    dqv: Vec<f32>,
    dact: Vec<f32>,
    dlogp: Vec<f32>,
    pub par: Parallelism,
    pub times: PhaseTimes,
    /// The bf16 tile kernel of the large GEMMs, if any (else all GEMMs are f32).
    bf16: Option<bf16::Kernel>,
}

impl FusedEngine {
    /// Whether the fused engine implements this actor and critic (else candle runs).
    pub fn supports(actor: TanhActorArch, critic: &CriticArch) -> bool {
        actor.agents == critic.agents() && CriticNet::supports(critic)
    }

    pub fn new(actor: TanhActorArch, critic: &CriticArch, batch: usize) -> Result<Self, RlError> {
        let critic_layout = Layout::new(&critic.shapes());
        let cn = CriticNet::new(critic, &critic_layout)?;
        if actor.agents != cn.agents()
            || actor.state_dim != cn.state()
            || actor.action_dim != cn.action()
            || batch == 0
        {
            return Err(RlError::Shape(
                "fused engine: actor and critic shapes disagree".into(),
            ));
        }
        let ad = ActorDims {
            agents: actor.agents,
            state: actor.state_dim,
            hidden: actor.hidden,
            action: actor.action_dim,
            stochastic: actor.stochastic,
        };
        let actor_layout = Layout::new(&actor.shapes());
        let (an, ncp) = (actor_layout.len(), critic_layout.len());
        let threads = rayon::current_num_threads();
        // The batch-sized workspace starts empty; `resize` allocates it, here and later.
        let mut fused = Self {
            ad,
            cn,
            batch_size: 0,
            al: MlpLayout::new(&actor_layout, "actor")?,
            actor_layout,
            critic_layout,
            actor: vec![0.0; an],
            actor_target: vec![0.0; an],
            next_from_current: false,
            action_reg: 0.0,
            critic: vec![0.0; ncp],
            critic_target: vec![0.0; ncp],
            g_actor: vec![0.0; an],
            g_critic: vec![0.0; ncp],
            batch: FusedBatch {
                s: Vec::new(),
                s2: Vec::new(),
                a: Vec::new(),
                r: Vec::new(),
            },
            aw: ActorAct::new(ad, 0),
            cw: cn.workspace(0),
            aw_t: ActorAct::new(ad, 0),
            cw_t: cn.workspace(0),
            eps_t: Vec::new(),
            eps: Vec::new(),
            y: Vec::new(),
            dqv: Vec::new(),
            dact: Vec::new(),
            dlogp: vec![0.0; ad.agents],
            par: if threads > 1 {
                Parallelism::Rayon(threads)
            } else {
                Parallelism::None
            },
            times: PhaseTimes::default(),
            bf16: None,
        };
        fused.resize(batch);
        Ok(fused)
    }

    /// Choose the GEMM precision. `Bf16` takes the machine's bf16 kernel (AMX, else
    /// AVX-512-BF16) and without either stays on f32 GEMMs (logged); see
    /// [`Self::bf16_kernel`] for what runs.
    pub fn set_precision(&mut self, p: crate::config::Precision) {
        let kern = match p {
            crate::config::Precision::Fp32 => None,
            crate::config::Precision::Bf16 => {
                let k = bf16::Kernel::native();
                if k.is_none() {
                    tracing::warn!(
                        backend = bf16::backend().name(),
                        "precision bf16: neither AMX nor AVX-512-BF16 here, the fused engine runs f32 GEMMs"
                    );
                }
                k
            }
            crate::config::Precision::Bf16Emulated => Some(bf16::Kernel::emulated()),
        };
        self.set_bf16_kernel(kern);
    }

    /// Route the large GEMMs through this bf16 kernel (`None`: f32). Tests force the
    /// portable kernel here to check the bf16 path on machines without AMX.
    pub fn set_bf16_kernel(&mut self, kern: Option<bf16::Kernel>) {
        self.bf16 = kern;
        self.aw.bf.kern = kern;
        self.cw.set_bf16_kernel(kern);
        self.aw_t.bf.kern = kern;
        self.cw_t.set_bf16_kernel(kern);
    }

    /// The bf16 kernel in use (`None`: every GEMM is f32).
    #[cfg(test)]
    pub fn bf16_kernel(&self) -> Option<bf16::Kernel> {
        self.bf16
    }

    /// (Re)allocate the batch-sized workspace for `batch` rows (parameters kept).
    pub fn resize(&mut self, batch: usize) {
        let (na, nd) = (self.ad.agents, self.ad.action);
        self.batch_size = batch;
        self.batch = FusedBatch {
            s: vec![0.0; batch * self.ad.state],
            s2: vec![0.0; batch * self.ad.state],
            a: vec![0.0; na * batch * nd],
            r: vec![0.0; na * batch],
        };
        self.aw = ActorAct::new(self.ad, batch);
        self.cw = self.cn.workspace(batch);
        self.aw_t = ActorAct::new(self.ad, batch);
        self.cw_t = self.cn.workspace(batch);
        self.eps_t = vec![0.0; na * batch * nd];
        self.eps = vec![0.0; na * batch * nd];
        self.y = vec![0.0; na * batch];
        self.dqv = vec![0.0; self.cn.copies() * batch];
        self.dact = vec![0.0; na * batch * nd];
        self.set_bf16_kernel(self.bf16);
    }

    /// Fill the batch from the replay's batch-major [`crate::replay::Batch`].
    pub fn load_batch(&mut self, b: &crate::replay::Batch) -> Result<(), RlError> {
        let (na, nd, nb) = (self.ad.agents, self.ad.action, self.batch_size);
        if b.size != nb
            || b.states.len() != self.batch.s.len()
            || b.next_states.len() != self.batch.s2.len()
            || b.actions.len() != self.batch.a.len()
            || b.rewards.len() != self.batch.r.len()
        {
            return Err(RlError::Shape(
                "fused engine: batch of the wrong size".into(),
            ));
        }
        self.batch.s.copy_from_slice(&b.states);
        self.batch.s2.copy_from_slice(&b.next_states);
        for r in 0..nb {
            for m in 0..na {
                let src = &b.actions[(r * na + m) * nd..(r * na + m + 1) * nd];
                self.batch.a[(m * nb + r) * nd..(m * nb + r + 1) * nd].copy_from_slice(src);
                self.batch.r[m * nb + r] = b.rewards[r * na + m];
            }
        }
        Ok(())
    }

    /// Flat ← all four `ParamSet`s (tests).
    #[cfg(test)]
    pub fn pull(
        &mut self,
        actor: &ParamSet,
        actor_target: &ParamSet,
        critic: &ParamSet,
        critic_target: &ParamSet,
    ) -> Result<(), RlError> {
        self.pull_actor(actor)?;
        self.pull_rest(actor_target, critic, critic_target)
    }

    /// Flat actor ← its `ParamSet`.
    pub fn pull_actor(&mut self, actor: &ParamSet) -> Result<(), RlError> {
        params_to_flat(actor, &self.actor_layout, &mut self.actor)
    }

    /// Flat target actor, critic and target critic ← their `ParamSet`s.
    pub fn pull_rest(
        &mut self,
        actor_target: &ParamSet,
        critic: &ParamSet,
        critic_target: &ParamSet,
    ) -> Result<(), RlError> {
        params_to_flat(actor_target, &self.actor_layout, &mut self.actor_target)?;
        params_to_flat(critic, &self.critic_layout, &mut self.critic)?;
        params_to_flat(critic_target, &self.critic_layout, &mut self.critic_target)
    }

    /// The actor's `ParamSet` ← the flat actor (in place).
    pub fn push_actor(&self, actor: &ParamSet) -> Result<(), RlError> {
        flat_to_params(&self.actor, &self.actor_layout, actor)
    }

    /// The target actor's, critic's and target critic's `ParamSet`s ← their flat buffers.
    pub fn push_rest(
        &self,
        actor_target: &ParamSet,
        critic: &ParamSet,
        critic_target: &ParamSet,
    ) -> Result<(), RlError> {
        flat_to_params(&self.actor_target, &self.actor_layout, actor_target)?;
        flat_to_params(&self.critic, &self.critic_layout, critic)?;
        flat_to_params(&self.critic_target, &self.critic_layout, critic_target)
    }

    fn ctx(&self) -> Ctx {
        Ctx {
            ad: self.ad,
            cn: self.cn,
            al: self.al,
            nb: self.batch_size,
            par: self.par,
            action_reg: self.action_reg,
        }
    }

    /// One update on `self.batch`; `alphas` the temperatures per agent (before this update).
    ///
    /// With a rayon pool of ≥ 2 threads, independent phases overlap (target pass ∥ critic
    /// forward; critic backward + Adam ∥ actor forward; critic Polyak ∥ policy step) and every
    /// phase's GEMMs may split over the pool, so a thread that finishes its half early steals
    /// work from the other's. The arithmetic is the same either way.
    pub fn update(
        &mut self,
        rng: &mut impl Rng,
        alphas: &[f32],
        gamma: f32,
        tau: f32,
        actor_opt: &mut Adam,
        critic_opt: &mut Adam,
        actors_learn: bool,
    ) -> FusedStats {
        let cx = self.ctx();
        let two = matches!(cx.par, Parallelism::Rayon(n) if n > 1);
        let mut times = self.times;
        times.updates += 1;
        let mut lap = Lap(Instant::now());
        // Same draws, same order as the candle path: target noise, then the policy's (a
        // deterministic actor draws none).
        if self.ad.stochastic {
            draw_noise(rng, &mut self.eps_t);
            draw_noise(rng, &mut self.eps);
        }
        let Self {
            actor,
            actor_target,
            critic,
            critic_target,
            g_actor,
            g_critic,
            batch,
            aw,
            cw,
            aw_t,
            cw_t,
            eps_t,
            eps,
            y,
            dqv,
            dact,
            dlogp,
            actor_layout,
            critic_layout,
            next_from_current,
            ..
        } = self;
        let batch = &*batch;
        let (ad, cn) = (cx.ad, cx.cn);
        let has_grad = |name: &str| cn.has_grad(name);
        let next_actor: &[f32] = if *next_from_current {
            actor
        } else {
            actor_target
        };

        // 1. TD target (target nets) and the critic's forward pass.
        let crit_fwd = |cw: &mut CriticWs, par| {
            cw.forward(critic, &batch.s, &batch.a, &batch.a, par);
        };
        // Both halves may split their GEMMs over the pool, so neither thread idles while the
        // longer half (the target pass) finishes.
        if two {
            rayon::join(
                || {
                    td_target(
                        cx,
                        next_actor,
                        critic_target,
                        batch,
                        eps_t,
                        aw_t,
                        cw_t,
                        alphas,
                        gamma,
                        y,
                    );
                },
                || crit_fwd(cw, cx.par),
            );
            lap.lap(&mut times.target);
        } else {
            td_target(
                cx,
                next_actor,
                critic_target,
                batch,
                eps_t,
                aw_t,
                cw_t,
                alphas,
                gamma,
                y,
            );
            lap.lap(&mut times.target);
            crit_fwd(cw, cx.par);
        }
        let (critic_loss, mean_q) = critic_dq(cx, cw, y, dqv);
        lap.lap(&mut times.critic_fwd);

        // 2. Critic backward + Adam; the actor's forward pass needs neither. The backward is
        // 6× the actor's forward, so its GEMMs also split over the pool: the thread that
        // finishes the actor first steals from them instead of idling.
        let critic_step = |opt: &mut Adam, p: &mut [f32], g: &[f32]| {
            adam::adam_step(opt, p, g, critic_layout, has_grad, cx.par);
        };
        if two {
            rayon::join(
                || {
                    cw.backward(critic, &batch.a, dqv, g_critic, cx.par);
                    critic_step(critic_opt, critic, g_critic);
                },
                || actor::forward(ad, &cx.al, actor, &batch.s, eps, aw, Parallelism::None),
            );
            lap.lap(&mut times.critic_bwd);
        } else {
            cw.backward(critic, &batch.a, dqv, g_critic, cx.par);
            lap.lap(&mut times.critic_bwd);
            critic_step(critic_opt, critic, g_critic);
            lap.lap(&mut times.critic_adam);
            actor::forward(ad, &cx.al, actor, &batch.s, eps, aw, cx.par);
            lap.lap(&mut times.actor_fwd);
        }

        // During the actors' delay (`train.actor_delay`) only the critics learn.
        if !actors_learn {
            adam::polyak(critic_target, critic, tau, cx.par);
            lap.lap(&mut times.polyak);
            self.times = times;
            return FusedStats {
                critic_loss,
                actor_loss: 0.0,
                mean_q,
                mean_logp: Vec::new(),
            };
        }

        // 3. Policy step through the updated critic; the critic's Polyak step meanwhile.
        let critic = &*critic;
        let mut pg = PolicyGrad {
            actor,
            critic,
            batch,
            eps,
            aw,
            cw,
            dqv,
            dact,
            dlogp,
            g_actor,
        };
        let (actor_loss, mean_logp) = if two {
            let mut t2 = PhaseTimes::default();
            let mut l2 = Lap(Instant::now());
            let (r, ()) = rayon::join(
                || policy_grad(cx, &mut pg, alphas, &mut t2, &mut l2),
                || adam::polyak(critic_target, critic, tau, Parallelism::None),
            );
            lap.lap(&mut times.actor_critic_bwd);
            r
        } else {
            policy_grad(cx, &mut pg, alphas, &mut times, &mut lap)
        };
        adam::adam_step(actor_opt, actor, g_actor, actor_layout, |_| true, cx.par);
        lap.lap(&mut times.actor_adam);
        if !two {
            adam::polyak(critic_target, critic, tau, cx.par);
        }
        adam::polyak(actor_target, actor, tau, cx.par);
        lap.lap(&mut times.polyak);
        self.times = times;
        FusedStats {
            critic_loss,
            actor_loss,
            mean_q,
            mean_logp,
        }
    }
}

/// Sizes, layouts, GEMM parallelism and constants of one update.
#[derive(Clone, Copy)]
struct Ctx {
    ad: ActorDims,
    cn: CriticNet,
    al: MlpLayout,
    nb: usize,
    par: Parallelism,
    action_reg: f64,
}

/// Standard normal noise `[A, B, D]` in the order of `nets::normal_tensor`.
pub fn draw_noise(rng: &mut impl Rng, buf: &mut [f32]) {
    for e in buf {
        *e = rng.sample::<f32, _>(rand_distr::StandardNormal);
    }
}

/// y = r + γ (min_j Q̄_j(s', ā') − α log π̄(ā'|s')) into `y` (log π̄ = 0 for a deterministic
/// actor: y = r + γ min_j Q̄_j(s', ā')).
#[allow(clippy::too_many_arguments)]
fn td_target(
    cx: Ctx,
    actor_t: &[f32],
    critic_t: &[f32],
    batch: &FusedBatch,
    eps_t: &[f32],
    aw: &mut ActorAct,
    cw: &mut CriticWs,
    alphas: &[f32],
    gamma: f32,
    y: &mut [f32],
) {
    let (na, nb) = (cx.ad.agents, cx.nb);
    actor::forward(cx.ad, &cx.al, actor_t, &batch.s2, eps_t, aw, cx.par);
    cw.forward(critic_t, &batch.s2, &aw.act, &aw.act, cx.par);
    let qv = cw.qv();
    for m in 0..na {
        for r in 0..nb {
            let mut q = qv[m * nb + r];
            for j in 1..cx.cn.twins() {
                q = q.min(qv[(j * na + m) * nb + r]);
            }
            let next_v = q - aw.logp[m * nb + r] * alphas[m];
            y[m * nb + r] = batch.r[m * nb + r] + next_v * gamma;
        }
    }
}

/// From the critic's Q (forward done): loss Σ_twins Σ_m mean_b (Q − y)², ∂L/∂Q into `dqv`,
/// and mean Q.
fn critic_dq(cx: Ctx, cw: &CriticWs, y: &[f32], dqv: &mut [f32]) -> (f32, f32) {
    let (na, nc, nb) = (cx.cn.agents(), cx.cn.copies(), cx.nb);
    let qv = cw.qv();
    let inv_b = (1.0 / nb as f64) as f32;
    let mut loss = 0.0f32;
    let mut qsum = 0.0f32;
    for c in 0..nc {
        let m = c % na;
        for r in 0..nb {
            let q = qv[c * nb + r];
            let diff = q - y[m * nb + r];
            loss += diff * diff;
            qsum += q;
            dqv[c * nb + r] = 2.0 * diff * inv_b;
        }
    }
    (loss * inv_b, qsum / (nc * nb) as f32)
}

/// What the policy step reads and writes.
struct PolicyGrad<'a> {
    actor: &'a [f32],
    critic: &'a [f32],
    batch: &'a FusedBatch,
    eps: &'a [f32],
    aw: &'a mut ActorAct,
    cw: &'a mut CriticWs,
    dqv: &'a mut [f32],
    dact: &'a mut [f32],
    dlogp: &'a mut [f32],
    g_actor: &'a mut [f32],
}

/// Σ_m mean_b(α_m log π_m − min_j Q_j(s, ã_m, a_−m)) through the critic (actor forward
/// already in `aw`), and its gradient w.r.t. the actor weights into `g_actor`. A
/// deterministic actor (MADDPG) has no log π and adds its pre-activation penalty
/// `action_reg / (B·D) · Σ head²` per agent instead. Returns (loss, mean log π per agent).
fn policy_grad(
    cx: Ctx,
    pg: &mut PolicyGrad<'_>,
    alphas: &[f32],
    times: &mut PhaseTimes,
    lap: &mut Lap,
) -> (f32, Vec<f32>) {
    let (ad, nb, par) = (cx.ad, cx.nb, cx.par);
    let (na, twins) = (ad.agents, cx.cn.twins());
    let inv_b = (1.0 / nb as f64) as f32;
    let b = pg.batch;
    pg.cw.forward(pg.critic, &b.s, &pg.aw.act, &b.a, par);
    let mut actor_loss = 0.0f32;
    let mut mean_logp = vec![0.0f32; na];
    let dmin = -inv_b;
    let qv = pg.cw.qv();
    // MADDPG's penalty coefficient per head entry: reg / (B·D), as candle's f64 → f32.
    let reg = (cx.action_reg / (nb * ad.action) as f64) as f32;
    let head = ad.head();
    for m in 0..na {
        let mut per_agent = 0.0f32;
        let mut lp_sum = 0.0f32;
        for r in 0..nb {
            // min over twins with candle's tie rule (equal minima share the gradient).
            let mut q = qv[m * nb + r];
            for j in 1..twins {
                q = q.min(qv[(j * na + m) * nb + r]);
            }
            let ties = (0..twins)
                .filter(|&j| qv[(j * na + m) * nb + r] == q)
                .count();
            for j in 0..twins {
                let c = j * na + m;
                pg.dqv[c * nb + r] = if qv[c * nb + r] == q {
                    dmin / ties as f32
                } else {
                    0.0
                };
            }
            let lp = pg.aw.logp[m * nb + r];
            per_agent += lp * alphas[m] - q;
            lp_sum += lp;
        }
        actor_loss += per_agent * inv_b;
        mean_logp[m] = lp_sum / nb as f32;
        if ad.stochastic {
            pg.dlogp[m] = alphas[m] * inv_b;
        } else {
            let out = &pg.aw.out[m * nb * head..(m + 1) * nb * head];
            actor_loss += out.iter().map(|x| x * x).sum::<f32>() * reg;
            pg.dlogp[m] = reg;
        }
    }
    lap.lap(&mut times.actor_critic_fwd);
    pg.cw.backward_to_own(pg.critic, &b.a, pg.dqv, pg.dact, par);
    lap.lap(&mut times.actor_critic_bwd);
    actor::backward(
        ad, &cx.al, pg.actor, &b.s, pg.eps, pg.dact, pg.dlogp, pg.aw, pg.g_actor, par,
    );
    lap.lap(&mut times.actor_bwd);
    (actor_loss, mean_logp)
}
