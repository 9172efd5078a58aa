//! Each off-policy algorithm beats `random` on a small scenario (2 UAVs, 25-slot episodes,
//! tiny networks) within a fixed seed and a few hundred updates. MAPPO has its own test in
//! `mappo.rs`.

use uavirs_rl::config::{Algo, RunConfig};
use uavirs_rl::evaluation::evaluate;
use uavirs_rl::run_dir::MeanMetrics;
use uavirs_rl::trainer::{Trainer, TrainerOptions};

fn small(algo: Algo, episodes: u64) -> RunConfig {
    let text = format!(
        "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 25\n\
         [train]\nalgo = \"{algo}\"\nepisodes = {episodes}\nhidden = 32\nbatch = 64\n\
         attention_dim = 16\nlearning_starts = 100\nreplay_capacity = 10000\n\
         publish_every = 10\nlr = 0.001\nseed = 3\n"
    );
    RunConfig::from_toml_str(&text).unwrap()
}

fn eval_reward(cfg: &RunConfig, policy: &mut dyn uavirs_rl::api::Policy) -> f64 {
    MeanMetrics::of(&evaluate(cfg, policy, 8, 999, 4).unwrap()).mean_reward
}

fn beats_random(algo: Algo) {
    let cfg = small(algo, 100);
    let mut trainer = Trainer::new(
        cfg.clone(),
        TrainerOptions {
            copies: 1,
            ..Default::default()
        },
    )
    .unwrap();
    trainer.run(&mut |_, _| {}).unwrap();
    let layout = uavirs_rl::layout_of(&cfg.scenario);
    let mut policy = uavirs_rl::make_policy(&cfg, layout).unwrap();
    policy
        .load(&trainer.learner().export_policy().unwrap())
        .unwrap();
    let learned = eval_reward(&cfg, policy.as_mut());
    let mut random = uavirs_rl::make_policy(&small(Algo::Random, 1), layout).unwrap();
    let baseline = eval_reward(&cfg, random.as_mut());
    assert!(
        learned > baseline + 0.3,
        "{algo}: mean reward {learned:.3} vs random {baseline:.3}"
    );
}

#[test]
fn hmca_beats_random() {
    beats_random(Algo::Hmca);
}

#[test]
fn masac_beats_random() {
    beats_random(Algo::Masac);
}

#[test]
fn maddpg_beats_random() {
    beats_random(Algo::Maddpg);
}

#[test]
fn sal_beats_random() {
    beats_random(Algo::Sal);
}
