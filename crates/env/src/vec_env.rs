//! K independent environment copies stepped together, each with its own RNG stream derived
//! from (seed, copy index) only, so results do not depend on the thread count.

use crate::mdp::{Env, EpisodeMetrics, SlotMetrics};
use crate::{EnvError, ScenarioConfig};

/// The vectorised environment a rollout worker runs.
#[derive(Debug, Clone)]
pub struct VecEnv {
    envs: Vec<Env>,
    agents: usize,
    state_dim: usize,
    /// Normalised action values per UAV.
    action_dim: usize,
    threads: usize,
}

/// Per-step outputs, preallocated once and reused every step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepOut {
    /// [copies × agents].
    pub rewards: Vec<f32>,
    /// [copies × state_dim]: the state reached by this slot, before any automatic reset.
    pub next_obs: Vec<f32>,
    /// [copies]: this slot was slot T (a time limit); the copy has been reset since.
    pub episode_end: Vec<bool>,
    /// [copies].
    pub slot: Vec<SlotMetrics>,
    /// [copies]: the finished episode's metrics on its last slot.
    pub finished: Vec<Option<EpisodeMetrics>>,
}

impl StepOut {
    pub fn new(env: &VecEnv) -> Self {
        let k = env.copies();
        Self {
            rewards: vec![0.0; k * env.agents],
            next_obs: vec![0.0; k * env.state_dim],
            episode_end: vec![false; k],
            slot: vec![SlotMetrics::default(); k],
            finished: vec![None; k],
        }
    }
}

impl VecEnv {
    /// Copies with indices 0..copies.
    pub fn new(cfg: &ScenarioConfig, seed: u64, copies: usize) -> Result<Self, EnvError> {
        Self::with_first_copy(cfg, seed, 0, copies)
    }

    /// Copies with indices first_copy..first_copy + copies (workers use disjoint ranges).
    pub fn with_first_copy(
        cfg: &ScenarioConfig,
        seed: u64,
        first_copy: u64,
        copies: usize,
    ) -> Result<Self, EnvError> {
        cfg.validate()?;
        if copies == 0 {
            return Err(EnvError::Config("a VecEnv needs at least one copy".into()));
        }
        let envs = (0..copies as u64)
            .map(|i| Env::new(cfg, seed, first_copy + i))
            .collect();
        Ok(Self {
            envs,
            agents: cfg.num_uavs(),
            state_dim: cfg.state_dim(),
            action_dim: cfg.action_dim(),
            threads: 1,
        })
    }

    pub fn copies(&self) -> usize {
        self.envs.len()
    }
    pub fn agents(&self) -> usize {
        self.agents
    }
    /// Normalised action values per UAV (`ScenarioConfig::action_dim`).
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }
    pub fn config(&self) -> &ScenarioConfig {
        self.envs[0].config()
    }

    /// Step the copies on this many threads (at least 1). Results are identical whatever
    /// the count: each copy only touches its own state and RNG.
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    /// Every copy starts a fresh episode.
    pub fn reset(&mut self) {
        self.envs.iter_mut().for_each(Env::reset);
    }

    /// The normalised state of every copy, [copies × state_dim].
    pub fn observe(&self, out: &mut [f32]) {
        assert_eq!(
            out.len(),
            self.copies() * self.state_dim,
            "observe: buffer length"
        );
        for (env, o) in self.envs.iter().zip(out.chunks_mut(self.state_dim)) {
            env.observe(o);
        }
    }

    /// One slot in every copy. `actions` is [copies × agents × action_dim] in [−1, 1]
    /// (clamped).
    pub fn step(&mut self, actions: &[f32], out: &mut StepOut) -> Result<(), EnvError> {
        let per_copy = self.agents * self.action_dim;
        let expected = self.copies() * per_copy;
        if actions.len() != expected {
            return Err(EnvError::ActionLength {
                expected,
                got: actions.len(),
            });
        }
        if let Some(index) = actions.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::NonFiniteAction { index });
        }
        if out.rewards.len() != self.copies() * self.agents
            || out.next_obs.len() != self.copies() * self.state_dim
        {
            *out = StepOut::new(self);
        }
        let chunk = self.copies().div_ceil(self.threads);
        let (agents, state_dim) = (self.agents, self.state_dim);
        let work = self
            .envs
            .chunks_mut(chunk)
            .zip(actions.chunks(chunk * per_copy))
            .zip(out.rewards.chunks_mut(chunk * agents))
            .zip(out.next_obs.chunks_mut(chunk * state_dim))
            .zip(out.episode_end.chunks_mut(chunk))
            .zip(out.slot.chunks_mut(chunk))
            .zip(out.finished.chunks_mut(chunk))
            .map(|((((((e, a), r), o), end), s), f)| Chunk {
                envs: e,
                actions: a,
                rewards: r,
                obs: o,
                end,
                slot: s,
                finished: f,
            });
        if self.threads == 1 {
            work.for_each(|c| c.run(agents, state_dim, per_copy));
        } else {
            std::thread::scope(|scope| {
                for c in work {
                    scope.spawn(move || c.run(agents, state_dim, per_copy));
                }
            });
        }
        Ok(())
    }

    pub fn uav_positions(&self, copy: usize) -> &[[f64; 3]] {
        self.envs[copy].uav_positions()
    }
    pub fn user_position(&self, copy: usize) -> [f64; 3] {
        self.envs[copy].user_position()
    }
    pub fn uav_weights(&self, copy: usize) -> &[f64] {
        self.envs[copy].uav_weights()
    }
    pub fn eavesdropper_positions(&self, copy: usize) -> Vec<[f64; 3]> {
        self.envs[copy].eavesdropper_positions()
    }
}

/// The slice of copies and outputs one thread steps.
struct Chunk<'a> {
    envs: &'a mut [Env],
    actions: &'a [f32],
    rewards: &'a mut [f32],
    obs: &'a mut [f32],
    end: &'a mut [bool],
    slot: &'a mut [SlotMetrics],
    finished: &'a mut [Option<EpisodeMetrics>],
}

impl Chunk<'_> {
    fn run(self, agents: usize, state_dim: usize, per_copy: usize) {
        for (i, env) in self.envs.iter_mut().enumerate() {
            let (metrics, finished) = env.step(
                &self.actions[i * per_copy..(i + 1) * per_copy],
                &mut self.rewards[i * agents..(i + 1) * agents],
                &mut self.obs[i * state_dim..(i + 1) * state_dim],
            );
            self.slot[i] = metrics;
            self.end[i] = finished.is_some();
            self.finished[i] = finished;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mdp::UniformActions;

    fn cfg() -> ScenarioConfig {
        let mut c = ScenarioConfig::default();
        c.episode.slots = 20;
        c
    }

    fn run(env: &mut VecEnv, steps: usize, seed: u64) -> Vec<u32> {
        let mut out = StepOut::new(env);
        let mut policy = UniformActions::new(seed);
        let mut a = vec![0.0; env.copies() * env.agents() * env.action_dim()];
        let mut bits = Vec::new();
        for _ in 0..steps {
            policy.fill(&mut a);
            env.step(&a, &mut out).unwrap();
            bits.extend(out.rewards.iter().chain(&out.next_obs).map(|x| x.to_bits()));
            bits.extend(out.slot.iter().map(|m| m.secrecy_rate.to_bits() as u32));
        }
        bits
    }

    #[test]
    fn same_seed_same_numbers_whatever_the_threads() {
        let mut a = VecEnv::new(&cfg(), 42, 5).unwrap();
        let mut b = VecEnv::new(&cfg(), 42, 5).unwrap();
        b.set_threads(3);
        assert_eq!(run(&mut a, 45, 1), run(&mut b, 45, 1));
        let mut c = VecEnv::new(&cfg(), 43, 5).unwrap();
        let mut d = VecEnv::new(&cfg(), 42, 5).unwrap();
        assert_ne!(run(&mut c, 5, 1), run(&mut d, 5, 1));
    }

    #[test]
    fn a_copy_depends_on_seed_and_index_only() {
        let all = VecEnv::new(&cfg(), 9, 4).unwrap();
        let third = VecEnv::with_first_copy(&cfg(), 9, 2, 1).unwrap();
        assert_eq!(all.uav_positions(2), third.uav_positions(0));
        assert_ne!(all.uav_positions(1), all.uav_positions(2));
    }

    #[test]
    fn episodes_end_at_t_and_reset() {
        let c = cfg();
        let mut env = VecEnv::new(&c, 1, 2).unwrap();
        let mut out = StepOut::new(&env);
        let a = vec![0.0; 2 * env.agents() * env.action_dim()];
        let mut obs = vec![0.0; 2 * env.state_dim()];
        for slot in 1..=c.episode.slots * 2 {
            env.step(&a, &mut out).unwrap();
            let end = slot % c.episode.slots == 0;
            assert_eq!(out.episode_end, vec![end; 2]);
            if end {
                let ep = out.finished[0].unwrap();
                assert_eq!(ep.slots as usize, c.episode.slots);
                assert_eq!(ep.episode as usize, slot / c.episode.slots - 1);
                assert!((ep.mean_reward * f64::from(ep.slots) - ep.total_reward).abs() < 1e-9);
                env.observe(&mut obs);
                assert_ne!(&obs[..env.state_dim()], &out.next_obs[..env.state_dim()]);
            } else {
                assert!(out.finished[0].is_none());
            }
            assert!(out.next_obs.iter().all(|x| (-1.0..=1.0).contains(x)));
        }
    }

    #[test]
    fn bad_actions_are_refused() {
        let mut env = VecEnv::new(&cfg(), 1, 1).unwrap();
        let mut out = StepOut::new(&env);
        let e = env.step(&[0.0; 3], &mut out).unwrap_err();
        assert!(matches!(e, EnvError::ActionLength { .. }));
        let mut a = vec![0.0; env.agents() * env.action_dim()];
        a[5] = f32::NAN;
        assert_eq!(
            env.step(&a, &mut out).unwrap_err(),
            EnvError::NonFiniteAction { index: 5 }
        );
        assert!(VecEnv::new(&cfg(), 1, 0).is_err());
    }
}
