//! The paper's evaluation (docs/model.md §9, paper §V): reading run directories,
//! statistics over seeds, figures, and one module per experiment.
//!
//! Every training goes through the training service ([`service`]): an experiment writes a
//! run config, spawns `learner serve --local-workers N`, waits for it, and reads the run
//! directory of the shared contract ([`records`]).

pub mod ablation;
pub mod context;
pub mod convergence;
pub mod curves;
pub mod draw;
pub mod evaluate;
pub mod final_eval;
pub mod hyper;
pub mod irs;
pub mod plan;
pub mod preset;
pub mod records;
pub mod reward;
pub mod scaling;
pub mod service;
pub mod stats;
pub mod synthetic;
pub mod table;
pub mod trajectory;

use anyhow::Result;
use context::{Context, Outputs};
use plan::Experiment;

/// Run one experiment (every one but `All`, which is a list of them) and return what it wrote.
pub fn run_one(ctx: &Context, e: Experiment) -> Result<Outputs> {
    match e {
        Experiment::Convergence => convergence::run(ctx),
        Experiment::Scaling => scaling::run(ctx),
        Experiment::Irs => irs::run(ctx),
        Experiment::Trajectory => trajectory::run(ctx),
        Experiment::Hyper => hyper::run(ctx),
        Experiment::Reward => reward::run(ctx),
        Experiment::Ablation => ablation::run(ctx),
        Experiment::All => anyhow::bail!("`all` is not a single experiment"),
    }
}

/// Refuse `ctx.variants` whose names spell no valid run (only `ablation` reads them).
pub fn check_variants(ctx: &Context, e: Experiment) -> Result<()> {
    if e == Experiment::Ablation {
        ablation::configs(ctx)?;
    }
    Ok(())
}
