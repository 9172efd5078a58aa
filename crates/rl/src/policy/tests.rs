use super::*;
use rand::Rng;

fn policies(algo: Algo) -> (ActorPolicy, ActorPolicy, TransitionLayout) {
    let mut cfg = RunConfig::default();
    cfg.train.algo = algo;
    cfg.train.hidden = 64;
    cfg.scenario.uav.count = 3;
    let layout = crate::layout_of(&cfg.scenario);
    let shapes = match algo {
        Algo::Mappo => mappo_actor_arch(&cfg, layout).shapes(),
        _ => actor_arch(&cfg, layout).shapes(),
    };
    // Plain init (log σ of MAPPO uniform in ±1), version 1: the trained path.
    let bytes = ParamSet::init(&shapes, 77)
        .unwrap()
        .to_safetensors(None)
        .unwrap();
    let weights = PolicyWeights {
        version: 1,
        algo: algo.name().into(),
        bytes,
    };
    let mut host = ActorPolicy::new(&cfg, layout).unwrap();
    let mut candle = ActorPolicy::new(&cfg, layout).unwrap();
    candle.candle_only = true;
    for p in [&mut host, &mut candle] {
        p.load(&weights).unwrap();
        p.set_seed(9);
    }
    (host, candle, layout)
}

/// The batch-1 host forward agrees with candle's within 1e-6 (the mat-vec sums in another
/// order) and draws the same noise in the same order, for every actor kind and mode.
#[test]
fn batch1_host_path_matches_candle() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for algo in [Algo::Hmca, Algo::Masac, Algo::Maddpg, Algo::Mappo] {
        let (mut host, mut candle, l) = policies(algo);
        let (mut worst_a, mut worst_lp) = (0.0f32, 0.0f32);
        for step in 0..50 {
            let obs: Vec<f32> = (0..l.state_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let mode = if step % 2 == 0 {
                ActMode::Explore { progress: 0.3 }
            } else {
                ActMode::Deterministic
            };
            let n_act = l.agents * l.action_dim;
            let (mut a1, mut a2) = (vec![0.0; n_act], vec![0.0; n_act]);
            let (mut p1, mut p2) = (vec![0.0; l.agents], vec![0.0; l.agents]);
            host.act(&obs, 1, mode, &mut a1, &mut p1).unwrap();
            candle.act(&obs, 1, mode, &mut a2, &mut p2).unwrap();
            for (x, y) in a1.iter().zip(&a2) {
                worst_a = worst_a.max((x - y).abs());
            }
            for (x, y) in p1.iter().zip(&p2) {
                worst_lp = worst_lp.max((x - y).abs() / y.abs().max(1.0));
            }
        }
        assert!(
            worst_a < 1e-6 && worst_lp < 1e-6,
            "{algo:?}: max |Δaction| {worst_a:e}, max relative |Δlogp| {worst_lp:e}"
        );
        println!("{algo:?}: max |Δaction| {worst_a:e}, max relative |Δlogp| {worst_lp:e}");
    }
}

/// Guided exploration: at progress 0 every exploring copy flies the heuristic's actions; past
/// `guide_fraction` none does; in between, about 1 − progress / fraction of them; the
/// deterministic mode is never guided.
#[test]
fn guided_exploration_follows_its_schedule() {
    let mut cfg = RunConfig::default();
    cfg.train.hidden = 16;
    cfg.scenario.uav.count = 3;
    cfg.train.guide_fraction = 0.5;
    let layout = crate::layout_of(&cfg.scenario);
    let mut policy = ActorPolicy::new(&cfg, layout).unwrap();
    let mut heuristic = HeuristicPolicy::new(&cfg, layout);
    let n = 200;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let obs: Vec<f32> = (0..n * layout.state_dim)
        .map(|_| rng.random_range(-0.9..0.9))
        .collect();
    let per_copy = layout.agents * layout.action_dim;
    let mut scripted = vec![0.0; n * per_copy];
    let mut lp = vec![0.0; n * layout.agents];
    let explore = ActMode::Explore { progress: 0.0 };
    heuristic
        .act(&obs, n, explore, &mut scripted, &mut lp)
        .unwrap();
    let mut guided_copies = |mode: ActMode| {
        let mut actions = vec![0.0; n * per_copy];
        policy.act(&obs, n, mode, &mut actions, &mut lp).unwrap();
        actions
            .chunks_exact(per_copy)
            .zip(scripted.chunks_exact(per_copy))
            .filter(|(a, h)| a == h)
            .count()
    };
    assert_eq!(guided_copies(ActMode::Explore { progress: 0.0 }), n);
    assert_eq!(guided_copies(ActMode::Explore { progress: 0.5 }), 0);
    assert_eq!(guided_copies(ActMode::Deterministic), 0);
    let half = guided_copies(ActMode::Explore { progress: 0.25 });
    assert!(
        (70..=130).contains(&half),
        "{half} of {n} copies guided at p = 0.5"
    );
}

/// Under residual control the learner's initial actor (what it publishes first) flies a = 0,
/// the heuristic itself, in the deterministic mode, and still explores around it.
#[test]
fn a_residual_actor_starts_on_the_heuristic() {
    for algo in [Algo::Sal, Algo::Maddpg] {
        let mut cfg = RunConfig::default();
        cfg.train.algo = algo;
        cfg.train.hidden = 16;
        cfg.scenario.uav.count = 3;
        cfg.scenario.uav.residual_scale = 0.5;
        let layout = crate::layout_of(&cfg.scenario);
        let learner = crate::offpolicy::ActorCritic::new(&cfg, layout).unwrap();
        let mut weights = learner.export_policy().unwrap();
        weights.version = 1;
        let mut policy = ActorPolicy::new(&cfg, layout).unwrap();
        policy.load(&weights).unwrap();
        let n = 4;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let obs: Vec<f32> = (0..n * layout.state_dim)
            .map(|_| rng.random_range(-0.9..0.9))
            .collect();
        let mut actions = vec![1.0; n * layout.agents * layout.action_dim];
        let mut lp = vec![0.0; n * layout.agents];
        policy
            .act(&obs, n, ActMode::Deterministic, &mut actions, &mut lp)
            .unwrap();
        assert!(actions.iter().all(|&a| a == 0.0), "{algo:?}: {actions:?}");
        let explore = ActMode::Explore { progress: 0.5 };
        policy.act(&obs, n, explore, &mut actions, &mut lp).unwrap();
        assert!(actions.iter().any(|&a| a != 0.0), "{algo:?} explores");
    }
}
