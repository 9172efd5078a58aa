//! The measurements behind `uavirs bench`: each module takes plain options and returns what
//! it measured (progress goes to stderr); the CLI prints it as a sentence, a table or JSON.

pub mod e2e;
pub mod env;
pub mod gemm;
pub mod net;
pub mod update;
