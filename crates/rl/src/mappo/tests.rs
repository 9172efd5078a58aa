use super::*;
use crate::nets::normal_tensor;
use candle_core::Var;
use rand::Rng;

const LAYOUT: TransitionLayout = TransitionLayout {
    state_dim: 3,
    agents: 2,
    action_dim: 2,
};
const TARGET: [[f32; 2]; 2] = [[0.5, -0.3], [-0.6, 0.2]];

fn small_config(rollout: usize) -> RunConfig {
    let mut cfg = RunConfig::default();
    cfg.train.algo = crate::config::Algo::Mappo;
    cfg.train.hidden = 32;
    cfg.train.mappo_rollout = rollout;
    cfg.train.mappo_minibatch = 64;
    cfg.train.mappo_epochs = 5;
    cfg.train.seed = 7;
    cfg
}

/// Samples `n` one-slot bandit episodes from exported weights: reward of agent k is
/// −‖a_k − TARGET_k‖², states are noise (the best action does not depend on them).
fn bandit_rows(weights: &PolicyWeights, n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let l = LAYOUT;
    let arch = GaussianActorArch {
        agents: l.agents,
        state_dim: l.state_dim,
        hidden: 32,
        action_dim: l.action_dim,
    };
    let params = arch.init(0).unwrap();
    params.load_safetensors(&weights.bytes).unwrap();
    let states: Vec<f32> = (0..n * l.state_dim)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let obs = Tensor::from_vec(states.clone(), (n, l.state_dim), &Device::Cpu).unwrap();
    let p = params.tensors();
    let mean = arch.mean(&p, &obs).unwrap();
    let log_std = arch.log_std(&p).unwrap();
    let eps = normal_tensor(rng, mean.dims()).unwrap();
    let act = (&mean + eps.broadcast_mul(&log_std.exp().unwrap()).unwrap()).unwrap();
    let logp = gaussian_logp(&act, &mean, &log_std).unwrap();
    let act = act.to_vec3::<f32>().unwrap(); // [m][n][a]
    let logp = logp.to_vec2::<f32>().unwrap(); // [m][n]
    let mut rows = Vec::with_capacity(n * l.width());
    for t in 0..n {
        rows.extend_from_slice(&states[t * l.state_dim..(t + 1) * l.state_dim]);
        for a in &act {
            rows.extend_from_slice(&a[t]);
        }
        for (k, a) in act.iter().enumerate() {
            // The environment clips the raw sample into the action box.
            let d: f32 = a[t]
                .iter()
                .zip(TARGET[k])
                .map(|(x, y)| (x.clamp(-1.0, 1.0) - y).powi(2))
                .sum();
            rows.push(-d);
        }
        rows.extend((0..l.state_dim).map(|_| rng.random_range(-1.0f32..1.0)));
        rows.extend(logp.iter().map(|lp| lp[t]));
        rows.push(1.0); // episode end: every slot is a one-step episode
        rows.push(0.0);
    }
    rows
}

fn deterministic_error(learner: &MappoLearner) -> f32 {
    let obs = Tensor::zeros((1, LAYOUT.state_dim), DType::F32, &Device::Cpu).unwrap();
    let a = learner
        .actor_arch
        .deterministic(&learner.actor.tensors(), &obs)
        .unwrap()
        .to_vec3::<f32>()
        .unwrap();
    let mut worst = 0.0f32;
    for (k, target) in TARGET.iter().enumerate() {
        let d: f32 = a[k][0]
            .iter()
            .zip(target)
            .map(|(x, y)| (x - y).powi(2))
            .sum();
        worst = worst.max(d.sqrt());
    }
    worst
}

#[test]
fn clipped_surrogate_has_no_gradient_outside_the_clip_range() {
    let ratio = Var::from_vec(vec![1.5f32, 1.1, 0.5, 0.5, 1.5], 5, &Device::Cpu).unwrap();
    let adv = Tensor::from_vec(vec![1.0f32, 1.0, -1.0, 1.0, -1.0], 5, &Device::Cpu).unwrap();
    let loss = clipped_surrogate_loss(ratio.as_tensor(), &adv, 0.2).unwrap();
    let grad = loss.backward().unwrap();
    let g = grad
        .get(ratio.as_tensor())
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    // Clipped (no gradient): ρ=1.5 with A>0, ρ=0.5 with A<0. Elsewhere dL/dρ = −A/n.
    let expected = [0.0, -0.2, 0.0, -0.2, 0.2];
    for (g, e) in g.iter().zip(expected) {
        assert!((g - e).abs() < 1e-6, "{g} vs {e}");
    }
}

#[test]
fn staleness_filter_drops_and_counts_old_rows() {
    let mut cfg = small_config(8);
    cfg.train.mappo_epochs = 1;
    let mut learner = MappoLearner::new(&cfg, LAYOUT).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let rows = bandit_rows(&learner.export_policy().unwrap(), 8, &mut rng);
    assert_eq!(
        learner.insert(&rows, 1).unwrap(),
        0,
        "newer than the learner"
    );
    assert_eq!(learner.insert(&rows, 0).unwrap(), 8);
    assert!(learner.ready());
    learner.update().unwrap().unwrap();
    assert_eq!((learner.updates(), learner.stored()), (1, 0));
    assert_eq!(learner.insert(&rows, 0).unwrap(), 8, "one update old: kept");
    learner.update().unwrap().unwrap();
    assert_eq!(
        learner.insert(&rows, 0).unwrap(),
        0,
        "two updates old: dropped"
    );
    assert_eq!(learner.insert(&rows, 2).unwrap(), 8);
    assert_eq!(learner.drop_counts().stale, 16);
    assert_eq!(learner.dropped(), 16);
}

#[test]
fn insert_refuses_rows_without_logp_or_with_nan_and_bad_lengths() {
    let mut learner = MappoLearner::new(&small_config(8), LAYOUT).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut rows = bandit_rows(&learner.export_policy().unwrap(), 3, &mut rng);
    let w = LAYOUT.width();
    for i in LAYOUT.behaviour_logp() {
        rows[i] = 0.0; // row 0: no behaviour log-prob
    }
    rows[w] = f32::NAN; // row 1
    assert_eq!(learner.insert(&rows, 0).unwrap(), 1);
    let counts = learner.drop_counts();
    assert_eq!((counts.no_logp, counts.non_finite), (1, 1));
    assert!(learner.insert(&rows[..w - 1], 0).is_err());
    assert!(learner.update().unwrap().is_none(), "not ready");
}

#[test]
fn mappo_learns_a_multi_agent_bandit() {
    let mut cfg = small_config(256);
    // lr 3e-3: at 3e-4 the σ = 1 start leaves the signal-to-noise ratio of this bandit so
    // low that 40 updates only reach an error of 0.6 (0.4 at 1e-3). 3e-3 is safe because log σ
    // is state-independent: it stays at σ ≈ 0.1 here, where a state-dependent log σ (a
    // tanh-Gaussian head) collapses σ at this rate and blows up the ratios (clip fraction 0.6).
    cfg.train.lr = Some(3e-3);
    let mut learner = MappoLearner::new(&cfg, LAYOUT).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let before = deterministic_error(&learner);
    for _ in 0..40 {
        let weights = learner.export_policy().unwrap();
        let rows = bandit_rows(&weights, 256, &mut rng);
        assert_eq!(learner.insert(&rows, weights.version).unwrap(), 256);
        let stats = learner.update().unwrap().unwrap();
        assert!(stats.actor_loss.is_finite() && stats.critic_loss.is_finite());
    }
    let after = deterministic_error(&learner);
    let diag = learner.diagnostics();
    assert!(diag.entropy.is_finite() && diag.approx_kl >= -1e-4);
    assert!(diag.mean_std > 0.02 && diag.clip_fraction < 0.5, "{diag:?}");
    assert_eq!(learner.updates(), 40);
    assert!(after < 0.1 && after < before / 4.0, "{before} -> {after}");
}

#[test]
fn gae_uses_linked_successors_of_interleaved_copies() {
    // Two copies, time-major, 4 slots: every row but the last of each copy links.
    let mut learner = MappoLearner::new(&small_config(8), LAYOUT).unwrap();
    let w = LAYOUT.width();
    let mut rows = Vec::new();
    for t in 0..4 {
        for c in 0..2 {
            let mut row = vec![0.1f32; w];
            let s = |t: usize| [c as f32, t as f32, 0.0];
            row[LAYOUT.state()].copy_from_slice(&s(t));
            row[LAYOUT.next_state()].copy_from_slice(&s(t + 1));
            row[LAYOUT.episode_end()] = 0.0;
            rows.extend(row);
        }
    }
    assert_eq!(learner.insert(&rows, 0).unwrap(), 8);
    let succ = learner.rollout.linker.successors().to_vec();
    assert_eq!(
        succ,
        [
            Some(2),
            Some(3),
            Some(4),
            Some(5),
            Some(6),
            Some(7),
            None,
            None
        ]
    );
    learner.update().unwrap().unwrap();
    assert!((learner.diagnostics().linked - 0.75).abs() < 1e-6);
}

#[test]
fn export_loads_into_the_gaussian_actor_and_carries_the_version() {
    let learner = MappoLearner::new(&small_config(8), LAYOUT).unwrap();
    let weights = learner.export_policy().unwrap();
    assert_eq!((weights.version, weights.algo.as_str()), (0, ALGO));
    let params = ParamSet::init(&learner.actor_arch().shapes(), 99).unwrap();
    params.load_safetensors(&weights.bytes).unwrap();
    for (a, b) in params.vars.iter().zip(&learner.actor.vars) {
        let d = (a.as_tensor() - b.as_tensor()).unwrap().abs().unwrap();
        assert_eq!(d.max_all().unwrap().to_scalar::<f32>().unwrap(), 0.0);
    }
}

/// The rollout side is `ActorPolicy`, a separate implementation of the same actor: loading
/// our export must make its behaviour log-probs agree with ours on its own samples
/// (importance ratio 1), or every importance ratio would be off by the difference.
#[test]
fn actor_policy_loads_export_and_its_logp_matches_ours() {
    let mut cfg = small_config(64);
    let mut learner = MappoLearner::new(&cfg, LAYOUT).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // Train a little so the exported actor is not the shared version-0 init.
    let rows = bandit_rows(&learner.export_policy().unwrap(), 64, &mut rng);
    learner.insert(&rows, 0).unwrap();
    learner.update().unwrap().unwrap();
    cfg.train.seed = 999; // the policy's own init differs: only the load makes them agree
    let mut policy = crate::make_policy(&cfg, LAYOUT).unwrap();
    policy.load(&learner.export_policy().unwrap()).unwrap();
    assert_eq!(policy.version(), 1);

    let n = 256;
    let obs: Vec<f32> = (0..n * LAYOUT.state_dim)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let mut actions = vec![0.0; n * LAYOUT.agents * LAYOUT.action_dim];
    let mut logp = vec![0.0; n * LAYOUT.agents];
    let explore = crate::api::ActMode::Explore { progress: 1.0 };
    policy
        .act(&obs, n, explore, &mut actions, &mut logp)
        .unwrap();

    let x = Tensor::from_vec(obs, (n, LAYOUT.state_dim), &Device::Cpu).unwrap();
    let p = learner.actor.tensors();
    let mean = learner.actor_arch.mean(&p, &x).unwrap();
    let log_std = learner.actor_arch.log_std(&p).unwrap();
    // [n, agents, A] → [agents, n, A]
    let a = Tensor::from_vec(actions, (n, LAYOUT.agents, LAYOUT.action_dim), &Device::Cpu)
        .unwrap()
        .transpose(0, 1)
        .unwrap()
        .contiguous()
        .unwrap();
    let ours = gaussian_logp(&a, &mean, &log_std).unwrap();
    let theirs = Tensor::from_vec(logp, (n, LAYOUT.agents), &Device::Cpu)
        .unwrap()
        .t()
        .unwrap();
    let worst = (ours - theirs)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    // Exact Gaussian log-densities of the raw samples on both sides: only rounding differs.
    assert!(worst < 1e-4, "max |log ratio| = {worst}");
}

#[test]
fn save_and_load_resume_identically() {
    let dir = std::env::temp_dir().join(format!("uavirs-mappo-ckpt-{}", std::process::id()));
    let cfg = small_config(64);
    let mut a = MappoLearner::new(&cfg, LAYOUT).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let rows = bandit_rows(&a.export_policy().unwrap(), 64, &mut rng);
    a.insert(&rows, 0).unwrap();
    a.update().unwrap().unwrap();
    let more = bandit_rows(&a.export_policy().unwrap(), 64, &mut rng);
    a.insert(&more, 1).unwrap();
    a.save(&dir, true).unwrap();

    let mut other = cfg.clone();
    other.train.seed = 123;
    let mut b = MappoLearner::new(&other, LAYOUT).unwrap();
    b.load(&dir).unwrap();
    assert_eq!((b.updates(), b.stored()), (1, 64));
    let (sa, sb) = (a.update().unwrap().unwrap(), b.update().unwrap().unwrap());
    assert_eq!(sa, sb, "same networks, optimiser state, rollout and rng");
    for (x, y) in a.actor.vars.iter().zip(&b.actor.vars) {
        let d = (x.as_tensor() - y.as_tensor()).unwrap().abs().unwrap();
        assert_eq!(d.max_all().unwrap().to_scalar::<f32>().unwrap(), 0.0);
    }
    let counters = crate::checkpoint::read_counters(&dir).unwrap();
    assert_eq!((counters.algo.as_str(), counters.updates), (ALGO, 1));
    assert_eq!(counters.inserted, 128);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn env_config(rollout: usize) -> RunConfig {
    let text = format!(
        "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 25\n\
         [train]\nalgo = \"mappo\"\nhidden = 32\nmappo_rollout = {rollout}\n\
         mappo_minibatch = 30\nmappo_epochs = 2\nseed = 11\n"
    );
    RunConfig::from_toml_str(&text).unwrap()
}

/// Against the real environment and the trainer's row packing: every row but each copy's
/// episode end and its last row of the rollout finds its successor, i.e. `next_obs` of a
/// slot is bit-identical to the next `observe`.
#[test]
fn real_env_rows_link_into_per_copy_trajectories() {
    let cfg = env_config(60);
    let layout = crate::layout_of(&cfg.scenario);
    let copies = 2;
    let mut env = uavirs_env::vec_env::VecEnv::new(&cfg.scenario, 5, copies).unwrap();
    let mut out = uavirs_env::vec_env::StepOut::new(&env);
    let mut learner = MappoLearner::new(&cfg, layout).unwrap();
    let mut policy = crate::make_policy(&cfg, layout).unwrap();
    policy.load(&learner.export_policy().unwrap()).unwrap();
    let mut obs = vec![0.0; copies * layout.state_dim];
    let mut actions = vec![0.0; copies * layout.agents * layout.action_dim];
    let mut logp = vec![0.0; copies * layout.agents];
    let mut rows = vec![0.0; copies * layout.width()];
    env.reset();
    while !learner.ready() {
        env.observe(&mut obs);
        let mode = crate::api::ActMode::Explore { progress: 0.0 };
        policy
            .act(&obs, copies, mode, &mut actions, &mut logp)
            .unwrap();
        env.step(&actions, &mut out).unwrap();
        crate::trainer::pack_rows(layout, &obs, &actions, &out, &logp, 0.0, &mut rows);
        assert_eq!(learner.insert(&rows, policy.version()).unwrap(), copies);
    }
    // 30 slots per copy: the episode end at slot 25 and the rollout's last row are cut.
    let linked = learner.rollout.linker.successors().iter().flatten().count();
    assert_eq!(linked, 60 - 2 * copies);
    let stats = learner.update().unwrap().unwrap();
    assert!(stats.critic_loss.is_finite() && stats.actor_loss.is_finite());
    assert_eq!(learner.dropped(), 0);
}

/// The trainer end to end on the small scenario of `tests/learns.rs` (2 UAVs, 25-slot
/// episodes, 4 copies, 1200 episodes = 150 updates of 200 rows): MAPPO's deterministic
/// policy must beat uniform random by a margin. Measured (seed 3): −2.25 against −3.11
/// (seeds 1–7: margins 0.60–1.25); about 3–4 s in release. The test scores the deterministic
/// policy because a good stochastic training reward alone does not imply it: a tanh-Gaussian
/// actor with a state-dependent log σ scored −3.67 here at a training reward of −2.05 (see
/// docs/notes/mappo.md).
#[test]
fn mappo_beats_random_on_a_small_scenario() {
    use crate::evaluation::evaluate;
    use crate::run_dir::MeanMetrics;
    use crate::trainer::{Trainer, TrainerOptions};
    let text = "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 25\n\
         [train]\nalgo = \"mappo\"\nepisodes = 1200\nhidden = 32\nlr = 0.0003\n\
         mappo_rollout = 200\nmappo_minibatch = 50\nmappo_epochs = 5\nseed = 3\n";
    let cfg = RunConfig::from_toml_str(text).unwrap();
    let opts = TrainerOptions {
        copies: 4,
        ..Default::default()
    };
    let mut trainer = Trainer::new(cfg.clone(), opts).unwrap();
    let mut train_rewards = Vec::new();
    trainer
        .run(&mut |r, _| train_rewards.push(r.mean_reward))
        .unwrap();
    let tenth = (train_rewards.len() / 10).max(1);
    let avg = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let layout = crate::layout_of(&cfg.scenario);
    let mut policy = crate::make_policy(&cfg, layout).unwrap();
    policy
        .load(&trainer.learner().export_policy().unwrap())
        .unwrap();
    let reward = |p: &mut dyn crate::api::Policy| {
        MeanMetrics::of(&evaluate(&cfg, p, 8, 999, 4).unwrap()).mean_reward
    };
    let learned = reward(policy.as_mut());
    let mut random_cfg = cfg.clone();
    random_cfg.train.algo = crate::config::Algo::Random;
    let mut random = crate::make_policy(&random_cfg, layout).unwrap();
    let baseline = reward(random.as_mut());
    let msg = format!(
        "mappo: {} updates; training reward first/last 10 %: {:.3} / {:.3}; \
         deterministic eval {learned:.3} vs random {baseline:.3}",
        trainer.learner().updates(),
        avg(&train_rewards[..tenth]),
        avg(&train_rewards[train_rewards.len() - tenth..]),
    );
    println!("{msg}");
    assert!(learned.is_finite() && baseline.is_finite());
    assert!(learned > baseline + 0.3, "{msg}");
}
