//! Developer probe: error (dB) and time of a candidate SLL budget against a dense search on
//! random 100 m swarms. Usage: sll_probe UAVS SAMPLES ASCENTS ITERATIONS
use std::time::Instant;

use rand::{Rng, SeedableRng};
use uavirs_env::config::SllBudget;
use uavirs_env::vaa::{SllWorkspace, Vaa};

fn main() {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let (n, samples, ascents, iters) = (a[0], a[1], a[2], a[3]);
    let k = 2.0 * std::f64::consts::PI * 2.4e9 / 299_792_458.0;
    let budget = SllBudget {
        samples,
        ascents,
        ascent_iterations: iters,
        cuts: 16,
        refine_iterations: 8,
    };
    let dense = SllBudget {
        samples: 1 << 23,
        ascents: 1 << 16,
        ascent_iterations: 20,
        cuts: 16,
        refine_iterations: 10,
    };
    let mut ws = SllWorkspace::default();
    let (mut worst, mut sum, mut time) = (0.0f64, 0.0, 0.0);
    for seed in 0..10 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let p: Vec<[f64; 3]> = (0..n)
            .map(|_| {
                [
                    rng.random_range(0.0..100.0),
                    rng.random_range(0.0..100.0),
                    75.0 + rng.random_range(0.0..20.0),
                ]
            })
            .collect();
        let v = Vaa::new(&p, &vec![1.0; n], [110.0, 50.0, 20.0], k).unwrap();
        let r = v.max_sll(&dense, &mut ws).max_sll_db;
        let t = Instant::now();
        let e = v.max_sll(&budget, &mut ws).max_sll_db - r;
        time += t.elapsed().as_secs_f64();
        worst = worst.min(e);
        sum += e;
    }
    println!(
        "{n} UAVs {samples} samples {ascents}x{iters}: mean {:.3} dB worst {worst:.3} dB, {:.1} ms",
        sum / 10.0,
        time * 100.0
    );
}
