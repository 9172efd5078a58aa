//! Glue for the `uavirs`, `learner` and `worker` programs: flags, logging, progress, plots.
//! Every subcommand lives in its own module under [`cmd`]; the libraries do the work.

pub mod args;
pub mod cmd;
pub mod experiments;
pub mod logging;
