//! `uavirs bench ingest` and `uavirs bench broadcast`: the training service on loopback.

use anyhow::Result;
use uavirs_lab::bench::net::{self, BroadcastOptions, IngestOptions};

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

pub fn run_ingest(args: IngestArgs) -> Result<()> {
    let opts = IngestOptions {
        senders: args.senders.clone(),
        rows: args.rows,
        agents: args.agents,
        seconds: args.seconds,
    };
    let points = net::ingest(&opts, |p| {
        if !args.json {
            println!(
                "{} sender(s): {:>10.0} transitions/s ({:.1} MB/s, {} rows × {} B per batch)",
                p.senders, p.transitions_per_s, p.megabytes_per_s, p.rows_per_batch, p.row_bytes
            );
        }
    })?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "bench": "ingest", "points": points })
        );
    }
    Ok(())
}

pub fn run_broadcast(args: BroadcastArgs) -> Result<()> {
    let p = net::broadcast(&BroadcastOptions {
        workers: args.workers,
        bytes: args.bytes,
        publications: args.publications,
    })?;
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
