//! `uavirs eval`: run the deterministic (or, with `--sample`, the sampled) policy of a
//! checkpoint (or the random or scripted policy) and print
//! the mean docs/model.md §7 metrics; `--json` prints one JSON object.

use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;
use uavirs_env::config::BudgetName;
use uavirs_rl::api::ActMode;
use uavirs_rl::config::Algo;
use uavirs_rl::critic_check::{CriticCheck, Flown, check_critic};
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
    /// Also check the checkpoint's critic (off-policy learners): on deterministic episodes
    /// flown by the policy, and again by a = 0 (the heuristic under residual control), its
    /// min-over-twins Q at the actions flown against the discounted return that followed
    /// (first half of each episode, the training reward's SLL budget), and whether it rates
    /// the policy's actions above a = 0.
    #[arg(long)]
    pub critic: bool,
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
    #[serde(skip_serializing_if = "Vec::is_empty")]
    critic: Vec<CriticCheck>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        !args.critic || args.checkpoint.is_some(),
        "--critic needs --checkpoint (a trained off-policy learner's critic)"
    );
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
    // The critic learned the training reward, so it is checked on that reward's budget.
    let critic = match &args.checkpoint {
        Some(dir) if args.critic => check_both(&cfg, &uavirs_rl::checkpoint::locate(dir), &args)?,
        _ => Vec::new(),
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
        critic,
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
        for c in &out.critic {
            println!(
                "critic on episodes flown by {} ({} slot-agent pairs): Q {:.2} against return {:.2} (bias {:+.2}, rmse {:.2}, correlation {:.3}); Q(s, π(s)) − Q(s, 0) {:+.3}, π preferred in {:.1} %",
                c.flown,
                c.compared,
                c.mean_q,
                c.mean_return,
                c.bias,
                c.rmse,
                c.correlation,
                c.policy_over_zero,
                100.0 * c.prefers_policy
            );
            println!(
                "  branched at {} (state, agent) pairs: the critic's advantage of π(s) over a = 0 {:+.3}, the true one {:+.3}; the sign agrees in {:.1} % (the first slot's reward difference's: {:.1} %)",
                c.branch_pairs,
                c.branch_predicted,
                c.branch_true,
                100.0 * c.branch_sign_agreement,
                100.0 * c.branch_myopic_agreement
            );
        }
    }
    Ok(())
}

/// The critic check on episodes flown by the policy, then by a = 0.
fn check_both(
    cfg: &uavirs_rl::config::RunConfig,
    dir: &std::path::Path,
    args: &Args,
) -> anyhow::Result<Vec<CriticCheck>> {
    [Flown::Policy, Flown::Zero]
        .into_iter()
        .map(|flown| {
            check_critic(cfg, dir, args.episodes, args.seed, flown)
                .with_context(|| format!("checking the critic of {}", dir.display()))
        })
        .collect()
}
