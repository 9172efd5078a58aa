//! Deterministic evaluation of a trained policy, in-process through the rl crate's API:
//! restore the learner from the run's checkpoint, export its actor weights, load them into a
//! rollout policy, and fly evaluation episodes in a [`VecEnv`] whose scenario may differ from
//! the training one (another IRS policy or size: the state does not depend on either).

use anyhow::{Context, Result, bail};
use std::path::Path;
use uavirs_env::{EpisodeMetrics, ScenarioConfig};
use uavirs_rl::api::{ActMode, Policy};
use uavirs_rl::config::RunConfig;
use uavirs_rl::evaluation::{EvalPlan, eval_seed, fly, trained_policy};

/// The trained rollout policy of a run. A run without a checkpoint (the `random` baseline,
/// or a synthetic run) gets the untrained policy, which acts uniformly at random.
pub fn load_policy(cfg: &RunConfig, checkpoint: &Path) -> Result<Box<dyn Policy>> {
    if !cfg.train.algo.learns() || !checkpoint.is_dir() {
        if cfg.train.algo.learns() {
            tracing::warn!(dir = %checkpoint.display(), "no checkpoint: evaluating the untrained policy");
        }
        let layout = uavirs_rl::layout_of(&cfg.scenario);
        return Ok(uavirs_rl::make_policy(cfg, layout)?);
    }
    trained_policy(cfg, checkpoint)
        .with_context(|| format!("loading the checkpoint {}", checkpoint.display()))
}

/// Per-slot positions of one evaluation episode (Fig. 9).
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// `uavs[slot][m]`.
    pub uavs: Vec<Vec<[f64; 3]>>,
    pub user: Vec<[f64; 3]>,
    /// `eavesdroppers[slot][e]`.
    pub eavesdroppers: Vec<Vec<[f64; 3]>>,
    /// `weights[slot][m]`: the transmit weights I_m the UAVs last flew with.
    pub weights: Vec<Vec<f64>>,
}

/// Fly `episodes` deterministic episodes (one per environment copy, stepped together, on the
/// evaluation seed of training seed `seed`) and return their metrics; when `record` is set,
/// also every copy's positions at every slot.
pub fn evaluate(
    policy: &mut dyn Policy,
    scenario: &ScenarioConfig,
    episodes: usize,
    seed: u64,
    record: bool,
) -> Result<(Vec<EpisodeMetrics>, Vec<Trajectory>)> {
    let k = episodes.max(1);
    let plan = EvalPlan {
        episodes: k as u64,
        seed: eval_seed(seed),
        copies: k,
        mode: ActMode::Deterministic,
        threads: 2,
    };
    let mut paths = vec![Trajectory::default(); if record { k } else { 0 }];
    let finished = fly(scenario, policy, &plan, &mut |env| {
        // Before the step: after the last one the copy has already been reset.
        for (copy, path) in paths.iter_mut().enumerate() {
            path.uavs.push(env.uav_positions(copy).to_vec());
            path.user.push(env.user_position(copy));
            path.eavesdroppers.push(env.eavesdropper_positions(copy));
            path.weights.push(env.uav_weights(copy).to_vec());
        }
    })?;
    if finished.len() != k {
        bail!("evaluation ended {} of {k} episodes", finished.len());
    }
    Ok((finished, paths))
}

/// Mean and population standard deviation of one episode figure over evaluation episodes.
pub fn summarise(episodes: &[EpisodeMetrics], f: fn(&EpisodeMetrics) -> f64) -> (f64, f64) {
    super::stats::mean_std(episodes.iter().map(f))
}
