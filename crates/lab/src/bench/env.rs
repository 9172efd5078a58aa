//! Environment steps per second on this machine (random actions, default scenario, SLL on its
//! default budget).

use std::time::Instant;

use uavirs_env::mdp::UniformActions;
use uavirs_env::{ScenarioConfig, StepOut, VecEnv};

/// What to time.
#[derive(Debug, Clone)]
pub struct EnvOptions {
    /// UAVs per copy (N_M).
    pub uavs: usize,
    /// Environment copies K stepped together.
    pub envs: usize,
    /// Steps of the vectorised environment to time.
    pub steps: usize,
    /// Threads stepping the copies.
    pub threads: usize,
}

/// What [`measure`] found.
#[derive(Debug, Clone)]
pub struct EnvRate {
    /// Copy-steps per second (`envs × steps / seconds`).
    pub steps_per_second: f64,
    pub seconds: f64,
    /// The max-SLL budget of the reward, lower case (`fast`, `thorough`).
    pub sll_budget: String,
}

/// Step the environment `o.steps` times after a short warm-up; the setup goes to stderr.
pub fn measure(o: &EnvOptions) -> anyhow::Result<EnvRate> {
    let mut cfg = ScenarioConfig::default();
    cfg.uav.count = o.uavs;
    let mut env = VecEnv::new(&cfg, 1, o.envs)?;
    env.set_threads(o.threads);
    let mut out = StepOut::new(&env);
    let mut policy = UniformActions::new(7);
    let mut actions = vec![0.0f32; env.copies() * env.agents() * env.action_dim()];
    eprintln!(
        "bench env: {} UAVs x {} copies, {} steps on {} thread(s), SLL budget {:?}",
        o.uavs, o.envs, o.steps, o.threads, cfg.sll.reward_budget
    );
    for _ in 0..o.steps.min(200) / 10 {
        policy.fill(&mut actions);
        env.step(&actions, &mut out)?; // warm-up
    }
    let start = Instant::now();
    for _ in 0..o.steps {
        policy.fill(&mut actions);
        env.step(&actions, &mut out)?;
    }
    let seconds = start.elapsed().as_secs_f64();
    Ok(EnvRate {
        steps_per_second: (o.steps * o.envs) as f64 / seconds,
        seconds,
        sll_budget: format!("{:?}", cfg.sll.reward_budget).to_lowercase(),
    })
}
