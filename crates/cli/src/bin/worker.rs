//! `worker`: K environment copies acting on the learner's latest weights.

use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;
use std::time::Duration;
use uavirs_rl::config::RunConfig;
use uavirs_service::worker::{self, WorkerExit, WorkerOptions};

#[derive(Debug, Parser)]
#[command(
    name = "worker",
    version,
    about = "A uavirs rollout worker: steps K environments, streams transitions to a learner"
)]
struct Cli {
    /// The learner's gRPC address (host:port).
    #[arg(long)]
    learner_addr: String,
    /// Environment copies (K).
    #[arg(long, default_value_t = 4)]
    envs: usize,
    /// Stable worker name: a restarted worker with the same name resumes its sequence numbers.
    #[arg(long)]
    id: Option<String>,
    /// Refuse to run unless the learner's run config is exactly this one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Slots per batch (a slot is K transitions).
    #[arg(long, default_value_t = 4)]
    batch_slots: usize,
    /// Unacknowledged batches in flight, at most.
    #[arg(long, default_value_t = 16)]
    max_in_flight: usize,
    /// Longest reconnect back-off (seconds).
    #[arg(long, default_value_t = 2.0)]
    backoff_max_s: f64,
    /// On SIGTERM, how long to try delivering queued batches (seconds).
    #[arg(long, default_value_t = 5.0)]
    flush_timeout_s: f64,
    /// Largest gRPC message (MiB).
    #[arg(long, default_value_t = 64)]
    max_message_mb: usize,
    #[arg(long, default_value = uavirs_service::backends::DEFAULT)]
    backend: String,
    /// Announce this protocol version instead of ours (for testing refusals).
    #[arg(long, hide = true)]
    protocol_version: Option<u32>,
}

fn main() {
    uavirs_cli::logging::init();
    let cli = Cli::parse();
    let result = tokio::runtime::Runtime::new()
        .context("tokio runtime")
        .and_then(|rt| rt.block_on(run(cli)));
    match result {
        Ok(exit) => eprintln!("worker: {exit:?}"),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}

async fn run(cli: Cli) -> Result<WorkerExit> {
    let config = match &cli.config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Some(
                RunConfig::from_toml_str(&text)
                    .with_context(|| format!("parsing {}", p.display()))?,
            )
        }
        None => None,
    };
    let defaults = WorkerOptions::default();
    let opts = WorkerOptions {
        learner_addr: cli.learner_addr,
        envs: cli.envs.max(1),
        name: cli.id,
        config,
        batch_slots: cli.batch_slots,
        max_in_flight: cli.max_in_flight,
        backoff_max: Duration::from_secs_f64(cli.backoff_max_s),
        flush_timeout: Duration::from_secs_f64(cli.flush_timeout_s),
        max_message_bytes: cli.max_message_mb << 20,
        protocol_version: cli.protocol_version.unwrap_or(defaults.protocol_version),
        ..defaults
    };
    let backend = uavirs_service::backends::by_name(&cli.backend)?;
    Ok(worker::run(opts, backend, stop_signal()).await?)
}

/// Resolves on SIGTERM or SIGINT.
async fn stop_signal() {
    let Ok(mut term) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
    else {
        let _ = tokio::signal::ctrl_c().await;
        return;
    };
    tokio::select! {
        _ = term.recv() => {}
        _ = tokio::signal::ctrl_c() => {}
    }
}
