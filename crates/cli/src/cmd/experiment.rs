//! `uavirs experiment NAME`: reproduce one of the paper's figures (docs/model.md §9) through the
//! training service, writing raw CSVs and a PNG into `--out` and printing a short table.

use anyhow::{Context as _, Result};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use uavirs_lab::experiments::context::Context;
use uavirs_lab::experiments::plan::{self, Experiment};
use uavirs_lab::experiments::preset::{Preset, PresetName};
use uavirs_lab::experiments::service::Backend;
use uavirs_lab::experiments::{check_variants, run_one};
use uavirs_rl::config::Algo;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// convergence (Fig. 7), scaling (Fig. 6), irs (Fig. 8), trajectory (Fig. 9), hyper (Fig. 5),
    /// reward (the reward's ranking of scripted policies), ablation (every switch and a
    /// learning-rate sweep of every learner), or all (the five figures).
    #[arg(value_enum)]
    pub name: Experiment,
    /// quick: scaled down (900 updates per run; all five in ~3 min on 2 cores); medium: 16× the
    /// updates (~40 min); paper: the paper's settings.
    #[arg(long, value_enum, default_value = "quick")]
    pub preset: PresetName,
    /// Seeds per configuration (default: the preset's, 2 for quick, 3 for paper).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// Training episodes per run instead of the preset's (everything else stays the preset's;
    /// runs are cached by config, so other budgets get their own runs).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// Results directory (CSVs, PNGs, and the shared run cache under runs/).
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Print the runs to train and the expected wall time, then stop.
    #[arg(long)]
    pub dry_run: bool,
    /// How runs are trained: `service` (`learner serve` with local workers, the real thing)
    /// or `single` (`uavirs train` in one process: the same config and seed give the same
    /// numbers every run, which the service's timing-dependent runs do not; slower). Each
    /// trainer caches its own runs.
    #[arg(long, value_enum, default_value_t = Trainer::Service)]
    pub trainer: Trainer,
    /// Rollout workers inside each `learner serve` (default: the preset's).
    #[arg(long)]
    pub local_workers: Option<usize>,
    /// Stop a training run that takes longer than this many minutes.
    #[arg(long, default_value_t = 600)]
    pub run_timeout_min: u64,
    /// `ablation` only: run just these variants (comma-separated, e.g.
    /// `hmca,hmca-no-gravity,sal`; default: the preset's list). A name is a recipe: an
    /// algorithm, then switches joined by `-` in any order (`sal-geofence-secrecy5-velocity`);
    /// the table's legend lists every switch. Runs are cached, so a later full run reuses them.
    #[arg(long, value_delimiter = ',')]
    pub variants: Vec<String>,
    /// Max-SLL budget of the deterministic evaluation episodes (default: the training
    /// reward's, `fast`, which under-reports R_SL by 1–3 dB for every policy alike; `thorough`
    /// is docs/model.md §2's evaluation budget, ~0.1–0.5 s per slot at 8 UAVs, i.e. minutes per
    /// policy).
    #[arg(long, value_enum)]
    pub eval_sll_budget: Option<super::eval::SllBudgetArg>,
    /// The fused engine's GEMM precision for every run (default: the config's, `fp32`):
    /// `fp32`, `bf16` (AMX or AVX-512-BF16 where the CPU has either, else f32; ≈ 1.2× faster
    /// there) or `bf16-emulated`. Runs are cached per precision.
    #[arg(long, value_parser = ["fp32", "bf16", "bf16-emulated"])]
    pub precision: Option<String>,
    /// Fake the training (plumbing tests only).
    #[arg(long, hide = true)]
    pub synthetic: bool,
}

/// Which trainer `experiment` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Trainer {
    Service,
    Single,
}

pub fn run(args: Args) -> Result<()> {
    let mut preset = Preset::get(args.preset);
    if let Some(episodes) = args.episodes {
        preset.episodes = episodes;
    }
    let seeds = args.seeds.unwrap_or(preset.seeds).max(1);
    preset.seeds = seeds; // so the preset's one-line description states what runs
    let workers = args.local_workers.unwrap_or(preset.local_workers).max(1);
    let timeout = Duration::from_secs(args.run_timeout_min * 60);
    let backend = match args.trainer {
        _ if args.synthetic => Backend::Synthetic,
        Trainer::Service => Backend::service(workers, timeout)?,
        Trainer::Single => Backend::single(timeout)?,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let ctx = Context {
        seeds,
        out: args.out.clone(),
        runs: args.out.join("runs"),
        backend,
        preset,
        variants: args.variants.clone(),
        eval_sll: args.eval_sll_budget.map(Into::into),
        precision: args.precision.as_deref().map(str::parse).transpose()?,
    };
    check_variants(&ctx, args.name)?;
    println!("{}", ctx.preset.describe());
    let configs = plan::distinct(plan::runs(&ctx, args.name));
    announce(
        &ctx,
        &configs,
        args.preset == PresetName::Paper || args.dry_run,
    )?;
    if args.dry_run {
        return Ok(());
    }
    let started = Instant::now();
    let experiments: Vec<Experiment> = match args.name {
        Experiment::All => Experiment::FIVE.to_vec(),
        one => vec![one],
    };
    for e in experiments {
        println!("\n== {e:?} ==");
        let outputs = run_one(&ctx, e)?;
        for p in outputs.csv.iter().chain(&outputs.png) {
            println!("wrote {}", p.display());
        }
    }
    println!(
        "\ndone in {:.1} min",
        started.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}

/// Say how many runs will be trained and, when asked, how long that takes here.
fn announce(ctx: &Context, configs: &[uavirs_rl::config::RunConfig], estimate: bool) -> Result<()> {
    let learning = configs.iter().filter(|c| c.train.algo.learns()).count();
    println!(
        "{} distinct training runs ({} learning, {} without learning), cached under {}",
        configs.len(),
        learning,
        configs.len() - learning,
        ctx.runs.display()
    );
    if estimate {
        let probe = ctx.config(Algo::Hmca, 0);
        let t = plan::measure_update_seconds(&probe, 20)?;
        let hours = plan::estimate_hours(ctx, configs, t);
        println!(
            "measured HMCA update (N_M = 8, hidden {}, batch {}): {:.3} s; \
             {:.0} updates per run → expected training wall time ≈ {:.1} h \
             (sequential runs, updates only)",
            probe.train.hidden,
            probe.train.batch,
            t,
            ctx.preset.updates_per_run(),
            hours
        );
    }
    Ok(())
}
