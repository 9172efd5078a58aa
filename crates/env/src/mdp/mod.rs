//! The decision process of one environment copy (docs/model.md §7): state, action mapping, one slot
//! of physics, rewards with penalties and incentives, per-slot and per-episode metrics.

use num_complex::Complex64;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::channel::{Channels, IrsGeometry, LinkParams, SecrecyRates};
use crate::config::{
    Boundary, DirectLink, DirectionTerm, EnergyCredit, EnergyTerms, IrsPolicyKind, ScenarioConfig,
};
use crate::heuristic::Heuristic;
use crate::irs;
use crate::math::{V3, dot, norm, sub};
use crate::mobility::{GroundNode, UavAction, collision_pairs, move_uav, sample_start};
use crate::power::PowerModel;
use crate::vaa::{SllWorkspace, Vaa, amplitude_db};

/// Figures of one slot of one copy.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SlotMetrics {
    pub rate_user: f64,
    pub rate_eavesdropper_max: f64,
    pub secrecy_rate: f64,
    pub max_sll: f64,
    pub max_sll_db: f64,
    /// Σ_m E_m (J).
    pub energy_j: f64,
    /// UAVs clipped at the box this slot.
    pub boundary_violations: u32,
    /// UAV pairs closer than D_min after the slot.
    pub collisions: u32,
    /// Mean of the agents' rewards.
    pub mean_reward: f64,
}

/// Figures of one finished episode of one copy.
///
/// The one definition of these fields: the training logs (`metrics.jsonl`), the service's
/// episode reports and the experiments' readers embed it (`#[serde(flatten)]`). The fields
/// marked `default` may be absent when reading (older logs lacked them).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Per-copy episode counter (0 for the first); global in a training log.
    pub episode: u64,
    #[serde(default)]
    pub slots: u32,
    /// Per agent per slot.
    pub mean_reward: f64,
    /// Σ over slots of the agents' mean reward.
    #[serde(default)]
    pub total_reward: f64,
    /// Mean per slot (bit/s).
    pub secrecy_rate: f64,
    /// Mean per slot.
    #[serde(default)]
    pub max_sll: f64,
    /// Mean per slot of the dB value.
    pub max_sll_db: f64,
    /// Total over the episode and all UAVs (J).
    pub energy_j: f64,
    /// Boundary + collision flags in the episode.
    #[serde(default)]
    pub violations: u32,
}

#[derive(Debug, Clone, Copy, Default)]
struct EpisodeSums {
    slots: u32,
    reward: f64,
    secrecy: f64,
    sll: f64,
    sll_db: f64,
    energy: f64,
    violations: u32,
}

/// Derive the RNG of copy `copy` from the run seed alone: one ChaCha key, one stream per copy.
pub(crate) fn copy_rng(seed: u64, copy: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(copy);
    rng
}

/// One environment copy with all its scratch buffers (no allocation per step).
#[derive(Debug, Clone)]
pub struct Env {
    cfg: ScenarioConfig,
    params: LinkParams,
    irs: IrsGeometry,
    power: PowerModel,
    hover_power: f64,
    rng: ChaCha8Rng,
    uavs: Vec<V3>,
    prev_speed: Vec<f64>,
    /// Each UAV's displacement over the last slot / Δt (zero at the start of an episode).
    velocity: Vec<V3>,
    weights: Vec<f64>,
    user: GroundNode,
    eaves: Vec<GroundNode>,
    slot: usize,
    episode: u64,
    sums: EpisodeSums,
    scratch: Scratch,
    /// The `csi` IRS policy's view of the user's channel.
    csi: irs::CsiEstimator,
    /// The scripted controller the actions are residuals on (`uav.residual_scale` > 0).
    prior: Option<Heuristic>,
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    vaa: Vaa,
    channels: Channels,
    phases: Vec<f64>,
    sll: SllWorkspace,
    nodes: Vec<V3>,
    clipped: Vec<bool>,
    close: Vec<u32>,
    old: Vec<V3>,
    amp: Vec<Complex64>,
    /// The executed actions under a residual prior.
    executed: Vec<f32>,
    /// Each UAV's slot energy as the reward charges it (`reward.energy_terms`, J).
    energy: Vec<f64>,
}

/// What one slot produced, before it is written into the caller's buffers.
struct SlotOutcome {
    metrics: SlotMetrics,
    psi: f64,
}

impl Env {
    /// A copy seeded from (seed, copy index), already at the start of an episode.
    pub fn new(cfg: &ScenarioConfig, seed: u64, copy: u64) -> Self {
        let power = PowerModel::new(&cfg.propulsion);
        let mut env = Self {
            cfg: cfg.clone(),
            params: LinkParams::from_config(cfg),
            irs: IrsGeometry::from_config(cfg),
            hover_power: power.power(0.0),
            power,
            rng: copy_rng(seed, copy),
            uavs: Vec::with_capacity(cfg.num_uavs()),
            prev_speed: vec![0.0; cfg.num_uavs()],
            velocity: vec![[0.0; 3]; cfg.num_uavs()],
            weights: vec![1.0; cfg.num_uavs()],
            user: GroundNode::default(),
            eaves: Vec::with_capacity(cfg.num_eavesdroppers()),
            slot: 0,
            episode: 0,
            sums: EpisodeSums::default(),
            scratch: Scratch::default(),
            csi: irs::CsiEstimator::new(&cfg.irs, cfg.irs.rows * cfg.irs.cols, seed, copy),
            prior: (cfg.uav.residual_scale > 0.0).then(|| Heuristic::new(cfg)),
        };
        let n_s = env.irs.elements();
        env.scratch.phases = vec![0.0; n_s];
        env.scratch.clipped = vec![false; cfg.num_uavs()];
        env.scratch.close = vec![0; cfg.num_uavs()];
        env.scratch.executed = vec![0.0; cfg.num_uavs() * cfg.action_dim()];
        env.scratch.energy = vec![0.0; cfg.num_uavs()];
        env.reset();
        env
    }

    /// Start a fresh episode: random UAV start, ground nodes at their starts.
    pub fn reset(&mut self) {
        sample_start(&self.cfg.uav, &mut self.rng, &mut self.uavs);
        self.prev_speed.iter_mut().for_each(|v| *v = 0.0);
        self.velocity.iter_mut().for_each(|v| *v = [0.0; 3]);
        self.weights.iter_mut().for_each(|w| *w = 1.0);
        let g = &self.cfg.ground;
        self.user = GroundNode::start(g.user_start, g, &mut self.rng);
        self.eaves.clear();
        for &e in &g.eavesdroppers {
            self.eaves.push(GroundNode::start(e, g, &mut self.rng));
        }
        self.slot = 0;
        self.sums = EpisodeSums::default();
    }

    pub fn config(&self) -> &ScenarioConfig {
        &self.cfg
    }
    pub fn uav_positions(&self) -> &[V3] {
        &self.uavs
    }
    pub fn user_position(&self) -> V3 {
        self.user.position()
    }
    /// Each UAV's transmit weight I_m of the last slot (1 after a reset).
    pub fn uav_weights(&self) -> &[f64] {
        &self.weights
    }
    pub fn eavesdropper_positions(&self) -> Vec<V3> {
        self.eaves.iter().map(GroundNode::position).collect()
    }
    /// Slots already played in the current episode.
    pub fn slot(&self) -> usize {
        self.slot
    }

    /// The normalised state (docs/model.md §7): UAV x, y by the box, z by the altitude band, ground
    /// nodes by the ground region; all in [−1, 1].
    pub fn observe(&self, out: &mut [f32]) {
        let u = &self.cfg.uav;
        let g = &self.cfg.ground;
        let norm01 = |v: f64, lo: f64, hi: f64| (2.0 * (v - lo) / (hi - lo) - 1.0) as f32;
        let mut i = 0;
        for p in &self.uavs {
            out[i] = norm01(p[0], u.area_min, u.area_max);
            out[i + 1] = norm01(p[1], u.area_min, u.area_max);
            out[i + 2] = norm01(p[2], u.h_min, u.h_max);
            i += 3;
        }
        for n in std::iter::once(&self.user).chain(&self.eaves) {
            out[i] = norm01(n.x, g.x_min, g.x_max);
            out[i + 1] = norm01(n.y, g.y_min, g.y_max);
            i += 2;
        }
        if self.cfg.observation.velocity {
            let scaled = |v: f64, max: f64| {
                if max > 0.0 {
                    (v / max).clamp(-1.0, 1.0) as f32
                } else {
                    0.0
                }
            };
            for v in &self.velocity {
                out[i] = scaled(v[0], u.v_max);
                out[i + 1] = scaled(v[1], u.v_max);
                out[i + 2] = scaled(v[2], u.l_max);
                i += 3;
            }
        }
    }

    /// Play one slot. `actions` holds agents × `action_dim()` normalised values, `rewards` one
    /// per agent, `next_obs` the state reached. Returns the slot metrics and, on slot T, the
    /// episode metrics — after which the copy has already been reset.
    ///
    /// # Panics
    /// If `actions` is shorter than agents × `action_dim()` (a caller's bug; `VecEnv::step`
    /// checks its input and returns an error instead).
    pub fn step(
        &mut self,
        actions: &[f32],
        rewards: &mut [f32],
        next_obs: &mut [f32],
    ) -> (SlotMetrics, Option<EpisodeMetrics>) {
        let energy = self.move_swarm(actions);
        self.move_ground();
        let outcome = self.evaluate_slot(energy);
        let mean = self.rewards(outcome.psi, rewards);
        let metrics = SlotMetrics {
            mean_reward: mean,
            ..outcome.metrics
        };
        self.observe(next_obs);
        self.accumulate(&metrics);
        self.slot += 1;
        if self.slot < self.cfg.episode.slots {
            return (metrics, None);
        }
        let finished = self.episode_metrics();
        self.episode += 1;
        self.reset();
        (metrics, Some(finished))
    }

    /// Apply the actions: move, clip, flag, and return the swarm's slot energy Σ_m E_m.
    fn move_swarm(&mut self, actions: &[f32]) -> f64 {
        let mut executed = std::mem::take(&mut self.scratch.executed);
        let actions = match &mut self.prior {
            Some(heuristic) => {
                let beta = self.cfg.uav.residual_scale as f32;
                compose_residual(heuristic, &self.uavs, actions, beta, &mut executed);
                &executed[..]
            }
            None => actions,
        };
        let energy = self.apply_moves(actions);
        self.scratch.executed = executed;
        energy
    }

    /// Move every UAV by its executed action; per-UAV charged energy into `scratch.energy`.
    fn apply_moves(&mut self, actions: &[f32]) -> f64 {
        let dt = self.cfg.episode.dt;
        let s = &mut self.scratch;
        s.old.clear();
        s.old.extend_from_slice(&self.uavs);
        let mut energy = 0.0;
        let d = self.cfg.action_dim();
        for m in 0..self.uavs.len() {
            let a = UavAction::from_normalised(&actions[m * d..(m + 1) * d], &self.cfg.uav);
            let (p, clipped) = move_uav(self.uavs[m], &a, &self.cfg.uav, dt);
            let moved = sub(p, s.old[m]);
            self.velocity[m] = [moved[0] / dt, moved[1] / dt, moved[2] / dt];
            let v_bar = norm(moved) / dt;
            let e = self
                .power
                .slot_energy(v_bar, self.prev_speed[m], p[2] - s.old[m][2], dt);
            energy += e;
            s.energy[m] = match self.cfg.reward.energy_terms {
                EnergyTerms::Full => e,
                EnergyTerms::Propulsion => self.power.power(v_bar) * dt,
            };
            self.prev_speed[m] = v_bar;
            self.uavs[m] = p;
            self.weights[m] = a.weight;
            // A geofence clips the move without breaking the constraint.
            s.clipped[m] = clipped && self.cfg.uav.boundary == Boundary::Penalty;
        }
        energy
    }

    fn move_ground(&mut self) {
        let (g, dt) = (&self.cfg.ground, self.cfg.episode.dt);
        self.user.step(g, dt, &mut self.rng);
        for e in &mut self.eaves {
            e.step(g, dt, &mut self.rng);
        }
    }

    /// Channels, IRS phases, rates, R_SL and Ψ of the slot just flown.
    fn evaluate_slot(&mut self, energy: f64) -> SlotOutcome {
        let s = &mut self.scratch;
        let collisions = collision_pairs(&self.uavs, self.cfg.uav.d_min, &mut s.close);
        let boundary = s.clipped.iter().filter(|&&c| c).count() as u32;
        let mut metrics = SlotMetrics {
            energy_j: energy,
            boundary_violations: boundary,
            collisions,
            max_sll: 1.0,
            max_sll_db: 0.0,
            ..SlotMetrics::default()
        };
        // All weights zero means nobody transmits: no rate, and no beam to credit (R_SL = 1).
        let radiating = s
            .vaa
            .update(&self.uavs, &self.weights, self.irs.position, self.params.k)
            .is_ok();
        if radiating {
            let rates = self.link_rates();
            let s = &mut self.scratch;
            let sll = s
                .vaa
                .max_sll(self.cfg.sll.budget(self.cfg.sll.reward_budget), &mut s.sll);
            metrics.rate_user = rates.rate_user;
            metrics.rate_eavesdropper_max = rates.rate_eavesdropper_max;
            metrics.secrecy_rate = rates.secrecy_rate;
            metrics.max_sll = sll.max_sll;
            metrics.max_sll_db = sll.max_sll_db;
        }
        let r = &self.cfg.reward;
        let n = self.uavs.len() as f64;
        let charged: f64 = self.scratch.energy.iter().sum();
        let shared_energy = match r.energy_credit {
            EnergyCredit::Shared => charged / (n * self.hover_power * self.cfg.episode.dt),
            EnergyCredit::Own => 0.0,
        };
        let psi = r.secrecy_weight * metrics.secrecy_rate / self.params.bandwidth
            - r.sll_weight * metrics.max_sll
            - r.energy_weight * shared_energy;
        SlotOutcome { metrics, psi }
    }

    /// Fading draws, the configured IRS policy, and the user's / eavesdroppers' rates.
    fn link_rates(&mut self) -> SecrecyRates {
        let s = &mut self.scratch;
        s.nodes.clear();
        s.nodes.push(self.user.position());
        s.nodes.extend(self.eaves.iter().map(GroundNode::position));
        let fading = self.cfg.radio.fading;
        s.channels.compute(
            &s.vaa,
            &self.irs,
            &s.nodes,
            &self.params,
            fading,
            Some(&mut self.rng),
        );
        if self.cfg.radio.direct_link == DirectLink::Blocked {
            s.channels.block_direct();
        }
        let d_int = s.vaa.directivity_integral();
        let irs_cfg = &self.cfg.irs;
        match irs_cfg.policy {
            IrsPolicyKind::Geometric => irs::geometric(
                &self.irs,
                self.params.k,
                s.channels.u_a,
                s.channels.u_nodes[0],
                &mut s.phases,
            ),
            IrsPolicyKind::Csi => {
                // The IRS decides on its estimate; the rates below use the true channel.
                let (direct, cascade) = self.csi.observe(&s.channels, 0, self.episode, self.slot);
                irs::csi_discrete_for(direct, cascade, irs_cfg.phase_bits, &mut s.phases);
            }
            IrsPolicyKind::Random => irs::random(&mut self.rng, &mut s.phases),
            IrsPolicyKind::Secrecy => {
                irs::geometric(
                    &self.irs,
                    self.params.k,
                    s.channels.u_a,
                    s.channels.u_nodes[0],
                    &mut s.phases,
                );
                let (sweeps, levels) = (irs_cfg.secrecy_sweeps, irs_cfg.secrecy_levels);
                irs::secrecy_ascent(
                    &s.channels,
                    &self.params,
                    d_int,
                    sweeps,
                    levels,
                    &mut s.amp,
                    &mut s.phases,
                );
            }
        }
        let p = &self.params;
        let gain = |g: usize| s.channels.gain(g, &s.phases, p.eta, d_int);
        let user = p.rate(gain(0));
        SecrecyRates::from_rates(user, (1..s.channels.nodes()).map(|g| p.rate(gain(g))))
    }

    /// Eqs. (22)–(23): Ψ + b_m for well-behaved UAVs, penalties for the others. Returns the
    /// agents' mean reward.
    fn rewards(&self, psi: f64, out: &mut [f32]) -> f64 {
        let r = &self.cfg.reward;
        let u = &self.cfg.uav;
        let centre = [
            0.5 * (u.area_min + u.area_max),
            0.5 * (u.area_min + u.area_max),
            0.5 * (u.h_min + u.h_max),
        ];
        let side = u.area_max - u.area_min;
        let l_ref = 0.5 * (2.0 * side * side + (u.h_max - u.h_min).powi(2)).sqrt();
        let s = &self.scratch;
        let own_energy = match r.energy_credit {
            EnergyCredit::Shared => 0.0,
            EnergyCredit::Own => r.energy_weight / (self.hover_power * self.cfg.episode.dt),
        };
        let mut total = 0.0;
        for m in 0..self.uavs.len() {
            let clipped = s.clipped[m];
            let close = s.close[m];
            let value = if clipped || close > 0 {
                -r.boundary_penalty * f64::from(u8::from(clipped))
                    - r.collision_penalty * f64::from(close)
            } else {
                let heading = direction_incentive(
                    self.irs.position,
                    s.old[m],
                    self.uavs[m],
                    r.direction_term,
                    u.v_max * self.cfg.episode.dt,
                );
                psi + r.direction_weight * heading
                    - r.centre_weight * norm(sub(self.uavs[m], centre)) / l_ref
                    - own_energy * s.energy[m]
            };
            out[m] = value as f32;
            total += value;
        }
        total / self.uavs.len() as f64
    }

    fn accumulate(&mut self, m: &SlotMetrics) {
        let s = &mut self.sums;
        s.slots += 1;
        s.reward += m.mean_reward;
        s.secrecy += m.secrecy_rate;
        s.sll += m.max_sll;
        s.sll_db += amplitude_db(m.max_sll);
        s.energy += m.energy_j;
        s.violations += m.boundary_violations + m.collisions;
    }

    fn episode_metrics(&self) -> EpisodeMetrics {
        let s = &self.sums;
        let n = f64::from(s.slots.max(1));
        EpisodeMetrics {
            episode: self.episode,
            slots: s.slots,
            mean_reward: s.reward / n,
            total_reward: s.reward,
            secrecy_rate: s.secrecy / n,
            max_sll: s.sll / n,
            max_sll_db: s.sll_db / n,
            energy_j: s.energy,
            violations: s.violations,
        }
    }
}

/// The executed actions under a residual prior: clip(h(s) + β a, −1, 1) per coordinate.
fn compose_residual(
    heuristic: &mut Heuristic,
    uavs: &[V3],
    actions: &[f32],
    beta: f32,
    executed: &mut [f32],
) {
    heuristic.act(uavs, executed);
    for (x, &a) in executed.iter_mut().zip(actions) {
        *x = (*x + beta * a).clamp(-1.0, 1.0);
    }
}

/// The factor of ζ_1 in b_m: the heading cosine, or the progress towards the IRS over `reach`
/// (the most horizontal distance one slot can cover).
pub(crate) fn direction_incentive(
    irs: V3,
    from: V3,
    to: V3,
    term: DirectionTerm,
    reach: f64,
) -> f64 {
    if term != DirectionTerm::Progress {
        return heading_cosine(irs, from, to, term);
    }
    let horizontal = |p: V3| (irs[0] - p[0]).hypot(irs[1] - p[1]);
    if reach > 0.0 {
        ((horizontal(from) - horizontal(to)) / reach).clamp(-1.0, 1.0)
    } else {
        0.0
    }
}

/// cos(w_mR, d_m) of the heading incentive (Eq. (23)): w_mR from where the UAV started the
/// slot to the IRS, d_m its displacement; 0 when either vanishes. `Horizontal` drops the z
/// components first (docs/model.md §7).
pub(crate) fn heading_cosine(irs: V3, from: V3, to: V3, term: DirectionTerm) -> f64 {
    let mut to_irs = sub(irs, from);
    let mut moved = sub(to, from);
    if term == DirectionTerm::Horizontal {
        to_irs[2] = 0.0;
        moved[2] = 0.0;
    }
    let (a, b) = (norm(to_irs), norm(moved));
    if a > 0.0 && b > 0.0 {
        dot(to_irs, moved) / (a * b)
    } else {
        0.0
    }
}

/// Uniform random actions in [−1, 1] from their own seeded stream: the `random` baseline of
/// the `simulate` and `bench env` commands.
#[derive(Debug, Clone)]
pub struct UniformActions {
    rng: ChaCha8Rng,
}

impl UniformActions {
    pub fn new(seed: u64) -> Self {
        // A stream no environment copy uses (copies use streams 0, 1, 2, ...).
        Self {
            rng: copy_rng(seed, u64::MAX),
        }
    }
    pub fn fill(&mut self, out: &mut [f32]) {
        use rand::Rng;
        out.iter_mut()
            .for_each(|a| *a = self.rng.random_range(-1.0..=1.0));
    }
}

#[cfg(test)]
mod tests;
