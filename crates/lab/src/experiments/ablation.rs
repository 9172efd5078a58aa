//! `ablation`: each switch of docs/model.md §8 against the default, and every learner at its
//! default and at the neighbouring learning rates, at one budget, on the same seeds; every
//! final policy evaluated deterministically on the same evaluation episodes, beside the
//! `random` and `heuristic` baselines.
//!
//! One table (episode reward, secrecy rate, SLL, energy, % of UAV-slots in violation, each
//! mean ± std over seeds, a seed's value being the mean over its evaluation episodes) and a
//! PNG of secrecy rate against energy, one point per variant with its seed spread.

use super::context::{Context, Outputs};
use super::draw::{Corner, Figure, Mark, Panel, Series};
use super::evaluate::{Trajectory, summarise};
use super::stats::mean_std;
use super::table::{Table, num, pm};
use super::trajectory::centre_distance;
use anyhow::Result;
use uavirs_env::EpisodeMetrics;
use uavirs_env::config::{ActionMapping, Boundary, DirectionTerm, WeightMapping};
use uavirs_rl::config::{Algo, AttentionInput, NextActions, RunConfig, Switch};

/// One configuration of the ablation: a name, an algorithm, and what it changes.
pub struct Variant {
    pub name: &'static str,
    pub algo: Algo,
    pub tweak: fn(&mut RunConfig),
}

const fn v(name: &'static str, algo: Algo, tweak: fn(&mut RunConfig)) -> Variant {
    Variant { name, algo, tweak }
}

/// The switches, each against the default (`hmca` as the paper defines it), and the other
/// learners at their defaults; in the order they are trained (most informative first).
pub const SWITCHES: &[Variant] = &[
    v("random", Algo::Random, |_| {}),
    v("heuristic", Algo::Heuristic, |_| {}),
    v("hmca", Algo::Hmca, |_| {}),
    v("random-centre", Algo::Random, |c| {
        c.scenario.reward.centre_weight = 0.5;
    }),
    v("heuristic-centre", Algo::Heuristic, |c| {
        c.scenario.reward.centre_weight = 0.5;
    }),
    v("hmca-velocity", Algo::Hmca, |c| {
        c.scenario.observation.velocity = true;
    }),
    v("sal-velocity", Algo::Sal, |c| {
        c.scenario.observation.velocity = true;
    }),
    v("hmca-secrecy10", Algo::Hmca, |c| {
        c.scenario.reward.secrecy_weight = 10.0;
    }),
    v("hmca-centre", Algo::Hmca, |c| {
        c.scenario.reward.centre_weight = 0.5;
    }),
    v("hmca-secrecy5", Algo::Hmca, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
    }),
    v("sal-secrecy5", Algo::Sal, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
    }),
    v("hmca-guided", Algo::Hmca, |c| c.train.guide_fraction = 0.3),
    v("masac-guided", Algo::Masac, |c| {
        c.train.guide_fraction = 0.3;
    }),
    v("hmca-guided-long", Algo::Hmca, |c| {
        c.train.guide_fraction = 1.0;
    }),
    v("masac-guided-long", Algo::Masac, |c| {
        c.train.guide_fraction = 1.0;
    }),
    v("hmca-guided-centre", Algo::Hmca, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.reward.centre_weight = 0.5;
    }),
    v("random-geofence", Algo::Random, |c| {
        c.scenario.uav.boundary = Boundary::Geofence;
    }),
    v("hmca-geofence", Algo::Hmca, |c| {
        c.scenario.uav.boundary = Boundary::Geofence;
    }),
    v("hmca-guided-geofence", Algo::Hmca, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.uav.boundary = Boundary::Geofence;
    }),
    v("hmca-guided-geofence-velocity", Algo::Hmca, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.observation.velocity = true;
    }),
    v("hmca-guided-long-geofence", Algo::Hmca, |c| {
        c.train.guide_fraction = 1.0;
        c.scenario.uav.boundary = Boundary::Geofence;
    }),
    v("hmca-guided-geofence-energy2", Algo::Hmca, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.reward.energy_weight = 2.0;
    }),
    v("hmca-guided-geofence-full-weight", Algo::Hmca, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.uav.weight_mapping = WeightMapping::Saturating;
    }),
    v("hmca-full-weight", Algo::Hmca, |c| {
        c.scenario.uav.weight_mapping = WeightMapping::Saturating;
    }),
    v("masac-guided-geofence", Algo::Masac, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.uav.boundary = Boundary::Geofence;
    }),
    v("sal", Algo::Sal, |_| {}),
    v("masac", Algo::Masac, |_| {}),
    v("maddpg", Algo::Maddpg, |_| {}),
    v("mappo", Algo::Mappo, |_| {}),
    v("hmca-no-gravity", Algo::Hmca, |c| {
        c.train.gravity = Switch::Off;
    }),
    v("masac-gravity", Algo::Masac, |c| {
        c.train.gravity = Switch::On;
    }),
    v("hmca-next-current", Algo::Hmca, |c| {
        c.train.next_actions = NextActions::Current;
    }),
    v("hmca-kv-embeddings", Algo::Hmca, |c| {
        c.train.attention_input = AttentionInput::Embeddings;
    }),
    v("hmca-auto-alpha", Algo::Hmca, |c| c.train.auto_alpha = true),
    v("hmca-polar", Algo::Hmca, |c| {
        c.scenario.uav.action_mapping = ActionMapping::Polar;
    }),
    v("hmca-cartesian", Algo::Hmca, |c| {
        c.scenario.uav.action_mapping = ActionMapping::Cartesian;
    }),
    v("masac-cartesian", Algo::Masac, |c| {
        c.scenario.uav.action_mapping = ActionMapping::Cartesian;
    }),
    v("hmca-3d-direction", Algo::Hmca, |c| {
        c.scenario.reward.direction_term = DirectionTerm::ThreeD;
    }),
    v("hmca-publish-1", Algo::Hmca, |c| c.train.publish_every = 1),
];

/// What each variant id changes, for `--help` and the notes.
pub const LEGEND: &str = "*-velocity: the state also holds each UAV's last velocity; \
hmca-secrecy10 / *-secrecy5: reward ε₁ = 10 / 5; *-centre: ζ₂ = 0.5 (the default until \
2026-12-22); *-guided: guided exploration (the heuristic flies a slot with \
probability 1 − ζ/0.3 during the first 30 % of training; *-guided-long: over all of it, 1 − ζ); *-geofence: the autopilot stops UAVs at the walls \
instead of the boundary penalty; *-energy2: reward ε₃ = 2; *-full-weight: I_m = min(1, x + 1) (an untrained policy radiates fully); *-no-gravity / *-gravity: \
gravity exploration off / on; hmca-next-current: soft-target next actions from the current \
actors; hmca-kv-embeddings: attention keys/values from the embeddings e_n (MAAC); \
hmca-auto-alpha: automatic entropy tuning; hmca-polar: polar action mapping; \
*-cartesian: the Cartesian action mapping (4 outputs; the default until 2026-12-21); \
hmca-3d-direction: 3-D heading incentive; hmca-publish-1: workers get weights after every \
update; ALGO-lrX: learning rate X";

/// The learners of the learning-rate sweep, and the rates beside the default 3e-4.
pub const LR_LEARNERS: [Algo; 5] = [
    Algo::Hmca,
    Algo::Sal,
    Algo::Masac,
    Algo::Maddpg,
    Algo::Mappo,
];
pub const LR_SWEEP: [f64; 2] = [1e-3, 1e-4];

/// Every (name, config) the ablation trains, seed 0 (the caller varies the seed), keeping
/// only the variants named in `ctx.variants` when it is not empty.
pub fn configs(ctx: &Context) -> Vec<(String, RunConfig)> {
    all_configs(ctx)
        .into_iter()
        .filter(|(name, _)| ctx.variants.is_empty() || ctx.variants.iter().any(|v| v == name))
        .collect()
}

/// The names of every variant (for error messages).
pub fn names(ctx: &Context) -> Vec<String> {
    all_configs(ctx).into_iter().map(|(n, _)| n).collect()
}

fn all_configs(ctx: &Context) -> Vec<(String, RunConfig)> {
    let mut out: Vec<(String, RunConfig)> = SWITCHES
        .iter()
        .map(|var| {
            let mut c = ctx.config(var.algo, 0);
            (var.tweak)(&mut c);
            (var.name.to_string(), c)
        })
        .collect();
    for algo in LR_LEARNERS {
        for lr in LR_SWEEP {
            let mut c = ctx.config(algo, 0);
            c.train.lr = lr;
            out.push((format!("{algo}-lr{lr:e}"), c));
        }
    }
    out
}

/// A variant's evaluation, per seed.
struct Row {
    name: String,
    /// Per seed: the figures of `COLUMNS`.
    seeds: Vec<[f64; 9]>,
}

const COLUMNS: [&str; 9] = [
    "reward",
    "secrecy_mbps",
    "max_sll_db",
    "energy_kj",
    "violations_pct",
    "irs_distance_m",
    "altitude_m",
    "spread_m",
    "weight",
];

pub fn run(ctx: &Context) -> Result<Outputs> {
    let mut rows = Vec::new();
    for (name, cfg) in configs(ctx) {
        let mut seeds = Vec::new();
        for run in ctx.train_seeds(&cfg)? {
            let mut policy = ctx.policy(&run)?;
            let (eps, paths) = ctx.evaluate(&run, policy.as_mut(), &run.config.scenario, true)?;
            seeds.push(figures(&run.config, &eps, &paths));
        }
        println!("  {name}: {}", cells(&seeds).join(" | "));
        rows.push(Row { name, seeds });
    }
    let raw_header: Vec<&str> = ["variant", "seed"].into_iter().chain(COLUMNS).collect();
    let mut raw = Table::new(&raw_header);
    let mut summary_header = vec!["variant".to_string()];
    for c in COLUMNS {
        summary_header.push(format!("{c}_mean"));
        summary_header.push(format!("{c}_std"));
    }
    let header: Vec<&str> = summary_header.iter().map(String::as_str).collect();
    let mut summary = Table::new(&header);
    let mut printed = Table::new(&[
        "variant",
        "reward",
        "secrecy (Mbit/s)",
        "max SLL (dB)",
        "energy (kJ)",
        "% UAV-slots in violation",
        "centre→IRS (m)",
        "altitude (m)",
        "spread (m)",
        "I_m",
    ]);
    for r in &rows {
        for (seed, f) in r.seeds.iter().enumerate() {
            let mut line = vec![r.name.clone(), seed.to_string()];
            line.extend(f.iter().map(|&x| num(x)));
            raw.push(line)?;
        }
        let mut line = vec![r.name.clone()];
        for i in 0..COLUMNS.len() {
            let (m, s) = mean_std(r.seeds.iter().map(|f| f[i]));
            line.push(num(m));
            line.push(num(s));
        }
        summary.push(line)?;
        let mut shown = vec![r.name.clone()];
        shown.extend(cells(&r.seeds));
        printed.push(shown)?;
    }
    let csv = ctx.out.join("ablation.csv");
    let csv_summary = ctx.out.join("ablation_summary.csv");
    let png = ctx.out.join("ablation.png");
    raw.write_csv(&csv)?;
    summary.write_csv(&csv_summary)?;
    figure(ctx, &rows).save(&png)?;
    println!("{}", printed.to_text());
    println!("{LEGEND}");
    Ok(Outputs {
        csv: vec![csv, csv_summary],
        png: vec![png],
    })
}

/// The figures of one seed's evaluation episodes. The last four describe the array the swarm
/// flies, averaged over every slot: the horizontal distance from the swarm centre to the IRS
/// (model §9 claim 4: the UAVs should drift towards the IRS), the UAVs' altitude, their mean
/// distance from the swarm centre (the array's size) and their transmit weight I_m.
fn figures(cfg: &RunConfig, eps: &[EpisodeMetrics], paths: &[Trajectory]) -> [f64; 9] {
    let m = |f: fn(&EpisodeMetrics) -> f64| summarise(eps, f).0;
    let uav_slots = (cfg.scenario.num_uavs() * cfg.scenario.episode.slots) as f64;
    [
        m(|e| e.mean_reward),
        m(|e| e.secrecy_rate) / 1e6,
        m(|e| e.max_sll_db),
        m(|e| e.energy_j) / 1e3,
        100.0 * m(|e| f64::from(e.violations)) / uav_slots,
        slot_mean(paths, |uavs| {
            centre_distance(uavs, cfg.scenario.irs.position)
        }),
        slot_mean(paths, |uavs| mean_of(uavs.iter().map(|p| p[2]))),
        slot_mean(paths, swarm_spread),
        mean_of(
            paths
                .iter()
                .flat_map(|p| p.weights.iter().flatten().copied()),
        ),
    ]
}

/// The mean over every recorded slot of every path of a figure of the UAVs' positions.
fn slot_mean(paths: &[Trajectory], f: impl Fn(&[[f64; 3]]) -> f64) -> f64 {
    mean_of(paths.iter().flat_map(|p| &p.uavs).map(|uavs| f(uavs)))
}

fn mean_of(xs: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    sum / n.max(1) as f64
}

/// The UAVs' mean 3-D distance from the swarm's centre.
fn swarm_spread(uavs: &[[f64; 3]]) -> f64 {
    let n = uavs.len().max(1) as f64;
    let c: [f64; 3] = std::array::from_fn(|k| uavs.iter().map(|p| p[k]).sum::<f64>() / n);
    mean_of(uavs.iter().map(|p| {
        let d: [f64; 3] = std::array::from_fn(|k| p[k] - c[k]);
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    }))
}

fn cells(seeds: &[[f64; 9]]) -> Vec<String> {
    let digits = [3, 2, 2, 1, 1, 1, 1, 1, 2];
    (0..COLUMNS.len())
        .map(|i| {
            let (m, s) = mean_std(seeds.iter().map(|f| f[i]));
            pm(m, s, digits[i])
        })
        .collect()
}

/// Secrecy rate against energy, one point (with its seed spread in secrecy) per variant.
fn figure(ctx: &Context, rows: &[Row]) -> Figure {
    let series = rows
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let (sec, sec_sd) = mean_std(r.seeds.iter().map(|f| f[1]));
            let (energy, _) = mean_std(r.seeds.iter().map(|f| f[3]));
            Series {
                name: r.name.clone(),
                points: vec![(energy, sec)],
                band: vec![(energy, sec - sec_sd, sec + sec_sd)],
                style: Mark::Dots,
                color: i,
                ..Default::default()
            }
        })
        .collect();
    Figure {
        title: format!(
            "Ablation: deterministic evaluation of the final policies ({} seed(s), {:?} preset)",
            ctx.seeds, ctx.preset.name
        ),
        rows: 1,
        cols: 1,
        panel_size: (1100, 700),
        panels: vec![Panel {
            title: "secrecy rate vs energy (up and left is better)".into(),
            x_desc: "energy per episode (kJ)".into(),
            y_desc: "mean secrecy rate (Mbit/s)".into(),
            series,
            legend: Some(Corner::UpperRight),
        }],
    }
}
