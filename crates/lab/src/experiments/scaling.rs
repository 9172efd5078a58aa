//! `scaling` (paper Fig. 6, docs/model.md §9 claim 2): mean secrecy rate, mean max-SLL and total
//! energy per episode of every method for N_M ∈ {4, 8, 12, 16}, from deterministic
//! evaluation episodes of each trained policy; spread over seeds.

use super::context::{Context, Outputs};
use super::draw::{Corner, Figure, Mark, Panel, Series};
use super::evaluate::summarise;
use super::stats::mean_std;
use super::table::{Table, num, pm};
use anyhow::Result;
use uavirs_env::EpisodeMetrics;
use uavirs_rl::config::Algo;

/// Per (N_M, method, seed): means over the evaluation episodes.
struct Point {
    uavs: usize,
    algo: Algo,
    seed: u64,
    secrecy: f64,
    sll_db: f64,
    sll: f64,
    energy: f64,
    reward: f64,
}

/// A plotted figure: panel title, axis text with unit, and how to read it from a point.
type Metric = (&'static str, &'static str, fn(&Point) -> f64);

const METRICS: [Metric; 3] = [
    ("Mean secrecy rate", "secrecy rate (Mbit/s)", |p| {
        p.secrecy / 1e6
    }),
    ("Mean maximum side-lobe level", "max SLL (dB)", |p| p.sll_db),
    ("Total energy per episode", "energy (kJ)", |p| {
        p.energy / 1e3
    }),
];

pub fn run(ctx: &Context) -> Result<Outputs> {
    let mut points = Vec::new();
    for &n in ctx.preset.scaling_uavs {
        for algo in Algo::ALL {
            let mut cfg = ctx.config(algo, 0);
            cfg.scenario.uav.count = n;
            for run in ctx.train_seeds_up_to(&cfg, ctx.preset.scaling_seeds)? {
                let mut policy = ctx.policy(&run)?;
                let (eps, _) = ctx.evaluate(&run, policy.as_mut(), &run.config.scenario, false)?;
                let m = |f: fn(&EpisodeMetrics) -> f64| summarise(&eps, f).0;
                points.push(Point {
                    uavs: n,
                    algo,
                    seed: run.config.train.seed,
                    secrecy: m(|e| e.secrecy_rate),
                    sll_db: m(|e| e.max_sll_db),
                    sll: m(|e| e.max_sll),
                    energy: m(|e| e.energy_j),
                    reward: m(|e| e.mean_reward),
                });
            }
        }
    }
    let mut raw = Table::new(&[
        "n_uavs",
        "algo",
        "seed",
        "secrecy_rate_bps",
        "max_sll_db",
        "max_sll",
        "energy_j",
        "mean_reward",
    ]);
    for p in &points {
        raw.push(vec![
            p.uavs.to_string(),
            p.algo.name().into(),
            p.seed.to_string(),
            num(p.secrecy),
            num(p.sll_db),
            num(p.sll),
            num(p.energy),
            num(p.reward),
        ])?;
    }
    let mut printed = Table::new(&[
        "N_M",
        "algo",
        "secrecy (Mbit/s)",
        "max SLL (dB)",
        "energy (kJ)",
    ]);
    for &n in ctx.preset.scaling_uavs {
        for algo in Algo::ALL {
            let stat = |f: fn(&Point) -> f64| {
                mean_std(
                    points
                        .iter()
                        .filter(|p| p.uavs == n && p.algo == algo)
                        .map(f),
                )
            };
            let cells: Vec<String> = METRICS
                .iter()
                .map(|(_, _, f)| {
                    let (m, s) = stat(*f);
                    pm(m, s, 3)
                })
                .collect();
            let mut row = vec![n.to_string(), algo.name().into()];
            row.extend(cells);
            printed.push(row)?;
        }
    }
    let panels = METRICS
        .iter()
        .map(|(title, axis, f)| Panel {
            title: (*title).into(),
            x_desc: "number of UAVs N_M".into(),
            y_desc: (*axis).into(),
            series: Algo::ALL
                .iter()
                .enumerate()
                .map(|(i, &algo)| algo_series(&points, algo, i, *f, ctx.preset.scaling_uavs))
                .collect(),
            legend: Some(Corner::UpperLeft),
        })
        .collect();
    let figure = Figure {
        title: format!(
            "Objectives vs swarm size (evaluation, band: ± 1 std over {} seed(s), {:?} preset)",
            ctx.seeds.min(ctx.preset.scaling_seeds),
            ctx.preset.name
        ),
        rows: 1,
        cols: 3,
        panel_size: (520, 460),
        panels,
    };
    let csv = ctx.out.join("scaling.csv");
    let png = ctx.out.join("scaling.png");
    raw.write_csv(&csv)?;
    figure.save(&png)?;
    println!("{}", printed.to_text());
    Ok(Outputs {
        csv: vec![csv],
        png: vec![png],
    })
}

fn algo_series(
    points: &[Point],
    algo: Algo,
    color: usize,
    f: fn(&Point) -> f64,
    sizes: &[usize],
) -> Series {
    let mut s = Series {
        name: algo.name().into(),
        style: Mark::LineAndDots,
        color,
        ..Default::default()
    };
    for &n in sizes {
        let (m, sd) = mean_std(
            points
                .iter()
                .filter(|p| p.uavs == n && p.algo == algo)
                .map(f),
        );
        if m.is_finite() {
            s.points.push((n as f64, m));
            s.band.push((n as f64, m - sd, m + sd));
        }
    }
    s
}
