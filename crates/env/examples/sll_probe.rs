//! Developer probe: time the pieces of one step's side-lobe estimate on random swarms.
use std::time::Instant;

use rand::{Rng, SeedableRng};
use uavirs_env::config::SllBudget;
use uavirs_env::vaa::{SllWorkspace, Vaa};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(8);
    let k = 2.0 * std::f64::consts::PI * 2.4e9 / 299_792_458.0;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let swarms: Vec<Vec<[f64; 3]>> = (0..200)
        .map(|_| {
            (0..n)
                .map(|_| {
                    [
                        rng.random_range(0.0..100.0),
                        rng.random_range(0.0..100.0),
                        rng.random_range(75.0..95.0),
                    ]
                })
                .collect()
        })
        .collect();
    let w = vec![1.0; n];
    let fast = SllBudget::fast();
    let mut ws = SllWorkspace::default();
    let vaas: Vec<Vaa> = swarms
        .iter()
        .map(|p| Vaa::new(p, &w, [110.0, 50.0, 20.0], k).unwrap())
        .collect();
    for _ in 0..3 {
        let t = Instant::now();
        let mut hw = 0.0;
        for v in &vaas {
            hw += v.mainlobe_halfwidth(fast.cuts, fast.refine_iterations);
        }
        println!(
            "halfwidth: {:.1} us/eval (mean {:.2e})",
            t.elapsed().as_secs_f64() / 200.0 * 1e6,
            hw / 200.0
        );
        let t = Instant::now();
        let mut s = 0.0;
        for v in &vaas {
            s += v.max_sll(&fast, &mut ws).max_sll_db;
        }
        println!(
            "fast max_sll: {:.1} us/eval (mean {:.3} dB)",
            t.elapsed().as_secs_f64() / 200.0 * 1e6,
            s / 200.0
        );
        let t = Instant::now();
        let mut s = 0.0;
        for v in &vaas {
            for i in 0..1000 {
                s += v.af_abs2(uavirs_env::vaa::fibonacci_point(i, 1000));
            }
        }
        println!(
            "af_abs2: {:.1} ns/eval ({s:.1})",
            t.elapsed().as_secs_f64() / 200.0 / 1000.0 * 1e9
        );
    }
    let th = SllBudget::thorough();
    let t = Instant::now();
    let mut s = 0.0;
    for v in vaas.iter().take(5) {
        s += v.max_sll(&th, &mut ws).max_sll_db;
    }
    println!(
        "thorough max_sll: {:.1} ms/eval (mean {:.3} dB)",
        t.elapsed().as_secs_f64() / 5.0 * 1e3,
        s / 5.0
    );
}
