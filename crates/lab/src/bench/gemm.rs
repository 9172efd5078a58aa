//! GFLOP/s of the learner update's GEMM shapes on one thread, f32 (`gemm` crate) against
//! bf16 × bf16 → f32 on AMX tiles, else the AVX-512-BF16 kernel (or, with neither, the
//! portable tile kernel, which only checks the path and is not meant to be fast). Best of `runs` runs, as the machine may be
//! shared.

use serde::Serialize;
use uavirs_rl::bench::{GemmRate, gemm_rates, paper_gemm_shapes};

/// The rates of every paper GEMM shape, and how they were taken.
#[derive(Debug, Serialize)]
pub struct GemmReport {
    /// What the CPU offers: `amx`, `avx512-bf16` or `none`.
    pub backend: &'static str,
    pub runs: usize,
    pub run_ms: f64,
    pub rates: Vec<GemmRate>,
}

/// Time every shape `runs` times for `run_ms` milliseconds each.
pub fn measure(runs: usize, run_ms: f64) -> anyhow::Result<GemmReport> {
    anyhow::ensure!(runs > 0, "--runs must be at least 1");
    anyhow::ensure!(
        run_ms.is_finite() && run_ms >= 0.0,
        "--run-ms must be a non-negative number"
    );
    let rates = gemm_rates(&paper_gemm_shapes(), runs, run_ms);
    Ok(GemmReport {
        backend: uavirs_rl::bf16_backend().name(),
        runs,
        run_ms,
        rates,
    })
}
