//! Criterion benchmarks at the paper's sizes (8 agents, hidden 256, batch 256): one full update
//! of all agents (critics, actors, targets) for `hmca` and `masac` (and `hmca_bf16`, bf16
//! GEMMs on AMX tiles or AVX-512-BF16, where the CPU has either), and batch-1 actor
//! inference (what a rollout worker pays per step), for the tanh-Gaussian actor (HMCA; MASAC
//! and SAL are the same network) and MAPPO's Gaussian actor. Run single-threaded:
//! `RAYON_NUM_THREADS=1 cargo bench -p uavirs-rl --bench update`, or only the inference part:
//! `RAYON_NUM_THREADS=1 cargo bench -p uavirs-rl --bench update -- actor_batch1`.
//! Short measurement windows (a few seconds per benchmark) keep a full run to minutes.

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use uavirs_rl::api::ActMode;
use uavirs_rl::config::{Algo, RunConfig};

fn paper_cfg(algo: Algo) -> RunConfig {
    let mut cfg = RunConfig::default();
    cfg.train.algo = algo;
    cfg.train.learning_starts = cfg.train.batch;
    cfg.train.replay_capacity = 4 * cfg.train.batch;
    cfg
}

fn update(c: &mut Criterion) {
    let mut group = c.benchmark_group("update");
    group.sample_size(10);
    for algo in [Algo::Hmca, Algo::Masac] {
        let cfg = paper_cfg(algo);
        let layout = uavirs_rl::layout_of(&cfg.scenario);
        let mut learner = uavirs_rl::make_learner(&cfg, layout).unwrap();
        let rows = uavirs_rl::bench::random_rows(layout, 4 * cfg.train.batch, 1);
        learner.insert(&rows, 0).unwrap();
        group.bench_function(algo.name(), |b| {
            b.iter(|| learner.update().unwrap().unwrap());
        });
    }
    // The fused HMCA update with bf16 GEMMs, only where a bf16 kernel (AMX or AVX-512-BF16)
    // runs (elsewhere it would measure the fp32 fallback again).
    if uavirs_rl::bf16_backend() != uavirs_rl::Bf16Backend::None {
        let mut cfg = paper_cfg(Algo::Hmca);
        cfg.train.precision = uavirs_rl::config::Precision::Bf16;
        let layout = uavirs_rl::layout_of(&cfg.scenario);
        let mut learner = uavirs_rl::make_learner(&cfg, layout).unwrap();
        let rows = uavirs_rl::bench::random_rows(layout, 4 * cfg.train.batch, 1);
        learner.insert(&rows, 0).unwrap();
        group.bench_function("hmca_bf16", |b| {
            b.iter(|| learner.update().unwrap().unwrap());
        });
    } else {
        eprintln!(
            "update/hmca_bf16 skipped: bf16 backend {}",
            uavirs_rl::bf16_backend().name()
        );
    }
    group.finish();
}

fn inference(c: &mut Criterion) {
    for (algo, suffix) in [(Algo::Hmca, ""), (Algo::Mappo, "_mappo")] {
        let cfg = paper_cfg(algo);
        let layout = uavirs_rl::layout_of(&cfg.scenario);
        let learner = uavirs_rl::make_learner(&cfg, layout).unwrap();
        let mut policy = uavirs_rl::make_policy(&cfg, layout).unwrap();
        let mut w = learner.export_policy().unwrap();
        w.version = 1; // trained: sample from the actor, not the uniform warm-up
        policy.load(&w).unwrap();
        let obs = vec![0.1f32; layout.state_dim];
        let mut act = vec![0.0; layout.agents * layout.action_dim];
        let mut logp = vec![0.0; layout.agents];
        c.bench_function(&format!("actor_batch1_explore{suffix}"), |b| {
            b.iter(|| {
                policy
                    .act(
                        &obs,
                        1,
                        ActMode::Explore { progress: 0.5 },
                        &mut act,
                        &mut logp,
                    )
                    .unwrap();
            });
        });
        c.bench_function(&format!("actor_batch1_deterministic{suffix}"), |b| {
            b.iter(|| {
                policy
                    .act(&obs, 1, ActMode::Deterministic, &mut act, &mut logp)
                    .unwrap();
            });
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .sample_size(30);
    targets = update, inference
}
criterion_main!(benches);
