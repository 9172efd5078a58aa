//! Deterministic evaluation of a trained policy, in-process through the rl crate's API:
//! restore the learner from the run's checkpoint, export its actor weights, load them into a
//! rollout policy, and fly evaluation episodes in a [`VecEnv`] whose scenario may differ from
//! the training one (another IRS policy or size: the state does not depend on either).

use anyhow::{Context, Result, bail};
use std::path::Path;
use uavirs_env::{EpisodeMetrics, ScenarioConfig, StepOut, VecEnv};
use uavirs_rl::api::{ActMode, Policy};
use uavirs_rl::config::RunConfig;

/// Seeds of evaluation environments are offset from training seeds so a policy is never
/// scored on the exact episodes it trained on.
pub const EVAL_SEED_OFFSET: u64 = 1_000_003;

/// The trained rollout policy of a run. A run without a checkpoint (the `random` baseline,
/// or a synthetic run) gets the untrained policy, which acts uniformly at random.
pub fn load_policy(cfg: &RunConfig, checkpoint: &Path) -> Result<Box<dyn Policy>> {
    let layout = uavirs_rl::layout_of(&cfg.scenario);
    let mut policy = uavirs_rl::make_policy(cfg, layout)?;
    if !cfg.train.algo.learns() || !checkpoint.is_dir() {
        if cfg.train.algo.learns() {
            tracing::warn!(dir = %checkpoint.display(), "no checkpoint: evaluating the untrained policy");
        }
        return Ok(policy);
    }
    let mut learner = uavirs_rl::make_learner(cfg, layout)?;
    learner
        .load(checkpoint)
        .with_context(|| format!("loading the checkpoint {}", checkpoint.display()))?;
    policy.load(&learner.export_policy()?)?;
    Ok(policy)
}

/// Per-slot positions of one evaluation episode (Fig. 9).
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// `uavs[slot][m]`.
    pub uavs: Vec<Vec<[f64; 3]>>,
    pub user: Vec<[f64; 3]>,
    /// `eavesdroppers[slot][e]`.
    pub eavesdroppers: Vec<Vec<[f64; 3]>>,
}

/// Fly `episodes` deterministic episodes (one per environment copy, stepped together) and
/// return their metrics; when `record` is set, also every copy's positions at every slot.
pub fn evaluate(
    policy: &mut dyn Policy,
    scenario: &ScenarioConfig,
    episodes: usize,
    seed: u64,
    record: bool,
) -> Result<(Vec<EpisodeMetrics>, Vec<Trajectory>)> {
    let mut env = VecEnv::new(
        scenario,
        seed.wrapping_add(EVAL_SEED_OFFSET),
        episodes.max(1),
    )?;
    env.set_threads(2);
    env.reset();
    let (k, agents, state_dim) = (env.copies(), env.agents(), env.state_dim());
    let mut obs = vec![0.0f32; k * state_dim];
    let mut actions = vec![0.0f32; k * agents * uavirs_env::ACTION_DIM];
    let mut logp = vec![0.0f32; k * agents];
    let mut out = StepOut::new(&env);
    let mut finished = Vec::with_capacity(k);
    let mut paths = vec![Trajectory::default(); if record { k } else { 0 }];
    for _ in 0..scenario.episode.slots {
        // Before the step: after the last one the copy has already been reset.
        for (copy, path) in paths.iter_mut().enumerate() {
            path.uavs.push(env.uav_positions(copy).to_vec());
            path.user.push(env.user_position(copy));
            path.eavesdroppers.push(env.eavesdropper_positions(copy));
        }
        env.observe(&mut obs);
        policy.act(&obs, k, ActMode::Deterministic, &mut actions, &mut logp)?;
        env.step(&actions, &mut out)?;
        finished.extend(out.finished.iter().flatten().copied());
    }
    if finished.len() != k {
        bail!("evaluation ended {} of {k} episodes", finished.len());
    }
    Ok((finished, paths))
}

/// Mean and population standard deviation of one episode figure over evaluation episodes.
pub fn summarise(episodes: &[EpisodeMetrics], f: fn(&EpisodeMetrics) -> f64) -> (f64, f64) {
    super::stats::mean_std(episodes.iter().map(f))
}
