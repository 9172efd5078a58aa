//! The training curves of one run (`uavirs plot`): reward, secrecy rate, max-SLL and energy
//! against episodes, raw (faint) and as a trailing moving average.

use super::draw::{Corner, Figure, Panel, Series};
use super::records::EpisodeRecord;
use super::stats::{moving_average, smoothing_window};

/// One quantity plotted against episodes: its title, unit text and how to read it.
pub struct Quantity {
    pub title: &'static str,
    pub axis: &'static str,
    pub value: fn(&EpisodeRecord) -> f64,
}

/// The four quantities of the training-curve figure, with the units shown on the axes.
/// Rates in Mbit/s and energy in kJ keep the tick labels short.
pub const QUANTITIES: [Quantity; 4] = [
    Quantity {
        title: "Average episode reward",
        axis: "mean reward per slot and UAV",
        value: |r| r.mean_reward,
    },
    Quantity {
        title: "Secrecy rate",
        axis: "mean secrecy rate (Mbit/s)",
        value: |r| r.secrecy_rate / 1e6,
    },
    Quantity {
        title: "Maximum side-lobe level",
        axis: "mean max SLL (dB)",
        value: |r| r.max_sll_db,
    },
    Quantity {
        title: "Energy",
        axis: "total energy per episode (kJ)",
        value: |r| r.energy_j / 1e3,
    },
];

/// The 2×2 training-curve figure of a run.
pub fn training_figure(title: &str, records: &[EpisodeRecord]) -> Figure {
    let window = smoothing_window(records.len());
    let episodes: Vec<f64> = records.iter().map(|r| r.episode as f64).collect();
    let panels = QUANTITIES
        .iter()
        .map(|q| {
            let raw: Vec<f64> = records.iter().map(q.value).collect();
            let smooth = moving_average(&raw, window);
            Panel {
                title: q.title.into(),
                x_desc: "episode".into(),
                y_desc: q.axis.into(),
                series: vec![
                    Series {
                        name: "per episode".into(),
                        points: zip(&episodes, &raw),
                        faint: true,
                        ..Default::default()
                    },
                    Series {
                        name: format!("moving average ({window} ep.)"),
                        points: zip(&episodes, &smooth),
                        ..Default::default()
                    },
                ],
                legend: Some(Corner::LowerRight),
            }
        })
        .collect();
    Figure {
        title: title.into(),
        rows: 2,
        cols: 2,
        panel_size: (560, 400),
        panels,
    }
}

pub fn zip(xs: &[f64], ys: &[f64]) -> Vec<(f64, f64)> {
    xs.iter().copied().zip(ys.iter().copied()).collect()
}
