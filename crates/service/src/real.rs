//! The real stack: `uavirs_env::VecEnv` and the learners and policies of `uavirs_rl`.

use crate::ServiceError;
use crate::backend::{Backend, RolloutEnv, RolloutStep};
use uavirs_env::{StepOut, VecEnv};
use uavirs_rl::api::{Learner, Policy, TransitionLayout};
use uavirs_rl::config::RunConfig;

/// The physics simulator and the algorithms of docs/model.md §8.
#[derive(Debug, Clone, Copy, Default)]
pub struct Real;

impl Backend for Real {
    fn layout(&self, cfg: &RunConfig) -> Result<TransitionLayout, ServiceError> {
        Ok(uavirs_rl::layout_of(&cfg.scenario))
    }
    fn learner(&self, cfg: &RunConfig) -> Result<Box<dyn Learner>, ServiceError> {
        let mut learner = uavirs_rl::make_learner(cfg, self.layout(cfg)?)?;
        if learner.evolution().is_some() {
            return Err(ServiceError::Config(format!(
                "algo = {} learns from whole episodes of its own members, not from streamed \
                 transitions: train it with `uavirs train --algo {}`",
                cfg.train.algo, cfg.train.algo
            )));
        }
        Ok(learner)
    }
    fn policy(&self, cfg: &RunConfig) -> Result<Box<dyn Policy>, ServiceError> {
        Ok(uavirs_rl::make_policy(cfg, self.layout(cfg)?)?)
    }
    fn episode_slots(&self, cfg: &RunConfig) -> u64 {
        cfg.scenario.episode.slots as u64
    }
    fn env(
        &self,
        cfg: &RunConfig,
        seed: u64,
        first_copy: u64,
        copies: usize,
    ) -> Result<Box<dyn RolloutEnv>, ServiceError> {
        let env = VecEnv::with_first_copy(&cfg.scenario, seed, first_copy, copies)?;
        let out = StepOut::new(&env);
        Ok(Box::new(RealEnv { env, out }))
    }
}

/// `VecEnv` behind the service's [`RolloutEnv`].
struct RealEnv {
    env: VecEnv,
    out: StepOut,
}

impl RolloutEnv for RealEnv {
    fn copies(&self) -> usize {
        self.env.copies()
    }
    fn observe(&mut self, obs: &mut [f32]) {
        self.env.observe(obs);
    }
    fn step(&mut self, actions: &[f32], out: &mut RolloutStep) -> Result<(), ServiceError> {
        self.env.step(actions, &mut self.out)?;
        out.rewards.copy_from_slice(&self.out.rewards);
        out.next_obs.copy_from_slice(&self.out.next_obs);
        out.episode_end.copy_from_slice(&self.out.episode_end);
        out.finished.clear();
        out.finished
            .extend(self.out.finished.iter().flatten().copied());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The service streams transitions; a learner that learns from whole episodes of its own
    /// members is refused with the command that trains it.
    #[test]
    fn an_evolution_strategy_is_refused_with_the_way_to_train_it() {
        let cfg = RunConfig::from_toml_str("[train]\nalgo = \"es\"\n").unwrap();
        let err = Real.learner(&cfg).err().expect("refused").to_string();
        assert!(err.contains("uavirs train --algo es"), "{err}");
        let sal = RunConfig::from_toml_str("[train]\nalgo = \"sal\"\n").unwrap();
        assert!(Real.learner(&sal).is_ok());
    }
}
