//! `irs` (paper Fig. 8, SPEC §9 claim 3): secrecy rate of the IRS control policies for
//! N_S ∈ {16, 36, 60, 100, 144}, with the UAVs flown by trained HMCA and MAPPO policies.
//!
//! Training always uses the geometric IRS (HMCA's IRS agent, shared by the baselines); the
//! compared IRS policies are applied at evaluation, on the same flights. The `paper` preset
//! trains once per N_S; `quick` trains once at N_S = 60 and evaluates that flight policy with
//! every size (the state has no N_S in it, so the policy runs unchanged).

use super::context::{Context, Outputs};
use super::draw::{Corner, Figure, Mark, Panel, Series};
use super::evaluate::summarise;
use super::service::TrainedRun;
use super::stats::mean_std;
use super::table::{Table, num, pm};
use anyhow::Result;
use uavirs_env::ScenarioConfig;
use uavirs_env::config::IrsPolicyKind;
use uavirs_rl::config::Algo;

/// N_S and its rows × columns layout (as square as the count allows).
pub const SIZES: [(usize, usize, usize); 5] = [
    (16, 4, 4),
    (36, 6, 6),
    (60, 6, 10),
    (100, 10, 10),
    (144, 12, 12),
];
pub const ALGOS: [Algo; 2] = [Algo::Hmca, Algo::Mappo];

/// A compared IRS policy: label, kind, phase bits (0 = continuous), CSV id.
pub const POLICIES: [(&str, IrsPolicyKind, u32, &str); 5] = [
    (
        "geometric (Eq. 21)",
        IrsPolicyKind::Geometric,
        0,
        "geometric",
    ),
    ("Wu & Zhang, 1 bit", IrsPolicyKind::Csi, 1, "csi_1bit"),
    ("Wu & Zhang, 2 bits", IrsPolicyKind::Csi, 2, "csi_2bit"),
    (
        "Wu & Zhang, continuous",
        IrsPolicyKind::Csi,
        0,
        "csi_continuous",
    ),
    ("secrecy-aware", IrsPolicyKind::Secrecy, 0, "secrecy_aware"),
];

struct Point {
    algo: Algo,
    seed: u64,
    n_s: usize,
    policy: usize,
    secrecy: f64,
    secrecy_std: f64,
}

fn with_irs(base: &ScenarioConfig, rows: usize, cols: usize, policy: usize) -> ScenarioConfig {
    let mut s = base.clone();
    s.irs.rows = rows;
    s.irs.cols = cols;
    s.irs.policy = POLICIES[policy].1;
    s.irs.phase_bits = POLICIES[policy].2;
    s
}

fn trained(ctx: &Context, algo: Algo, rows: usize, cols: usize) -> Result<Vec<TrainedRun>> {
    let mut cfg = ctx.config(algo, 0);
    if ctx.preset.irs_train_per_size {
        cfg.scenario = with_irs(&cfg.scenario, rows, cols, 0);
    }
    ctx.train_seeds(&cfg)
}

pub fn run(ctx: &Context) -> Result<Outputs> {
    let mut points = Vec::new();
    for algo in ALGOS {
        for (n_s, rows, cols) in SIZES {
            for run in trained(ctx, algo, rows, cols)? {
                let mut flight = ctx.policy(&run)?;
                for policy in 0..POLICIES.len() {
                    let scenario = with_irs(&run.config.scenario, rows, cols, policy);
                    let (eps, _) = ctx.evaluate(&run, flight.as_mut(), &scenario, false)?;
                    let (m, s) = summarise(&eps, |e| e.secrecy_rate);
                    points.push(Point {
                        algo,
                        seed: run.config.train.seed,
                        n_s,
                        policy,
                        secrecy: m,
                        secrecy_std: s,
                    });
                }
            }
        }
    }
    let mut raw = Table::new(&[
        "algo",
        "seed",
        "n_s",
        "irs_policy",
        "secrecy_rate_bps",
        "secrecy_rate_std_over_episodes",
    ]);
    for p in &points {
        raw.push(vec![
            p.algo.name().into(),
            p.seed.to_string(),
            p.n_s.to_string(),
            POLICIES[p.policy].3.into(),
            num(p.secrecy),
            num(p.secrecy_std),
        ])?;
    }
    let mut header = vec!["algo", "N_S"];
    header.extend(POLICIES.iter().map(|p| p.0));
    let mut printed = Table::new(&header);
    for algo in ALGOS {
        for (n_s, _, _) in SIZES {
            let mut row = vec![algo.name().to_string(), n_s.to_string()];
            for policy in 0..POLICIES.len() {
                let (m, s) = stat(&points, algo, n_s, policy);
                row.push(pm(m / 1e6, s / 1e6, 3));
            }
            printed.push(row)?;
        }
    }
    let panels = ALGOS
        .iter()
        .map(|&algo| Panel {
            title: format!("UAVs flown by {algo}"),
            x_desc: "IRS elements N_S".into(),
            y_desc: "mean secrecy rate (Mbit/s)".into(),
            series: (0..POLICIES.len())
                .map(|p| policy_series(&points, algo, p))
                .collect(),
            legend: Some(Corner::UpperLeft),
        })
        .collect();
    let figure = Figure {
        title: format!(
            "IRS policies vs N_S (band: ± 1 std over {} seed(s), {:?} preset)",
            ctx.seeds, ctx.preset.name
        ),
        rows: 1,
        cols: 2,
        panel_size: (640, 480),
        panels,
    };
    let csv = ctx.out.join("irs.csv");
    let png = ctx.out.join("irs.png");
    raw.write_csv(&csv)?;
    figure.save(&png)?;
    println!(
        "secrecy rate (Mbit/s), mean ± std over seeds\n{}",
        printed.to_text()
    );
    Ok(Outputs {
        csv: vec![csv],
        png: vec![png],
    })
}

fn stat(points: &[Point], algo: Algo, n_s: usize, policy: usize) -> (f64, f64) {
    mean_std(
        points
            .iter()
            .filter(|p| p.algo == algo && p.n_s == n_s && p.policy == policy)
            .map(|p| p.secrecy),
    )
}

fn policy_series(points: &[Point], algo: Algo, policy: usize) -> Series {
    let mut s = Series {
        name: POLICIES[policy].0.into(),
        style: Mark::LineAndDots,
        color: policy,
        ..Default::default()
    };
    for (n_s, _, _) in SIZES {
        let (m, sd) = stat(points, algo, n_s, policy);
        if m.is_finite() {
            let x = n_s as f64;
            s.points.push((x, m / 1e6));
            s.band.push((x, (m - sd) / 1e6, (m + sd) / 1e6));
        }
    }
    s
}
