//! `uavirs bench ingest` and `uavirs bench broadcast`: the training service on loopback.

use anyhow::Result;
use std::time::Duration;
use uavirs_service::bench;

#[derive(Debug, clap::Args)]
pub struct IngestArgs {
    /// Sender counts to measure (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    senders: Vec<usize>,
    /// Transitions per batch (a worker sends K copies × slots per batch).
    #[arg(long, default_value_t = 256)]
    rows: usize,
    /// UAVs (sets the row width as in the paper's state: 3 N_M + 4).
    #[arg(long, default_value_t = 8)]
    agents: usize,
    /// Seconds per measurement.
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub struct BroadcastArgs {
    /// Receiving workers.
    #[arg(long, default_value_t = 8)]
    workers: usize,
    /// Bytes per publication; default: the paper's 8 actors,
    /// 8 × (28·256 + 256·256 + 256·8) f32 ≈ 2.4 MB.
    #[arg(long, default_value_t = 8 * (28 * 256 + 256 * 256 + 256 * 8) * 4)]
    bytes: usize,
    /// Publications to time.
    #[arg(long, default_value_t = 100)]
    publications: usize,
    #[arg(long)]
    json: bool,
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?)
}

pub fn run_ingest(args: IngestArgs) -> Result<()> {
    let rt = runtime()?;
    let mut points = Vec::new();
    for &n in &args.senders {
        let p = rt.block_on(bench::ingest(
            n.max(1),
            args.rows.max(1),
            args.agents.max(1),
            Duration::from_secs_f64(args.seconds),
        ))?;
        if !args.json {
            println!(
                "{} sender(s): {:>10.0} transitions/s ({:.1} MB/s, {} rows × {} B per batch)",
                p.senders, p.transitions_per_s, p.megabytes_per_s, p.rows_per_batch, p.row_bytes
            );
        }
        points.push(p);
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "bench": "ingest", "points": points })
        );
    }
    Ok(())
}

pub fn run_broadcast(args: BroadcastArgs) -> Result<()> {
    let rt = runtime()?;
    let p = rt.block_on(bench::broadcast(
        args.workers.max(1),
        args.bytes.max(8),
        args.publications.max(1),
    ))?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "bench": "broadcast", "result": p })
        );
    } else {
        println!(
            "{} workers, {} B weights, {} publications: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            p.workers, p.weight_bytes, p.publications, p.p50_ms, p.p99_ms, p.max_ms
        );
    }
    Ok(())
}
