//! Evaluation of a policy: the one loop `uavirs eval`, the experiments and the tests fly, and
//! the one way a trained policy comes out of a checkpoint.

use std::path::Path;

use uavirs_env::{EpisodeMetrics, ScenarioConfig, StepOut, VecEnv};

use crate::RlError;
use crate::api::{ActMode, Policy};
use crate::config::RunConfig;

/// Seeds of the experiments' evaluation environments are the training seed plus this, so a
/// policy is never scored on the exact episodes it trained on.
pub const EVAL_SEED_OFFSET: u64 = 1_000_003;

/// The evaluation seed of a run trained with `training_seed` (the experiments' rule).
pub fn eval_seed(training_seed: u64) -> u64 {
    training_seed.wrapping_add(EVAL_SEED_OFFSET)
}

/// What to fly.
#[derive(Debug, Clone, Copy)]
pub struct EvalPlan {
    pub episodes: u64,
    /// Seed of the evaluation environments.
    pub seed: u64,
    /// Environment copies stepped together (at least 1).
    pub copies: usize,
    /// The policy's mean (`Deterministic`) or its distribution.
    pub mode: ActMode,
    /// Threads that step the copies (the numbers do not depend on it).
    pub threads: usize,
}

impl EvalPlan {
    /// `episodes` deterministic episodes with `seed`, on `copies` copies and one thread.
    pub fn deterministic(episodes: u64, seed: u64, copies: usize) -> Self {
        Self {
            episodes,
            seed,
            copies,
            mode: ActMode::Deterministic,
            threads: 1,
        }
    }
}

/// Flies `plan.episodes` episodes of `policy` in `scenario` and returns their metrics, in the
/// order they end. `before_slot` sees the environment before every step (to record paths).
pub fn fly(
    scenario: &ScenarioConfig,
    policy: &mut dyn Policy,
    plan: &EvalPlan,
    before_slot: &mut dyn FnMut(&VecEnv),
) -> Result<Vec<EpisodeMetrics>, RlError> {
    let layout = crate::layout_of(scenario);
    let copies = plan.copies.max(1);
    let mut env = VecEnv::new(scenario, plan.seed, copies)?;
    env.set_threads(plan.threads.max(1));
    env.reset();
    let mut obs = vec![0.0; copies * layout.state_dim];
    let mut actions = vec![0.0; copies * layout.agents * layout.action_dim];
    let mut logp = vec![0.0; copies * layout.agents];
    let mut step = StepOut::new(&env);
    let mut out = Vec::new();
    while (out.len() as u64) < plan.episodes {
        before_slot(&env);
        env.observe(&mut obs);
        policy.act(&obs, copies, plan.mode, &mut actions, &mut logp)?;
        env.step(&actions, &mut step)?;
        out.extend(step.finished.iter().flatten().copied());
    }
    out.truncate(plan.episodes as usize);
    Ok(out)
}

/// [`fly`] with the deterministic action of `policy` in `cfg`'s scenario (the random policy
/// ignores the mode).
pub fn evaluate(
    cfg: &RunConfig,
    policy: &mut dyn Policy,
    episodes: u64,
    seed: u64,
    copies: usize,
) -> Result<Vec<EpisodeMetrics>, RlError> {
    let plan = EvalPlan::deterministic(episodes, seed, copies);
    fly(&cfg.scenario, policy, &plan, &mut |_| {})
}

/// The rollout policy of the checkpoint in `dir` (trained with `cfg`): the learner is
/// restored and its actor weights loaded into a policy.
pub fn trained_policy(cfg: &RunConfig, dir: &Path) -> Result<Box<dyn Policy>, RlError> {
    let layout = crate::layout_of(&cfg.scenario);
    let mut learner = crate::make_learner(cfg, layout)?;
    learner.load(dir)?;
    let mut policy = crate::make_policy(cfg, layout)?;
    policy.load(&learner.export_policy()?)?;
    Ok(policy)
}
