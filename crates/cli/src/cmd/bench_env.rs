//! `uavirs bench env`: environment steps per second on this machine (random actions, default
//! scenario, SLL on its default budget). Progress goes to stderr; `--json` prints one object.

use uavirs_lab::bench::env::{EnvOptions, measure};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// UAVs per copy (N_M).
    #[arg(long, default_value_t = 8)]
    pub uavs: usize,
    /// Environment copies K stepped together.
    #[arg(long, default_value_t = 1)]
    pub envs: usize,
    /// Steps of the vectorised environment to time.
    #[arg(long, default_value_t = 5000)]
    pub steps: usize,
    /// Threads stepping the copies.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Print one JSON object instead of a sentence.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let rate = measure(&EnvOptions {
        uavs: args.uavs,
        envs: args.envs,
        steps: args.steps,
        threads: args.threads,
    })?;
    let (steps_per_second, seconds) = (rate.steps_per_second, rate.seconds);
    if args.json {
        let report = serde_json::json!({
            "steps_per_second": steps_per_second,
            "threads": args.threads,
            "uavs": args.uavs,
            "envs": args.envs,
            "steps": args.steps,
            "seconds": seconds,
            "sll_budget": rate.sll_budget,
        });
        println!("{report}");
    } else {
        println!(
            "{steps_per_second:.0} env steps/s ({} copies x {} steps in {seconds:.2} s, {} thread(s), {} UAVs)",
            args.envs, args.steps, args.threads, args.uavs
        );
    }
    Ok(())
}
