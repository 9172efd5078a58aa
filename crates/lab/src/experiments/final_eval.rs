//! The final policy of a run flown deterministically on its evaluation episodes, and the
//! figures every experiment that compares methods reports for it (one row per method, mean ±
//! std over seeds, a seed's value being the mean over its evaluation episodes).

use super::context::Context;
use super::evaluate::{Trajectory, summarise};
use super::service::TrainedRun;
use super::stats::mean_std;
use super::table::{Table, num, pm};
use super::trajectory::centre_distance;
use anyhow::Result;
use std::borrow::Borrow;
use uavirs_env::EpisodeMetrics;
use uavirs_rl::config::RunConfig;

/// One seed's figures, in the order of `COLUMNS`.
pub type Figures = [f64; 11];

pub const COLUMNS: [&str; 11] = [
    "reward",
    "secrecy_mbps",
    "max_sll_db",
    "energy_kj",
    "violations_pct",
    "irs_distance_m",
    "altitude_m",
    "spread_m",
    "weight",
    "speed_mps",
    "near_hover_pct",
];

/// `COLUMNS` as a reader sees them.
const SHOWN: [&str; 11] = [
    "reward",
    "secrecy (Mbit/s)",
    "max SLL (dB)",
    "energy (kJ)",
    "% UAV-slots in violation",
    "centre→IRS (m)",
    "altitude (m)",
    "spread (m)",
    "I_m",
    "speed (m/s)",
    "% UAV-slots near hover",
];

/// Decimal places of each column in the printed table.
const DIGITS: [usize; 11] = [3, 2, 2, 1, 1, 1, 1, 1, 2, 1, 1];

/// A method's evaluation, per seed.
pub struct Row {
    pub name: String,
    pub seeds: Vec<Figures>,
}

/// Every seed's run of a method, evaluated deterministically (the same evaluation episodes
/// for every method of a seed).
pub fn evaluate_runs(ctx: &Context, name: &str, runs: &[TrainedRun]) -> Result<Row> {
    let mut seeds = Vec::new();
    for run in runs {
        let mut policy = ctx.policy(run)?;
        let (eps, paths) = ctx.evaluate(run, policy.as_mut(), &run.config.scenario, true)?;
        seeds.push(figures(&run.config, &eps, &paths));
    }
    Ok(Row {
        name: name.to_string(),
        seeds,
    })
}

impl Row {
    /// Mean ± std over seeds of every column, formatted.
    pub fn cells(&self) -> Vec<String> {
        (0..COLUMNS.len())
            .map(|i| {
                let (m, s) = self.mean_std(i);
                pm(m, s, DIGITS[i])
            })
            .collect()
    }

    /// Mean and std over seeds of column `i`.
    pub fn mean_std(&self, i: usize) -> (f64, f64) {
        mean_std(self.seeds.iter().map(|f| f[i]))
    }
}

/// The tables of a set of rows: raw (one line per seed), summary (mean and std columns) and
/// printed (mean ± std); `key` names the first column (`variant`, `algo`).
pub fn tables<R: Borrow<Row>>(key: &str, rows: &[R]) -> Result<(Table, Table, Table)> {
    let raw_header: Vec<&str> = [key, "seed"].into_iter().chain(COLUMNS).collect();
    let mut raw = Table::new(&raw_header);
    let mut summary_header = vec![key.to_string()];
    for c in COLUMNS {
        summary_header.push(format!("{c}_mean"));
        summary_header.push(format!("{c}_std"));
    }
    let header: Vec<&str> = summary_header.iter().map(String::as_str).collect();
    let mut summary = Table::new(&header);
    let printed_header: Vec<&str> = [key].into_iter().chain(SHOWN).collect();
    let mut printed = Table::new(&printed_header);
    for r in rows.iter().map(Borrow::borrow) {
        for (seed, f) in r.seeds.iter().enumerate() {
            let mut line = vec![r.name.clone(), seed.to_string()];
            line.extend(f.iter().map(|&x| num(x)));
            raw.push(line)?;
        }
        let mut line = vec![r.name.clone()];
        for i in 0..COLUMNS.len() {
            let (m, s) = r.mean_std(i);
            line.push(num(m));
            line.push(num(s));
        }
        summary.push(line)?;
        let mut shown = vec![r.name.clone()];
        shown.extend(r.cells());
        printed.push(shown)?;
    }
    Ok((raw, summary, printed))
}

/// The figures of one seed's evaluation episodes. The next four describe the array the swarm
/// flies, averaged over every slot: the horizontal distance from the swarm centre to the IRS
/// (model §9 claim 4: the UAVs should drift towards the IRS), the UAVs' altitude, their mean
/// distance from the swarm centre (the array's size) and their transmit weight I_m. The last
/// two say where the energy goes: the UAVs' mean speed over each slot's move, and the share
/// of UAV-slots flown below [`NEAR_HOVER_MPS`] (within 3 % of hover power, the most costly).
fn figures(cfg: &RunConfig, eps: &[EpisodeMetrics], paths: &[Trajectory]) -> Figures {
    let m = |f: fn(&EpisodeMetrics) -> f64| summarise(eps, f).0;
    let uav_slots = (cfg.scenario.num_uavs() * cfg.scenario.episode.slots) as f64;
    let (speed, near_hover) = speed_figures(paths, cfg.scenario.episode.dt);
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
        speed,
        near_hover,
    ]
}

/// Mean speed and % of moves below [`NEAR_HOVER_MPS`], in one pass over the moves.
fn speed_figures(paths: &[Trajectory], dt: f64) -> (f64, f64) {
    let (sum, slow, n) = speeds(paths, dt).fold((0.0, 0usize, 0usize), |(s, k, n), v| {
        (s + v, k + usize::from(v < NEAR_HOVER_MPS), n + 1)
    });
    let n = n.max(1) as f64;
    (sum / n, 100.0 * slow as f64 / n)
}

/// Below this speed a rotary-wing UAV of model §5 draws within 3 % of its hover power
/// (163 W at 2 m/s against P(0) = 168.5 W; 126 W at v_me = 10.2 m/s).
pub const NEAR_HOVER_MPS: f64 = 2.0;

/// Every UAV's speed over every recorded slot-to-slot move of every path.
fn speeds(paths: &[Trajectory], dt: f64) -> impl Iterator<Item = f64> + '_ {
    paths.iter().flat_map(move |p| {
        p.uavs.windows(2).flat_map(move |w| {
            w[0].iter().zip(&w[1]).map(move |(a, b)| {
                let d: [f64; 3] = std::array::from_fn(|k| b[k] - a[k]);
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() / dt
            })
        })
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speeds_are_each_uav_s_moves_over_the_slot_length() {
        let path = Trajectory {
            uavs: vec![
                vec![[0.0, 0.0, 80.0], [10.0, 0.0, 80.0]],
                vec![[3.0, 4.0, 80.0], [10.0, 0.0, 80.0]],
                vec![[3.0, 4.0, 82.0], [10.0, 1.0, 80.0]],
            ],
            user: vec![],
            eavesdroppers: vec![],
            weights: vec![],
        };
        let got: Vec<f64> = speeds(std::slice::from_ref(&path), 0.5).collect();
        assert_eq!(got, vec![10.0, 0.0, 4.0, 2.0]);
    }

    #[test]
    fn the_spread_of_a_swarm_is_its_mean_distance_from_the_centre() {
        let uavs = [[0.0, 0.0, 80.0], [6.0, 8.0, 80.0]];
        assert!((swarm_spread(&uavs) - 5.0).abs() < 1e-12);
        assert_eq!(swarm_spread(&[[1.0, 2.0, 3.0]]), 0.0);
    }
}
