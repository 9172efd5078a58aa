//! What an experiment will train, and how long that takes: the run configs of each
//! experiment (deduplicated, since runs are shared through the cache) and a wall-time
//! estimate from a learner update timed on this machine.

use super::context::Context;
use super::{ablation, hyper, irs};
use anyhow::Result;
use std::collections::BTreeMap;
use std::time::Instant;
use uavirs_rl::config::{Algo, RunConfig};

/// The experiments, named as on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Experiment {
    Convergence,
    Scaling,
    Irs,
    Trajectory,
    Hyper,
    /// Does the reward rank scripted policies as the objectives do? (No training.)
    Reward,
    /// Every switch against the default, and a learning-rate sweep of every learner.
    Ablation,
    /// All five, sharing their runs.
    All,
}

impl Experiment {
    /// In the order `all` runs them: the ones that reuse the default runs first, the
    /// `scaling` sweep (most new runs) last.
    pub const FIVE: [Experiment; 5] = [
        Experiment::Convergence,
        Experiment::Trajectory,
        Experiment::Irs,
        Experiment::Hyper,
        Experiment::Scaling,
    ];
}

/// Every run config `experiment` trains, one per seed (before deduplication).
pub fn runs(ctx: &Context, experiment: Experiment) -> Vec<RunConfig> {
    let seeds_up_to = |n: u64, cfg: RunConfig| -> Vec<RunConfig> {
        (0..n)
            .map(|s| {
                let mut c = cfg.clone();
                c.train.seed = s;
                c
            })
            .collect()
    };
    let seeds = |cfg: RunConfig| seeds_up_to(ctx.seeds, cfg);
    let scaling_seeds = ctx.seeds.min(ctx.preset.scaling_seeds);
    match experiment {
        Experiment::Convergence => Algo::ALL
            .iter()
            .flat_map(|&a| seeds(ctx.config(a, 0)))
            .collect(),
        Experiment::Scaling => ctx
            .preset
            .scaling_uavs
            .iter()
            .flat_map(|&n| {
                Algo::ALL.iter().flat_map(move |&a| {
                    let mut c = ctx.config(a, 0);
                    c.scenario.uav.count = n;
                    seeds_up_to(scaling_seeds, c)
                })
            })
            .collect(),
        Experiment::Irs => irs::ALGOS
            .iter()
            .flat_map(|&a| {
                irs::SIZES.iter().flat_map(move |&(_, rows, cols)| {
                    let mut c = ctx.config(a, 0);
                    if ctx.preset.irs_train_per_size {
                        c.scenario.irs.rows = rows;
                        c.scenario.irs.cols = cols;
                    }
                    seeds(c)
                })
            })
            .collect(),
        Experiment::Trajectory => vec![ctx.config(Algo::Hmca, 0), ctx.config(Algo::Random, 0)],
        Experiment::Hyper => {
            let base = ctx.config(Algo::Hmca, 0);
            let lrs = hyper::LEARNING_RATES.iter().map(|&lr| {
                let mut c = base.clone();
                c.train.lr = Some(lr);
                c
            });
            let gammas = hyper::GAMMAS.iter().map(|&g| {
                let mut c = base.clone();
                c.train.gamma = g;
                c
            });
            lrs.chain(gammas).flat_map(seeds).collect()
        }
        Experiment::Reward => Vec::new(),
        // `check_variants` has refused names that spell no run.
        Experiment::Ablation => ablation::configs(ctx)
            .unwrap_or_default()
            .into_iter()
            .flat_map(|(_, c)| seeds(c))
            .collect(),
        Experiment::All => Experiment::FIVE
            .iter()
            .flat_map(|&e| runs(ctx, e))
            .collect(),
    }
}

/// Distinct configs (by hash), in first-seen order.
pub fn distinct(configs: Vec<RunConfig>) -> Vec<RunConfig> {
    let mut seen = BTreeMap::new();
    configs
        .into_iter()
        .filter(|c| seen.insert(c.hash(), ()).is_none())
        .collect()
}

/// Seconds per learner update of `cfg` on this machine: fill the replay past its start with
/// random transitions, run three updates to warm up, then time `timed` more (median).
pub fn measure_update_seconds(cfg: &RunConfig, timed: usize) -> Result<f64> {
    let layout = uavirs_rl::layout_of(&cfg.scenario);
    let mut learner = uavirs_rl::make_learner(cfg, layout)?;
    let rows = cfg
        .train
        .learning_starts
        .max(cfg.train.batch)
        .max(cfg.train.mappo_rollout)
        + 1;
    let width = layout.width();
    let mut data = vec![0.0f32; rows * width];
    // A deterministic pseudo-random fill in [-1, 1]: values only need to be finite and varied.
    let mut x: u32 = 0x9e37_79b9;
    for v in data.iter_mut() {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        *v = (x as f32 / u32::MAX as f32) * 2.0 - 1.0;
    }
    for r in 0..rows {
        data[r * width + layout.episode_end()] = if (r + 1) % cfg.scenario.episode.slots == 0 {
            1.0
        } else {
            0.0
        };
        data[r * width + layout.progress()] = 0.5;
    }
    learner.insert(&data, 0)?;
    // Warm-up: the first updates grow the workspaces and touch their pages.
    for _ in 0..3 {
        learner.update()?;
    }
    // The median: a shared machine's stalls would drag a mean.
    let mut times = Vec::with_capacity(timed);
    for _ in 0..timed {
        if learner.ready() {
            let start = Instant::now();
            learner.update()?;
            times.push(start.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    Ok(times.get(times.len() / 2).copied().unwrap_or(0.0))
}

/// Expected training wall time of `configs` in hours, from updates per run × measured update
/// time (scaled linearly with the number of agents from the N_M = 8 measurement; `random`
/// makes no update). Environment stepping runs beside the learner on the other core and is
/// not counted.
pub fn estimate_hours(ctx: &Context, configs: &[RunConfig], seconds_per_update_n8: f64) -> f64 {
    let updates = ctx.preset.updates_per_run();
    configs
        .iter()
        .filter(|c| c.train.algo.learns())
        .map(|c| updates * seconds_per_update_n8 * c.scenario.uav.count as f64 / 8.0)
        // A fold from +0, not `sum` (which starts at −0 and prints "-0.0 h" for no runs).
        .fold(0.0, |total, h| total + h)
        / 3600.0
}
