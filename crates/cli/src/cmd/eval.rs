//! `uavirs eval`: run the deterministic (or, with `--sample`, the sampled) policy of a
//! checkpoint (or the random or scripted policy) and print
//! the mean docs/model.md §7 metrics; `--json` prints one JSON object.

use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;
use uavirs_env::config::BudgetName;
use uavirs_rl::api::ActMode;
use uavirs_rl::config::Algo;
use uavirs_rl::evaluation::{EvalPlan, fly, trained_policy};
use uavirs_rl::run_dir::MeanMetrics;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A checkpoint directory (DIR/checkpoint of a run, or the run directory itself).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Evaluate this algorithm without a checkpoint (`random` or `heuristic`, which learn
    /// nothing).
    #[arg(long)]
    pub algo: Option<String>,
    /// Scenario/run config for `--algo random|heuristic` (default: the embedded one).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, default_value_t = 10)]
    pub episodes: u64,
    /// Evaluation seed (independent of the training seed).
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
    /// Environment copies stepped together.
    #[arg(long, default_value_t = 1)]
    pub envs: usize,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Max-SLL estimator budget for the per-slot metrics: `thorough` (docs/model.md §2's evaluation
    /// budget, within 0.5 dB of a dense search; ~0.1–0.5 s per slot at 8 UAVs) or `fast`
    /// (the training reward's budget; under-reports R_SL by 1–3 dB, ~0.03 ms per slot).
    #[arg(long, value_enum, default_value_t = SllBudgetArg::Thorough)]
    pub sll_budget: SllBudgetArg,
    /// Also write the result to this file (JSON).
    #[arg(long)]
    pub write: Option<PathBuf>,
    /// Sample the actions from the trained policy's distribution (as in training at its end:
    /// no gravity, progress 1) instead of taking its deterministic mean. Tells what the
    /// policy's mean does from what its distribution does.
    #[arg(long)]
    pub sample: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SllBudgetArg {
    Fast,
    Thorough,
}

impl From<SllBudgetArg> for BudgetName {
    fn from(b: SllBudgetArg) -> Self {
        match b {
            SllBudgetArg::Fast => BudgetName::Fast,
            SllBudgetArg::Thorough => BudgetName::Thorough,
        }
    }
}

#[derive(Debug, Serialize)]
struct EvalOut {
    algo: String,
    policy_version: u64,
    seed: u64,
    #[serde(flatten)]
    metrics: MeanMetrics,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (cfg, mut policy) = match (&args.checkpoint, &args.algo) {
        (Some(dir), _) => {
            let dir = uavirs_rl::checkpoint::locate(dir);
            let cfg = super::train::load_config(
                Some(&dir.join(uavirs_rl::run_dir::CONFIG_FILE)),
                None,
                None,
                None,
            )?;
            let policy = trained_policy(&cfg, &dir)
                .with_context(|| format!("loading checkpoint {}", dir.display()))?;
            (cfg, policy)
        }
        (None, Some(algo)) => {
            let algo: Algo = algo.parse()?;
            anyhow::ensure!(
                !algo.learns(),
                "--algo {algo} needs --checkpoint (only random and heuristic evaluate without one)"
            );
            let cfg =
                super::train::load_config(args.config.as_deref(), Some(algo.name()), None, None)?;
            let policy = uavirs_rl::make_policy(&cfg, uavirs_rl::layout_of(&cfg.scenario))?;
            (cfg, policy)
        }
        (None, None) => anyhow::bail!("give --checkpoint DIR, or --algo random|heuristic"),
    };
    // The policy was trained on the fast budget's reward; evaluation reports R_SL (and the
    // reward, which contains it) with the budget asked for, thorough by default (docs/model.md §2).
    let mut cfg = cfg;
    cfg.scenario.sll.reward_budget = args.sll_budget.into();
    let mode = if args.sample {
        ActMode::Explore { progress: 1.0 }
    } else {
        ActMode::Deterministic
    };
    let plan = EvalPlan {
        mode,
        ..EvalPlan::deterministic(args.episodes, args.seed, args.envs)
    };
    let episodes = fly(&cfg.scenario, policy.as_mut(), &plan, &mut |_| {})?;
    let out = EvalOut {
        algo: cfg.train.algo.name().to_string(),
        policy_version: policy.version(),
        seed: args.seed,
        metrics: MeanMetrics::of(&episodes),
    };
    let json = serde_json::to_string(&out)?;
    if let Some(path) = &args.write {
        std::fs::write(path, &json).with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        println!("{json}");
    } else {
        let m = &out.metrics;
        println!(
            "{} (policy version {}), {} episodes, seed {}:\n  secrecy rate {:.4} Mbit/s\n  max SLL {:.3} ({:.2} dB)\n  energy {:.1} J per episode\n  violations {:.2} per episode\n  mean reward {:.4}",
            out.algo,
            out.policy_version,
            m.episodes,
            out.seed,
            m.secrecy_rate / 1e6,
            m.max_sll,
            m.max_sll_db,
            m.energy_j,
            m.violations,
            m.mean_reward
        );
    }
    Ok(())
}
