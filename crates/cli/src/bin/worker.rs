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
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..=4096))]
    envs: u16,
    /// Stable worker name: a restarted worker with the same name resumes its sequence numbers.
    #[arg(long)]
    id: Option<String>,
    /// File holding the learner's token (the learner's --auth-token-file).
    #[arg(long, env = "UAVIRS_AUTH_TOKEN_FILE")]
    auth_token_file: Option<PathBuf>,
    #[command(flatten)]
    tls: uavirs_cli::args::TlsClientArgs,
    /// Refuse to run unless the learner's run config is exactly this one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Slots per batch (a slot is K transitions).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..=4096))]
    batch_slots: u16,
    /// Unacknowledged batches in flight, at most.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u16).range(1..=4096))]
    max_in_flight: u16,
    /// Longest reconnect back-off (seconds, more than 0).
    #[arg(long, default_value_t = 2.0, value_parser = uavirs_cli::args::positive_seconds)]
    backoff_max_s: f64,
    /// On SIGTERM, how long to try delivering queued batches (seconds).
    #[arg(long, default_value_t = 5.0, value_parser = uavirs_cli::args::seconds)]
    flush_timeout_s: f64,
    /// While the learner says another live process holds --id, how long to keep asking
    /// before giving up (seconds): a restarted worker's old connection can take the learner
    /// a keepalive timeout (~30 s) to notice.
    #[arg(long, default_value_t = 60.0, value_parser = uavirs_cli::args::seconds)]
    name_wait_s: f64,
    /// Largest gRPC message (MiB).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u16).range(1..=1024))]
    max_message_mb: u16,
    #[arg(long, default_value = uavirs_service::backend::DEFAULT)]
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
    if cli.backoff_max_s < WorkerOptions::default().backoff_initial.as_secs_f64() {
        anyhow::bail!("--backoff-max-s must be at least the initial back-off, 0.1 s");
    }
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
    let auth_token = cli
        .auth_token_file
        .as_deref()
        .map(uavirs_service::auth::read_token)
        .transpose()?;
    let defaults = WorkerOptions::default();
    let opts = WorkerOptions {
        learner_addr: cli.learner_addr,
        envs: usize::from(cli.envs),
        name: cli.id,
        config,
        batch_slots: usize::from(cli.batch_slots),
        max_in_flight: usize::from(cli.max_in_flight),
        backoff_max: Duration::from_secs_f64(cli.backoff_max_s),
        flush_timeout: Duration::from_secs_f64(cli.flush_timeout_s),
        name_wait: Duration::from_secs_f64(cli.name_wait_s),
        auth_token,
        tls: cli.tls.load()?,
        max_message_bytes: usize::from(cli.max_message_mb) << 20,
        protocol_version: cli.protocol_version.unwrap_or(defaults.protocol_version),
        ..defaults
    };
    let backend = uavirs_service::backend::by_name(&cli.backend)?;
    let stop = uavirs_cli::args::stop_signal().context("installing signal handlers")?;
    Ok(worker::run(opts, backend, stop).await?)
}
