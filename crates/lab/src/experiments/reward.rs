//! `reward`: does the reward rank policies the way the paper's objectives do?
//!
//! Scripted policies, no training: `random`; `heuristic` (secrecy-minded: towards the IRS,
//! cruising at v_me); `hover` (stays where it starts: never breaks a constraint and ignores
//! secrecy); `centre` (flies to the box centre, where ζ₂ pulls, and hovers there: the
//! wall-avoiding policy that ignores secrecy); `wall-hover` (the heuristic's target, but
//! hovering there instead of cruising). Each is flown on the same environment seeds under
//! several reward weightings; the table gives the mean reward per slot and UAV (mean ± std
//! over seeds), and the physical objectives, which do not depend on the weights.

use super::context::{Context, Outputs};
use super::stats::mean_std;
use super::table::{Table, num, pm};
use anyhow::Result;
use uavirs_env::heuristic::write_normalised;
use uavirs_env::math::V3;
use uavirs_env::mdp::{Env, UniformActions};
use uavirs_env::mobility::UavAction;
use uavirs_env::{EpisodeMetrics, Heuristic, ScenarioConfig};

/// The scripted policies compared.
pub const POLICIES: [&str; 5] = ["random", "heuristic", "hover", "centre", "wall-hover"];

/// A reward weighting: (name, ε₁, ε₂, ε₃, ζ₁, ζ₂).
pub type Weighting = (&'static str, f64, f64, f64, f64, f64);

pub const WEIGHTINGS: [Weighting; 5] = [
    ("paper ε=1 ζ=0.5", 1.0, 1.0, 1.0, 0.5, 0.5),
    ("ε₁=10", 10.0, 1.0, 1.0, 0.5, 0.5),
    ("ζ₂=0", 1.0, 1.0, 1.0, 0.5, 0.0),
    ("ε₁=5 ζ₂=0", 5.0, 1.0, 1.0, 0.5, 0.0),
    ("ε₁=10 ζ₂=0", 10.0, 1.0, 1.0, 0.5, 0.0),
];

/// Episodes flown per seed and (policy, weighting).
const EPISODES: usize = 10;

pub fn run(ctx: &Context) -> Result<Outputs> {
    let base = ctx.preset.run_config().scenario;
    let seeds: Vec<u64> = (0..ctx.seeds.max(3)).collect();
    let mut csv = Table::new(&[
        "policy",
        "weighting",
        "reward_mean",
        "reward_std",
        "secrecy_rate_mbps",
        "energy_kj",
        "violations_pct",
    ]);
    let mut printed = Table::new(&[
        "policy",
        "secrecy Mbit/s",
        "energy kJ",
        "% UAV-slots in violation",
    ]);
    let mut by_weighting = Table::new(
        &std::iter::once("weighting")
            .chain(POLICIES.iter().copied())
            .collect::<Vec<_>>(),
    );
    let mut rows: Vec<Vec<String>> = WEIGHTINGS.iter().map(|w| vec![w.0.to_string()]).collect();
    for policy in POLICIES {
        let mut objectives = None;
        for (wi, w) in WEIGHTINGS.iter().enumerate() {
            let scenario = weighted(&base, w);
            let per_seed: Vec<Vec<EpisodeMetrics>> = seeds
                .iter()
                .map(|&s| fly(policy, &scenario, s, EPISODES))
                .collect();
            let reward = mean_std(per_seed.iter().map(|eps| mean(eps, |e| e.mean_reward)));
            let all: Vec<EpisodeMetrics> = per_seed.concat();
            let (sec, energy, viol) = physical(&scenario, &all);
            objectives.get_or_insert((sec, energy, viol));
            csv.push(vec![
                policy.into(),
                w.0.into(),
                num(reward.0),
                num(reward.1),
                num(sec),
                num(energy),
                num(viol),
            ])?;
            rows[wi].push(pm(reward.0, reward.1, 3));
        }
        let (sec, energy, viol) = objectives.unwrap_or_default();
        printed.push(vec![
            policy.into(),
            format!("{sec:.2}"),
            format!("{energy:.1}"),
            format!("{viol:.1}"),
        ])?;
    }
    for r in rows {
        by_weighting.push(r)?;
    }
    let path = ctx.out.join("reward.csv");
    csv.write_csv(&path)?;
    println!("{}", printed.to_text());
    println!(
        "mean reward per slot and UAV (± std over {} seeds):",
        seeds.len()
    );
    println!("{}", by_weighting.to_text());
    Ok(Outputs {
        csv: vec![path],
        png: vec![],
    })
}

fn weighted(base: &ScenarioConfig, w: &Weighting) -> ScenarioConfig {
    let mut s = base.clone();
    let r = &mut s.reward;
    (r.secrecy_weight, r.sll_weight, r.energy_weight) = (w.1, w.2, w.3);
    (r.direction_weight, r.centre_weight) = (w.4, w.5);
    s
}

fn mean(eps: &[EpisodeMetrics], f: impl Fn(&EpisodeMetrics) -> f64) -> f64 {
    eps.iter().map(f).sum::<f64>() / eps.len().max(1) as f64
}

/// (secrecy Mbit/s, energy kJ per episode, % of UAV-slots in violation).
fn physical(s: &ScenarioConfig, eps: &[EpisodeMetrics]) -> (f64, f64, f64) {
    let slots = (s.num_uavs() * s.episode.slots) as f64;
    (
        mean(eps, |e| e.secrecy_rate) / 1e6,
        mean(eps, |e| e.energy_j) / 1e3,
        100.0 * mean(eps, |e| f64::from(e.violations)) / slots,
    )
}

/// Fly `episodes` episodes of a scripted policy on environment seed `seed` (copy 0).
pub fn fly(
    policy: &str,
    scenario: &ScenarioConfig,
    seed: u64,
    episodes: usize,
) -> Vec<EpisodeMetrics> {
    let mut env = Env::new(scenario, seed, 0);
    let n = scenario.num_uavs();
    let mut heuristic = Heuristic::new(scenario);
    let mut uniform = UniformActions::new(seed);
    let d = scenario.action_dim();
    let mut actions = vec![0.0f32; d * n];
    let mut rewards = vec![0.0f32; n];
    let mut obs = vec![0.0f32; scenario.state_dim()];
    let mut out = Vec::with_capacity(episodes);
    while out.len() < episodes {
        match policy {
            "random" => uniform.fill(&mut actions),
            "heuristic" => heuristic.act(env.uav_positions(), &mut actions),
            "hover" => hover(scenario, &mut actions),
            "centre" => {
                let u = &scenario.uav;
                let c = 0.5 * (u.area_min + u.area_max);
                go_and_hover(scenario, env.uav_positions(), [c, c], &mut actions);
            }
            _ => {
                let u = &scenario.uav;
                let irs = scenario.irs.position;
                let (lo, hi) = (u.area_min + 3.0, u.area_max - 3.0);
                let target = [irs[0].clamp(lo, hi), irs[1].clamp(lo, hi)];
                go_and_hover(scenario, env.uav_positions(), target, &mut actions);
            }
        }
        if let (_, Some(done)) = env.step(&actions, &mut rewards, &mut obs) {
            out.push(done);
        }
    }
    out
}

fn hover(scenario: &ScenarioConfig, out: &mut [f32]) {
    let still = UavAction {
        weight: 1.0,
        ..UavAction::default()
    };
    for a in out.chunks_exact_mut(scenario.action_dim()) {
        write_normalised(&still, scenario, a);
    }
}

/// Fly each UAV at v_me, holding altitude, to its own point on a 3 m circle around `target`
/// (x, y), and hover once there.
fn go_and_hover(scenario: &ScenarioConfig, uavs: &[V3], target: [f64; 2], out: &mut [f32]) {
    let v_me = scenario.min_power_speed();
    let dt = scenario.episode.dt;
    let n = uavs.len() as f64;
    let d = scenario.action_dim();
    for (m, (p, a)) in uavs.iter().zip(out.chunks_exact_mut(d)).enumerate() {
        let angle = std::f64::consts::TAU * m as f64 / n;
        let goal = [target[0] + 3.0 * angle.cos(), target[1] + 3.0 * angle.sin()];
        let (dx, dy) = (goal[0] - p[0], goal[1] - p[1]);
        let dist = dx.hypot(dy);
        let action = UavAction {
            weight: 1.0,
            speed: (dist / dt).min(v_me),
            heading: dy.atan2(dx),
            climb: 0.0,
        };
        write_normalised(&action, scenario, a);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use uavirs_env::config::ActionMapping;

    /// Every scripted policy flies under every action mapping (their action widths differ).
    #[test]
    fn every_policy_flies_under_every_mapping() {
        for mapping in ActionMapping::ALL {
            let mut scenario = ScenarioConfig::default();
            scenario.uav.action_mapping = mapping;
            scenario.episode.slots = 5;
            for policy in POLICIES {
                let eps = fly(policy, &scenario, 1, 1);
                assert_eq!(eps.len(), 1, "{policy} under {mapping:?}");
                assert!(eps[0].energy_j > 0.0, "{policy} under {mapping:?}");
            }
        }
    }
}
