//! Tests that catch the classic actor-critic mistakes (issue #3): a wrong tanh log-prob, an
//! attention that sees itself, targets that learn, policy losses that leak across agents,
//! checkpoints and exported policies that do not round-trip.

use crate::api::{ActMode, Learner, TransitionLayout};
use crate::config::{Algo, RunConfig};
use crate::nets::{self, AttentionCriticArch, ParamSet};
use crate::offpolicy::{ActorCritic, BatchTensors, OffPolicyLearner};
use crate::replay::Batch;
use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const LAYOUT: TransitionLayout = TransitionLayout {
    state_dim: 5,
    agents: 3,
    action_dim: 4,
};

fn small_cfg(algo: Algo) -> RunConfig {
    let mut cfg = RunConfig::default();
    cfg.train.algo = algo;
    cfg.train.hidden = 16;
    cfg.train.batch = 8;
    cfg.train.attention_dim = 8;
    cfg.train.learning_starts = 8;
    cfg.train.replay_capacity = 1000;
    cfg.train.seed = 7;
    cfg
}

fn random_rows(rng: &mut impl Rng, n: usize) -> Vec<f32> {
    (0..n * LAYOUT.width())
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect()
}

fn random_batch(seed: u64, size: usize) -> BatchTensors {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut b = Batch::new(LAYOUT, size);
    for v in [
        &mut b.states,
        &mut b.actions,
        &mut b.rewards,
        &mut b.next_states,
    ] {
        v.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
    }
    BatchTensors::from_batch(&b, LAYOUT).unwrap()
}

fn values(p: &ParamSet) -> Vec<Vec<f32>> {
    p.vars
        .iter()
        .map(|v| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
        .collect()
}

#[test]
fn tanh_gaussian_logp_matches_change_of_variables_and_integrates_to_one() {
    let (mu, log_std) = (0.3f64, -0.4f64);
    let sigma = log_std.exp();
    let n = 20_000;
    let grid: Vec<f32> = (0..n)
        .map(|i| (-1.0 + (i as f64 + 0.5) * 2.0 / n as f64) as f32)
        .collect();
    let a = Tensor::from_slice(&grid, (n, 1), &Device::Cpu).unwrap();
    let mean = Tensor::full(mu as f32, (n, 1), &Device::Cpu).unwrap();
    let ls = Tensor::full(log_std as f32, (n, 1), &Device::Cpu).unwrap();
    let lp: Vec<f32> = nets::tanh_gaussian_logp_of_action(&mean, &ls, &a)
        .unwrap()
        .to_vec1()
        .unwrap();
    let mut integral = 0.0f64;
    for (x, lp) in grid.iter().zip(&lp) {
        let x = f64::from(*x);
        let u = x.atanh();
        let normal = -0.5 * ((u - mu) / sigma).powi(2)
            - sigma.ln()
            - 0.5 * (2.0 * std::f64::consts::PI).ln();
        let expected = normal - (1.0 - x * x).ln();
        if x.abs() < 0.999 {
            assert!(
                (f64::from(*lp) - expected).abs() < 2e-3 * expected.abs().max(1.0),
                "a={x}"
            );
        }
        integral += f64::from(*lp).exp() * 2.0 / n as f64;
    }
    assert!(
        (integral - 1.0).abs() < 5e-3,
        "density integrates to {integral}"
    );

    // The sampling path gives the same log-prob as re-evaluating its action, and stays finite
    // for a far-saturated pre-tanh sample.
    let eps = Tensor::from_slice(&[0.5f32, -1.0, 30.0], (3, 1), &Device::Cpu).unwrap();
    let m3 = Tensor::full(mu as f32, (3, 1), &Device::Cpu).unwrap();
    let l3 = Tensor::full(log_std as f32, (3, 1), &Device::Cpu).unwrap();
    let (act, lp) = nets::tanh_gaussian_sample(&m3, &l3, &eps).unwrap();
    let lp: Vec<f32> = lp.to_vec1().unwrap();
    assert!(lp.iter().all(|x| x.is_finite()));
    let back: Vec<f32> = nets::tanh_gaussian_logp_of_action(&m3, &l3, &act)
        .unwrap()
        .to_vec1()
        .unwrap();
    for i in 0..2 {
        assert!((lp[i] - back[i]).abs() < 1e-3, "{} vs {}", lp[i], back[i]);
    }
}

#[test]
fn attention_weights_sum_to_one_and_never_attend_to_self() {
    for kv_from_embeddings in [false, true] {
        attention_weights_check(AttentionCriticArch {
            agents: 4,
            state_dim: 5,
            action_dim: 4,
            hidden: 16,
            attention_dim: 8,
            twins: 2,
            kv_from_embeddings,
        });
    }
}

fn attention_weights_check(arch: AttentionCriticArch) {
    let p = ParamSet::init(&arch.shapes(), 3).unwrap().tensors();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let s = nets::normal_tensor(&mut rng, &[6, 5]).unwrap();
    let acts = nets::normal_tensor(&mut rng, &[4, 6, 4])
        .unwrap()
        .tanh()
        .unwrap();
    let (q, w) = arch.forward(&p, &s, &acts, &acts).unwrap();
    assert_eq!(q.dims(), &[2, 4, 6]);
    let w: Vec<f32> = w.flatten_all().unwrap().to_vec1().unwrap(); // [t, b, m, n]
    for row in 0..2 * 6 * 4 {
        let r = &w[row * 4..row * 4 + 4];
        let m = row % 4;
        assert_eq!(r[m], 0.0, "agent {m} attends to itself");
        assert!((r.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }
    // Q_m must not depend on agent m's key/value action, only on the others'.
    let mut other_vals: Vec<f32> = acts.flatten_all().unwrap().to_vec1().unwrap();
    for x in &mut other_vals[..6 * 4] {
        *x = -*x; // change agent 0's key/value action
    }
    let others = Tensor::from_vec(other_vals, (4, 6, 4), &Device::Cpu).unwrap();
    let (q2, _) = arch.forward(&p, &s, &acts, &others).unwrap();
    let diff = (q2 - &q).unwrap().abs().unwrap();
    let diff: Vec<Vec<Vec<f32>>> = diff.to_vec3().unwrap();
    for twin in &diff {
        assert!(
            twin[0].iter().all(|d| *d == 0.0),
            "Q_0 saw its own key/value"
        );
        assert!(twin[1].iter().any(|d| *d > 0.0), "Q_1 ignores agent 0");
    }
}

#[test]
fn targets_get_no_gradient_and_follow_tau_exactly() {
    for algo in [Algo::Hmca, Algo::Masac, Algo::Maddpg, Algo::Sal] {
        let cfg = small_cfg(algo);
        let mut net = ActorCritic::new(&cfg, LAYOUT).unwrap();
        let bt = random_batch(2, 8);
        // Perturb the online nets so target ≠ online before the update.
        net.update_on(&bt).unwrap();
        let old_ct = values(net.critic_target().unwrap());
        let old_at = values(net.actor_target().unwrap());
        let y = net.td_target(&bt).unwrap();
        let q = net
            .critic_arch
            .q(&net.critic().unwrap().tensors(), &bt.s, &bt.a, &bt.a, true)
            .unwrap();
        let grads = (q.broadcast_sub(&y.unsqueeze(0).unwrap()).unwrap())
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        for v in net
            .critic_target()
            .unwrap()
            .vars
            .iter()
            .chain(&net.actor_target().unwrap().vars)
        {
            assert!(
                grads.get(v.as_tensor()).is_none(),
                "{algo}: target got a gradient"
            );
        }
        net.update_on(&bt).unwrap();
        let tau = cfg.train.tau as f32;
        for (target, online, old) in [
            (net.critic_target().unwrap(), net.critic().unwrap(), &old_ct),
            (net.actor_target().unwrap(), net.actor().unwrap(), &old_at),
        ] {
            for ((t, o), old) in values(target).iter().zip(values(online)).zip(old) {
                for ((t, o), old) in t.iter().zip(&o).zip(old) {
                    assert_eq!(*t, (1.0 - tau) * old + tau * o, "{algo}: Polyak mismatch");
                }
            }
        }
    }
}

#[test]
fn policy_loss_of_agent_m_moves_only_agent_ms_actor() {
    for algo in [Algo::Hmca, Algo::Masac, Algo::Maddpg, Algo::Sal] {
        let cfg = small_cfg(algo);
        let mut net = ActorCritic::new(&cfg, LAYOUT).unwrap();
        let bt = random_batch(4, 8);
        let (per_agent, _) = net.actor_loss_per_agent(&bt).unwrap();
        let m = 1;
        let grads = per_agent.get(m).unwrap().backward().unwrap();
        for critic in &net.critic().unwrap().vars {
            assert!(
                grads.get(critic.as_tensor()).is_none(),
                "{algo}: critic got a gradient"
            );
        }
        for (name, var) in {
            let p = net.actor().unwrap();
            p.names.iter().zip(&p.vars)
        } {
            let g = grads.get(var.as_tensor()).expect("actor gradient");
            for agent in 0..LAYOUT.agents {
                let norm: f32 = g
                    .get(agent)
                    .unwrap()
                    .sqr()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar()
                    .unwrap();
                if agent == m {
                    assert!(norm > 0.0, "{algo}: {name} of agent {m} gets no gradient");
                } else {
                    assert_eq!(norm, 0.0, "{algo}: {name} of agent {agent} moved");
                }
            }
        }
    }
}

#[test]
fn exported_policy_round_trips_bit_identically() {
    for algo in [
        Algo::Hmca,
        Algo::Masac,
        Algo::Maddpg,
        Algo::Sal,
        Algo::Mappo,
    ] {
        let cfg = small_cfg(algo);
        let mut learner = crate::make_learner(&cfg, LAYOUT).unwrap();
        if !learner.on_policy() {
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            learner.insert(&random_rows(&mut rng, 16), 0).unwrap();
            learner.update().unwrap().expect("ready");
        }
        let w = learner.export_policy().unwrap();
        let mut policy = crate::make_policy(&cfg, LAYOUT).unwrap();
        policy.load(&w).unwrap();
        assert_eq!(policy.version(), w.version);
        let obs: Vec<f32> = (0..2 * LAYOUT.state_dim)
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let mut a1 = vec![0.0; 2 * LAYOUT.agents * LAYOUT.action_dim];
        let mut lp = vec![0.0; 2 * LAYOUT.agents];
        policy
            .act(&obs, 2, ActMode::Deterministic, &mut a1, &mut lp)
            .unwrap();
        // A fresh policy loading the same bytes acts bit-identically.
        let mut again = crate::make_policy(&cfg, LAYOUT).unwrap();
        again.load(&w).unwrap();
        let mut a2 = vec![0.0; a1.len()];
        again
            .act(&obs, 2, ActMode::Deterministic, &mut a2, &mut lp)
            .unwrap();
        assert_eq!(a1, a2, "{algo}");
        assert!(a1.iter().all(|x| x.abs() <= 1.0));
        // Weights of another algorithm are refused.
        let mut other = w.clone();
        other.algo = "random".into();
        assert!(policy.load(&other).is_err());
    }
    // …and weights of another shape.
    let cfg = small_cfg(Algo::Masac);
    let w = crate::make_learner(&cfg, LAYOUT)
        .unwrap()
        .export_policy()
        .unwrap();
    let mut bigger = small_cfg(Algo::Masac);
    bigger.train.hidden = 32;
    assert!(
        crate::make_policy(&bigger, LAYOUT)
            .unwrap()
            .load(&w)
            .is_err()
    );
}

#[test]
fn checkpoint_round_trip_restores_networks_optimiser_and_counters() {
    let dir = std::env::temp_dir().join(format!("uavirs-ckpt-test-{}", std::process::id()));
    for algo in [Algo::Hmca, Algo::Maddpg] {
        let cfg = small_cfg(algo);
        let mut a = OffPolicyLearner::new(&cfg, LAYOUT).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        a.insert(&random_rows(&mut rng, 20), 0).unwrap();
        for _ in 0..3 {
            a.update().unwrap();
        }
        a.save(&dir, true).unwrap();
        let mut b = OffPolicyLearner::new(&cfg, LAYOUT).unwrap();
        b.load(&dir).unwrap();
        assert_eq!(b.updates(), 3);
        assert_eq!(b.stored(), 20);
        assert_eq!(b.replay().inserted(), 20);
        for (x, y) in [
            (a.net.actor().unwrap(), b.net.actor().unwrap()),
            (a.net.critic().unwrap(), b.net.critic().unwrap()),
            (a.net.actor_target().unwrap(), b.net.actor_target().unwrap()),
            (
                a.net.critic_target().unwrap(),
                b.net.critic_target().unwrap(),
            ),
        ] {
            assert_eq!(values(x), values(y), "{algo}");
        }
        assert_eq!(a.net.critic_opt.to_flat(), b.net.critic_opt.to_flat());
        assert_eq!(a.net.actor_opt.to_flat(), b.net.actor_opt.to_flat());
        assert_eq!(
            a.export_policy().unwrap().version,
            b.export_policy().unwrap().version
        );
        // Another algorithm refuses the checkpoint.
        let other = if algo == Algo::Hmca {
            Algo::Masac
        } else {
            Algo::Hmca
        };
        let mut c = OffPolicyLearner::new(&small_cfg(other), LAYOUT).unwrap();
        assert!(c.load(&dir).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn untrained_policy_explores_uniformly_and_gravity_pulls_speed_to_v_me() {
    let cfg = small_cfg(Algo::Hmca);
    let layout = crate::layout_of(&cfg.scenario);
    let mut learner = crate::make_learner(&cfg, layout).unwrap();
    let mut policy = crate::make_policy(&cfg, layout).unwrap();
    let n = 256;
    let obs = vec![0.1; n * layout.state_dim];
    let mut act = vec![0.0; n * layout.agents * layout.action_dim];
    let mut lp = vec![0.0; n * layout.agents];
    policy
        .act(
            &obs,
            n,
            ActMode::Explore { progress: 0.0 },
            &mut act,
            &mut lp,
        )
        .unwrap();
    let mean = act.iter().sum::<f32>() / act.len() as f32;
    assert!(mean.abs() < 0.05, "uniform warm-up mean {mean}");
    // A trained version with progress 0: the speed is pure N(v_me, σ0²) noise.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    learner
        .insert(&random_rows_for(layout, &mut rng, 16), 0)
        .unwrap();
    let mut w = learner.export_policy().unwrap();
    w.version = 1;
    policy.load(&w).unwrap();
    policy
        .act(
            &obs,
            n,
            ActMode::Explore { progress: 0.0 },
            &mut act,
            &mut lp,
        )
        .unwrap();
    let speeds: Vec<f64> = act
        .chunks_exact(layout.action_dim)
        .map(|a| cfg.scenario.action_speed(a))
        .collect();
    let mean_v = speeds.iter().sum::<f64>() / speeds.len() as f64;
    let v_me = cfg.scenario.min_power_speed();
    assert!(
        (mean_v - v_me).abs() < 0.3,
        "mean speed {mean_v}, v_me {v_me}"
    );
    // Progress 1: gravity leaves the sampled speed alone (only clipping applies).
    policy.set_seed(11);
    let mut det = vec![0.0; act.len()];
    policy
        .act(
            &obs,
            n,
            ActMode::Explore { progress: 1.0 },
            &mut det,
            &mut lp,
        )
        .unwrap();
    assert!(det.iter().all(|x| x.abs() <= 1.0));
}

fn random_rows_for(layout: TransitionLayout, rng: &mut impl Rng, n: usize) -> Vec<f32> {
    (0..n * layout.width())
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect()
}

/// `train.actor_delay`: during the first N updates the critics learn and the actors (and
/// their targets) stay exactly as initialised, on the fused engine and on candle's path;
/// from update N + 1 the actors move.
#[test]
fn an_actor_delay_holds_the_actors_while_the_critics_learn() {
    for algo in [Algo::Hmca, Algo::Masac, Algo::Maddpg, Algo::Sal] {
        for fused in [true, false] {
            let mut cfg = small_cfg(algo);
            cfg.train.actor_delay = 2;
            cfg.train.fused_update = fused;
            let mut net = ActorCritic::new(&cfg, LAYOUT).unwrap();
            let bt = random_batch(3, 8);
            let actor0 = values(net.actor().unwrap());
            let actor_t0 = values(net.actor_target().unwrap());
            let critic0 = values(net.critic().unwrap());
            for _ in 0..2 {
                net.update_on(&bt).unwrap();
            }
            let what = format!("{algo}, fused {fused}");
            assert_eq!(values(net.actor().unwrap()), actor0, "{what}: actor moved");
            assert_eq!(values(net.actor_target().unwrap()), actor_t0, "{what}");
            assert_ne!(
                values(net.critic().unwrap()),
                critic0,
                "{what}: critic idle"
            );
            net.update_on(&bt).unwrap();
            assert_ne!(
                values(net.actor().unwrap()),
                actor0,
                "{what}: actor still held"
            );
        }
    }
}
