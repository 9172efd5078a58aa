//! The paper's evaluation (docs/model.md §9, paper §V) as commands: reading run directories,
//! statistics over seeds, figures, and one module per experiment.
//!
//! Every training goes through the training service ([`service`]): an experiment writes a
//! run config, spawns `learner serve --local-workers N`, waits for it, and reads the run
//! directory of the shared contract ([`records`]).

pub mod ablation;
pub mod context;
pub mod convergence;
pub mod curves;
pub mod draw;
pub mod evaluate;
pub mod hyper;
pub mod irs;
pub mod plan;
pub mod preset;
pub mod records;
pub mod reward;
pub mod scaling;
pub mod service;
pub mod stats;
pub mod synthetic;
pub mod table;
pub mod trajectory;
