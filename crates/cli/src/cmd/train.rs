//! `uavirs train`: train one algorithm in a single process with a progress bar, writing the run
//! directory (config.toml, metrics.jsonl, checkpoint/, summary.json); `--resume` continues it.

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use uavirs_rl::config::{Algo, RunConfig};
use uavirs_rl::trainer::{Trainer, TrainerOptions};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Algorithm: hmca, masac, maddpg, mappo, sal, random, heuristic, or es (evolution
    /// strategies, beyond the paper) (default: the config's).
    #[arg(long)]
    pub algo: Option<String>,
    /// Run configuration TOML with [scenario] and [train] tables (default: the embedded one,
    /// see `uavirs config`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Training episodes N_E (also the gravity schedule's denominator).
    #[arg(long)]
    pub episodes: Option<u64>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run directory (default: runs/<algo>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run in --out from its checkpoint (its config.toml; --episodes may extend it).
    #[arg(long)]
    pub resume: bool,
    /// Environment copies stepped together.
    #[arg(long, default_value_t = 1)]
    pub envs: usize,
    /// Also store the replay buffer in checkpoints (large).
    #[arg(long)]
    pub checkpoint_replay: bool,
    /// Threads that fly an evolution strategy's members (`--algo es`; the result does not
    /// depend on it). The other learners step their copies on one thread.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// No progress bar; print one line per episode instead.
    #[arg(long)]
    pub quiet: bool,
}

/// The run config from `--config` (or the default) with the command-line overrides.
pub fn load_config(
    path: Option<&std::path::Path>,
    algo: Option<&str>,
    episodes: Option<u64>,
    seed: Option<u64>,
) -> anyhow::Result<RunConfig> {
    let mut cfg = match path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            RunConfig::from_toml_str(&text).with_context(|| format!("parsing {}", p.display()))?
        }
        None => RunConfig::default(),
    };
    if let Some(a) = algo {
        cfg.train.algo = a.parse::<Algo>()?;
    }
    if let Some(e) = episodes {
        cfg.train.episodes = e;
    }
    if let Some(s) = seed {
        cfg.train.seed = s;
    }
    cfg.validate()?;
    Ok(cfg)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // candle gains nothing from a second thread at these sizes (docs/notes/rl.md): pin to one
    // unless the user chose otherwise.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        uavirs_lab::bench::update::pin_threads(1);
    }
    uavirs_rl::tune_allocator();
    let cfg = if args.resume {
        let out = args.out.as_ref().context("--resume needs --out DIR")?;
        let path = uavirs_rl::checkpoint::locate(out).join(uavirs_rl::run_dir::CONFIG_FILE);
        let cfg = load_config(Some(&path), None, args.episodes, None)?;
        if let Some(a) = &args.algo {
            anyhow::ensure!(
                a.parse::<Algo>()? == cfg.train.algo,
                "the run in {} trains {}, not {a}",
                out.display(),
                cfg.train.algo
            );
        }
        cfg
    } else {
        load_config(
            args.config.as_deref(),
            args.algo.as_deref(),
            args.episodes,
            args.seed,
        )?
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(cfg.train.algo.name()));
    let total = cfg.train.episodes;
    let mut trainer = Trainer::new(
        cfg,
        TrainerOptions {
            out: Some(out.clone()),
            copies: args.envs,
            checkpoint_replay: args.checkpoint_replay,
            resume: args.resume,
            threads: args.threads,
        },
    )?;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(ProgressStyle::with_template(
        "{bar:30} {pos}/{len} ep  {msg}  [{elapsed_precise} < {eta_precise}]",
    )?);
    bar.set_position(trainer.episodes_done());
    let quiet = args.quiet;
    let summary = trainer.run(&mut |r, p| {
        let msg = format!(
            "reward {:.3}  R_sec {:.2} Mbit/s  SLL {:.1} dB  E {:.0} J  viol {}  {:.1} upd/s",
            r.mean_reward,
            r.secrecy_rate / 1e6,
            r.max_sll_db,
            r.energy_j,
            r.violations,
            p.updates_per_s
        );
        if quiet {
            println!("episode {} {msg}", r.episode);
        } else {
            bar.set_position(p.episodes_done);
            bar.set_message(msg);
        }
    })?;
    bar.finish();
    let m = &summary.last_10pct;
    println!(
        "{}: {} episodes, {} updates in {:.1} s; last 10 %: reward {:.3}, secrecy {:.3} Mbit/s, max SLL {:.2} dB, energy {:.0} J, violations {:.2}",
        summary.algo,
        summary.episodes,
        summary.updates,
        summary.wall_s,
        m.mean_reward,
        m.secrecy_rate / 1e6,
        m.max_sll_db,
        m.energy_j,
        m.violations
    );
    println!("run directory: {}", out.display());
    Ok(())
}
