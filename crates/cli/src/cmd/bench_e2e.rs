//! `uavirs bench e2e`: the whole training service on loopback, env steps/s against workers.
//!
//! For each worker count N: an in-process learner (the real HMCA stack unless `--backend`)
//! and N `worker` processes on 127.0.0.1; after a warm-up (the learner ready and updating,
//! every worker connected), the learner's `/metrics` counters are read twice, `--seconds`
//! apart, and turned into rates. Progress goes to stderr, the table (or `--json`) to stdout.

use anyhow::Result;
use std::path::PathBuf;
use uavirs_lab::bench::e2e::{E2eOptions, load_config, measure_all};
use uavirs_rl::config::Algo;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Worker process counts to measure (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    workers: Vec<usize>,
    /// Environment copies per worker (K).
    #[arg(long, default_value_t = 4)]
    envs: usize,
    /// Seconds measured per worker count, after the warm-up.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Seconds to keep running after the learner is ready and every worker is connected,
    /// before measuring.
    #[arg(long, default_value_t = 2.0)]
    warmup: f64,
    /// Give up if the warm-up has not completed after this many seconds.
    #[arg(long, default_value_t = 300.0)]
    warmup_timeout: f64,
    /// Algorithm (overrides the config's).
    #[arg(long)]
    algo: Option<Algo>,
    /// Run config TOML; default: the built-in defaults (8 UAVs, hidden 256, batch 256,
    /// replay ratio 1).
    #[arg(long)]
    config: Option<PathBuf>,
    /// What trains and what is simulated (`stand-in`: no networks, protocol only).
    #[arg(long, default_value = uavirs_service::backend::DEFAULT)]
    backend: String,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<()> {
    let opts = E2eOptions {
        workers: a.workers.clone(),
        envs: a.envs,
        seconds: a.seconds,
        warmup: a.warmup,
        warmup_timeout: a.warmup_timeout,
        algo: a.algo,
        config: a.config.clone(),
        backend: a.backend.clone(),
    };
    let cfg = load_config(&opts)?;
    let points = measure_all(&opts, &cfg)?;
    let t = &cfg.train;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "e2e",
                "algo": t.algo.name(),
                "backend": a.backend,
                "uavs": cfg.scenario.uav.count,
                "hidden": t.hidden,
                "batch": t.batch,
                "replay_ratio": t.replay_ratio,
                "envs_per_worker": a.envs,
                "points": points,
            })
        );
        return Ok(());
    }
    println!(
        "{:>7} {:>6} {:>12} {:>12} {:>10} {:>9} {:>11} {:>8}",
        "workers",
        "envs",
        "env steps/s",
        "ingested/s",
        "updates/s",
        "upd/trans",
        "learner idle",
        "limit"
    );
    for p in &points {
        println!(
            "{:>7} {:>6} {:>12.0} {:>12.0} {:>10.1} {:>9.2} {:>11.0}% {:>8}",
            p.workers,
            p.workers * p.envs_per_worker,
            p.env_steps_per_s,
            p.transitions_ingested_per_s,
            p.updates_per_s,
            p.updates_per_transition,
            100.0 * p.learner_idle_fraction,
            p.limit
        );
    }
    Ok(())
}
