//! `irs` (paper Fig. 8, docs/model.md §9 claim 3): secrecy rate of the IRS control policies for
//! N_S ∈ {16, 36, 60, 100, 144}, with the UAVs flown by trained HMCA and MAPPO policies.
//!
//! Training always uses the geometric IRS (HMCA's IRS agent, shared by the baselines); the
//! compared IRS policies are applied at evaluation, on the same flights. The `paper` preset
//! trains once per N_S; `quick` trains once at N_S = 60 and evaluates that flight policy with
//! every size (the state has no N_S in it, so the policy runs unchanged).
//!
//! A fair test of the claim: Wu & Zhang's policy is evaluated with perfect instantaneous CSI
//! and a direct link it can co-phase with, which the geometric policy cannot use. The
//! [`CONDITIONS`] take those advantages away one at a time (direct link blocked, CSI with
//! estimation error, CSI some slots old) and compare geometric with continuous Wu & Zhang
//! under each, on the same flights and channels (`irs_fair.csv`, `irs_fair.png`).

use super::context::{Context, Outputs};
use super::draw::{Corner, Figure, Mark, Panel, Series};
use super::evaluate::summarise;
use super::service::TrainedRun;
use super::stats::mean_std;
use super::table::{Table, num, pm};
use anyhow::Result;
use uavirs_env::ScenarioConfig;
use uavirs_env::config::{DirectLink, IrsPolicyKind};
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

/// A channel condition of the fair test: label, CSV id, direct link, the csi policy's
/// estimation-error variance σ_e² and its CSI delay (slots). The first is the main table's.
pub const CONDITIONS: [(&str, &str, DirectLink, f64, usize); 7] = [
    ("full CSI", "full_csi", DirectLink::On, 0.0, 0),
    (
        "direct link blocked",
        "blocked",
        DirectLink::Blocked,
        0.0,
        0,
    ),
    ("CSI error 0.1", "csi_error_0.1", DirectLink::On, 0.1, 0),
    ("CSI error 0.5", "csi_error_0.5", DirectLink::On, 0.5, 0),
    ("CSI 1 slot old", "csi_delay_1", DirectLink::On, 0.0, 1),
    ("CSI 5 slots old", "csi_delay_5", DirectLink::On, 0.0, 5),
    (
        "blocked, error 0.5, 5 slots old",
        "blocked_error_0.5_delay_5",
        DirectLink::Blocked,
        0.5,
        5,
    ),
];
/// The policies compared under every condition (indices into [`POLICIES`]): geometric and
/// continuous Wu & Zhang.
const FAIR: [usize; 2] = [0, 3];

#[derive(Debug, Clone, Copy)]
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

fn with_condition(base: &ScenarioConfig, condition: usize) -> ScenarioConfig {
    let (_, _, link, variance, delay) = CONDITIONS[condition];
    let mut s = base.clone();
    s.radio.direct_link = link;
    s.irs.csi_error_variance = variance;
    s.irs.csi_delay_slots = delay;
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
    // Per condition (the first is `points` itself), the fair test's points.
    let mut fair: Vec<Vec<Point>> = (0..CONDITIONS.len()).map(|_| Vec::new()).collect();
    for algo in ALGOS {
        for (n_s, rows, cols) in SIZES {
            for run in trained(ctx, algo, rows, cols)? {
                let mut flight = ctx.policy(&run)?;
                let seed = run.config.train.seed;
                for policy in 0..POLICIES.len() {
                    let scenario = with_irs(&run.config.scenario, rows, cols, policy);
                    let (eps, _) = ctx.evaluate(&run, flight.as_mut(), &scenario, false)?;
                    let (m, s) = summarise(&eps, |e| e.secrecy_rate);
                    points.push(Point {
                        algo,
                        seed,
                        n_s,
                        policy,
                        secrecy: m,
                        secrecy_std: s,
                    });
                }
                for (condition, points) in fair.iter_mut().enumerate().skip(1) {
                    for policy in FAIR {
                        let scenario = with_condition(
                            &with_irs(&run.config.scenario, rows, cols, policy),
                            condition,
                        );
                        let (eps, _) = ctx.evaluate(&run, flight.as_mut(), &scenario, false)?;
                        let (m, s) = summarise(&eps, |e| e.secrecy_rate);
                        points.push(Point {
                            algo,
                            seed,
                            n_s,
                            policy,
                            secrecy: m,
                            secrecy_std: s,
                        });
                    }
                }
            }
        }
    }
    fair[0] = points
        .iter()
        .filter(|p| FAIR.contains(&p.policy))
        .copied()
        .collect();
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
    let (fair_csv, fair_png) = write_fair(ctx, &fair)?;
    Ok(Outputs {
        csv: vec![csv, fair_csv],
        png: vec![png, fair_png],
    })
}

/// The fair test's CSV, table (geometric / Wu & Zhang per condition) and figure.
fn write_fair(
    ctx: &Context,
    fair: &[Vec<Point>],
) -> Result<(std::path::PathBuf, std::path::PathBuf)> {
    let mut raw = Table::new(&[
        "algo",
        "seed",
        "n_s",
        "condition",
        "irs_policy",
        "secrecy_rate_bps",
        "secrecy_rate_std_over_episodes",
    ]);
    for (condition, points) in fair.iter().enumerate() {
        for p in points {
            raw.push(vec![
                p.algo.name().into(),
                p.seed.to_string(),
                p.n_s.to_string(),
                CONDITIONS[condition].1.into(),
                POLICIES[p.policy].3.into(),
                num(p.secrecy),
                num(p.secrecy_std),
            ])?;
        }
    }
    let mut header = vec!["algo", "N_S"];
    header.extend(CONDITIONS.iter().map(|c| c.0));
    let mut printed = Table::new(&header);
    for algo in ALGOS {
        for (n_s, _, _) in SIZES {
            let mut row = vec![algo.name().to_string(), n_s.to_string()];
            for points in fair {
                let (g, _) = stat(points, algo, n_s, FAIR[0]);
                let (c, _) = stat(points, algo, n_s, FAIR[1]);
                row.push(format!("{:.2} / {:.2}", g / 1e6, c / 1e6));
            }
            printed.push(row)?;
        }
    }
    let panels = fair
        .iter()
        .enumerate()
        .map(|(condition, points)| Panel {
            title: format!("{}, {} flights", CONDITIONS[condition].0, ALGOS[0]),
            x_desc: "IRS elements N_S".into(),
            y_desc: "mean secrecy rate (Mbit/s)".into(),
            series: FAIR
                .iter()
                .map(|&p| policy_series(points, ALGOS[0], p))
                .collect(),
            legend: Some(Corner::UpperLeft),
        })
        .collect();
    let figure = Figure {
        title: format!(
            "Geometric vs Wu & Zhang (continuous) when CSI and the direct link are not free (± 1 std over {} seed(s), {:?} preset)",
            ctx.seeds, ctx.preset.name
        ),
        rows: 2,
        cols: 4,
        panel_size: (480, 360),
        panels,
    };
    let csv = ctx.out.join("irs_fair.csv");
    let png = ctx.out.join("irs_fair.png");
    raw.write_csv(&csv)?;
    figure.save(&png)?;
    println!(
        "fair test: secrecy rate (Mbit/s), geometric / Wu & Zhang continuous, mean over seeds\n{}",
        printed.to_text()
    );
    Ok((csv, png))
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
