//! Criterion benchmarks of the environment: steps per second for N_M ∈ {4, 8, 16} (one copy
//! and K copies), the max-SLL estimator at each budget (time; accuracy against a dense search
//! is printed first), and the closed-form radiated-power integral against quadrature.

use std::time::Instant;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group};
use rand::{Rng, SeedableRng};
use uavirs_env::config::SllBudget;
use uavirs_env::mdp::UniformActions;
use uavirs_env::vaa::{SllWorkspace, Vaa};
use uavirs_env::{ScenarioConfig, StepOut, VecEnv};

const IRS: [f64; 3] = [110.0, 50.0, 20.0];

fn wavenumber() -> f64 {
    ScenarioConfig::default().radio.wavenumber()
}

/// Random swarm of `n` UAVs uniform in a box of side `side` (altitude band scaled alike).
fn swarm(n: usize, side: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let h = if side >= 100.0 { 20.0 } else { side };
    (0..n)
        .map(|_| {
            [
                rng.random_range(0.0..side),
                rng.random_range(0.0..side),
                75.0 + rng.random_range(0.0..h),
            ]
        })
        .collect()
}

/// `n` UAVs nearly on a line along ŷ: 2 m apart with ±10 cm errors, ±7 cm lateral jitter.
/// The main lobe is long across the line and narrow along it, with near-grating lobes close
/// to u_0 (docs/model.md §2's star-shaped main lobe matters here).
fn near_line(n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            [
                50.0 + rng.random_range(-0.07..0.07),
                40.0 + 2.0 * i as f64 + rng.random_range(-0.1..0.1),
                85.0 + rng.random_range(-0.07..0.07),
            ]
        })
        .collect()
}

/// The reference: 8.4 M directions, 65 536 Newton ascents.
fn dense() -> SllBudget {
    SllBudget {
        samples: 1 << 23,
        ascents: 1 << 16,
        ascent_iterations: 20,
        cuts: 16,
        refine_iterations: 10,
    }
}

/// Mean and worst error (dB) of each budget against the dense search, and time per call.
fn accuracy_report() {
    let k = wavenumber();
    let mut ws = SllWorkspace::default();
    println!("max-SLL estimator vs dense search (10 random swarms per row)");
    println!(
        "{:<22} {:>9} {:>12} {:>12} {:>12}",
        "swarm", "budget", "mean err dB", "worst err dB", "ms per eval"
    );
    // side 0: nearly collinear swarms (`near_line`).
    for (n, side) in [(8usize, 100.0), (16, 100.0), (8, 2.0), (8, 0.0)] {
        let positions = |s| {
            if side > 0.0 {
                swarm(n, side, s)
            } else {
                near_line(n, s)
            }
        };
        let swarms: Vec<Vaa> = (0..10)
            .map(|s| Vaa::new(&positions(s), &vec![1.0; n], IRS, k).unwrap())
            .collect();
        let reference: Vec<f64> = swarms
            .iter()
            .map(|v| v.max_sll(&dense(), &mut ws).max_sll_db)
            .collect();
        let median = {
            let mut r = reference.clone();
            r.sort_by(f64::total_cmp);
            r[5]
        };
        println!(
            "{:<22} {:>9} {:>12} {:>12} {:>12}",
            if side > 0.0 {
                format!("{n} UAVs, {side} m box")
            } else {
                format!("{n} UAVs near a line")
            },
            "dense",
            format!("({median:.3})"),
            "",
            ""
        );
        for (name, budget) in [
            ("fast", SllBudget::fast()),
            ("thorough", SllBudget::thorough()),
        ] {
            let start = Instant::now();
            let errs: Vec<f64> = swarms
                .iter()
                .zip(&reference)
                .map(|(v, r)| v.max_sll(&budget, &mut ws).max_sll_db - r)
                .collect();
            let ms = start.elapsed().as_secs_f64() * 1e3 / swarms.len() as f64;
            let mean = errs.iter().sum::<f64>() / errs.len() as f64;
            let worst = errs.iter().copied().fold(0.0, f64::min);
            println!("{:<22} {name:>9} {mean:>12.3} {worst:>12.3} {ms:>12.3}", "");
        }
    }
}

fn env_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_step");
    for n in [4usize, 8, 16] {
        for copies in [1usize, 8] {
            let mut cfg = ScenarioConfig::default();
            cfg.uav.count = n;
            let mut env = VecEnv::new(&cfg, 1, copies).unwrap();
            let mut out = StepOut::new(&env);
            let mut policy = UniformActions::new(2);
            let mut actions = vec![0.0; copies * n * cfg.action_dim()];
            group.throughput(Throughput::Elements(copies as u64));
            group.bench_function(
                BenchmarkId::new(format!("uavs{n}"), format!("copies{copies}")),
                |b| {
                    b.iter(|| {
                        policy.fill(&mut actions);
                        env.step(&actions, &mut out).unwrap();
                    });
                },
            );
        }
    }
    group.finish();
}

fn sll(c: &mut Criterion) {
    let k = wavenumber();
    let mut group = c.benchmark_group("max_sll");
    group.sample_size(10);
    for n in [8usize, 16] {
        let v = Vaa::new(&swarm(n, 100.0, 99), &vec![1.0; n], IRS, k).unwrap();
        let mut ws = SllWorkspace::default();
        for (name, budget) in [
            ("fast", SllBudget::fast()),
            ("thorough", SllBudget::thorough()),
        ] {
            group.bench_function(BenchmarkId::new(name, format!("uavs{n}")), |b| {
                b.iter(|| v.max_sll(&budget, &mut ws).max_sll);
            });
        }
    }
    group.finish();
}

fn directivity(c: &mut Criterion) {
    let k = wavenumber();
    let v = Vaa::new(&swarm(8, 0.5, 5), &[1.0; 8], IRS, k).unwrap();
    let mut group = c.benchmark_group("directivity_integral");
    group.bench_function("closed_form", |b| b.iter(|| v.directivity_integral()));
    group.sample_size(10);
    group.bench_function("quadrature_96x192", |b| {
        b.iter(|| v.directivity_quadrature(96, 192));
    });
    group.finish();
}

criterion_group!(benches, env_steps, sll, directivity);

fn main() {
    // `cargo bench` passes --bench; plain test runs (`cargo test --benches`) skip the long report.
    if std::env::args().any(|a| a == "--bench") {
        accuracy_report();
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
