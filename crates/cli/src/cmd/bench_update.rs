//! `uavirs bench_update` (placeholder until its issue lands).

#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    super::not_yet("bench_update")
}
