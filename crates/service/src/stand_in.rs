//! A deterministic, dependency-free stand-in for the simulator and the learner.
//!
//! It implements the same traits as the real stack with trivial arithmetic, so the protocol,
//! the fault handling and the network benchmarks can be exercised (and measured) without the
//! cost of physics or neural networks: `bench ingest` measures the service, not candle.
//! Selected with `--backend stand-in`.

use crate::ServiceError;
use crate::backend::{Backend, EpisodeMetrics, RolloutEnv, RolloutStep};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use uavirs_rl::RlError;
use uavirs_rl::api::{ActMode, Learner, Policy, PolicyWeights, TransitionLayout, UpdateStats};
use uavirs_rl::config::RunConfig;

/// Shape of the stand-in problem.
#[derive(Debug, Clone, Copy)]
pub struct StandIn {
    pub agents: usize,
    /// Slots per episode.
    pub slots: usize,
    /// Size of the exported "actor weights" (to measure broadcast with realistic sizes).
    pub weight_bytes: usize,
}

impl Default for StandIn {
    fn default() -> Self {
        Self {
            agents: 3,
            slots: 20,
            weight_bytes: 4096,
        }
    }
}

impl StandIn {
    pub fn layout(&self) -> TransitionLayout {
        // State of docs/model.md §7 with one eavesdropper: 3 N_M + 2 + 2.
        TransitionLayout {
            state_dim: 3 * self.agents + 4,
            agents: self.agents,
            action_dim: 4,
        }
    }
}

impl Backend for StandIn {
    fn layout(&self, _cfg: &RunConfig) -> Result<TransitionLayout, ServiceError> {
        Ok(StandIn::layout(self))
    }
    fn learner(&self, cfg: &RunConfig) -> Result<Box<dyn Learner>, ServiceError> {
        Ok(Box::new(StandInLearner::new(
            cfg,
            StandIn::layout(self),
            self.weight_bytes,
        )))
    }
    fn policy(&self, cfg: &RunConfig) -> Result<Box<dyn Policy>, ServiceError> {
        Ok(Box::new(StandInPolicy::new(cfg, StandIn::layout(self))))
    }
    fn episode_slots(&self, _cfg: &RunConfig) -> u64 {
        self.slots as u64
    }
    fn env(
        &self,
        _cfg: &RunConfig,
        seed: u64,
        first_copy: u64,
        copies: usize,
    ) -> Result<Box<dyn RolloutEnv>, ServiceError> {
        Ok(Box::new(StandInEnv::new(*self, seed, first_copy, copies)))
    }
}

/// Points drifting in [-1, 1]² under the actions; reward = minus the distance to the origin.
pub struct StandInEnv {
    shape: StandIn,
    layout: TransitionLayout,
    copies: usize,
    state: Vec<f32>,
    slot: Vec<usize>,
    episode: Vec<u64>,
    total: Vec<f64>,
    rng: StdRng,
}

impl StandInEnv {
    pub fn new(shape: StandIn, seed: u64, first_copy: u64, copies: usize) -> Self {
        let layout = shape.layout();
        let mut rng = StdRng::seed_from_u64(seed ^ first_copy.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let state = (0..copies * layout.state_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        Self {
            shape,
            layout,
            copies,
            state,
            slot: vec![0; copies],
            episode: vec![0; copies],
            total: vec![0.0; copies],
            rng,
        }
    }
}

impl RolloutEnv for StandInEnv {
    fn copies(&self) -> usize {
        self.copies
    }
    fn observe(&mut self, obs: &mut [f32]) {
        obs.copy_from_slice(&self.state);
    }
    fn step(&mut self, actions: &[f32], out: &mut RolloutStep) -> Result<(), ServiceError> {
        let (sd, ag, ad) = (self.layout.state_dim, self.layout.agents, 4);
        if actions.len() != self.copies * ag * ad {
            return Err(ServiceError::StandIn(format!(
                "expected {} actions, got {}",
                self.copies * ag * ad,
                actions.len()
            )));
        }
        out.finished.clear();
        for c in 0..self.copies {
            let s = &mut self.state[c * sd..(c + 1) * sd];
            for m in 0..ag {
                let a = &actions[(c * ag + m) * ad..(c * ag + m + 1) * ad];
                s[3 * m] = (s[3 * m] + 0.1 * a[0]).clamp(-1.0, 1.0);
                s[3 * m + 1] = (s[3 * m + 1] + 0.1 * a[1]).clamp(-1.0, 1.0);
                let r = -(s[3 * m].powi(2) + s[3 * m + 1].powi(2)).sqrt();
                out.rewards[c * ag + m] = r;
                self.total[c] += f64::from(r);
            }
            out.next_obs[c * sd..(c + 1) * sd].copy_from_slice(s);
            self.slot[c] += 1;
            let end = self.slot[c] >= self.shape.slots;
            out.episode_end[c] = end;
            if end {
                out.finished.push(self.summary(c));
                self.reset_copy(c);
            }
        }
        Ok(())
    }
}

impl StandInEnv {
    fn summary(&self, c: usize) -> EpisodeMetrics {
        let slots = self.slot[c] as u32;
        let mean = self.total[c] / (f64::from(slots) * self.layout.agents as f64);
        EpisodeMetrics {
            episode: self.episode[c],
            slots,
            mean_reward: mean,
            total_reward: self.total[c],
            secrecy_rate: 1.0e6 * (1.0 + mean),
            max_sll: 0.5,
            max_sll_db: 20.0 * 0.5f64.log10(),
            energy_j: 100.0 * f64::from(slots),
            violations: 0,
        }
    }
    fn reset_copy(&mut self, c: usize) {
        let sd = self.layout.state_dim;
        for v in &mut self.state[c * sd..(c + 1) * sd] {
            *v = self.rng.random_range(-1.0..1.0);
        }
        self.slot[c] = 0;
        self.total[c] = 0.0;
        self.episode[c] += 1;
    }
}

/// Uniform random actions whatever the weights; remembers the version it was given.
pub struct StandInPolicy {
    algo: String,
    version: u64,
    layout: TransitionLayout,
    rng: StdRng,
}

impl StandInPolicy {
    pub fn new(cfg: &RunConfig, layout: TransitionLayout) -> Self {
        Self {
            algo: cfg.train.algo.name().to_string(),
            version: 0,
            layout,
            rng: StdRng::seed_from_u64(cfg.train.seed),
        }
    }
}

impl Policy for StandInPolicy {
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
        if obs.len() != n * l.state_dim
            || actions.len() != n * l.agents * l.action_dim
            || logp.len() != n * l.agents
        {
            return Err(RlError::Shape("stand-in policy: buffer sizes".into()));
        }
        actions
            .iter_mut()
            .for_each(|a| *a = self.rng.random_range(-1.0..1.0));
        // Density of the uniform distribution on [-1, 1]^action_dim.
        logp.fill(-(l.action_dim as f32) * std::f32::consts::LN_2);
        Ok(())
    }
    fn load(&mut self, weights: &PolicyWeights) -> Result<(), RlError> {
        if weights.algo != self.algo {
            return Err(RlError::Weights(format!(
                "weights of '{}' offered to a '{}' policy",
                weights.algo, self.algo
            )));
        }
        self.version = weights.version;
        Ok(())
    }
}

/// A FIFO replay of packed rows; an "update" averages the rewards of a random batch.
pub struct StandInLearner {
    cfg: RunConfig,
    layout: TransitionLayout,
    rows: Vec<f32>,
    capacity: usize,
    next: usize,
    stored: usize,
    updates: u64,
    weight_bytes: usize,
    rng: StdRng,
}

impl StandInLearner {
    pub fn new(cfg: &RunConfig, layout: TransitionLayout, weight_bytes: usize) -> Self {
        let capacity = if cfg.train.algo == uavirs_rl::config::Algo::Mappo {
            cfg.train.mappo_rollout
        } else {
            cfg.train.replay_capacity
        };
        Self {
            cfg: cfg.clone(),
            layout,
            rows: Vec::new(),
            capacity,
            next: 0,
            stored: 0,
            updates: 0,
            weight_bytes,
            rng: StdRng::seed_from_u64(cfg.train.seed),
        }
    }
    fn push_row(&mut self, row: &[f32]) {
        let w = self.layout.width();
        if self.rows.len() < self.capacity * w {
            self.rows.extend_from_slice(row);
        } else {
            self.rows[self.next * w..(self.next + 1) * w].copy_from_slice(row);
        }
        self.next = (self.next + 1) % self.capacity;
        self.stored = (self.stored + 1).min(self.capacity);
    }
}

impl Learner for StandInLearner {
    fn layout(&self) -> TransitionLayout {
        self.layout
    }
    fn on_policy(&self) -> bool {
        self.cfg.train.algo == uavirs_rl::config::Algo::Mappo
    }
    fn insert(&mut self, rows: &[f32], policy_version: u64) -> Result<usize, RlError> {
        let w = self.layout.width();
        if !rows.len().is_multiple_of(w) {
            return Err(RlError::Shape(format!(
                "{} values is not rows of {w}",
                rows.len()
            )));
        }
        let stale = self.on_policy()
            && self.updates.saturating_sub(policy_version) > self.cfg.train.mappo_max_staleness;
        if stale {
            return Ok(0);
        }
        rows.chunks_exact(w).for_each(|r| self.push_row(r));
        Ok(rows.len() / w)
    }
    fn stored(&self) -> usize {
        self.stored
    }
    fn ready(&self) -> bool {
        if self.on_policy() {
            self.stored >= self.cfg.train.mappo_rollout
        } else {
            self.stored >= self.cfg.train.learning_starts.max(1)
        }
    }
    fn update(&mut self) -> Result<Option<UpdateStats>, RlError> {
        if !self.ready() {
            return Ok(None);
        }
        let w = self.layout.width();
        let r0 = self.layout.rewards().start;
        let mut sum = 0.0f32;
        for _ in 0..self.cfg.train.batch {
            let i = self.rng.random_range(0..self.stored);
            sum += self.rows[i * w + r0];
        }
        self.updates += 1;
        if self.on_policy() {
            self.rows.clear();
            self.stored = 0;
            self.next = 0;
        }
        Ok(Some(UpdateStats {
            mean_q: sum / self.cfg.train.batch as f32,
            ..UpdateStats::default()
        }))
    }
    fn updates(&self) -> u64 {
        self.updates
    }
    fn export_policy(&self) -> Result<PolicyWeights, RlError> {
        Ok(PolicyWeights {
            version: self.updates,
            algo: self.cfg.train.algo.name().to_string(),
            bytes: vec![(self.updates % 251) as u8; self.weight_bytes],
        })
    }
    fn save(&self, dir: &std::path::Path, with_replay: bool) -> Result<(), RlError> {
        std::fs::create_dir_all(dir)?;
        std::fs::write(
            dir.join("stand_in.json"),
            format!("{{\"updates\":{}}}", self.updates),
        )?;
        if with_replay {
            let bytes: Vec<u8> = self.rows.iter().flat_map(|v| v.to_le_bytes()).collect();
            std::fs::write(dir.join("stand_in_replay.bin"), bytes)?;
        }
        Ok(())
    }
    fn load(&mut self, dir: &std::path::Path) -> Result<(), RlError> {
        let path = dir.join("stand_in.json");
        let text = std::fs::read_to_string(&path)?;
        let bad = |reason: &str| RlError::Checkpoint {
            path: path.display().to_string(),
            reason: reason.to_string(),
        };
        let digits: String = text.chars().filter(char::is_ascii_digit).collect();
        self.updates = digits.parse().map_err(|_| bad("no update count"))?;
        if let Ok(bytes) = std::fs::read(dir.join("stand_in_replay.bin")) {
            let w = self.layout.width();
            let values: Vec<f32> = bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            values.chunks_exact(w).for_each(|r| self.push_row(r));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn env_reports_episodes_after_the_configured_slots() {
        let shape = StandIn {
            slots: 3,
            ..StandIn::default()
        };
        let mut env = StandInEnv::new(shape, 1, 0, 2);
        let mut out = RolloutStep::new(shape.layout(), 2);
        let actions = vec![0.0; 2 * 3 * 4];
        for slot in 0..3 {
            env.step(&actions, &mut out).unwrap();
            assert_eq!(out.finished.len(), if slot == 2 { 2 } else { 0 });
        }
        assert!(out.episode_end.iter().all(|&e| e));
    }

    #[test]
    fn on_policy_learner_drops_stale_rows() {
        let mut cfg = RunConfig::default();
        cfg.train.algo = uavirs_rl::config::Algo::Mappo;
        cfg.train.mappo_rollout = 2;
        cfg.train.mappo_max_staleness = 0;
        let layout = StandIn::default().layout();
        let mut l = StandInLearner::new(&cfg, layout, 8);
        let row = vec![0.5; layout.width()];
        assert_eq!(
            l.insert(&[row.clone(), row.clone()].concat(), 0).unwrap(),
            2
        );
        assert!(l.update().unwrap().is_some());
        assert_eq!(
            l.insert(&row, 0).unwrap(),
            0,
            "version 0 is stale after an update"
        );
        assert_eq!(l.insert(&row, 1).unwrap(), 1);
    }
}
