//! Milliseconds per full learner update of all agents (critics, actors, targets) at chosen
//! sizes, on this machine.
//!
//! `--algo mappo` measures one on-policy update instead: GAE over a rollout of `--rollout`
//! rows (default `mappo_rollout` = 2000) and `--epochs` passes of `--minibatch`-row Adam steps
//! (defaults 5 and 500, the config's), i.e. what the learner pays per `mappo_rollout` collected
//! rows; `ms_per_row` divides by the rollout.

use std::time::Instant;

use serde::Serialize;
use uavirs_rl::config::{Algo, RunConfig};

/// What to measure; `None` takes the config's (MAPPO) or the bench's default (`iters`).
#[derive(Debug, Clone)]
pub struct UpdateOptions {
    /// Algorithm name (`hmca`, `masac`, `maddpg`, `sal`, `mappo`).
    pub algo: String,
    /// Number of UAVs (agents); the state has one eavesdropper as in the default scenario.
    pub uavs: usize,
    /// Off-policy minibatch (the replay sample of one update).
    pub batch: usize,
    /// MAPPO: rows per update.
    pub rollout: Option<usize>,
    /// MAPPO: rows per Adam step.
    pub minibatch: Option<usize>,
    /// MAPPO: passes over the rollout per update.
    pub epochs: Option<usize>,
    pub hidden: usize,
    /// Threads for candle's matmuls (sets RAYON_NUM_THREADS).
    pub threads: usize,
    /// Off-policy update engine: `fused` or `candle` (the report says which one ran).
    pub engine: String,
    /// Fused engine GEMMs: `fp32`, `bf16` or `bf16-emulated`.
    pub precision: String,
    /// HMCA: attention keys and values from the embeddings instead of the actions.
    pub embeddings: bool,
    /// Timed updates, after the warm-up (default 20; MAPPO 5).
    pub iters: Option<usize>,
    /// Also time each phase of the fused update, and the sync of its flat buffers
    /// into the candle parameter sets.
    pub phases: bool,
}

/// One measurement, as `uavirs bench update --json` prints it.
#[derive(Debug, Serialize)]
pub struct UpdateReport {
    pub algo: String,
    pub engine: String,
    /// The precision asked for.
    pub precision: String,
    /// What the large GEMMs ran as: `bf16-amx`, `bf16-emulated` or `fp32`.
    pub gemm: &'static str,
    pub uavs: usize,
    pub batch: usize,
    pub hidden: usize,
    pub threads: usize,
    pub iters: usize,
    pub ms_per_update: f64,
    pub ms_min: f64,
    pub updates_per_s: f64,
    /// Multiply-adds × 2 of the matmuls of one update, counted from the layer shapes.
    pub gflop_per_update: f64,
    pub gflop_per_s: f64,
    /// MAPPO: rows consumed per update (the rollout).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rows_per_update: Option<usize>,
    /// MAPPO: `ms_per_update / rows_per_update`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ms_per_row: Option<f64>,
    /// MAPPO: rows per Adam step and passes per update.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub minibatch: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epochs: Option<usize>,
    /// `--phases`: mean milliseconds per update of each phase of the fused update.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phases_ms: Option<uavirs_rl::PhaseTimes>,
    /// `--phases`: milliseconds to copy the fused engine's flat buffers into the candle
    /// parameter sets (what a checkpoint pays first; an export copies the actors only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sync_ms: Option<f64>,
}

/// Set the matmul thread count before candle's first matmul reads it.
pub fn pin_threads(threads: usize) {
    // SAFETY: called at the start of a command, before this process starts other threads.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", threads.max(1).to_string()) };
}

/// Pin the matmul threads, tune the allocator, and time updates of `o.algo`.
pub fn measure(o: &UpdateOptions) -> anyhow::Result<UpdateReport> {
    pin_threads(o.threads);
    uavirs_rl::tune_allocator();
    let algo: Algo = o.algo.parse()?;
    check_phases(o, algo)?;
    if algo == Algo::Mappo {
        measure_mappo(o)
    } else {
        measure_off_policy(o, algo)
    }
}

/// Only the fused engine (every off-policy learner) has phases to time.
fn check_phases(o: &UpdateOptions, algo: Algo) -> anyhow::Result<()> {
    anyhow::ensure!(
        !o.phases || (algo.off_policy() && o.engine == "fused"),
        "--phases times the fused engine's phases: it needs an off-policy --algo \
         (hmca, masac, sal, maddpg) and --engine fused"
    );
    Ok(())
}

/// Median and minimum of `times` (ms).
fn median_min(mut times: Vec<f64>) -> (f64, f64) {
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[0])
}

fn measure_off_policy(args: &UpdateOptions, algo: Algo) -> anyhow::Result<UpdateReport> {
    anyhow::ensure!(
        algo.learns(),
        "bench update measures the learners (hmca, masac, maddpg, sal, mappo)"
    );
    let mut cfg = RunConfig::default();
    cfg.scenario.uav.count = args.uavs;
    cfg.train.algo = algo;
    cfg.train.batch = args.batch;
    cfg.train.hidden = args.hidden;
    cfg.train.learning_starts = args.batch;
    cfg.train.replay_capacity = 4 * args.batch;
    cfg.train.fused_update = args.engine == "fused";
    cfg.train.precision = args.precision.parse()?;
    if args.embeddings {
        cfg.train.attention_input = uavirs_rl::config::AttentionInput::Embeddings;
    }
    cfg.validate()?;
    let layout = uavirs_rl::layout_of(&cfg.scenario);
    let engine = uavirs_rl::bench::engine_name(&cfg, layout)?;
    let mut learner = uavirs_rl::make_learner(&cfg, layout)?;
    let rows = uavirs_rl::bench::random_rows(layout, 4 * args.batch, 1);
    learner.insert(&rows, 0)?;
    for _ in 0..3 {
        learner.update()?;
    }
    let iters = args.iters.unwrap_or(20).max(1);
    let mut times = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = Instant::now();
        learner.update()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let (median, min) = median_min(times);
    let gflop = uavirs_rl::bench::update_flops(&cfg, layout) / 1e9;
    let (phases_ms, sync_ms) = if args.phases {
        (
            Some(uavirs_rl::bench::fused_phase_times(&cfg, layout, iters)?),
            Some(uavirs_rl::bench::sync_ms(&cfg, layout)?),
        )
    } else {
        (None, None)
    };
    Ok(UpdateReport {
        algo: algo.name().into(),
        engine: engine.into(),
        precision: args.precision.clone(),
        gemm: gemm_name(engine, cfg.train.precision),
        uavs: args.uavs,
        batch: args.batch,
        hidden: args.hidden,
        threads: args.threads,
        iters,
        ms_per_update: median,
        ms_min: min,
        updates_per_s: 1e3 / median,
        gflop_per_update: gflop,
        gflop_per_s: gflop / (median / 1e3),
        rows_per_update: None,
        ms_per_row: None,
        minibatch: None,
        epochs: None,
        phases_ms,
        sync_ms,
    })
}

/// One MAPPO update per iteration on a fresh rollout of random rows (inserting is not timed).
fn measure_mappo(args: &UpdateOptions) -> anyhow::Result<UpdateReport> {
    let mut cfg = RunConfig::default();
    cfg.scenario.uav.count = args.uavs;
    cfg.train.algo = Algo::Mappo;
    cfg.train.hidden = args.hidden;
    if let Some(r) = args.rollout {
        cfg.train.mappo_rollout = r;
    }
    if let Some(m) = args.minibatch {
        cfg.train.mappo_minibatch = m;
    }
    if let Some(e) = args.epochs {
        cfg.train.mappo_epochs = e;
    }
    cfg.validate()?;
    let t = &cfg.train;
    let (rollout, minibatch, epochs) = (t.mappo_rollout, t.mappo_minibatch, t.mappo_epochs);
    let layout = uavirs_rl::layout_of(&cfg.scenario);
    let mut learner = uavirs_rl::make_learner(&cfg, layout)?;
    let rows = uavirs_rl::bench::random_rows(layout, rollout, 1);
    let update = |learner: &mut Box<dyn uavirs_rl::api::Learner>| -> anyhow::Result<f64> {
        let kept = learner.insert(&rows, learner.updates())?;
        anyhow::ensure!(
            kept == rollout,
            "mappo refused {} bench rows",
            rollout - kept
        );
        let start = Instant::now();
        anyhow::ensure!(learner.update()?.is_some(), "mappo was not ready");
        Ok(start.elapsed().as_secs_f64() * 1e3)
    };
    update(&mut learner)?; // warm-up
    let iters = args.iters.unwrap_or(5).max(1);
    let mut times = Vec::with_capacity(iters);
    for _ in 0..iters {
        times.push(update(&mut learner)?);
    }
    let (median, min) = median_min(times);
    let gflop = mappo_update_flops(&cfg, layout) / 1e9;
    Ok(UpdateReport {
        algo: Algo::Mappo.name().into(),
        engine: "candle".into(),
        precision: "fp32".into(),
        gemm: "fp32",
        uavs: args.uavs,
        batch: minibatch,
        hidden: args.hidden,
        threads: args.threads,
        iters,
        ms_per_update: median,
        ms_min: min,
        updates_per_s: 1e3 / median,
        gflop_per_update: gflop,
        gflop_per_s: gflop / (median / 1e3),
        rows_per_update: Some(rollout),
        ms_per_row: Some(median / rollout as f64),
        minibatch: Some(minibatch),
        epochs: Some(epochs),
        phases_ms: None,
        sync_ms: None,
    })
}

/// Matmul FLOPs of one MAPPO update counted from the layer shapes: the value forward over
/// states and next states for GAE, then per minibatch the actor and value forward and
/// backward (≈ 3 forwards each), summed over `epochs` passes of the rollout.
fn mappo_update_flops(cfg: &RunConfig, layout: uavirs_rl::api::TransitionLayout) -> f64 {
    let t = &cfg.train;
    let (s, h, m) = (layout.state_dim, t.hidden, layout.agents);
    let actor = uavirs_rl::policy::mappo_actor_arch(cfg, layout);
    let actor_per_row: f64 = actor
        .shapes()
        .iter()
        .filter(|(n, sh)| n.ends_with(".w") && sh.len() == 3)
        .map(|(_, sh)| 2.0 * (sh[0] * sh[1] * sh[2]) as f64)
        .sum();
    let value_per_row = 2.0 * (s * h + h * h + h * m) as f64;
    let n = t.mappo_rollout as f64;
    let gae = 2.0 * n * value_per_row;
    gae + t.mappo_epochs as f64 * n * 3.0 * (actor_per_row + value_per_row)
}

/// What ran the large GEMMs: `bf16-amx`, `bf16-avx512`, `bf16-emulated` or `fp32`.
fn gemm_name(engine: &str, precision: uavirs_rl::config::Precision) -> &'static str {
    use uavirs_rl::Bf16Backend;
    use uavirs_rl::config::Precision;
    match (precision, uavirs_rl::bf16_backend()) {
        _ if engine != "fused" => "fp32",
        (Precision::Bf16, Bf16Backend::Amx) => "bf16-amx",
        (Precision::Bf16, Bf16Backend::Avx512Bf16) => "bf16-avx512",
        (Precision::Bf16Emulated, _) => "bf16-emulated",
        _ => "fp32",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(algo: &str) -> UpdateOptions {
        UpdateOptions {
            algo: algo.into(),
            uavs: 2,
            batch: 8,
            rollout: Some(40),
            minibatch: Some(16),
            epochs: Some(2),
            hidden: 8,
            threads: 1,
            engine: "fused".into(),
            precision: "fp32".into(),
            embeddings: false,
            iters: Some(2),
            phases: false,
        }
    }

    #[test]
    fn phases_are_timed_for_the_fused_engine_only() {
        // Not `measure`: it sets an environment variable, which tests on other threads read.
        let with_phases = UpdateOptions {
            phases: true,
            ..args("hmca")
        };
        let out = measure_off_policy(&with_phases, Algo::Hmca).unwrap();
        let p = out.phases_ms.expect("phases asked for");
        assert!(p.updates > 0 && p.critic_bwd > 0.0 && p.actor_adam > 0.0);
        assert!(out.sync_ms.unwrap() > 0.0);
        let masac = UpdateOptions {
            phases: true,
            ..args("masac")
        };
        let out = measure_off_policy(&masac, Algo::Masac).unwrap();
        assert_eq!(out.engine, "fused");
        assert!(out.phases_ms.expect("phases asked for").critic_bwd > 0.0);
        for (algo, engine) in [("masac", "candle"), ("hmca", "candle"), ("mappo", "fused")] {
            let asked = UpdateOptions {
                phases: true,
                engine: engine.into(),
                ..args(algo)
            };
            let algo: Algo = algo.parse().unwrap();
            assert!(check_phases(&asked, algo).is_err(), "{algo} on {engine}");
        }
        let plain = measure_off_policy(&args("hmca"), Algo::Hmca).unwrap();
        let plain = serde_json::to_value(plain).unwrap();
        assert!(plain.get("phases_ms").is_none() && plain.get("sync_ms").is_none());
    }

    #[test]
    fn the_embeddings_critic_is_benched_on_the_fused_engine_with_its_extra_pass() {
        let plain = measure_off_policy(&args("hmca"), Algo::Hmca).unwrap();
        let emb = UpdateOptions {
            embeddings: true,
            ..args("hmca")
        };
        let emb = measure_off_policy(&emb, Algo::Hmca).unwrap();
        assert_eq!(emb.engine, "fused");
        assert!(emb.gflop_per_update > plain.gflop_per_update);
    }

    #[test]
    fn mappo_bench_reports_ms_per_update_and_per_row() {
        let out = measure_mappo(&args("mappo")).unwrap();
        let v = serde_json::to_value(&out).unwrap();
        assert_eq!(
            (v["algo"].as_str(), v["threads"].as_u64()),
            (Some("mappo"), Some(1))
        );
        let ms = v["ms_per_update"].as_f64().unwrap();
        assert!(ms > 0.0);
        assert_eq!(v["rows_per_update"], 40);
        assert!((v["ms_per_row"].as_f64().unwrap() - ms / 40.0).abs() < 1e-12);
        assert_eq!(
            (v["minibatch"].as_u64(), v["epochs"].as_u64()),
            (Some(16), Some(2))
        );
        assert!(v["gflop_per_update"].as_f64().unwrap() > 0.0);
    }

    #[test]
    fn off_policy_bench_has_no_mappo_fields_and_random_is_refused() {
        let out = measure_off_policy(&args("masac"), Algo::Masac).unwrap();
        let v = serde_json::to_value(&out).unwrap();
        assert!(v.get("ms_per_row").is_none() && v["ms_per_update"].as_f64().unwrap() > 0.0);
        assert!(measure_off_policy(&args("random"), Algo::Random).is_err());
    }
}
