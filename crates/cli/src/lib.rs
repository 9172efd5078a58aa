//! Glue for the `uavirs`, `learner` and `worker` programs: flags, logging, progress.
//! Every subcommand lives in its own module under [`cmd`]; the libraries do the work (the
//! experiments and benchmarks: `uavirs-lab`).

pub mod args;
pub mod cmd;
pub mod logging;

pub use uavirs_lab::experiments;
