//! `learner`: the training service's learner (`learner serve`) and its health probe.

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Child, Command};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use uavirs_rl::config::{Algo, RunConfig};
use uavirs_service::learner::wal::FsyncPolicy;
use uavirs_service::learner::{self, LearnerOptions};
use uavirs_service::state::Stats;

#[derive(Debug, Parser)]
#[command(
    name = "learner",
    version,
    about = "The uavirs learner: replay, critics, training; serves workers over gRPC"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Serve a training run until its episode budget is reached.
    Serve(ServeArgs),
    /// Exit 0 if the learner at --addr reports SERVING on the gRPC health service.
    Health(HealthArgs),
}

#[derive(Debug, Args)]
struct ServeArgs {
    /// gRPC address to listen on.
    #[arg(long, default_value = "127.0.0.1:50051")]
    listen: SocketAddr,
    /// Address of the Prometheus `/metrics` endpoint (off when absent).
    #[arg(long)]
    metrics_addr: Option<SocketAddr>,
    /// Run config (TOML with [scenario] and [train]); default: the built-in defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Algorithm (overrides the config's train.algo).
    #[arg(long)]
    algo: Option<Algo>,
    /// Run directory: config.toml, metrics.jsonl, checkpoint/, summary.json.
    #[arg(long, default_value = "runs/serve")]
    out: PathBuf,
    /// Continue from the checkpoint in this run directory (starts afresh if there is none).
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Also start this many `worker` processes on loopback.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u16).range(0..=256))]
    local_workers: u16,
    /// Environment copies of each local worker.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..=4096))]
    envs: u16,
    /// Episode budget (default: the config's train.episodes, N_E).
    #[arg(long)]
    episodes: Option<u64>,
    /// Include the replay buffer in checkpoints.
    #[arg(long)]
    save_replay: bool,
    /// Batches the ingest queue holds before backpressure reaches the workers.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..=65536))]
    ingest_queue: u32,
    /// Unacknowledged batches one stream may have read before the learner stops reading it
    /// (bounds each stream's ack queue; keep it at least the workers' in-flight window, 16).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..=65536))]
    ack_window: u32,
    /// Largest gRPC message accepted or sent (MiB); weight publications must fit (2.4 MB at
    /// the paper's sizes).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u16).range(1..=1024))]
    max_message_mb: u16,
    /// TCP connections the gRPC port holds at most; more are closed at once, and so is a
    /// connection silent for 10 s (a worker needs one).
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(1..=65536))]
    max_connections: u32,
    /// Open `Weights` streams at most: one per worker, so raise it for more than 32 workers.
    /// Publications are encoded once and shared, so an unread stream costs ~0.1 MB.
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u32).range(1..=65536))]
    max_weights_streams: u32,
    /// File holding the token every worker must present (give workers the same file). Make
    /// one with `openssl rand -hex 32 > token`. Required to listen beyond loopback.
    #[arg(long, env = "UAVIRS_AUTH_TOKEN_FILE")]
    auth_token_file: Option<PathBuf>,
    /// Serve TLS with this certificate chain (PEM, leaf first); workers then need --tls-ca.
    #[arg(long, env = "UAVIRS_TLS_CERT", requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// The private key (PEM) of --tls-cert.
    #[arg(long, env = "UAVIRS_TLS_KEY", requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// Listen beyond loopback without a token: anyone who reaches the port can feed the run,
    /// end it and download the policy. Only on a network you trust.
    #[arg(long)]
    insecure: bool,
    /// When the write-ahead log of acknowledged batches (RUN/wal/) is fsynced: `always`
    /// before every acknowledgement (survives power loss), `interval` at most 1 s behind, `off`
    /// left to the OS. All three survive a crash of the learner process itself.
    #[arg(long, default_value = "interval", value_parser = parse_fsync)]
    wal_fsync: FsyncPolicy,
    /// What trains and what is simulated (`stand-in`: the protocol test double).
    #[arg(long, default_value = uavirs_service::backend::DEFAULT)]
    backend: String,
}

#[derive(Debug, Args)]
struct HealthArgs {
    #[arg(long, default_value = "127.0.0.1:50051")]
    addr: String,
    #[command(flatten)]
    tls: uavirs_cli::args::TlsClientArgs,
    #[arg(long, default_value_t = 3.0, value_parser = uavirs_cli::args::positive_seconds)]
    timeout_s: f64,
}

fn main() {
    uavirs_cli::logging::init();
    let cli = Cli::parse();
    let result = tokio::runtime::Runtime::new()
        .context("tokio runtime")
        .and_then(|rt| {
            rt.block_on(async {
                match cli.command {
                    Cmd::Serve(a) => serve(a).await,
                    Cmd::Health(a) => health(a).await,
                }
            })
        });
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

async fn health(a: HealthArgs) -> Result<()> {
    let tls = a.tls.load()?;
    uavirs_service::health::check(&a.addr, Duration::from_secs_f64(a.timeout_s), tls.as_ref())
        .await?;
    println!("SERVING");
    Ok(())
}

fn parse_fsync(s: &str) -> Result<FsyncPolicy, String> {
    s.parse()
}

fn load_config(a: &ServeArgs) -> Result<Option<RunConfig>> {
    let Some(path) = &a.config else {
        return Ok(a.algo.map(|algo| {
            let mut c = RunConfig::default();
            c.train.algo = algo;
            c
        }));
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut cfg =
        RunConfig::from_toml_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    if let Some(algo) = a.algo {
        cfg.train.algo = algo;
    }
    Ok(Some(cfg))
}

async fn serve(a: ServeArgs) -> Result<()> {
    let auth_token = a
        .auth_token_file
        .as_deref()
        .map(uavirs_service::auth::read_token)
        .transpose()?;
    if auth_token.is_none() && !a.listen.ip().is_loopback() && !a.insecure {
        bail!(
            "--listen {} is reachable from other hosts: give --auth-token-file (and the same file \
             to every worker), or --insecure to accept anyone",
            a.listen
        );
    }
    let backend = uavirs_service::backend::by_name(&a.backend)?;
    let opts = LearnerOptions {
        listen: a.listen,
        metrics_addr: a.metrics_addr,
        config: load_config(&a)?,
        out: a.out.clone(),
        resume: a.resume.clone(),
        episodes: a.episodes,
        ingest_queue: a.ingest_queue as usize,
        ack_window: a.ack_window as usize,
        max_message_bytes: usize::from(a.max_message_mb) << 20,
        save_replay: a.save_replay,
        connections: uavirs_service::limits::ConnectionLimits {
            max_connections: a.max_connections as usize,
            ..Default::default()
        },
        max_weights_streams: a.max_weights_streams as usize,
        auth_token,
        wal_fsync: a.wal_fsync,
        tls: match (&a.tls_cert, &a.tls_key) {
            (Some(cert), Some(key)) => Some(uavirs_service::tls::ServerTls::from_files(cert, key)?),
            _ => None,
        },
        ..LearnerOptions::default()
    };
    // The connection caps, not the descriptor budget, should bound what clients hold.
    match uavirs_service::limits::raise_fd_limit() {
        Ok(n) => tracing::info!(open_files = n, "file descriptor limit"),
        Err(e) => tracing::warn!(error = %e, "could not read the file descriptor limit"),
    }
    // Before anything slow (resuming loads a checkpoint): a stop during it must be clean.
    let stop = uavirs_cli::args::stop_signal().context("installing signal handlers")?;
    let handle = learner::start(opts, backend, stop).await?;
    eprintln!("learner listening on {}", handle.addr);
    if let Some(m) = handle.metrics_addr {
        eprintln!("metrics on http://{m}/metrics");
    }
    let mut children = spawn_local_workers(&a, handle.addr)?;
    let progress = tokio::spawn(progress_line(handle.stats.clone()));
    let exit = handle.wait().await;
    progress.abort();
    reap(&mut children);
    let exit = exit?;
    eprintln!("learner: {exit:?}");
    Ok(())
}

fn spawn_local_workers(a: &ServeArgs, addr: SocketAddr) -> Result<Vec<Child>> {
    if a.local_workers == 0 {
        return Ok(Vec::new());
    }
    let exe = std::env::current_exe()?.with_file_name("worker");
    if !exe.is_file() {
        bail!(
            "--local-workers needs the `worker` program next to this one ({} is missing)",
            exe.display()
        );
    }
    let target = format!("127.0.0.1:{}", addr.port());
    let envs = a.envs.to_string();
    (0..a.local_workers)
        .map(|i| {
            let mut cmd = Command::new(&exe);
            cmd.args(["--learner-addr", &target, "--envs", &envs])
                .args(["--id", &format!("local-{i}"), "--backend", &a.backend]);
            if let Some(token) = &a.auth_token_file {
                cmd.arg("--auth-token-file").arg(token);
            }
            cmd.spawn()
                .with_context(|| format!("starting {}", exe.display()))
        })
        .collect()
}

/// Waits (bounded) for local workers to exit after the stop signal, then kills stragglers.
fn reap(children: &mut [Child]) {
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    for child in children.iter_mut() {
        loop {
            match child.try_wait() {
                Ok(Some(_)) | Err(_) => break,
                Ok(None) if std::time::Instant::now() >= deadline => {
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(50)),
            }
        }
    }
}

/// A progress line on stderr when it is a terminal.
async fn progress_line(stats: Arc<Stats>) {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return;
    }
    let bar = indicatif::ProgressBar::new(Stats::get(&stats.episode_budget));
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} episodes {msg} [{elapsed_precise}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    loop {
        bar.set_position(Stats::get(&stats.episodes));
        bar.set_message(format!(
            "| v{} | {} updates | replay {} | {} workers | R_sec {:.3e}",
            Stats::get(&stats.policy_version),
            Stats::get(&stats.updates),
            Stats::get(&stats.replay_size),
            stats.workers_connected.load(Ordering::Relaxed),
            stats.last_secrecy_rate.get(),
        ));
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}
