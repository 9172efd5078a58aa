//! Rollout-side policies: the actor networks of every algorithm, and the uniform random one.
//!
//! [`ActorPolicy`] serves HMCA, MASAC and SAL (tanh-squashed Gaussian actors), MADDPG
//! (deterministic actors + Gaussian noise) and MAPPO (a plain Gaussian with a
//! state-independent σ, [`GaussianActorArch`]; its raw samples are clipped by the
//! environment). Version 0 of an off-policy algorithm means "untrained": `Explore` then acts
//! uniformly at random in [−1, 1] (docs/model.md §8 warm-up).

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::RlError;
use crate::api::{ActMode, Policy, PolicyWeights, TransitionLayout};
use crate::config::{Algo, RunConfig};
use crate::nets::{self, GaussianActorArch, ParamSet, TanhActorArch};
use crate::tanh_gaussian;
use uavirs_env::config::ActionMapping;

mod host;
#[cfg(test)]
mod tests;

use host::HostActor;

/// Gravity exploration (Eq. (29)) on the horizontal speed.
#[derive(Debug, Clone, PartialEq)]
pub struct Gravity {
    pub scenario: uavirs_env::ScenarioConfig,
    /// v_me: the minimum-power speed the noise centres on (m/s).
    pub v_me: f64,
    /// σ_0 (m/s).
    pub sigma: f64,
}

impl Gravity {
    pub fn from_config(cfg: &RunConfig) -> Self {
        Self {
            v_me: cfg.scenario.min_power_speed(),
            sigma: cfg.train.gravity_sigma,
            scenario: cfg.scenario.clone(),
        }
    }

    /// ṽ = clip(ζ v + (1 − ζ) v_0, 0, v_max), v_0 ~ N(v_me, σ_0²), written back into one
    /// agent's normalised action. Under the Cartesian mapping the noised speed rescales
    /// (u_x, u_y); an action at rest (u = 0) takes a uniformly drawn heading.
    pub fn apply(&self, rng: &mut impl Rng, action: &mut [f32], progress: f32) {
        let zeta = f64::from(progress.clamp(0.0, 1.0));
        let v = self.scenario.action_speed(action);
        let noise: f64 = rng.sample(rand_distr::StandardNormal);
        let v0 = self.v_me + self.sigma * noise;
        let mixed = (zeta * v + (1.0 - zeta) * v0).clamp(0.0, self.scenario.max_speed());
        let at_rest = self.scenario.uav.action_mapping == ActionMapping::Cartesian
            && action[1] == 0.0
            && action[2] == 0.0;
        let fallback = if at_rest {
            rng.random_range(0.0..std::f64::consts::TAU)
        } else {
            0.0
        };
        self.scenario.set_action_speed(action, mixed, fallback);
    }
}

/// The actor arch every algorithm's policy uses.
pub fn actor_arch(cfg: &RunConfig, layout: TransitionLayout) -> TanhActorArch {
    TanhActorArch {
        agents: layout.agents,
        state_dim: layout.state_dim,
        hidden: cfg.train.hidden,
        action_dim: layout.action_dim,
        stochastic: !matches!(cfg.train.algo, Algo::Maddpg | Algo::Es),
    }
}

/// The initial actor of every off-policy algorithm (the learner's and the policy's, so that
/// version 0 of both agree): [`ParamSet::init`], except that under residual control
/// (`scenario.uav.residual_scale` > 0) the mean head starts at zero. A residual policy then
/// starts on the heuristic (a = 0) instead of on a random correction of it, as residual RL
/// initialises it (Johannink et al. 2019); the log σ head keeps its init.
pub fn init_actor(cfg: &RunConfig, arch: TanhActorArch) -> Result<ParamSet, RlError> {
    let params = ParamSet::init(&arch.shapes(), cfg.train.seed)?;
    if cfg.scenario.uav.residual_scale > 0.0 {
        for name in ["actor.out.w", "actor.out.b"] {
            zero_mean_columns(params.get(name)?, arch.action_dim)?;
        }
    }
    Ok(params)
}

/// Zero the first `means` columns of an output layer's `[agents, rows, out]` tensor.
fn zero_mean_columns(v: &candle_core::Var, means: usize) -> Result<(), RlError> {
    let dims = v.dims().to_vec();
    let out = dims[dims.len() - 1];
    let mut data = v.as_tensor().flatten_all()?.to_vec1::<f32>()?;
    for row in data.chunks_exact_mut(out) {
        row[..means.min(out)].fill(0.0);
    }
    v.set(&Tensor::from_vec(data, dims.as_slice(), &Device::Cpu)?)?;
    Ok(())
}

/// MAPPO's actor arch (the learner's and the policy's).
pub fn mappo_actor_arch(cfg: &RunConfig, layout: TransitionLayout) -> GaussianActorArch {
    GaussianActorArch {
        agents: layout.agents,
        state_dim: layout.state_dim,
        hidden: cfg.train.hidden,
        action_dim: layout.action_dim,
    }
}

/// The policy of actor networks (every algorithm but `random`).
pub struct ActorPolicy {
    algo: Algo,
    /// The dimensions (and, but for MAPPO, the network).
    arch: TanhActorArch,
    /// MAPPO's network (`arch` then only gives the dimensions).
    mappo: Option<GaussianActorArch>,
    params: ParamSet,
    /// Detached parameter tensors for inference (rebuilt on load).
    tensors: Vec<Tensor>,
    version: u64,
    rng: ChaCha8Rng,
    gravity: Option<Gravity>,
    maddpg_noise: f32,
    /// Off-policy algorithms act uniformly at random while `version == 0`.
    uniform_warmup: bool,
    /// Guided exploration (`train.guide_fraction`): the scripted controller and the fraction.
    guide: Option<(uavirs_env::Heuristic, f32)>,
    /// Host copy of the weights for the batch-1 path (rebuilt on load).
    host: HostActor,
    /// Use the candle path for batch 1 too (tests compare the two).
    candle_only: bool,
}

impl ActorPolicy {
    pub fn new(cfg: &RunConfig, layout: TransitionLayout) -> Result<Self, RlError> {
        let algo = cfg.train.algo;
        let arch = actor_arch(cfg, layout);
        let mappo = (algo == Algo::Mappo).then(|| mappo_actor_arch(cfg, layout));
        let params = match mappo {
            Some(g) => g.init(cfg.train.seed)?,
            None => init_actor(cfg, arch)?,
        };
        Ok(Self {
            algo,
            arch,
            mappo,
            tensors: params.detached(),
            host: HostActor::new(&params, arch)?,
            candle_only: false,
            params,
            version: 0,
            rng: ChaCha8Rng::seed_from_u64(cfg.train.seed ^ 0x5eed_0001),
            gravity: cfg.train.uses_gravity().then(|| Gravity::from_config(cfg)),
            maddpg_noise: cfg.train.maddpg_noise as f32,
            uniform_warmup: algo != Algo::Mappo,
            guide: (cfg.train.guide_fraction > 0.0).then(|| {
                (
                    uavirs_env::Heuristic::new(&cfg.scenario),
                    cfg.train.guide_fraction as f32,
                )
            }),
        })
    }

    fn check_shapes(
        &self,
        obs: &[f32],
        n: usize,
        actions: &[f32],
        logp: &[f32],
    ) -> Result<(), RlError> {
        let a = self.arch;
        if obs.len() != n * a.state_dim
            || actions.len() != n * a.agents * a.action_dim
            || logp.len() != n * a.agents
        {
            return Err(RlError::Shape(format!(
                "act: n = {n} needs obs {}, actions {}, logp {}; got {}, {}, {}",
                n * a.state_dim,
                n * a.agents * a.action_dim,
                n * a.agents,
                obs.len(),
                actions.len(),
                logp.len()
            )));
        }
        Ok(())
    }

    /// Write `[agents, n, d]` network output into `[n, agents, d]`.
    fn write_agent_major(&self, t: &Tensor, n: usize, out: &mut [f32]) -> Result<(), RlError> {
        let d = t.dim(2)?;
        let a = self.arch.agents;
        crate::optim::with_f32(t, |v| {
            for m in 0..a {
                for i in 0..n {
                    let src = &v[(m * n + i) * d..(m * n + i + 1) * d];
                    out[(i * a + m) * d..(i * a + m + 1) * d].copy_from_slice(src);
                }
            }
        })
    }

    /// Batch 1 without candle: the same maths, random draws and their order as the tensor
    /// path (matmuls summed in input order instead of by the GEMM kernel, so results agree to
    /// rounding, not bit for bit; see the tests).
    fn act_one(&mut self, obs: &[f32], mode: ActMode, actions: &mut [f32], logp: &mut [f32]) {
        let a = self.arch;
        let d = a.action_dim;
        let half_log_2pi = tanh_gaussian::HALF_LOG_2PI;
        let explore = matches!(mode, ActMode::Explore { .. });
        // The tensor path draws all agents' noise first ([agents, 1, d], agent-major).
        let draws = if explore && a.stochastic {
            a.agents * d
        } else {
            0
        };
        self.host.eps.resize(draws, 0.0);
        for e in self.host.eps.iter_mut() {
            *e = self.rng.sample(rand_distr::StandardNormal);
        }
        for k in 0..a.agents {
            self.host.forward(k, obs);
            let (out, eps) = (&self.host.out, &self.host.eps);
            let act = &mut actions[k * d..(k + 1) * d];
            match (mode, self.mappo.is_some()) {
                (ActMode::Deterministic, mappo) => {
                    for (x, &m) in act.iter_mut().zip(&out[..d]) {
                        *x = if mappo { m.clamp(-1.0, 1.0) } else { m.tanh() };
                    }
                    logp[k] = 0.0;
                }
                (ActMode::Explore { .. }, true) => {
                    let log_std = &self.host.log_std[k * d..(k + 1) * d];
                    let mut lp = 0.0f32;
                    for j in 0..d {
                        let ls = log_std[j];
                        let x = out[j] + ls.exp() * eps[k * d + j];
                        let z = (x - out[j]) / ls.exp();
                        lp += z * z * -0.5 - half_log_2pi - ls;
                        act[j] = x;
                    }
                    logp[k] = lp;
                }
                (ActMode::Explore { .. }, false) if a.stochastic => {
                    let mut lp = 0.0f32;
                    for j in 0..d {
                        let c = tanh_gaussian::sample(out[j], out[d + j], eps[k * d + j]);
                        lp += c.logp;
                        act[j] = c.action;
                    }
                    logp[k] = lp;
                }
                (ActMode::Explore { .. }, false) => {
                    for (x, &m) in act.iter_mut().zip(&out[..d]) {
                        *x = m.tanh();
                    }
                    logp[k] = 0.0;
                }
            }
        }
        if let ActMode::Explore { progress } = mode {
            if !a.stochastic {
                for x in actions.iter_mut() {
                    let noise: f32 = self.rng.sample(rand_distr::StandardNormal);
                    *x = (*x + self.maddpg_noise * noise).clamp(-1.0, 1.0);
                }
            }
            self.apply_gravity(actions, progress);
        }
    }

    /// MAPPO: the clipped mean, or a raw Gaussian sample with its exact log-prob.
    fn act_mappo(
        &mut self,
        g: GaussianActorArch,
        x: &Tensor,
        n: usize,
        mode: ActMode,
        actions: &mut [f32],
        logp: &mut [f32],
    ) -> Result<(), RlError> {
        match mode {
            ActMode::Deterministic => {
                let act = g.deterministic(&self.tensors, x)?;
                self.write_agent_major(&act, n, actions)?;
                logp.fill(0.0);
            }
            ActMode::Explore { .. } => {
                let mean = g.mean(&self.tensors, x)?;
                let log_std = g.log_std(&self.tensors)?;
                let eps = nets::normal_tensor(&mut self.rng, &[g.agents, n, g.action_dim])?;
                let act = (&mean + eps.broadcast_mul(&log_std.exp()?)?)?;
                let lp = nets::gaussian_logp(&act, &mean, &log_std)?;
                self.write_agent_major(&act, n, actions)?;
                self.write_agent_major(&lp.unsqueeze(2)?, n, logp)?;
            }
        }
        Ok(())
    }

    /// Gravity exploration when configured. The stored action is the noised one; the logp
    /// stays that of the pre-gravity sample (only MAPPO reads logp, and it has no gravity).
    fn apply_gravity(&mut self, actions: &mut [f32], progress: f32) {
        if let Some(g) = &self.gravity {
            for chunk in actions.chunks_exact_mut(self.arch.action_dim) {
                g.apply(&mut self.rng, chunk, progress);
            }
        }
    }

    fn act_uniform(&mut self, actions: &mut [f32], logp: &mut [f32]) {
        for x in actions.iter_mut() {
            *x = self.rng.random_range(-1.0..=1.0);
        }
        // Density of the uniform box [−1, 1]^d is 2^−d.
        let lp = -(self.arch.action_dim as f32) * std::f32::consts::LN_2;
        logp.fill(lp);
    }
}

impl Policy for ActorPolicy {
    fn version(&self) -> u64 {
        self.version
    }

    fn act(
        &mut self,
        obs: &[f32],
        n: usize,
        mode: ActMode,
        actions: &mut [f32],
        logp: &mut [f32],
    ) -> Result<(), RlError> {
        self.check_shapes(obs, n, actions, logp)?;
        self.act_policy(obs, n, mode, actions, logp)?;
        if let ActMode::Explore { progress } = mode {
            self.apply_guide(obs, progress, actions);
        }
        Ok(())
    }

    fn load(&mut self, weights: &PolicyWeights) -> Result<(), RlError> {
        self.load_weights(weights)
    }

    fn set_seed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }
}

impl ActorPolicy {
    /// Guided exploration: each copy's slot is the heuristic's with probability
    /// 1 − progress / fraction. The logp stays the policy's (only MAPPO reads it, and MAPPO
    /// refuses a guide).
    fn apply_guide(&mut self, obs: &[f32], progress: f32, actions: &mut [f32]) {
        let Some((controller, fraction)) = &mut self.guide else {
            return;
        };
        let p = 1.0 - progress / *fraction;
        if p <= 0.0 {
            return;
        }
        let a = self.arch;
        let per_copy = a.agents * a.action_dim;
        for (o, act) in obs
            .chunks_exact(a.state_dim)
            .zip(actions.chunks_exact_mut(per_copy))
        {
            if self.rng.random::<f32>() < p {
                controller.act_from_observation(o, act);
            }
        }
    }

    fn act_policy(
        &mut self,
        obs: &[f32],
        n: usize,
        mode: ActMode,
        actions: &mut [f32],
        logp: &mut [f32],
    ) -> Result<(), RlError> {
        let explore = matches!(mode, ActMode::Explore { .. });
        if explore && self.version == 0 && self.uniform_warmup {
            self.act_uniform(actions, logp);
            return Ok(());
        }
        if n == 1 && !self.candle_only {
            self.act_one(obs, mode, actions, logp);
            return Ok(());
        }
        let a = self.arch;
        let x = Tensor::from_slice(obs, (n, a.state_dim), &Device::Cpu)?;
        if let Some(g) = self.mappo {
            return self.act_mappo(g, &x, n, mode, actions, logp);
        }
        match mode {
            ActMode::Deterministic => {
                let act = a.deterministic(&self.tensors, &x)?;
                self.write_agent_major(&act, n, actions)?;
                logp.fill(0.0);
            }
            ActMode::Explore { progress } if a.stochastic => {
                let (mean, log_std) = a.mean_log_std(&self.tensors, &x)?;
                let eps = nets::normal_tensor(&mut self.rng, &[a.agents, n, a.action_dim])?;
                let (act, lp) = nets::tanh_gaussian_sample(&mean, &log_std, &eps)?;
                self.write_agent_major(&act, n, actions)?;
                // logp [agents, n] → [n, agents]
                let lp = lp.unsqueeze(2)?;
                self.write_agent_major(&lp, n, logp)?;
                self.apply_gravity(actions, progress);
            }
            ActMode::Explore { progress } => {
                let act = a.deterministic(&self.tensors, &x)?;
                self.write_agent_major(&act, n, actions)?;
                for x in actions.iter_mut() {
                    let noise: f32 = self.rng.sample(rand_distr::StandardNormal);
                    *x = (*x + self.maddpg_noise * noise).clamp(-1.0, 1.0);
                }
                logp.fill(0.0);
                self.apply_gravity(actions, progress);
            }
        }
        Ok(())
    }

    fn load_weights(&mut self, weights: &PolicyWeights) -> Result<(), RlError> {
        if weights.algo != self.algo.name() {
            return Err(RlError::Weights(format!(
                "weights are for '{}', this policy is '{}'",
                weights.algo,
                self.algo.name()
            )));
        }
        self.params.load_safetensors(&weights.bytes)?;
        self.tensors = self.params.detached();
        self.host = HostActor::new(&self.params, self.arch)?;
        self.version = weights.version;
        Ok(())
    }
}

/// Uniform random actions in [−1, 1] (the `random` baseline); accepts only `random` weights.
pub struct RandomPolicy {
    agents: usize,
    action_dim: usize,
    state_dim: usize,
    rng: ChaCha8Rng,
    version: u64,
}

impl RandomPolicy {
    pub fn new(cfg: &RunConfig, layout: TransitionLayout) -> Self {
        Self {
            agents: layout.agents,
            action_dim: layout.action_dim,
            state_dim: layout.state_dim,
            rng: ChaCha8Rng::seed_from_u64(cfg.train.seed ^ 0x5eed_0001),
            version: 0,
        }
    }
}

impl Policy for RandomPolicy {
    fn version(&self) -> u64 {
        self.version
    }

    fn act(
        &mut self,
        obs: &[f32],
        n: usize,
        _mode: ActMode,
        actions: &mut [f32],
        logp: &mut [f32],
    ) -> Result<(), RlError> {
        if obs.len() != n * self.state_dim
            || actions.len() != n * self.agents * self.action_dim
            || logp.len() != n * self.agents
        {
            return Err(RlError::Shape(
                "random policy: buffer sizes do not match n".into(),
            ));
        }
        for x in actions.iter_mut() {
            *x = self.rng.random_range(-1.0..=1.0);
        }
        logp.fill(-(self.action_dim as f32) * std::f32::consts::LN_2);
        Ok(())
    }

    fn load(&mut self, weights: &PolicyWeights) -> Result<(), RlError> {
        if weights.algo != Algo::Random.name() {
            return Err(RlError::Weights(format!(
                "weights are for '{}', this policy is 'random'",
                weights.algo
            )));
        }
        self.version = weights.version;
        Ok(())
    }

    fn set_seed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }
}

/// The scripted controller (`uavirs_env::Heuristic`) as a policy: the same actions when
/// exploring and when deterministic, logp 0. Accepts only `heuristic` weights.
pub struct HeuristicPolicy {
    controller: uavirs_env::Heuristic,
    layout: TransitionLayout,
    version: u64,
}

impl HeuristicPolicy {
    pub fn new(cfg: &RunConfig, layout: TransitionLayout) -> Self {
        Self {
            controller: uavirs_env::Heuristic::new(&cfg.scenario),
            layout,
            version: 0,
        }
    }
}

impl Policy for HeuristicPolicy {
    fn version(&self) -> u64 {
        self.version
    }

    fn act(
        &mut self,
        obs: &[f32],
        n: usize,
        _mode: ActMode,
        actions: &mut [f32],
        logp: &mut [f32],
    ) -> Result<(), RlError> {
        let l = self.layout;
        let per_copy = l.agents * l.action_dim;
        if obs.len() != n * l.state_dim
            || actions.len() != n * per_copy
            || logp.len() != n * l.agents
        {
            return Err(RlError::Shape(
                "heuristic policy: buffer sizes do not match n".into(),
            ));
        }
        for (o, a) in obs
            .chunks_exact(l.state_dim)
            .zip(actions.chunks_exact_mut(per_copy))
        {
            self.controller.act_from_observation(o, a);
        }
        logp.fill(0.0);
        Ok(())
    }

    fn load(&mut self, weights: &PolicyWeights) -> Result<(), RlError> {
        if weights.algo != Algo::Heuristic.name() {
            return Err(RlError::Weights(format!(
                "weights are for '{}', this policy is 'heuristic'",
                weights.algo
            )));
        }
        self.version = weights.version;
        Ok(())
    }

    fn set_seed(&mut self, _seed: u64) {}
}
