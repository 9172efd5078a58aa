//! `trajectory` (paper Fig. 9, docs/model.md §9 claim 4): the UAVs' paths in one deterministic
//! episode of a trained HMCA policy, with the IRS, the user and the eavesdroppers, as a top
//! view and a side view. The claim "UAVs drift towards the IRS" is measured as the horizontal
//! distance from the swarm centre to the IRS at the first and last slot, over every
//! evaluation episode, next to the same figure for the random policy.

use super::context::{Context, Outputs};
use super::draw::{Corner, Figure, Mark, Panel, Series};
use super::evaluate::Trajectory;
use super::stats::mean_std;
use super::table::{Table, num, pm};
use anyhow::{Result, bail};
use uavirs_env::ScenarioConfig;
use uavirs_rl::config::Algo;

pub fn run(ctx: &Context) -> Result<Outputs> {
    let irs = ctx.preset.run_config().scenario.irs.position;
    let mut drift = Table::new(&[
        "policy",
        "centre→IRS at start (m)",
        "at end (m)",
        "change (m)",
    ]);
    let mut hmca_paths = Vec::new();
    for algo in [Algo::Hmca, Algo::Random] {
        let run = ctx.train(&ctx.config(algo, 0))?;
        let mut policy = ctx.policy(&run)?;
        let (_, paths) = ctx.evaluate(&run, policy.as_mut(), &run.config.scenario, true)?;
        let (start, end): (Vec<f64>, Vec<f64>) = paths
            .iter()
            .filter_map(|p| {
                Some((
                    centre_distance(p.uavs.first()?, irs),
                    centre_distance(p.uavs.last()?, irs),
                ))
            })
            .unzip();
        let (s, ss) = mean_std(start.iter().copied());
        let (e, es) = mean_std(end.iter().copied());
        let change = mean_std(start.iter().zip(&end).map(|(s, e)| e - s));
        drift.push(vec![
            algo.name().into(),
            pm(s, ss, 1),
            pm(e, es, 1),
            pm(change.0, change.1, 1),
        ])?;
        if algo == Algo::Hmca {
            hmca_paths = paths;
        }
    }
    let Some(path) = hmca_paths.first() else {
        bail!("the evaluation recorded no trajectory");
    };
    let csv = ctx.out.join("trajectory.csv");
    let png = ctx.out.join("trajectory.png");
    positions_table(path)?.write_csv(&csv)?;
    figure(ctx, path, irs, &ctx.preset.run_config().scenario).save(&png)?;
    println!("{}", drift.to_text());
    Ok(Outputs {
        csv: vec![csv],
        png: vec![png],
    })
}

/// Horizontal distance from the swarm centre to the IRS.
pub(super) fn centre_distance(uavs: &[[f64; 3]], irs: [f64; 3]) -> f64 {
    let n = uavs.len().max(1) as f64;
    let cx = uavs.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = uavs.iter().map(|p| p[1]).sum::<f64>() / n;
    (cx - irs[0]).hypot(cy - irs[1])
}

fn positions_table(path: &Trajectory) -> Result<Table> {
    let mut t = Table::new(&["slot", "node", "index", "x_m", "y_m", "z_m"]);
    let mut push = |slot: usize, node: &str, i: usize, p: &[f64; 3]| {
        t.push(vec![
            slot.to_string(),
            node.into(),
            i.to_string(),
            num(p[0]),
            num(p[1]),
            num(p[2]),
        ])
    };
    for slot in 0..path.uavs.len() {
        for (i, p) in path.uavs[slot].iter().enumerate() {
            push(slot, "uav", i, p)?;
        }
        push(slot, "user", 0, &path.user[slot])?;
        for (i, p) in path.eavesdroppers[slot].iter().enumerate() {
            push(slot, "eavesdropper", i, p)?;
        }
    }
    Ok(t)
}

/// Top view (x, y) and side view (x, z) of one episode.
fn figure(ctx: &Context, path: &Trajectory, irs: [f64; 3], scenario: &ScenarioConfig) -> Figure {
    let u = &scenario.uav;
    let view = |title: &str, vertical: usize, y_desc: &str| {
        let pick = |p: &[f64; 3]| (p[0], p[vertical]);
        // The flyable box, seen from above or from the side.
        let (lo, hi) = if vertical == 1 {
            (u.area_min, u.area_max)
        } else {
            (u.h_min, u.h_max)
        };
        let bounds = Series {
            name: "flyable box".into(),
            points: vec![
                (u.area_min, lo),
                (u.area_max, lo),
                (u.area_max, hi),
                (u.area_min, hi),
                (u.area_min, lo),
            ],
            color: 7,
            faint: true,
            ..Default::default()
        };
        let uavs = path.uavs.first().map_or(0, Vec::len);
        let mut series: Vec<Series> = (0..uavs)
            .map(|m| Series {
                name: if m == 0 {
                    "UAV paths".into()
                } else {
                    String::new()
                },
                points: path.uavs.iter().map(|slot| pick(&slot[m])).collect(),
                color: 0,
                ..Default::default()
            })
            .collect();
        series.push(bounds);
        series.push(Series {
            name: "UAV starts".into(),
            points: path
                .uavs
                .first()
                .map(|s| s.iter().map(pick).collect())
                .unwrap_or_default(),
            style: Mark::Dots,
            color: 0,
            ..Default::default()
        });
        series.push(Series {
            name: "user".into(),
            points: path.user.iter().map(pick).collect(),
            color: 2,
            ..Default::default()
        });
        let eaves = path.eavesdroppers.first().map_or(0, Vec::len);
        for e in 0..eaves {
            series.push(Series {
                name: if e == 0 {
                    "eavesdroppers".into()
                } else {
                    String::new()
                },
                points: path.eavesdroppers.iter().map(|s| pick(&s[e])).collect(),
                color: 3,
                ..Default::default()
            });
        }
        series.push(Series {
            name: "IRS".into(),
            points: vec![pick(&irs)],
            style: Mark::Crosses,
            color: 1,
            ..Default::default()
        });
        Panel {
            title: title.into(),
            x_desc: "x (m)".into(),
            y_desc: y_desc.into(),
            series,
            legend: Some(Corner::LowerLeft),
        }
    };
    Figure {
        title: format!(
            "Trained HMCA trajectories, one evaluation episode ({:?} preset)",
            ctx.preset.name
        ),
        rows: 1,
        cols: 2,
        panel_size: (640, 520),
        panels: vec![
            view("Top view", 1, "y (m)"),
            view("Side view", 2, "altitude z (m)"),
        ],
    }
}
