//! The training service on loopback: ingest throughput against sender count, and the weight
//! broadcast's latency.

use anyhow::Result;
use std::time::Duration;
use uavirs_service::bench::{self, BroadcastPoint, IngestPoint};

/// What `ingest` measures.
#[derive(Debug, Clone)]
pub struct IngestOptions {
    /// Sender counts to measure.
    pub senders: Vec<usize>,
    /// Transitions per batch.
    pub rows: usize,
    /// UAVs (sets the row width as in the paper's state: 3 N_M + 4).
    pub agents: usize,
    /// Seconds per measurement.
    pub seconds: f64,
}

/// What `broadcast` measures.
#[derive(Debug, Clone)]
pub struct BroadcastOptions {
    /// Receiving workers.
    pub workers: usize,
    /// Bytes per publication.
    pub bytes: usize,
    /// Publications to time.
    pub publications: usize,
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?)
}

/// One point per sender count, each handed to `each` as soon as it is measured.
pub fn ingest(o: &IngestOptions, mut each: impl FnMut(&IngestPoint)) -> Result<Vec<IngestPoint>> {
    let rt = runtime()?;
    let mut points = Vec::new();
    for &n in &o.senders {
        let p = rt.block_on(bench::ingest(
            n.max(1),
            o.rows.max(1),
            o.agents.max(1),
            Duration::from_secs_f64(o.seconds),
        ))?;
        each(&p);
        points.push(p);
    }
    Ok(points)
}

/// Publication latency to `o.workers` receivers.
pub fn broadcast(o: &BroadcastOptions) -> Result<BroadcastPoint> {
    let rt = runtime()?;
    Ok(rt.block_on(bench::broadcast(
        o.workers.max(1),
        o.bytes.max(8),
        o.publications.max(1),
    ))?)
}
