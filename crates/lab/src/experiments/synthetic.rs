//! Synthetic run directories for testing the experiment plumbing without training: the
//! run-directory contract filled with smooth, seed-dependent curves. Used by the hidden
//! `--synthetic` flag and the tests; never by a user-facing result.

use super::records::EpisodeRecord;
use anyhow::Result;
use std::path::Path;
use uavirs_rl::config::RunConfig;
use uavirs_rl::run_dir;

/// Write `config.toml`, `metrics.jsonl` and `summary.json` (no checkpoint), through the
/// run directory's own writers.
pub fn write_run(dir: &Path, cfg: &RunConfig) -> Result<()> {
    run_dir::create(dir, cfg)?;
    // A fresh log: a synthetic run replaces whatever was there.
    let mut log = run_dir::EpisodeLog::open(dir, 0)?;
    let mut all = Vec::new();
    for episode in 0..cfg.train.episodes {
        let r = fake_episode(cfg, episode);
        log.append(&r)?;
        all.push(r.metrics);
    }
    let totals = run_dir::RunTotals {
        episodes: cfg.train.episodes,
        ..run_dir::RunTotals::default()
    };
    run_dir::write_summary(
        dir,
        &run_dir::Summary::of(cfg.train.algo.name(), totals, &all),
    )?;
    Ok(())
}

fn fake_episode(cfg: &RunConfig, episode: u64) -> EpisodeRecord {
    let x = episode as f64 / cfg.train.episodes.max(1) as f64;
    let noise = ((episode as f64 + 1.0) * 12.9898 + cfg.train.seed as f64 * 78.233)
        .sin()
        .fract()
        * 0.1;
    let n = cfg.scenario.uav.count as f64;
    let learned = 1.0 - (-4.0 * x).exp();
    EpisodeRecord {
        metrics: uavirs_env::EpisodeMetrics {
            episode,
            slots: cfg.scenario.episode.slots as u32,
            mean_reward: learned + noise,
            total_reward: (learned + noise) * cfg.scenario.episode.slots as f64,
            secrecy_rate: 1e6 * (1.0 + learned + noise),
            max_sll: 0.99,
            max_sll_db: -0.05 - noise.abs(),
            energy_j: 150.0 * n * cfg.scenario.episode.slots as f64 * (1.0 - 0.1 * learned),
            violations: 0,
        },
        algo: cfg.train.algo.name().into(),
        updates: episode * 10,
        wall_s: episode as f64,
        policy_lag: 0,
    }
}
