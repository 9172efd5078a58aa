//! What exploration noise does to the scripted heuristic's swarm: each normalised action
//! coordinate gets N(0, σ²) added (clipped to [−1, 1]), as a residual learner's exploration
//! adds it around the heuristic. It prints, per σ, the reward and how much of it the
//! collision penalty takes. The learning notes (docs/notes/learning.md, round 10) use it to
//! ask whether the heuristic's tight formation is a collision trap for an exploring learner.
//!
//! `cargo run --release -p uavirs-env --example noisy_heuristic`

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use uavirs_env::config::{Boundary, ScenarioConfig};
use uavirs_env::heuristic::Heuristic;
use uavirs_env::mdp::Env;

const EPISODES: usize = 20;
const SEED: u64 = 1_000_003;

fn main() {
    // Round 9's best-learner weights: ε₁ = 5, ε₃ = 8, geofence, velocity observation.
    let mut cfg = ScenarioConfig::default();
    cfg.uav.boundary = Boundary::Geofence;
    cfg.observation.velocity = true;
    cfg.reward.secrecy_weight = 5.0;
    cfg.reward.energy_weight = 8.0;
    println!("{EPISODES} episodes, environment seed {SEED}, ε₁ = 5, ε₃ = 8, geofence");
    for sigma in [0.0, 0.05, 0.1, 0.2, 0.3, 0.5] {
        let f = fly(&cfg, sigma);
        println!(
            "σ = {sigma:4.2}  reward {:7.3}  secrecy {:.2} Mbit/s  energy {:6.1} kJ  \
             collision flags per UAV-slot {:6.2} %",
            f.reward,
            f.secrecy / 1e6,
            f.energy / 1e3,
            100.0 * f.violations
        );
    }
}

struct Flown {
    reward: f64,
    secrecy: f64,
    energy: f64,
    violations: f64,
}

/// Means per episode (violations per UAV-slot) over the episodes.
fn fly(cfg: &ScenarioConfig, sigma: f64) -> Flown {
    let mut h = Heuristic::new(cfg);
    let mut env = Env::new(cfg, SEED, 0);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let noise = Normal::new(0.0, sigma.max(1e-12)).expect("σ is finite");
    let (n, d) = (cfg.num_uavs(), cfg.action_dim());
    let mut obs = vec![0.0; cfg.state_dim()];
    let mut actions = vec![0.0; d * n];
    let mut rewards = vec![0.0; n];
    let mut sums = Flown {
        reward: 0.0,
        secrecy: 0.0,
        energy: 0.0,
        violations: 0.0,
    };
    for _ in 0..EPISODES {
        env.observe(&mut obs);
        loop {
            h.act_from_observation(&obs, &mut actions);
            if sigma > 0.0 {
                for a in actions.iter_mut() {
                    *a = (*a + noise.sample(&mut rng) as f32).clamp(-1.0, 1.0);
                }
            }
            let (_, done) = env.step(&actions, &mut rewards, &mut obs);
            if let Some(e) = done {
                sums.reward += e.mean_reward;
                sums.secrecy += e.secrecy_rate;
                sums.energy += e.energy_j;
                sums.violations += f64::from(e.violations) / (f64::from(e.slots) * n as f64);
                break;
            }
        }
    }
    let k = EPISODES as f64;
    Flown {
        reward: sums.reward / k,
        secrecy: sums.secrecy / k,
        energy: sums.energy / k,
        violations: sums.violations / k,
    }
}
