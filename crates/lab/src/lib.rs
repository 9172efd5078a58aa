//! The lab of uavirs: the paper's experiments (presets, plans, statistics over seeds, tables
//! and figures) and the benchmarks, as a library. The `uavirs` program's `experiment` and
//! `bench` subcommands parse their flags and call in here.

pub mod bench;
pub mod experiments;
