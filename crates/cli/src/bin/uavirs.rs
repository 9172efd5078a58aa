//! `uavirs`: simulate, check physics, train, evaluate, benchmark and plot.

use clap::{Parser, Subcommand};
use uavirs_cli::cmd;

#[derive(Debug, Parser)]
#[command(
    name = "uavirs",
    version,
    about = "UAV-swarm virtual antenna array + IRS secure communications: physics, training, evaluation",
    long_about = "uavirs trains a UAV swarm (a virtual antenna array aimed at an intelligent \
reflecting surface) to keep a link to a moving ground user secret from eavesdroppers, \
following arXiv 2510.22117. Run `uavirs <command> --help` for each command."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run one simulated episode with a random policy and print per-slot metrics.
    Simulate(cmd::simulate::Args),
    /// Evaluate every model quantity for one JSON snapshot (docs/model.md §10).
    Physics(cmd::physics::Args),
    /// Print the default run configuration (scenario + training) as TOML.
    Config(cmd::config::Args),
    /// Train one algorithm in a single process.
    Train(cmd::train::Args),
    /// Evaluate a checkpoint (or the random policy) deterministically.
    Eval(cmd::eval::Args),
    /// Measure speed on this machine.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Reproduce one of the paper's experiments and draw its figure.
    Experiment(cmd::experiment::Args),
    /// Draw the training curves of a run directory as PNG.
    Plot(cmd::plot::Args),
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Environment steps per second (random actions, default scenario).
    Env(cmd::bench_env::Args),
    /// Milliseconds per learner update of all agents.
    Update(cmd::bench_update::Args),
    /// GFLOP/s of the update's GEMM shapes: f32 against bf16 (AMX tiles or AVX-512-BF16).
    Gemm(cmd::bench_gemm::Args),
    /// Transitions per second ingested by a learner over loopback gRPC.
    Ingest(cmd::bench_net::IngestArgs),
    /// Weight broadcast latency from publish to applied in every worker.
    Broadcast(cmd::bench_net::BroadcastArgs),
    /// The whole service on loopback: env steps/s and updates/s against worker count.
    E2e(cmd::bench_e2e::Args),
}

fn main() {
    uavirs_cli::logging::init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Physics(a) => cmd::physics::run(a),
        Command::Config(a) => cmd::config::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Bench(BenchCommand::Env(a)) => cmd::bench_env::run(a),
        Command::Bench(BenchCommand::Update(a)) => cmd::bench_update::run(a),
        Command::Bench(BenchCommand::Gemm(a)) => cmd::bench_gemm::run(a),
        Command::Bench(BenchCommand::Ingest(a)) => cmd::bench_net::run_ingest(a),
        Command::Bench(BenchCommand::Broadcast(a)) => cmd::bench_net::run_broadcast(a),
        Command::Bench(BenchCommand::E2e(a)) => cmd::bench_e2e::run(a),
        Command::Experiment(a) => cmd::experiment::run(a),
        Command::Plot(a) => cmd::plot::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
