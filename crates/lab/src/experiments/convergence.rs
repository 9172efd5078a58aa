//! `convergence` (paper Fig. 7, docs/model.md §9 claim 1): the average episode reward of every
//! method against episodes, mean and spread over seeds, and each method's episodes to stable;
//! then every method's final policy flown deterministically on the same evaluation episodes
//! (`convergence_final.csv`), which is what the comparison of methods rests on.

use super::context::{Context, CurveSummary, Outputs};
use super::draw::{Corner, Figure, Panel};
use super::final_eval::{evaluate_runs, tables};
use super::service::TrainedRun;
use super::table::{Table, num, pm};
use anyhow::Result;
use uavirs_rl::config::Algo;

pub fn run(ctx: &Context) -> Result<Outputs> {
    let mut curves = Vec::new();
    for algo in Algo::ALL {
        let runs = ctx.train_seeds(&ctx.config(algo, 0))?;
        curves.push((algo, runs));
    }
    let raw = raw_table(&curves)?;
    let summaries: Vec<(Algo, CurveSummary)> = curves
        .iter()
        .map(|(a, runs)| (*a, CurveSummary::of(runs)))
        .collect();
    let summary = summary_table(&summaries)?;
    let finals = curves
        .iter()
        .map(|(a, runs)| evaluate_runs(ctx, a.name(), runs))
        .collect::<Result<Vec<_>>>()?;
    let (final_raw, final_summary, final_printed) = tables("algo", &finals)?;
    let figure = Figure {
        title: format!(
            "Convergence (N_M = {}, {} seed(s), {:?} preset)",
            ctx.preset.run_config().scenario.uav.count,
            ctx.seeds,
            ctx.preset.name
        ),
        rows: 1,
        cols: 1,
        panel_size: (900, 560),
        panels: vec![Panel {
            title: "Average episode reward (moving average, band: ± 1 std over seeds)".into(),
            x_desc: "episode".into(),
            y_desc: "mean reward per slot and UAV".into(),
            series: summaries
                .iter()
                .enumerate()
                .map(|(i, (a, s))| s.series(a.name(), i))
                .collect(),
            legend: Some(Corner::LowerRight),
        }],
    };
    let csv = ctx.out.join("convergence.csv");
    let csv_summary = ctx.out.join("convergence_summary.csv");
    let csv_final = ctx.out.join("convergence_final.csv");
    let csv_final_summary = ctx.out.join("convergence_final_summary.csv");
    let png = ctx.out.join("convergence.png");
    raw.write_csv(&csv)?;
    summary.write_csv(&csv_summary)?;
    final_raw.write_csv(&csv_final)?;
    final_summary.write_csv(&csv_final_summary)?;
    figure.save(&png)?;
    println!("{}", printable(&summaries)?.to_text());
    println!("Final policies, deterministic evaluation (mean ± std over seeds):");
    println!("{}", final_printed.to_text());
    Ok(Outputs {
        csv: vec![csv, csv_summary, csv_final, csv_final_summary],
        png: vec![png],
    })
}

/// Every episode of every run: the raw numbers behind the figure.
pub fn raw_table(curves: &[(Algo, Vec<TrainedRun>)]) -> Result<Table> {
    let mut t = Table::new(&[
        "algo",
        "seed",
        "episode",
        "mean_reward",
        "secrecy_rate_bps",
        "max_sll_db",
        "energy_j",
        "violations",
        "updates",
        "wall_s",
    ]);
    for (algo, runs) in curves {
        for run in runs {
            for r in &run.records {
                t.push(vec![
                    algo.name().into(),
                    run.config.train.seed.to_string(),
                    r.episode.to_string(),
                    num(r.mean_reward),
                    num(r.secrecy_rate),
                    num(r.max_sll_db),
                    num(r.energy_j),
                    r.violations.to_string(),
                    r.updates.to_string(),
                    num(r.wall_s),
                ])?;
            }
        }
    }
    Ok(t)
}

fn summary_table(summaries: &[(Algo, CurveSummary)]) -> Result<Table> {
    let mut t = Table::new(&[
        "algo",
        "final_reward_mean",
        "final_reward_std",
        "episodes_to_stable_mean",
        "episodes_to_stable_std",
        "last20_range",
        "last20_seed_std",
    ]);
    for (a, s) in summaries {
        t.push(vec![
            a.name().into(),
            num(s.final_reward.0),
            num(s.final_reward.1),
            num(s.stable.0),
            num(s.stable.1),
            num(s.tail.0),
            num(s.tail.1),
        ])?;
    }
    Ok(t)
}

fn printable(summaries: &[(Algo, CurveSummary)]) -> Result<Table> {
    // Episode rewards vary with the ground nodes' paths, so even a policy that cannot learn
    // moves over the tail: the noise floor is the largest tail range of such a policy, and a
    // learner's curve has flattened when it moves no more than that.
    let floor = summaries
        .iter()
        .filter(|(a, _)| !a.learns())
        .map(|(_, s)| s.tail.0)
        .fold(f64::NAN, f64::max);
    let mut t = Table::new(&[
        "algo",
        "final reward (last 10 %)",
        "episodes to stable",
        "last 20 %: range / seed std",
    ]);
    for (a, s) in summaries {
        let flat = match (a.learns(), s.tail.0 <= floor) {
            (false, _) => "no learning: the noise floor",
            (true, true) => "flat",
            (true, false) => "moving",
        };
        t.push(vec![
            a.name().into(),
            pm(s.final_reward.0, s.final_reward.1, 3),
            pm(s.stable.0, s.stable.1, 0),
            format!("{:.3} / {:.3} ({flat})", s.tail.0, s.tail.1),
        ])?;
    }
    Ok(t)
}
