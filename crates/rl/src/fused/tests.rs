//! The fused update against candle's autograd: gradients, parameters after 1 and 3 updates,
//! Adam moments, statistics, on a small config, one agent, and a non-trivial size; HMCA
//! (attention critic) and MASAC, SAL, MADDPG (MLP critics, MADDPG's deterministic actor).

use candle_core::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::api::TransitionLayout;
use crate::config::{Algo, RunConfig};
use crate::offpolicy::{ActorCritic, BatchTensors};
use crate::replay::Batch;

#[derive(Clone, Copy)]
struct Size {
    agents: usize,
    state: usize,
    hidden: usize,
    att: usize,
    batch: usize,
}

const SMALL: Size = Size {
    agents: 3,
    state: 7,
    hidden: 16,
    att: 8,
    batch: 5,
};
const SINGLE: Size = Size {
    agents: 1,
    state: 7,
    hidden: 16,
    att: 8,
    batch: 5,
};
const MEDIUM: Size = Size {
    agents: 6,
    state: 20,
    hidden: 64,
    att: 32,
    batch: 48,
};

fn layout(sz: Size) -> TransitionLayout {
    TransitionLayout {
        state_dim: sz.state,
        agents: sz.agents,
        action_dim: 4,
    }
}

/// The MLP-critic learners the fused engine runs besides HMCA.
const MLP_ALGOS: [Algo; 3] = [Algo::Masac, Algo::Sal, Algo::Maddpg];

fn cfg(sz: Size, fused: bool, auto_alpha: bool) -> RunConfig {
    cfg_of(Algo::Hmca, sz, fused, auto_alpha)
}

fn cfg_of(algo: Algo, sz: Size, fused: bool, auto_alpha: bool) -> RunConfig {
    let mut cfg = RunConfig::default();
    cfg.train.algo = algo;
    cfg.train.hidden = sz.hidden;
    cfg.train.attention_dim = sz.att;
    cfg.train.batch = sz.batch;
    cfg.train.seed = 11;
    cfg.train.auto_alpha = auto_alpha;
    // A large step so three updates move the weights visibly.
    cfg.train.lr = Some(3e-3);
    cfg.train.fused_update = fused;
    // f32 GEMMs (the default, stated), so the fused engine can be held to candle's f32
    // autograd tightly; the bf16 tests ask for bf16 themselves.
    cfg.train.precision = crate::config::Precision::Fp32;
    cfg
}

fn random_batch(sz: Size, seed: u64) -> Batch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut b = Batch::new(layout(sz), sz.batch);
    for v in [
        &mut b.states,
        &mut b.actions,
        &mut b.rewards,
        &mut b.next_states,
    ] {
        v.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
    }
    b
}

fn values(p: &ParamSet) -> Vec<Vec<f32>> {
    p.vars
        .iter()
        .map(|v| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
        .collect()
}

fn close(what: &str, got: &[f32], want: &[f32], tol: f32) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tol * (1.0 + w.abs()),
            "{what}[{i}]: fused {g} vs candle {w}"
        );
    }
}

/// Tolerances of one precision: values (relative), gradients (of the tensor's largest entry
/// and of the entry itself).
#[derive(Clone, Copy)]
struct Tol {
    val: f32,
    grad_scale: f32,
    grad_rel: f32,
    /// Compare whole tensors by relative L2 error instead (bf16).
    grad_l2: Option<f64>,
}

const FP32: Tol = Tol {
    val: 1e-5,
    grad_scale: 1e-4,
    grad_rel: 1e-3,
    grad_l2: None,
};

/// bf16 GEMM inputs (8 mantissa bits, relative rounding ≤ 2⁻⁹ per operand) through up to
/// ~6 chained products, f32 accumulation: errors of a few 10⁻³ of the magnitudes involved,
/// amplified where a difference cancels (the TD error Q − y, batch sums of gradients).
/// Measured at MEDIUM: 0.3–8 % relative L2 per gradient tensor (actor.l1.w the largest);
/// a misplaced operand or tile gives O(100 %). The GEMM itself is checked tightly in
/// `bf16::tests`.
const BF16: Tol = Tol {
    val: 2e-2,
    grad_scale: 3e-2,
    grad_rel: 3e-2,
    grad_l2: Some(0.12),
};

/// Gradients: relative to the tensor's largest entry, so a wrong small component shows.
/// With bf16 the entries are sums over the batch with cancellation, whose rounding error
/// scales with the summed magnitudes rather than the result: there the whole tensor is
/// compared (relative L2 error), which any misplaced operand would still blow up.
fn close_grad(what: &str, got: &[f32], want: &[f32], tol: Tol) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    if let Some(l2) = tol.grad_l2 {
        let (mut d, mut w2) = (0.0f64, 0.0f64);
        for (g, w) in got.iter().zip(want) {
            d += f64::from(g - w).powi(2);
            w2 += f64::from(*w).powi(2);
        }
        let rel = (d / w2.max(1e-30)).sqrt();
        eprintln!("{what}: relative L2 error {rel:.2e}");
        assert!(rel <= l2, "{what}: relative L2 error {rel:.3e} > {l2}");
        return;
    }
    let scale = want.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tol.grad_scale * scale + tol.grad_rel * w.abs() + 1e-9,
            "{what}[{i}]: fused {g} vs candle {w} (scale {scale})"
        );
    }
}

fn tensor_vec(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

fn engine_for(net: &ActorCritic, batch: usize) -> FusedEngine {
    let mut f = FusedEngine::new(net.actor_arch, &net.critic_arch, batch).unwrap();
    f.action_reg = net.cfg.maddpg_action_reg;
    f.pull(
        net.actor().unwrap(),
        net.actor_target().unwrap(),
        net.critic().unwrap(),
        net.critic_target().unwrap(),
    )
    .unwrap();
    f
}

/// Critic and actor gradients of the fused backward equal candle's `loss.backward()`; with
/// `bf16` the large GEMMs run on the bf16 tile kernel (AMX, or the portable one). Returns the
/// fused critic and actor gradients.
fn check_gradients(sz: Size, bf16: bool) -> (Vec<f32>, Vec<f32>) {
    check_gradients_of(Algo::Hmca, sz, bf16)
}

fn check_gradients_of(algo: Algo, sz: Size, bf16: bool) -> (Vec<f32>, Vec<f32>) {
    check_gradients_with(cfg_of(algo, sz, false, false), sz, bf16)
}

/// As [`check_gradients_of`] for the (candle) learner of config `c`.
fn check_gradients_with(c: RunConfig, sz: Size, bf16: bool) -> (Vec<f32>, Vec<f32>) {
    let tol = if bf16 { BF16 } else { FP32 };
    let mut net = ActorCritic::new(&c, layout(sz)).unwrap();
    // Move away from the init (targets ≠ online) with a couple of candle updates.
    for s in 0..2 {
        let bt = BatchTensors::from_batch(&random_batch(sz, 100 + s), layout(sz)).unwrap();
        net.update_on(&bt).unwrap();
    }
    let batch = random_batch(sz, 7);
    let bt = BatchTensors::from_batch(&batch, layout(sz)).unwrap();
    let mut f = engine_for(&net, sz.batch);
    if bf16 {
        f.set_bf16_kernel(Some(bf16::Kernel::best()));
    }
    f.load_batch(&batch).unwrap();
    // Replay the candle learner's noise stream: same seed, two updates of two draws each
    // (MADDPG draws none and its actor reads no noise: the draws are harmless there).
    let mut rng = ChaCha8Rng::seed_from_u64(c.train.seed ^ 0x1ea2_0002);
    for _ in 0..4 {
        draw_noise(&mut rng, &mut f.eps);
    }
    let alphas = vec![(c.train.alpha.max(1e-12) as f32).ln().exp(); sz.agents];

    // TD target.
    let y = net.td_target(&bt).unwrap();
    draw_noise(&mut rng, &mut f.eps_t);
    f.td_target(&alphas, c.train.gamma as f32);
    close("td target", &f.y, &tensor_vec(&y), tol.val);

    // Critic gradient.
    let q = net
        .critic_arch
        .q(&net.critic().unwrap().tensors(), &bt.s, &bt.a, &bt.a, true)
        .unwrap();
    let loss = (q
        .broadcast_sub(&y.unsqueeze(0).unwrap())
        .unwrap()
        .sqr()
        .unwrap()
        .sum_all()
        .unwrap()
        / sz.batch as f64)
        .unwrap();
    let grads = loss.backward().unwrap();
    let (floss, _) = f.critic_grad();
    close(
        "critic loss",
        &[floss],
        &[loss.to_scalar::<f32>().unwrap()],
        tol.val,
    );
    for (name, var) in {
        let p = net.critic().unwrap();
        p.names.iter().zip(&p.vars)
    } {
        let got = &f.g_critic[f.critic_layout.range(name).unwrap()];
        match grads.get(var.as_tensor()) {
            Some(g) => close_grad(name, got, &tensor_vec(g), tol),
            None => assert!(!f.cn.has_grad(name), "{name}: no grad"),
        }
    }

    // Actor gradient through the (same) critic.
    let (per_agent, mean_logp) = net.actor_loss_per_agent(&bt).unwrap();
    let loss = per_agent.sum_all().unwrap();
    let grads = loss.backward().unwrap();
    draw_noise(&mut rng, &mut f.eps);
    let (floss, flogp) = f.actor_grad(&alphas);
    close(
        "actor loss",
        &[floss],
        &[loss.to_scalar::<f32>().unwrap()],
        tol.val,
    );
    close("mean logp", &flogp, &mean_logp, tol.val);
    for (name, var) in {
        let p = net.actor().unwrap();
        p.names.iter().zip(&p.vars)
    } {
        let got = &f.g_actor[f.actor_layout.range(name).unwrap()];
        let g = grads.get(var.as_tensor()).expect("actor grad");
        close_grad(name, got, &tensor_vec(g), tol);
    }
    (f.g_critic.clone(), f.g_actor.clone())
}

#[test]
fn gradients_match_candle_small() {
    check_gradients(SMALL, false);
}

#[test]
fn gradients_match_candle_single_agent() {
    check_gradients(SINGLE, false);
}

#[test]
fn gradients_match_candle_medium() {
    check_gradients(MEDIUM, false);
}

#[test]
fn gradients_match_candle_mlp_critics() {
    for algo in MLP_ALGOS {
        for sz in [SMALL, SINGLE, MEDIUM] {
            check_gradients_of(algo, sz, false);
        }
    }
}

/// The bf16 path within bf16 tolerances of candle's f32 autograd, and really taken (its
/// gradients differ from the fp32 engine's).
fn check_bf16_gradients(sz: Size) {
    check_bf16_gradients_of(Algo::Hmca, sz);
}

fn check_bf16_gradients_of(algo: Algo, sz: Size) {
    let (c32, a32) = check_gradients_of(algo, sz, false);
    let (c16, a16) = check_gradients_of(algo, sz, true);
    assert!(
        c32 != c16 && a32 != a16,
        "bf16 gradients equal the fp32 ones"
    );
}

#[test]
fn bf16_gradients_match_candle_medium() {
    check_bf16_gradients(MEDIUM);
}

#[test]
fn bf16_gradients_match_candle_mlp_critics_medium() {
    check_bf16_gradients_of(Algo::Masac, MEDIUM);
    check_bf16_gradients_of(Algo::Maddpg, MEDIUM);
}

#[test]
fn bf16_gradients_match_candle_single_agent() {
    check_bf16_gradients(Size {
        hidden: 32,
        batch: 24,
        ..SINGLE
    });
}

/// Full updates with bf16 GEMMs: deterministic, and near the fp32 engine after 3 steps.
#[test]
fn bf16_updates_are_deterministic_and_near_fp32() {
    let sz = MEDIUM;
    let run = |bf16: bool| {
        let mut net = ActorCritic::new(&cfg(sz, true, true), layout(sz)).unwrap();
        if bf16 {
            let f = net.fused_mut().unwrap();
            f.set_bf16_kernel(Some(bf16::Kernel::best()));
            assert!(f.bf16_kernel().is_some());
        }
        let mut stats = Vec::new();
        for step in 0..3 {
            let bt = BatchTensors::from_batch(&random_batch(sz, step), layout(sz)).unwrap();
            let s = net.update_on(&bt).unwrap();
            stats.push(vec![s.critic_loss, s.actor_loss, s.alpha, s.mean_q]);
        }
        (
            stats,
            values(net.actor().unwrap()),
            values(net.critic().unwrap()),
        )
    };
    let a = run(true);
    assert!(a == run(true), "two bf16 runs from the same seed differ");
    let b = run(false);
    assert!(a != b, "bf16 and fp32 gave identical runs");
    for (x, y) in a.0.iter().zip(&b.0) {
        close("bf16 stats", x, y, 5e-2);
    }
    // Adam steps of lr = 3e-3 on near-zero gradients may differ in sign: allow a few steps.
    for (x, y) in a.1.iter().chain(&a.2).zip(b.1.iter().chain(&b.2)) {
        for (p, q) in x.iter().zip(y) {
            assert!((p - q).abs() <= 2e-2, "bf16 vs fp32 weight {p} vs {q}");
        }
    }
}

/// `precision = "bf16-emulated"` gives the tile kernels' numerics on any machine: its
/// updates follow the portable tile kernel's closely (only the order of f32 sums differs).
#[test]
fn emulated_bf16_updates_follow_the_tile_kernel() {
    let sz = MEDIUM;
    let run = |kern: bf16::Kernel| {
        let mut c = cfg(sz, true, true);
        if kern.is_emulated() {
            c.train.precision = crate::config::Precision::Bf16Emulated;
        }
        let mut net = ActorCritic::new(&c, layout(sz)).unwrap();
        let f = net.fused_mut().unwrap();
        if !kern.is_emulated() {
            f.set_bf16_kernel(Some(kern));
        }
        assert_eq!(f.bf16_kernel(), Some(kern));
        for step in 0..3 {
            let bt = BatchTensors::from_batch(&random_batch(sz, step), layout(sz)).unwrap();
            net.update_on(&bt).unwrap();
        }
        (values(net.actor().unwrap()), values(net.critic().unwrap()))
    };
    let (e, p) = (run(bf16::Kernel::emulated()), run(bf16::Kernel::portable()));
    for (x, y) in e.0.iter().chain(&e.1).zip(p.0.iter().chain(&p.1)) {
        for (a, b) in x.iter().zip(y) {
            assert!((a - b).abs() <= 1e-3, "emulated vs tile weight {a} vs {b}");
        }
    }
}

#[test]
fn precision_fp32_by_default_and_bf16_on_the_hardware_kernel_when_asked() {
    use crate::config::Precision;
    assert_eq!(RunConfig::default().train.precision, Precision::Fp32);
    let from_empty_file = RunConfig::from_toml_str("").unwrap();
    assert_eq!(from_empty_file.train.precision, Precision::Fp32);
    let sz = SMALL;
    let mut c = cfg(sz, true, false);
    let net = ActorCritic::new(&c, layout(sz)).unwrap();
    assert!(net.fused().unwrap().bf16_kernel().is_none());
    c.train.precision = Precision::Bf16;
    let net = ActorCritic::new(&c, layout(sz)).unwrap();
    let k = net.fused().unwrap().bf16_kernel();
    assert_eq!(k.is_some(), bf16::backend() != bf16::Backend::None);
    assert_eq!(k, bf16::Kernel::native());
}

/// The four parameter sets of a learner, read through its syncing accessors.
fn all_values(net: &ActorCritic) -> Vec<Vec<Vec<f32>>> {
    [
        net.actor().unwrap(),
        net.actor_target().unwrap(),
        net.critic().unwrap(),
        net.critic_target().unwrap(),
    ]
    .into_iter()
    .map(values)
    .collect()
}

/// The engine keeps both copies honest: a candle critic step on a fused learner is taken by
/// its next fused update, and the accessors read what the fused update wrote.
#[test]
fn a_candle_step_on_a_fused_learner_reaches_the_next_fused_update() {
    let sz = SMALL;
    let mut fused = ActorCritic::new(&cfg(sz, true, false), layout(sz)).unwrap();
    let mut cand = ActorCritic::new(&cfg(sz, false, false), layout(sz)).unwrap();
    for step in 0..2u64 {
        let bt = BatchTensors::from_batch(&random_batch(sz, 60 + step), layout(sz)).unwrap();
        for net in [&mut fused, &mut cand] {
            let y = net.td_target(&bt).unwrap();
            net.critic_step(&bt, &y).unwrap();
            net.update_on(&bt).unwrap();
        }
        let f = fused.fused().unwrap();
        assert_eq!(values(fused.actor().unwrap()).concat(), f.actor);
        assert_eq!(
            values(fused.critic_target().unwrap()).concat(),
            f.critic_target
        );
        for (x, y) in all_values(&fused).iter().zip(all_values(&cand)) {
            for (vx, vy) in x.iter().zip(&y) {
                close(&format!("step {step}"), vx, vy, 1e-4);
            }
        }
    }
}

/// Parameters (all four sets), Adam moments and statistics after 1 and 3 updates.
fn check_updates(sz: Size, auto_alpha: bool) {
    check_updates_of(Algo::Hmca, sz, auto_alpha);
}

fn check_updates_of(algo: Algo, sz: Size, auto_alpha: bool) {
    check_updates_with(algo, sz, auto_alpha, |_| {});
}

/// As [`check_updates_of`], both learners' configs changed by `tweak`.
fn check_updates_with(algo: Algo, sz: Size, auto_alpha: bool, tweak: fn(&mut RunConfig)) {
    let (mut cf, mut cc) = (
        cfg_of(algo, sz, true, auto_alpha),
        cfg_of(algo, sz, false, auto_alpha),
    );
    tweak(&mut cf);
    tweak(&mut cc);
    let mut fused = ActorCritic::new(&cf, layout(sz)).unwrap();
    let mut cand = ActorCritic::new(&cc, layout(sz)).unwrap();
    assert!(fused.is_fused() && !cand.is_fused());
    for step in 0..3u64 {
        let bt = BatchTensors::from_batch(&random_batch(sz, 40 + step), layout(sz)).unwrap();
        let a = fused.update_on(&bt).unwrap();
        let b = cand.update_on(&bt).unwrap();
        let tol = 1e-4;
        close(
            "stats",
            &[a.critic_loss, a.actor_loss, a.alpha, a.mean_q],
            &[b.critic_loss, b.actor_loss, b.alpha, b.mean_q],
            tol,
        );
        if step == 0 || step == 2 {
            for (what, x, y) in [
                ("actor", fused.actor().unwrap(), cand.actor().unwrap()),
                (
                    "actor_target",
                    fused.actor_target().unwrap(),
                    cand.actor_target().unwrap(),
                ),
                ("critic", fused.critic().unwrap(), cand.critic().unwrap()),
                (
                    "critic_target",
                    fused.critic_target().unwrap(),
                    cand.critic_target().unwrap(),
                ),
            ] {
                for ((name, vx), vy) in x.names.iter().zip(values(x)).zip(values(y)) {
                    close(&format!("step {step} {what} {name}"), &vx, &vy, tol);
                }
            }
            close(
                "actor adam",
                &fused.actor_opt.to_flat()[2..],
                &cand.actor_opt.to_flat()[2..],
                tol,
            );
            close(
                "critic adam",
                &fused.critic_opt.to_flat()[2..],
                &cand.critic_opt.to_flat()[2..],
                tol,
            );
            assert_eq!(fused.actor_opt.step, cand.actor_opt.step);
            assert_eq!(fused.critic_opt.step, cand.critic_opt.step);
        }
    }
    assert_eq!(fused.updates, 3);
}

#[test]
fn updates_match_candle_small() {
    check_updates(SMALL, false);
    check_updates(SMALL, true);
}

#[test]
fn updates_match_candle_single_agent() {
    check_updates(SINGLE, true);
}

#[test]
fn updates_match_candle_medium() {
    check_updates(MEDIUM, false);
}

#[test]
fn updates_match_candle_mlp_critics() {
    for algo in MLP_ALGOS {
        check_updates_of(algo, SMALL, false);
        check_updates_of(algo, SMALL, true);
        check_updates_of(algo, SINGLE, true);
        check_updates_of(algo, MEDIUM, false);
    }
}

/// Every off-policy learner runs on the fused engine by default, the attention-embeddings
/// ablation included.
#[test]
fn fused_engine_covers_every_off_policy_learner_and_the_embeddings_ablation() {
    let sz = SMALL;
    for algo in [Algo::Hmca, Algo::Masac, Algo::Sal, Algo::Maddpg] {
        let net = ActorCritic::new(&cfg_of(algo, sz, true, false), layout(sz)).unwrap();
        assert!(net.is_fused(), "{algo} not fused");
        let net = ActorCritic::new(&cfg_of(algo, sz, false, false), layout(sz)).unwrap();
        assert!(!net.is_fused(), "{algo} fused without fused_update");
    }
    let mut c = cfg(sz, true, false);
    kv_embeddings(&mut c);
    assert!(ActorCritic::new(&c, layout(sz)).unwrap().is_fused());
}

fn kv_embeddings(c: &mut RunConfig) {
    c.train.attention_input = crate::config::AttentionInput::Embeddings;
}

/// Keys and values from the embeddings (MAAC): gradients and three updates against candle,
/// in f32 and (gradients) bf16.
#[test]
fn kv_embeddings_critic_matches_candle() {
    for sz in [SMALL, SINGLE, MEDIUM] {
        let mut c = cfg_of(Algo::Hmca, sz, false, false);
        kv_embeddings(&mut c);
        let (c32, _) = check_gradients_with(c.clone(), sz, false);
        if sz.agents > 1 {
            assert!(c32.iter().any(|&g| g != 0.0));
        }
        check_updates_with(Algo::Hmca, sz, true, kv_embeddings);
    }
    let mut c = cfg_of(Algo::Hmca, MEDIUM, false, false);
    kv_embeddings(&mut c);
    check_gradients_with(c, MEDIUM, true);
}

/// More critics than twins (`train.critics`): the minimum over all of them, gradients and
/// three updates against candle, attention and MLP critics.
#[test]
fn more_critics_match_candle() {
    let three = |c: &mut RunConfig| c.train.critics = Some(3);
    for algo in [Algo::Hmca, Algo::Sal] {
        let mut c = cfg_of(algo, SMALL, false, false);
        three(&mut c);
        check_gradients_with(c, SMALL, false);
        check_updates_with(algo, SMALL, true, three);
    }
}

#[test]
fn fused_update_is_deterministic() {
    for algo in [Algo::Hmca, Algo::Masac, Algo::Maddpg] {
        check_deterministic(algo);
    }
}

fn check_deterministic(algo: Algo) {
    let sz = SMALL;
    let run = || {
        let mut net = ActorCritic::new(&cfg_of(algo, sz, true, true), layout(sz)).unwrap();
        let mut stats = Vec::new();
        for step in 0..3 {
            let bt = BatchTensors::from_batch(&random_batch(sz, step), layout(sz)).unwrap();
            stats.push(format!("{:?}", net.update_on(&bt).unwrap()));
        }
        (
            stats,
            values(net.actor().unwrap()),
            values(net.critic().unwrap()),
            values(net.actor_target().unwrap()),
            values(net.critic_target().unwrap()),
            net.actor_opt.to_flat(),
            net.critic_opt.to_flat(),
        )
    };
    let a = run();
    let b = run();
    assert!(a == b, "{algo}: two fused runs from the same seed differ");
}

#[test]
fn one_and_two_threads_give_bit_identical_updates() {
    for algo in [Algo::Hmca, Algo::Masac, Algo::Sal, Algo::Maddpg] {
        check_threads(algo, None, |_| {});
    }
    // The twins side by side with keys and values from the embeddings (their gradients
    // accumulate into the g layers'), and with one agent (no attention).
    check_threads(Algo::Hmca, None, kv_embeddings);
    check_threads_at(Algo::Hmca, SINGLE, None, |_| {});
    // The bf16 path too (its row-split GEMMs): the machine's kernel, or the portable one.
    check_threads(Algo::Hmca, Some(bf16::Kernel::best()), |_| {});
    check_threads(Algo::Masac, Some(bf16::Kernel::best()), |_| {});
}

fn check_threads(algo: Algo, kern: Option<bf16::Kernel>, tweak: fn(&mut RunConfig)) {
    check_threads_at(algo, MEDIUM, kern, tweak);
}

fn check_threads_at(algo: Algo, sz: Size, kern: Option<bf16::Kernel>, tweak: fn(&mut RunConfig)) {
    let run = |par: Parallelism| {
        let mut cfg = cfg_of(algo, sz, true, true);
        tweak(&mut cfg);
        let mut net = ActorCritic::new(&cfg, layout(sz)).unwrap();
        net.fused_mut().unwrap().par = par;
        net.fused_mut().unwrap().set_bf16_kernel(kern);
        let mut stats = Vec::new();
        for step in 0..3 {
            let bt = BatchTensors::from_batch(&random_batch(sz, step), layout(sz)).unwrap();
            stats.push(format!("{:?}", net.update_on(&bt).unwrap()));
        }
        (
            stats,
            values(net.actor().unwrap()),
            values(net.critic().unwrap()),
            values(net.actor_target().unwrap()),
            values(net.critic_target().unwrap()),
            net.actor_opt.to_flat(),
            net.critic_opt.to_flat(),
        )
    };
    let a = run(Parallelism::None);
    let b = run(Parallelism::Rayon(2));
    assert!(
        a == b,
        "{algo}: the two-thread schedule changed the numbers"
    );
}

/// Entry points into single phases of the update, to compare each with the candle path.
impl FusedEngine {
    /// The TD target into `self.y` from the noise in `self.eps_t` (tests).
    fn td_target(&mut self, alphas: &[f32], gamma: f32) {
        let cx = self.ctx();
        td_target(
            cx,
            &self.actor_target,
            &self.critic_target,
            &self.batch,
            &self.eps_t,
            &mut self.aw_t,
            &mut self.cw_t,
            alphas,
            gamma,
            &mut self.y,
        );
    }

    /// Critic loss and its gradient into `g_critic` (tests). Returns (loss, mean Q).
    fn critic_grad(&mut self) -> (f32, f32) {
        let cx = self.ctx();
        let b = &self.batch;
        self.cw.forward(&self.critic, &b.s, &b.a, &b.a, cx.par);
        let out = critic_dq(cx, &self.cw, &self.y, &mut self.dqv);
        self.cw
            .backward(&self.critic, &b.a, &self.dqv, &mut self.g_critic, cx.par);
        out
    }

    /// Policy loss and its gradient into `g_actor` from the noise in `self.eps` (tests).
    fn actor_grad(&mut self, alphas: &[f32]) -> (f32, Vec<f32>) {
        let cx = self.ctx();
        actor::forward(
            cx.ad,
            &cx.al,
            &self.actor,
            &self.batch.s,
            &self.eps,
            &mut self.aw,
            cx.par,
        );
        let mut pg = PolicyGrad {
            actor: &self.actor,
            critic: &self.critic,
            batch: &self.batch,
            eps: &self.eps,
            aw: &mut self.aw,
            cw: &mut self.cw,
            dqv: &mut self.dqv,
            dact: &mut self.dact,
            dlogp: &mut self.dlogp,
            g_actor: &mut self.g_actor,
        };
        let (mut t, mut l) = (PhaseTimes::default(), Lap(Instant::now()));
        policy_grad(cx, &mut pg, alphas, &mut t, &mut l)
    }
}
