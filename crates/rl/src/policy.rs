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
use crate::nets::{self, ActorArch, GaussianActorArch, ParamSet};
use uavirs_env::config::ActionMapping;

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
pub fn actor_arch(cfg: &RunConfig, layout: TransitionLayout) -> ActorArch {
    ActorArch {
        agents: layout.agents,
        state_dim: layout.state_dim,
        hidden: cfg.train.hidden,
        action_dim: layout.action_dim,
        gaussian: cfg.train.algo != Algo::Maddpg,
    }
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
    arch: ActorArch,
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
            None => ParamSet::init(&arch.shapes(), cfg.train.seed)?,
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
        let half_log_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        let explore = matches!(mode, ActMode::Explore { .. });
        // The tensor path draws all agents' noise first ([agents, 1, d], agent-major).
        let draws = if explore && a.gaussian {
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
                (ActMode::Explore { .. }, false) if a.gaussian => {
                    let mut lp = 0.0f32;
                    for j in 0..d {
                        let ls = out[d + j].clamp(nets::LOG_STD_MIN, nets::LOG_STD_MAX);
                        let e = eps[k * d + j];
                        let u = out[j] + ls.exp() * e;
                        let normal = e * e * -0.5 - half_log_2pi - ls;
                        let sp = softplus(-2.0 * u);
                        let corr = (sp + u) * -2.0 + 2.0 * std::f32::consts::LN_2;
                        lp += normal - corr;
                        act[j] = u.tanh();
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
            if !a.gaussian {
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
            ActMode::Explore { progress } if a.gaussian => {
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

    fn load(&mut self, weights: &PolicyWeights) -> Result<(), RlError> {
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

    fn set_seed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }
}

/// Numerically stable softplus, as [`nets::softplus`]: max(x, 0) + log(1 + exp(−|x|)).
fn softplus(x: f32) -> f32 {
    x.max(0.0) + ((-x.abs()).exp() + 1.0).ln()
}

/// The actor's weights on the host, for the batch-1 forward (three small mat-vecs per agent:
/// at batch 1 candle's per-op tensor overhead is most of the cost).
struct HostActor {
    /// `[agents, in, out]` weights and `[agents, out]` biases of the three layers.
    layers: [(Vec<f32>, Vec<f32>, usize, usize); 3],
    /// MAPPO's log σ `[agents, action_dim]`, clamped as the tensor path does (else empty).
    log_std: Vec<f32>,
    h1: Vec<f32>,
    h2: Vec<f32>,
    out: Vec<f32>,
    /// The noise of one explore call.
    eps: Vec<f32>,
}

impl HostActor {
    fn new(params: &ParamSet, arch: ActorArch) -> Result<Self, RlError> {
        let host = |i: usize| -> Result<Vec<f32>, RlError> {
            Ok(params.vars[i].as_tensor().flatten_all()?.to_vec1::<f32>()?)
        };
        let dims = |i: usize| {
            let d = params.vars[i].dims();
            (d[1], d[2])
        };
        let layer = |i: usize| -> Result<(Vec<f32>, Vec<f32>, usize, usize), RlError> {
            let (fan_in, fan_out) = dims(i);
            Ok((host(i)?, host(i + 1)?, fan_in, fan_out))
        };
        let log_std = if params.vars.len() > 6 {
            host(6)?
                .into_iter()
                .map(|x| x.clamp(nets::GAUSSIAN_LOG_STD_MIN, nets::GAUSSIAN_LOG_STD_MAX))
                .collect()
        } else {
            Vec::new()
        };
        let layers = [layer(0)?, layer(2)?, layer(4)?];
        let out = layers[2].3;
        Ok(Self {
            layers,
            log_std,
            h1: vec![0.0; arch.hidden],
            h2: vec![0.0; arch.hidden],
            out: vec![0.0; out],
            eps: Vec::new(),
        })
    }

    /// Head output of agent `k` for one observation, into `self.out`.
    fn forward(&mut self, k: usize, obs: &[f32]) {
        let [l1, l2, l3] = &self.layers;
        matvec(l1, k, obs, &mut self.h1, true);
        matvec(l2, k, &self.h1, &mut self.h2, true);
        matvec(l3, k, &self.h2, &mut self.out, false);
    }
}

/// `y = x W_k + b_k` (optionally ReLU) for copy `k` of a stacked `[copies, in, out]` layer,
/// summed over the inputs in order (row-major axpys: the inner loop vectorises). Runs an
/// AVX-512 (or AVX2) compilation of the same loop when the CPU has it: no FMA contraction, the
/// same order of operations, so every build gives the same bits.
fn matvec(
    layer: &(Vec<f32>, Vec<f32>, usize, usize),
    k: usize,
    x: &[f32],
    y: &mut [f32],
    relu: bool,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked above).
            return unsafe { matvec_avx512(layer, k, x, y, relu) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above).
            return unsafe { matvec_avx2(layer, k, x, y, relu) };
        }
    }
    matvec_generic(layer, k, x, y, relu)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn matvec_avx512(
    layer: &(Vec<f32>, Vec<f32>, usize, usize),
    k: usize,
    x: &[f32],
    y: &mut [f32],
    relu: bool,
) {
    matvec_generic(layer, k, x, y, relu)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn matvec_avx2(
    layer: &(Vec<f32>, Vec<f32>, usize, usize),
    k: usize,
    x: &[f32],
    y: &mut [f32],
    relu: bool,
) {
    matvec_generic(layer, k, x, y, relu)
}

#[inline(always)]
fn matvec_generic(
    layer: &(Vec<f32>, Vec<f32>, usize, usize),
    k: usize,
    x: &[f32],
    y: &mut [f32],
    relu: bool,
) {
    let (w, b, fan_in, fan_out) = (&layer.0, &layer.1, layer.2, layer.3);
    let w = &w[k * fan_in * fan_out..(k + 1) * fan_in * fan_out];
    y.copy_from_slice(&b[k * fan_out..(k + 1) * fan_out]);
    for (xi, row) in x.iter().zip(w.chunks_exact(fan_out)) {
        for (yj, wij) in y.iter_mut().zip(row) {
            *yj += xi * wij;
        }
    }
    if relu {
        for v in y.iter_mut() {
            *v = v.max(0.0);
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    fn policies(algo: Algo) -> (ActorPolicy, ActorPolicy, TransitionLayout) {
        let mut cfg = RunConfig::default();
        cfg.train.algo = algo;
        cfg.train.hidden = 64;
        cfg.scenario.uav.count = 3;
        let layout = crate::layout_of(&cfg.scenario);
        let shapes = match algo {
            Algo::Mappo => mappo_actor_arch(&cfg, layout).shapes(),
            _ => actor_arch(&cfg, layout).shapes(),
        };
        // Plain init (log σ of MAPPO uniform in ±1), version 1: the trained path.
        let bytes = ParamSet::init(&shapes, 77)
            .unwrap()
            .to_safetensors(None)
            .unwrap();
        let weights = PolicyWeights {
            version: 1,
            algo: algo.name().into(),
            bytes,
        };
        let mut host = ActorPolicy::new(&cfg, layout).unwrap();
        let mut candle = ActorPolicy::new(&cfg, layout).unwrap();
        candle.candle_only = true;
        for p in [&mut host, &mut candle] {
            p.load(&weights).unwrap();
            p.set_seed(9);
        }
        (host, candle, layout)
    }

    /// The batch-1 host forward agrees with candle's within 1e-6 (the mat-vec sums in another
    /// order) and draws the same noise in the same order, for every actor kind and mode.
    #[test]
    fn batch1_host_path_matches_candle() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for algo in [Algo::Hmca, Algo::Masac, Algo::Maddpg, Algo::Mappo] {
            let (mut host, mut candle, l) = policies(algo);
            let (mut worst_a, mut worst_lp) = (0.0f32, 0.0f32);
            for step in 0..50 {
                let obs: Vec<f32> = (0..l.state_dim)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect();
                let mode = if step % 2 == 0 {
                    ActMode::Explore { progress: 0.3 }
                } else {
                    ActMode::Deterministic
                };
                let n_act = l.agents * l.action_dim;
                let (mut a1, mut a2) = (vec![0.0; n_act], vec![0.0; n_act]);
                let (mut p1, mut p2) = (vec![0.0; l.agents], vec![0.0; l.agents]);
                host.act(&obs, 1, mode, &mut a1, &mut p1).unwrap();
                candle.act(&obs, 1, mode, &mut a2, &mut p2).unwrap();
                for (x, y) in a1.iter().zip(&a2) {
                    worst_a = worst_a.max((x - y).abs());
                }
                for (x, y) in p1.iter().zip(&p2) {
                    worst_lp = worst_lp.max((x - y).abs() / y.abs().max(1.0));
                }
            }
            assert!(
                worst_a < 1e-6 && worst_lp < 1e-6,
                "{algo:?}: max |Δaction| {worst_a:e}, max relative |Δlogp| {worst_lp:e}"
            );
            println!("{algo:?}: max |Δaction| {worst_a:e}, max relative |Δlogp| {worst_lp:e}");
        }
    }

    /// Batch-1 `act` latency at paper size, host path against candle (µs; min and median of
    /// 20 blocks of 200 calls). A measurement, not a check:
    /// `RAYON_NUM_THREADS=1 cargo test --release -p uavirs-rl batch1_latency -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn batch1_latency() {
        for algo in [Algo::Hmca, Algo::Mappo] {
            let mut cfg = RunConfig::default();
            cfg.train.algo = algo;
            let layout = crate::layout_of(&cfg.scenario);
            let learner = crate::make_learner(&cfg, layout).unwrap();
            let mut w = learner.export_policy().unwrap();
            w.version = 1;
            for candle_only in [false, true] {
                let mut p = ActorPolicy::new(&cfg, layout).unwrap();
                p.load(&w).unwrap();
                p.candle_only = candle_only;
                let obs = vec![0.1f32; layout.state_dim];
                let mut act = vec![0.0; layout.agents * layout.action_dim];
                let mut lp = vec![0.0; layout.agents];
                for (name, mode) in [
                    ("explore", ActMode::Explore { progress: 0.5 }),
                    ("deterministic", ActMode::Deterministic),
                ] {
                    let mut blocks = Vec::new();
                    for _ in 0..20 {
                        let t = std::time::Instant::now();
                        for _ in 0..200 {
                            p.act(&obs, 1, mode, &mut act, &mut lp).unwrap();
                        }
                        blocks.push(t.elapsed().as_secs_f64() * 1e6 / 200.0);
                    }
                    blocks.sort_by(f64::total_cmp);
                    println!(
                        "{algo:?} {name} {}: min {:.1} µs, median {:.1} µs",
                        if candle_only { "candle" } else { "host" },
                        blocks[0],
                        blocks[10]
                    );
                }
            }
        }
    }
}
