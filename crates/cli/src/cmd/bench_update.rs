//! `uavirs bench update`: milliseconds per full learner update of all agents (critics, actors,
//! targets) at chosen sizes, on this machine. `--json` prints one object.

use std::time::Instant;

use serde::Serialize;
use uavirs_rl::config::{Algo, RunConfig};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[arg(long, default_value = "hmca")]
    pub algo: String,
    /// Number of UAVs (agents); the state has one eavesdropper as in the default scenario.
    #[arg(long, default_value_t = 8)]
    pub uavs: usize,
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    #[arg(long, default_value_t = 256)]
    pub hidden: usize,
    /// Threads for candle's matmuls (sets RAYON_NUM_THREADS; default 1, the fastest here).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// HMCA update engine: `fused` (hand-written forward/backward over flat buffers) or
    /// `candle` (autograd; the reference implementation).
    #[arg(long, default_value = "fused", value_parser = ["fused", "candle"])]
    pub engine: String,
    /// Timed updates (after 3 warm-up updates).
    #[arg(long, default_value_t = 20)]
    pub iters: usize,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct BenchOut {
    algo: String,
    engine: String,
    uavs: usize,
    batch: usize,
    hidden: usize,
    threads: usize,
    iters: usize,
    ms_per_update: f64,
    ms_min: f64,
    updates_per_s: f64,
    /// Multiply-adds × 2 of the matmuls of one update, counted from the layer shapes.
    gflop_per_update: f64,
    gflop_per_s: f64,
}

/// Set the matmul thread count before candle's first matmul reads it.
pub fn pin_threads(threads: usize) {
    // SAFETY: called at the start of a command, before this process starts other threads.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", threads.max(1).to_string()) };
}

pub fn run(args: Args) -> anyhow::Result<()> {
    pin_threads(args.threads);
    uavirs_rl::tune_allocator();
    let algo: Algo = args.algo.parse()?;
    anyhow::ensure!(
        !matches!(algo, Algo::Random | Algo::Mappo),
        "bench update measures the off-policy learners (hmca, masac, maddpg, sal)"
    );
    let mut cfg = RunConfig::default();
    cfg.scenario.uav.count = args.uavs;
    cfg.train.algo = algo;
    cfg.train.batch = args.batch;
    cfg.train.hidden = args.hidden;
    cfg.train.learning_starts = args.batch;
    cfg.train.replay_capacity = 4 * args.batch;
    cfg.train.fused_update = args.engine == "fused";
    cfg.validate()?;
    let layout = uavirs_rl::layout_of(&cfg.scenario);
    let mut learner = uavirs_rl::make_learner(&cfg, layout)?;
    let rows = uavirs_rl::bench::random_rows(layout, 4 * args.batch, 1);
    learner.insert(&rows, 0)?;
    for _ in 0..3 {
        learner.update()?;
    }
    let mut times = Vec::with_capacity(args.iters);
    for _ in 0..args.iters.max(1) {
        let t = Instant::now();
        learner.update()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let gflop = uavirs_rl::bench::update_flops(&cfg, layout) / 1e9;
    let out = BenchOut {
        algo: algo.name().into(),
        engine: args.engine.clone(),
        uavs: args.uavs,
        batch: args.batch,
        hidden: args.hidden,
        threads: args.threads,
        iters: times.len(),
        ms_per_update: median,
        ms_min: times[0],
        updates_per_s: 1e3 / median,
        gflop_per_update: gflop,
        gflop_per_s: gflop / (median / 1e3),
    };
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "{} update, {} agents, batch {}, hidden {}, {} thread(s): {:.1} ms median ({:.1} min) = {:.1} updates/s; {:.2} GFLOP/update, {:.1} GFLOP/s",
            out.algo,
            out.uavs,
            out.batch,
            out.hidden,
            out.threads,
            out.ms_per_update,
            out.ms_min,
            out.updates_per_s,
            out.gflop_per_update,
            out.gflop_per_s
        );
    }
    Ok(())
}
