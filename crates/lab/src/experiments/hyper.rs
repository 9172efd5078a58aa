//! `hyper` (paper Fig. 5, docs/model.md §9 claim 5): HMCA's convergence for learning rates
//! {1e-4, 3e-4, 1e-3} (γ = 0.95) and discount factors {0.9, 0.95, 0.99} (lr = 3e-4); then each
//! setting's final policies flown deterministically (`hyper_final.csv`).

use super::context::{Context, CurveSummary, Outputs};
use super::draw::{Corner, Figure, Panel};
use super::final_eval::{Row, evaluate_runs, tables};
use super::table::{Table, num, pm};
use anyhow::Result;
use uavirs_rl::config::{Algo, RunConfig};

pub const LEARNING_RATES: [f64; 3] = [1e-4, 3e-4, 1e-3];
pub const GAMMAS: [f64; 3] = [0.9, 0.95, 0.99];

/// One swept setting and its curve.
struct Setting {
    parameter: &'static str,
    value: f64,
    curve: CurveSummary,
    /// Its final policies' deterministic evaluation.
    fin: Row,
}

impl Setting {
    fn of(ctx: &Context, parameter: &'static str, value: f64, cfg: &RunConfig) -> Result<Self> {
        let runs = ctx.train_seeds(cfg)?;
        Ok(Setting {
            parameter,
            value,
            curve: CurveSummary::of(&runs),
            fin: evaluate_runs(ctx, &format!("{parameter}={value}"), &runs)?,
        })
    }
}

pub fn run(ctx: &Context) -> Result<Outputs> {
    let base = ctx.config(Algo::Hmca, 0);
    let mut settings = Vec::new();
    for lr in LEARNING_RATES {
        let mut cfg = base.clone();
        cfg.train.lr = Some(lr);
        settings.push(Setting::of(ctx, "lr", lr, &cfg)?);
    }
    for gamma in GAMMAS {
        let mut cfg = base.clone();
        cfg.train.gamma = gamma;
        settings.push(Setting::of(ctx, "gamma", gamma, &cfg)?);
    }
    let mut raw = Table::new(&[
        "parameter",
        "value",
        "episode",
        "reward_ma_mean",
        "reward_ma_std",
    ]);
    let mut summary = Table::new(&[
        "parameter",
        "value",
        "final_reward_mean",
        "final_reward_std",
        "episodes_to_stable_mean",
        "episodes_to_stable_std",
    ]);
    let mut printed = Table::new(&["parameter", "value", "final reward", "episodes to stable"]);
    for s in &settings {
        for (i, e) in s.curve.episodes.iter().enumerate() {
            raw.push(vec![
                s.parameter.into(),
                num(s.value),
                num(*e),
                num(s.curve.band.mean[i]),
                num(s.curve.band.std[i]),
            ])?;
        }
        let (f, st) = (s.curve.final_reward, s.curve.stable);
        summary.push(vec![
            s.parameter.into(),
            num(s.value),
            num(f.0),
            num(f.1),
            num(st.0),
            num(st.1),
        ])?;
        printed.push(vec![
            s.parameter.into(),
            num(s.value),
            pm(f.0, f.1, 3),
            pm(st.0, st.1, 0),
        ])?;
    }
    let panel = |parameter: &str, title: &str| Panel {
        title: title.into(),
        x_desc: "episode".into(),
        y_desc: "mean reward per slot and UAV (moving average)".into(),
        series: settings
            .iter()
            .filter(|s| s.parameter == parameter)
            .enumerate()
            .map(|(i, s)| s.curve.series(&format!("{parameter} = {}", s.value), i))
            .collect(),
        legend: Some(Corner::LowerRight),
    };
    let figure = Figure {
        title: format!(
            "HMCA hyper-parameters ({} seed(s), {:?} preset)",
            ctx.seeds, ctx.preset.name
        ),
        rows: 1,
        cols: 2,
        panel_size: (640, 480),
        panels: vec![
            panel("lr", "Learning rate (γ = 0.95)"),
            panel("gamma", "Discount factor γ (lr = 3e-4)"),
        ],
    };
    let finals: Vec<&Row> = settings.iter().map(|s| &s.fin).collect();
    let (final_raw, final_summary, final_printed) = tables("setting", &finals)?;
    let csv = ctx.out.join("hyper.csv");
    let csv_summary = ctx.out.join("hyper_summary.csv");
    let csv_final = ctx.out.join("hyper_final.csv");
    let csv_final_summary = ctx.out.join("hyper_final_summary.csv");
    let png = ctx.out.join("hyper.png");
    raw.write_csv(&csv)?;
    summary.write_csv(&csv_summary)?;
    final_raw.write_csv(&csv_final)?;
    final_summary.write_csv(&csv_final_summary)?;
    figure.save(&png)?;
    println!("{}", printed.to_text());
    println!("Final policies, deterministic evaluation (mean ± std over seeds):");
    println!("{}", final_printed.to_text());
    Ok(Outputs {
        csv: vec![csv, csv_summary, csv_final, csv_final_summary],
        png: vec![png],
    })
}
