//! What every experiment shares: the preset, the seeds, where results go, how runs are
//! trained, and the learning-curve summary used by `convergence` and `hyper`.

use super::draw::Series;
use super::preset::Preset;
use super::records::tail_mean;
use super::service::{self, Backend, TrainedRun};
use super::stats::{
    Band, STABLE_TOLERANCE, episodes_to_stable, mean_std, moving_average, smoothing_window,
};
use anyhow::Result;
use std::path::PathBuf;
use uavirs_rl::config::{Algo, RunConfig};

pub struct Context {
    pub preset: Preset,
    pub seeds: u64,
    /// Figures and CSVs of the experiment go here.
    pub out: PathBuf,
    /// Shared run cache (see [`service`]).
    pub runs: PathBuf,
    pub backend: Backend,
    /// `ablation` only: the variants to run (empty: all).
    pub variants: Vec<String>,
    /// The max-SLL budget of the evaluation episodes (`None`: the run's own reward budget,
    /// `fast` at every preset; `thorough` costs 0.1–0.5 s per slot at 8 UAVs).
    pub eval_sll: Option<uavirs_env::config::BudgetName>,
    /// The fused engine's GEMM precision of every run (`None`: the config default, fp32);
    /// variants that set their own keep it.
    pub precision: Option<uavirs_rl::config::Precision>,
}

/// Files an experiment wrote (the test checks each of them).
#[derive(Debug, Clone, Default)]
pub struct Outputs {
    pub csv: Vec<PathBuf>,
    pub png: Vec<PathBuf>,
}

impl Context {
    /// The preset's run config for `algo` and `seed` (scenario and the rest at the defaults of
    /// docs/model.md).
    pub fn config(&self, algo: Algo, seed: u64) -> RunConfig {
        let mut cfg = self.preset.run_config();
        cfg.train.algo = algo;
        cfg.train.seed = seed;
        if let Some(p) = self.precision {
            cfg.train.precision = p;
        }
        cfg
    }

    pub fn train(&self, cfg: &RunConfig) -> Result<TrainedRun> {
        service::train(&self.backend, &self.runs, cfg)
    }

    /// Train `cfg` once per seed (the seed of `cfg` is replaced).
    pub fn train_seeds(&self, cfg: &RunConfig) -> Result<Vec<TrainedRun>> {
        self.train_seeds_up_to(cfg, self.seeds)
    }

    /// Train `cfg` for seeds 0..min(n, --seeds).
    pub fn train_seeds_up_to(&self, cfg: &RunConfig, n: u64) -> Result<Vec<TrainedRun>> {
        (0..self.seeds.min(n))
            .map(|seed| {
                let mut c = cfg.clone();
                c.train.seed = seed;
                self.train(&c)
            })
            .collect()
    }
}

/// The share of the episodes over which a curve must have flattened.
pub const FLAT_TAIL: f64 = 0.2;

/// A configuration's learning curve over seeds and its convergence figures.
#[derive(Debug, Clone)]
pub struct CurveSummary {
    pub episodes: Vec<f64>,
    /// Moving average of the reward, mean and spread over seeds.
    pub band: Band,
    /// Mean over the last 10 % of episodes, per seed.
    pub final_reward: (f64, f64),
    /// Episodes to stable ([`episodes_to_stable`] of each seed's moving average).
    pub stable: (f64, f64),
    /// The mean curve's range over the last 20 % of episodes and the seed spread there
    /// ([`Band::tail_drift`]); `convergence` calls a learner's curve flat when its range is at
    /// most that of a policy that does not learn (the episodes' own noise).
    pub tail: (f64, f64),
}

impl CurveSummary {
    pub fn of(runs: &[TrainedRun]) -> CurveSummary {
        let smoothed: Vec<Vec<f64>> = runs
            .iter()
            .map(|r| {
                let raw: Vec<f64> = r.records.iter().map(|e| e.mean_reward).collect();
                moving_average(&raw, smoothing_window(raw.len()))
            })
            .collect();
        let band = Band::across(&smoothed);
        let episodes = (0..band.mean.len()).map(|e| e as f64).collect();
        let finals = runs
            .iter()
            .filter_map(|r| tail_mean(&r.records))
            .map(|t| t.mean_reward);
        let stables = smoothed
            .iter()
            .filter_map(|s| episodes_to_stable(s, STABLE_TOLERANCE))
            .map(|e| e as f64);
        CurveSummary {
            episodes,
            tail: band.tail_drift(FLAT_TAIL),
            band,
            final_reward: mean_std(finals.collect::<Vec<_>>().into_iter()),
            stable: mean_std(stables.collect::<Vec<_>>().into_iter()),
        }
    }

    /// The curve as a plotted series with its ± one-std band.
    pub fn series(&self, name: &str, color: usize) -> Series {
        let points = self
            .episodes
            .iter()
            .copied()
            .zip(self.band.mean.iter().copied())
            .collect();
        let band = self
            .episodes
            .iter()
            .zip(self.band.lower().into_iter().zip(self.band.upper()))
            .map(|(&x, (lo, hi))| (x, lo, hi))
            .collect();
        Series {
            name: name.into(),
            points,
            band,
            color,
            ..Default::default()
        }
    }
}

impl Context {
    /// The trained policy of a run (load it once, evaluate it in many scenarios).
    pub fn policy(&self, run: &TrainedRun) -> Result<Box<dyn uavirs_rl::api::Policy>> {
        super::evaluate::load_policy(&run.config, &run.checkpoint())
    }

    /// Deterministic evaluation of `policy` (trained in `run`) in `scenario` (the training
    /// scenario or a variant of it), over the preset's number of evaluation episodes.
    pub fn evaluate(
        &self,
        run: &TrainedRun,
        policy: &mut dyn uavirs_rl::api::Policy,
        scenario: &uavirs_env::ScenarioConfig,
        record: bool,
    ) -> Result<(
        Vec<uavirs_env::EpisodeMetrics>,
        Vec<super::evaluate::Trajectory>,
    )> {
        let mut scenario = scenario.clone();
        if let Some(budget) = self.eval_sll {
            scenario.sll.reward_budget = budget;
        }
        super::evaluate::evaluate(
            policy,
            &scenario,
            self.preset.eval_episodes,
            run.config.train.seed,
            record,
        )
    }
}
