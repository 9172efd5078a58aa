//! `uavirs plot RUN_DIR`: draw the training curves of a run directory (finished or still
//! training) as one 2×2 PNG: reward, secrecy rate, max-SLL and energy against episodes.

use anyhow::{Result, bail};
use std::path::PathBuf;
use uavirs_lab::experiments::{curves, records};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A run directory written by `uavirs train` or `learner serve` (reads its metrics.jsonl).
    pub run_dir: PathBuf,
    /// Output PNG (default: RUN_DIR/curves.png).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let episodes = records::read_metrics(&args.run_dir)?;
    if episodes.is_empty() {
        bail!(
            "{} has no finished episode yet",
            args.run_dir.join(records::METRICS_FILE).display()
        );
    }
    let algo = episodes.last().map(|r| r.algo.clone()).unwrap_or_default();
    let title = format!(
        "{} — {} episodes ({})",
        args.run_dir.display(),
        episodes.len(),
        if algo.is_empty() { "?" } else { &algo }
    );
    let out = args.out.unwrap_or_else(|| args.run_dir.join("curves.png"));
    curves::training_figure(&title, &episodes).save(&out)?;
    println!("wrote {}", out.display());
    Ok(())
}
