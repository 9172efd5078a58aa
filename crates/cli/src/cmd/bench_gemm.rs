//! `uavirs bench gemm`: GFLOP/s of the learner update's GEMM shapes on one thread, f32
//! (`gemm` crate) against bf16 × bf16 → f32 on AMX tiles, else AVX-512-BF16 (or, with
//! neither, the portable tile kernel, which only checks the path and is not meant to be
//! fast). Best of `--runs` runs,
//! as the machine may be shared. `--json` prints one object.

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Runs per shape and variant; the best is reported.
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Milliseconds per run.
    #[arg(long, default_value_t = 200.0)]
    pub run_ms: f64,
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let out = uavirs_lab::bench::gemm::measure(args.runs, args.run_ms)?;
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
        return Ok(());
    }
    println!(
        "bf16 backend: {} (best of {} runs of {} ms, 1 thread; GFLOP/s)",
        out.backend, out.runs, out.run_ms
    );
    println!(
        "{:<22} {:>16} {:>8} {:>8} {:>12} {:>12} {:>9} {:>9}  kernel",
        "shape",
        "count×m×k×n",
        "f32",
        "bf16",
        "bf16 B-pack",
        "bf16 kernel",
        "pack A µs",
        "pack B µs"
    );
    for r in &out.rates {
        let s = &r.shape;
        println!(
            "{:<22} {:>16} {:>8.1} {:>8.1} {:>12.1} {:>12.1} {:>9.1} {:>9.1}  {}",
            s.name,
            format!("{}×{}×{}×{}", s.count, s.m, s.k, s.n),
            r.f32_gflops,
            r.bf16_gflops,
            r.bf16_prepacked_b_gflops,
            r.bf16_kernel_gflops,
            r.pack_a_us,
            r.pack_b_us,
            r.bf16_kernel
        );
    }
    Ok(())
}
