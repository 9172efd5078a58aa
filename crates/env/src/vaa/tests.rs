use super::sll::{LobeRule, MainLobe};
use super::*;
use crate::config::SllBudget;
use crate::math::angle_between;
use crate::math::cross;
use rand::{Rng, SeedableRng};

const LAMBDA: f64 = 299_792_458.0 / 2.4e9;

fn k() -> f64 {
    2.0 * std::f64::consts::PI / LAMBDA
}

fn ula(n: usize, spacing: f64) -> Vec<V3> {
    (0..n).map(|i| [i as f64 * spacing, 0.0, 0.0]).collect()
}

#[test]
fn af_peak_is_sum_of_weights() {
    let p = vec![[0.0, 0.0, 80.0], [3.0, 1.0, 85.0], [7.0, 2.0, 90.0]];
    let w = vec![1.0, 0.5, 0.25];
    let v = Vaa::new(&p, &w, [110.0, 50.0, 20.0], k()).unwrap();
    assert!((v.af(v.steering()).norm() - 1.75).abs() < 1e-12);
    assert_eq!(v.peak(), 1.75);
}

#[test]
fn half_wavelength_ula_directivity_is_n() {
    for n in [2usize, 8, 16] {
        let p = ula(n, LAMBDA / 2.0);
        let v = Vaa::new(&p, &vec![1.0; n], [0.0, 0.0, 1e3], k()).unwrap();
        let d = 4.0 * std::f64::consts::PI * v.peak().powi(2) / v.directivity_integral();
        assert!((d - n as f64).abs() < 1e-9, "N = {n}: directivity {d}");
    }
}

#[test]
fn closed_form_matches_quadrature() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let p: Vec<V3> = (0..5)
        .map(|_| {
            [
                rng.random_range(0.0..0.4),
                rng.random_range(0.0..0.4),
                rng.random_range(0.0..0.3),
            ]
        })
        .collect();
    let w: Vec<f64> = (0..5).map(|_| rng.random_range(0.2..1.0)).collect();
    let v = Vaa::new(&p, &w, [5.0, 3.0, -2.0], k()).unwrap();
    let closed = v.directivity_integral();
    let quad = v.directivity_quadrature(96, 192);
    assert!(
        (closed - quad).abs() < 1e-8 * closed,
        "closed {closed} vs quadrature {quad}"
    );
}

#[test]
fn ula_first_sidelobe_along_axis() {
    for (n, expected) in [(8usize, -12.80), (16, -13.15)] {
        let p = ula(n, LAMBDA / 2.0);
        let mut v = Vaa::default();
        v.update_with_direction(&p, &vec![1.0; n], [0.0, 0.0, 1.0], k())
            .unwrap();
        let (_, level) = v.cut_first_sidelobe([1.0, 0.0, 0.0], 20).unwrap();
        let db = amplitude_db(level);
        assert!((db - expected).abs() < 0.005, "N = {n}: {db} dB");
    }
}

#[test]
fn collinear_swarm_has_unit_sll() {
    let p: Vec<V3> = (0..6)
        .map(|i| [10.0 + 7.3 * f64::from(i), 20.0 + 3.1 * f64::from(i), 80.0])
        .collect();
    let v = Vaa::new(&p, &[1.0; 6], [110.0, 50.0, 20.0], k()).unwrap();
    let r = v.max_sll(&SllBudget::fast(), &mut SllWorkspace::default());
    assert_eq!(r.max_sll, 1.0);
    assert_eq!(r.max_sll_db, 0.0);
}

#[test]
fn coplanar_swarm_has_unit_sll() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let p: Vec<V3> = (0..8)
        .map(|_| {
            [
                rng.random_range(0.0..100.0),
                rng.random_range(0.0..100.0),
                85.0,
            ]
        })
        .collect();
    let v = Vaa::new(&p, &[1.0; 8], [110.0, 50.0, 20.0], k()).unwrap();
    let r = v.max_sll(&SllBudget::fast(), &mut SllWorkspace::default());
    assert_eq!(r.max_sll, 1.0);
    // A tilted plane too.
    let tilted: Vec<V3> = p.iter().map(|q| [q[0], q[1], 75.0 + 0.1 * q[0]]).collect();
    let v = Vaa::new(&tilted, &[1.0; 8], [110.0, 50.0, 20.0], k()).unwrap();
    assert_eq!(
        v.max_sll(&SllBudget::fast(), &mut SllWorkspace::default())
            .max_sll,
        1.0
    );
}

#[test]
fn single_radiator_is_flat() {
    let p = vec![[0.0, 0.0, 80.0], [5.0, 0.0, 80.0]];
    let v = Vaa::new(&p, &[1.0, 0.0], [110.0, 50.0, 20.0], k()).unwrap();
    let r = v.max_sll(&SllBudget::thorough(), &mut SllWorkspace::default());
    assert_eq!((r.max_sll, r.mainlobe_halfwidth), (1.0, 0.0));
}

#[test]
fn ascent_finds_higher_lobes_than_sampling_and_stays_bounded() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let p: Vec<V3> = (0..8)
        .map(|_| {
            [
                rng.random_range(0.0..2.0),
                rng.random_range(0.0..2.0),
                80.0 + rng.random_range(0.0..2.0),
            ]
        })
        .collect();
    let v = Vaa::new(&p, &[1.0; 8], [110.0, 50.0, 20.0], k()).unwrap();
    let mut ws = SllWorkspace::default();
    let small = SllBudget {
        samples: 2048,
        ascents: 64,
        ascent_iterations: 20,
        cuts: 16,
        refine_iterations: 30,
    };
    let no_ascent = SllBudget {
        ascents: 0,
        ..small.clone()
    };
    let a = v.max_sll(&small, &mut ws).max_sll;
    let b = v.max_sll(&no_ascent, &mut ws).max_sll;
    assert!(a >= b && a <= 1.0 && b > 0.0, "{a} {b}");
}

/// 8 UAVs on a line along ŷ, 2 m apart with ±10 cm errors, and ±7 cm lateral jitter:
/// the main lobe is narrow along the line and wide across it, and the first grating lobe
/// (a·u ≈ λ / 2 m, 0.06 rad from u_0) nearly repeats the main lobe.
fn near_collinear_swarm() -> Vec<V3> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    (0..8)
        .map(|i| {
            [
                50.0 + rng.random_range(-0.07..0.07),
                40.0 + 2.0 * f64::from(i) + rng.random_range(-0.1..0.1),
                85.0 + rng.random_range(-0.07..0.07),
            ]
        })
        .collect()
}

/// Dense search near u_0 with the main lobe decided by the definition itself (the full
/// walk of each point's own cut), and, on the same points, by the old cone. Points lie on
/// a grid in the tangent plane: fine along the line's projection `a`, coarser across.
/// Returns (star max, cone max, angle of the star max), amplitudes relative to AF(u_0).
fn brute_force_near_u0(v: &Vaa, line: V3, radius: f64, cone: f64) -> (f64, f64, f64) {
    let u0 = v.steering();
    let a = unit(sub(line, scale(u0, dot(line, u0)))).unwrap();
    let b = cross(u0, a);
    let (mut star, mut cone_best, mut at) = (0.0f64, 0.0f64, 0.0);
    let (na, nb) = (1200, 60);
    for i in 0..=2 * na {
        let alpha = radius * (f64::from(i) / f64::from(na) - 1.0);
        for j in 0..=2 * nb {
            let beta = radius * (f64::from(j) / f64::from(nb) - 1.0);
            let u = unit(add(u0, add(scale(a, alpha), scale(b, beta)))).unwrap();
            let t = angle_between(u0, u);
            if t == 0.0 {
                continue;
            }
            let f = v.af_abs2(u).sqrt() / v.peak();
            if t > cone {
                cone_best = cone_best.max(f);
            }
            if f > star {
                let e = unit(sub(u, scale(u0, dot(u, u0)))).unwrap();
                if t > v.cut_first_minimum(e, 8).0 {
                    star = f;
                    at = t;
                }
            }
        }
    }
    (star, cone_best, at)
}

#[test]
fn star_shaped_main_lobe_keeps_near_grating_lobes() {
    let v = Vaa::new(&near_collinear_swarm(), &[1.0; 8], [110.0, 50.0, 20.0], k()).unwrap();
    let budget = SllBudget {
        samples: 1 << 16,
        ascents: 256,
        ascent_iterations: 12,
        cuts: 16,
        refine_iterations: 8,
    };
    let mut ws = SllWorkspace::default();
    let star = v.max_sll(&budget, &mut ws);
    let cone = v.max_sll_with(&budget, &mut ws, LobeRule::Cone);
    let widest = star.mainlobe_halfwidth;
    let (reference, cone_reference, at) =
        brute_force_near_u0(&v, [0.0, 1.0, 0.0], 1.2 * widest, widest);
    let reference_db = amplitude_db(reference);
    // The highest lobe is a near-grating lobe inside the widest cut's angle.
    assert!(
        at < 0.5 * widest,
        "lobe at {at} rad, widest cut {widest} rad"
    );
    assert!(reference_db > -0.2, "reference {reference_db} dB");
    // The estimator finds it (ascent may top the grid's value a little) ...
    assert!(
        (star.max_sll_db - reference_db).abs() < 0.05,
        "star {} dB vs reference {reference_db} dB",
        star.max_sll_db
    );
    // ... and the cone, which discards every direction nearer than the widest cut's first
    // minimum, reports more than 1 dB less, here and on the dense grid alike.
    assert!(
        cone.max_sll_db < reference_db - 1.0,
        "cone {} dB vs reference {reference_db} dB",
        cone.max_sll_db
    );
    assert!(amplitude_db(cone_reference) < reference_db - 1.0);
}

/// The fast paths of [`MainLobe::outside`] against the definition (a full walk of every
/// point's own cut) on a grid around u_0: where they disagree, |AF| is far below any side
/// lobe that could matter (the disagreements sit near the first minimum).
#[test]
fn fast_membership_agrees_with_the_definition() {
    let mut swarms = vec![(near_collinear_swarm(), [0.0, 1.0, 0.0])];
    for (seed, side) in [(0u64, 100.0f64), (2, 100.0), (1, 2.0)] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let p: Vec<V3> = (0..8)
            .map(|_| {
                [
                    rng.random_range(0.0..side),
                    rng.random_range(0.0..side),
                    75.0 + rng.random_range(0.0..side.min(20.0)),
                ]
            })
            .collect();
        swarms.push((p, [1.0, 0.0, 0.0]));
    }
    for (p, line) in swarms {
        let v = Vaa::new(&p, &[1.0; 8], [110.0, 50.0, 20.0], k()).unwrap();
        for (cuts, rounds) in [(16, 8), (8, 2)] {
            let lobe = MainLobe::new(&v, cuts, rounds, LobeRule::Star);
            let u0 = v.steering();
            let a = unit(sub(line, scale(u0, dot(line, u0)))).unwrap();
            let b = cross(u0, a);
            let radius = 2.5 * lobe.widest;
            let (mut disagree, mut worst) = (0, 0.0f64);
            let n = 60;
            for i in 0..=2 * n {
                for j in 0..=2 * n {
                    let alpha = radius * (f64::from(i) / f64::from(n) - 1.0);
                    let beta = radius * (f64::from(j) / f64::from(n) - 1.0);
                    let u = unit(add(u0, add(scale(a, alpha), scale(b, beta)))).unwrap();
                    let t = angle_between(u0, u);
                    let Some(e) = unit(sub(u, scale(u0, dot(u, u0)))) else {
                        continue;
                    };
                    let exact = t > v.cut_first_minimum(e, rounds).0;
                    if lobe.outside(&v, u) != exact {
                        disagree += 1;
                        worst = worst.max(v.af_abs2(u).sqrt() / v.peak());
                    }
                }
            }
            assert!(
                worst < 0.3,
                "{cuts} cuts: {disagree} disagreements, |AF| up to {worst:.3} AF(u_0)"
            );
        }
    }
}

#[test]
fn bad_swarms_are_refused() {
    assert!(Vaa::new(&[], &[], [0.0; 3], k()).is_err());
    assert!(Vaa::new(&[[0.0; 3]], &[0.0], [1.0, 0.0, 0.0], k()).is_err());
    assert!(Vaa::new(&[[0.0; 3]], &[1.5], [1.0, 0.0, 0.0], k()).is_err());
    assert!(Vaa::new(&[[f64::NAN, 0.0, 0.0]], &[1.0], [1.0, 0.0, 0.0], k()).is_err());
}
