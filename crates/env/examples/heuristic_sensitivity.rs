//! How much secrecy the scripted heuristic loses when it flies the way the learners do: higher
//! altitude lanes, a wider margin from the wall, uneven transmit weights I_m. The learning
//! notes (docs/notes/learning.md, round 6) use it to say which trait of a learned swarm costs
//! what.
//!
//! `cargo run --release -p uavirs-env --example heuristic_sensitivity`

use uavirs_env::config::ScenarioConfig;
use uavirs_env::heuristic::Heuristic;
use uavirs_env::mdp::Env;

/// One way of flying the heuristic.
struct Case {
    name: &'static str,
    /// Height of the lowest altitude lane above H_min (m); the heuristic's own is 2.
    lane_floor: f64,
    /// Distance kept from the walls (m); the heuristic's own is 3.
    margin: f64,
    /// I_m of UAV m (of `n`), overriding the heuristic's 1.
    weight: fn(usize, usize) -> f32,
}

const CASES: &[Case] = &[
    Case {
        name: "the heuristic",
        lane_floor: 2.0,
        margin: 3.0,
        weight: |_, _| 1.0,
    },
    Case {
        name: "lanes 4 m higher",
        lane_floor: 6.0,
        margin: 3.0,
        weight: |_, _| 1.0,
    },
    Case {
        name: "lanes 8 m higher",
        lane_floor: 10.0,
        margin: 3.0,
        weight: |_, _| 1.0,
    },
    Case {
        name: "margin 20 m",
        lane_floor: 2.0,
        margin: 20.0,
        weight: |_, _| 1.0,
    },
    Case {
        name: "every I_m = 0.8",
        lane_floor: 2.0,
        margin: 3.0,
        weight: |_, _| 0.8,
    },
    Case {
        name: "I_m spread over [0.6, 1]",
        lane_floor: 2.0,
        margin: 3.0,
        weight: |m, n| 0.6 + 0.4 * m as f32 / (n - 1).max(1) as f32,
    },
];

const EPISODES: usize = 30;
const SEED: u64 = 1_000_003;

fn main() {
    let cfg = ScenarioConfig::default();
    println!("{EPISODES} episodes, environment seed {SEED}, default scenario");
    for case in CASES {
        let (altitude, secrecy, reward) = fly(&cfg, case);
        println!(
            "{:<26} altitude {altitude:5.1} m  secrecy {:.2} Mbit/s  reward {reward:.3}",
            case.name,
            secrecy / 1e6
        );
    }
}

/// Mean altitude, secrecy rate and reward per slot over the episodes.
fn fly(cfg: &ScenarioConfig, case: &Case) -> (f64, f64, f64) {
    let mut h = Heuristic::new(cfg);
    h.lane_floor = case.lane_floor;
    h.margin = case.margin;
    let mut env = Env::new(cfg, SEED, 0);
    let (n, d) = (cfg.num_uavs(), cfg.action_dim());
    let mut obs = vec![0.0; cfg.state_dim()];
    let mut actions = vec![0.0; d * n];
    let mut rewards = vec![0.0; n];
    let (mut altitude, mut secrecy, mut reward, mut slots) = (0.0, 0.0, 0.0, 0usize);
    for _ in 0..EPISODES {
        env.observe(&mut obs);
        loop {
            h.act_from_observation(&obs, &mut actions);
            for m in 0..n {
                actions[m * d] = 2.0 * (case.weight)(m, n) - 1.0;
            }
            let (_, done) = env.step(&actions, &mut rewards, &mut obs);
            altitude += env.uav_positions().iter().map(|p| p[2]).sum::<f64>() / n as f64;
            slots += 1;
            if let Some(e) = done {
                secrecy += e.secrecy_rate;
                reward += e.mean_reward;
                break;
            }
        }
    }
    let k = EPISODES as f64;
    (altitude / slots as f64, secrecy / k, reward / k)
}
