//! `uavirs bench env`: environment steps per second on this machine (random actions, default
//! scenario, SLL on its default budget). Progress goes to stderr; `--json` prints one object.

use std::time::Instant;

use uavirs_env::mdp::UniformActions;
use uavirs_env::{ACTION_DIM, ScenarioConfig, StepOut, VecEnv};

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
    let mut cfg = ScenarioConfig::default();
    cfg.uav.count = args.uavs;
    let mut env = VecEnv::new(&cfg, 1, args.envs)?;
    env.set_threads(args.threads);
    let mut out = StepOut::new(&env);
    let mut policy = UniformActions::new(7);
    let mut actions = vec![0.0f32; env.copies() * env.agents() * ACTION_DIM];
    eprintln!(
        "bench env: {} UAVs x {} copies, {} steps on {} thread(s), SLL budget {:?}",
        args.uavs, args.envs, args.steps, args.threads, cfg.sll.reward_budget
    );
    for _ in 0..args.steps.min(200) / 10 {
        policy.fill(&mut actions);
        env.step(&actions, &mut out)?; // warm-up
    }
    let start = Instant::now();
    for _ in 0..args.steps {
        policy.fill(&mut actions);
        env.step(&actions, &mut out)?;
    }
    let seconds = start.elapsed().as_secs_f64();
    let steps_per_second = (args.steps * args.envs) as f64 / seconds;
    if args.json {
        let report = serde_json::json!({
            "steps_per_second": steps_per_second,
            "threads": args.threads,
            "uavs": args.uavs,
            "envs": args.envs,
            "steps": args.steps,
            "seconds": seconds,
            "sll_budget": format!("{:?}", cfg.sll.reward_budget).to_lowercase(),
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
