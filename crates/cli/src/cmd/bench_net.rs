//! `uavirs bench ingest` and `uavirs bench broadcast` (placeholder until the service lands).

#[derive(Debug, clap::Args)]
pub struct IngestArgs {}

#[derive(Debug, clap::Args)]
pub struct BroadcastArgs {}

pub fn run_ingest(_args: IngestArgs) -> anyhow::Result<()> {
    super::not_yet("bench ingest")
}

pub fn run_broadcast(_args: BroadcastArgs) -> anyhow::Result<()> {
    super::not_yet("bench broadcast")
}
