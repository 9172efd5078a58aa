//! One module per `uavirs` subcommand; each exposes `Args` (clap) and `run`.

pub mod bench_e2e;
pub mod bench_env;
pub mod bench_gemm;
pub mod bench_net;
pub mod bench_update;
pub mod config;
pub mod eval;
pub mod experiment;
pub mod physics;
pub mod plot;
pub mod simulate;
pub mod train;
