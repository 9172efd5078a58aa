//! Helpers for benchmarks: FLOP count of one update and random replay rows.

use rand::{Rng, SeedableRng};

use crate::api::TransitionLayout;
use crate::config::RunConfig;
use crate::nets::Shapes;
use crate::offpolicy::CriticArch;

/// Matmul FLOPs (2 × multiply-adds) of one forward pass of a network over a batch `b`.
/// Per-agent weights `[copies, in, out]` see `b` rows per copy; the attention's shared
/// `W_q, W_k, W_v` (`[twins, in, out]`) see `agents × b` rows per twin.
fn forward_flops(shapes: &Shapes, b: usize, agents: usize) -> f64 {
    shapes
        .iter()
        .filter(|(n, s)| s.len() == 3 && !n.ends_with(".b"))
        .map(|(n, s)| {
            let rows = if n.ends_with(".wq") || n.ends_with(".wk") || n.ends_with(".wv") {
                agents * b
            } else {
                b
            };
            2.0 * (s[0] * rows * s[1] * s[2]) as f64
        })
        .sum()
}

/// FLOPs of one full off-policy update counted from the layer shapes (what the work needs,
/// not what candle does): target pass (actor + critic forward), critic step (forward +
/// backward ≈ 3 forwards), actor step (actor forward and backward ≈ 3, critic forward and its
/// input-gradient backward ≈ 2): 4 F_actor + 6 F_critic, plus the attention products.
pub fn update_flops(cfg: &RunConfig, layout: TransitionLayout) -> f64 {
    let b = cfg.train.batch;
    let a = layout.agents;
    let actor = crate::policy::actor_arch(cfg, layout).shapes();
    let Ok(critic_arch) = CriticArch::for_algo(&cfg.train, layout) else {
        return 0.0;
    };
    let mut fc = forward_flops(&critic_arch.shapes(), b, a);
    if let CriticArch::Attention(att) = critic_arch {
        // q·k and w·v: 2 products of [a, d] × [d, a] per twin and sample.
        fc += 2.0 * 2.0 * (att.twins * b * a * a * att.attention_dim) as f64;
        if att.kv_from_embeddings {
            // The second pass of the g layers, over the replayed actions.
            let g_in = att.state_dim + att.action_dim;
            fc += 2.0 * (att.twins * a * b * g_in * att.hidden) as f64;
        }
    }
    4.0 * forward_flops(&actor, b, a) + 6.0 * fc
}

/// `n` rows of uniform noise in [−1, 1] (benchmark replay content).
pub fn random_rows(layout: TransitionLayout, n: usize, seed: u64) -> Vec<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n * layout.width())
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect()
}

/// Mean wall time per phase of the fused update (ms per update) over `iters` updates
/// after 3 warm-up ones, on random batches at the sizes of `cfg` (fused_update forced on).
pub fn fused_phase_times(
    cfg: &RunConfig,
    layout: TransitionLayout,
    iters: usize,
) -> Result<crate::PhaseTimes, crate::RlError> {
    let mut cfg = cfg.clone();
    cfg.train.fused_update = true;
    let mut net = crate::offpolicy::ActorCritic::new(&cfg, layout)?;
    let mut batch = crate::replay::Batch::new(layout, cfg.train.batch);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for v in [
        &mut batch.states,
        &mut batch.actions,
        &mut batch.rewards,
        &mut batch.next_states,
    ] {
        v.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
    }
    for _ in 0..3 {
        net.update_on_batch(&batch)?;
    }
    let before = net.fused().map(|f| f.times).unwrap_or_default();
    for _ in 0..iters.max(1) {
        net.update_on_batch(&batch)?;
    }
    let after = net.fused().map(|f| f.times).unwrap_or_default();
    let n = (after.updates - before.updates).max(1) as f64;
    let d = |a: f64, b: f64| (a - b) / n;
    Ok(crate::PhaseTimes {
        updates: after.updates - before.updates,
        target: d(after.target, before.target),
        critic_fwd: d(after.critic_fwd, before.critic_fwd),
        critic_bwd: d(after.critic_bwd, before.critic_bwd),
        critic_adam: d(after.critic_adam, before.critic_adam),
        actor_fwd: d(after.actor_fwd, before.actor_fwd),
        actor_critic_fwd: d(after.actor_critic_fwd, before.actor_critic_fwd),
        actor_critic_bwd: d(after.actor_critic_bwd, before.actor_critic_bwd),
        actor_bwd: d(after.actor_bwd, before.actor_bwd),
        actor_adam: d(after.actor_adam, before.actor_adam),
        polyak: d(after.polyak, before.polyak),
    })
}

/// The engine an off-policy learner of `cfg` updates on: `"fused"` or `"candle"` (the
/// attention-embeddings ablation and `fused_update = false` run on candle).
pub fn engine_name(
    cfg: &RunConfig,
    layout: TransitionLayout,
) -> Result<&'static str, crate::RlError> {
    let net = crate::offpolicy::ActorCritic::new(cfg, layout)?;
    Ok(if net.is_fused() { "fused" } else { "candle" })
}

/// Milliseconds to copy all four fused parameter sets into their candle `ParamSet`s (the
/// lazy sync the learner does before a save; an export copies the actor only). Best of 5.
pub fn sync_ms(cfg: &RunConfig, layout: TransitionLayout) -> Result<f64, crate::RlError> {
    let mut cfg = cfg.clone();
    cfg.train.fused_update = true;
    let mut net = crate::offpolicy::ActorCritic::new(&cfg, layout)?;
    let batch = crate::replay::Batch::new(layout, cfg.train.batch);
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        net.update_on_batch(&batch)?;
        let t = std::time::Instant::now();
        net.sync()?;
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(best)
}

/// One GEMM shape of the update: `count` independent `m × k · k × n` products (e.g. one per
/// agent), operands stored transposed or not as the engine has them.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct GemmShape {
    pub name: &'static str,
    pub count: usize,
    pub m: usize,
    pub k: usize,
    pub n: usize,
    pub trans_a: bool,
    pub trans_b: bool,
}

/// The update's GEMM shapes at the paper's sizes (8 agents, hidden 256, batch 256; the
/// critic's first layer has K = 28 + 4, its f1 layer K = 256 + 64).
pub fn paper_gemm_shapes() -> Vec<GemmShape> {
    let s = |name, count, m, k, n, trans_a, trans_b| GemmShape {
        name,
        count,
        m,
        k,
        n,
        trans_a,
        trans_b,
    };
    vec![
        s("hidden fwd X·W", 8, 256, 256, 256, false, false),
        s("hidden dX = dY·Wᵀ", 8, 256, 256, 256, false, true),
        s("hidden dW = Xᵀ·dY", 8, 256, 256, 256, true, false),
        s("critic f1 [e, x]·W", 8, 256, 320, 256, false, false),
        s("actor layer 1", 8, 256, 28, 256, false, false),
        s("critic layer 1", 8, 256, 32, 256, false, false),
        s("actor head", 8, 256, 256, 8, false, false),
        s("critic head", 8, 256, 256, 1, false, false),
    ]
}

/// GFLOP/s of one shape on one thread, best of several runs (the machine may be shared).
#[derive(Debug, Clone, serde::Serialize)]
pub struct GemmRate {
    pub shape: GemmShape,
    /// f32 `gemm` crate.
    pub f32_gflops: f64,
    /// bf16 with both operands packed per call.
    pub bf16_gflops: f64,
    /// bf16 with B (the weights) packed beforehand: what the engine pays per activation.
    pub bf16_prepacked_b_gflops: f64,
    /// bf16 tile kernel alone, both operands packed beforehand.
    pub bf16_kernel_gflops: f64,
    /// `amx`, `avx512-bf16` or `portable` (the tile semantics in plain Rust: no speed-up
    /// expected).
    pub bf16_kernel: &'static str,
    /// Microseconds to pack one A (m × k) and one B (k × n) operand into tiles, best run.
    pub pack_a_us: f64,
    pub pack_b_us: f64,
}

/// Best-of-`runs` GFLOP/s of the f32 and bf16 GEMMs at `shapes`, one thread; each run
/// repeats the `count` products until ~`run_ms` milliseconds have passed.
pub fn gemm_rates(shapes: &[GemmShape], runs: usize, run_ms: f64) -> Vec<GemmRate> {
    use crate::fused::bf16::{Bf16Gemm, Kernel, PackedA, PackedB, mm_packed};
    use crate::fused::gemm::{Op, Parallelism, mm};
    let kern = Kernel::best();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    shapes
        .iter()
        .map(|sh| {
            let (m, k, n, cnt) = (sh.m, sh.k, sh.n, sh.count);
            let fill = |len: usize, rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f32> {
                (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect()
            };
            let a: Vec<Vec<f32>> = (0..cnt).map(|_| fill(m * k, &mut rng)).collect();
            let b: Vec<Vec<f32>> = (0..cnt).map(|_| fill(k * n, &mut rng)).collect();
            let mut c: Vec<Vec<f32>> = (0..cnt).map(|_| vec![0.0; m * n]).collect();
            fn op(d: &[f32], rows: usize, cols: usize, tr: bool) -> Op<'_> {
                if tr {
                    crate::fused::gemm::t(d, rows)
                } else {
                    crate::fused::gemm::n(d, cols)
                }
            }
            let flop = 2.0 * (m * n * k * cnt) as f64;
            // Best rate over runs; a run repeats `f` (all `count` products) for ~run_ms.
            let best = |f: &mut dyn FnMut()| -> f64 {
                f();
                let mut rate = 0.0f64;
                for _ in 0..runs.max(1) {
                    let t0 = std::time::Instant::now();
                    let mut reps = 0usize;
                    while reps == 0 || t0.elapsed().as_secs_f64() * 1e3 < run_ms {
                        f();
                        reps += 1;
                    }
                    let s = t0.elapsed().as_secs_f64();
                    rate = rate.max(flop * reps as f64 / s / 1e9);
                }
                rate
            };
            let f32_gflops = best(&mut || {
                for i in 0..cnt {
                    mm(
                        m,
                        n,
                        k,
                        &mut c[i],
                        n,
                        false,
                        op(&a[i], m, k, sh.trans_a),
                        op(&b[i], k, n, sh.trans_b),
                        Parallelism::None,
                    );
                }
            });
            let mut g = Bf16Gemm::new();
            let bf16_gflops = best(&mut || {
                for i in 0..cnt {
                    g.mm(
                        kern,
                        m,
                        n,
                        k,
                        &mut c[i],
                        n,
                        false,
                        op(&a[i], m, k, sh.trans_a),
                        op(&b[i], k, n, sh.trans_b),
                    );
                }
            });
            let packed_b: Vec<PackedB> = (0..cnt)
                .map(|i| {
                    let mut p = PackedB::new();
                    p.pack(k, n, op(&b[i], k, n, sh.trans_b));
                    p
                })
                .collect();
            let bf16_prepacked_b_gflops = best(&mut || {
                for i in 0..cnt {
                    g.mm_b(
                        kern,
                        m,
                        &mut c[i],
                        n,
                        false,
                        op(&a[i], m, k, sh.trans_a),
                        &packed_b[i],
                    );
                }
            });
            let packed_a: Vec<PackedA> = (0..cnt)
                .map(|i| {
                    let mut p = PackedA::new();
                    p.pack(m, k, op(&a[i], m, k, sh.trans_a));
                    p
                })
                .collect();
            let bf16_kernel_gflops = best(&mut || {
                for i in 0..cnt {
                    mm_packed(kern, &mut c[i], n, false, &packed_a[i], &packed_b[i]);
                }
            });
            // Packing alone: the same best-of-runs loop, as a time per operand.
            let mut pa = PackedA::new();
            let mut pb = PackedB::new();
            let per_op_us = |gflops: f64| flop / (gflops * 1e9) / cnt as f64 * 1e6;
            let pack_a_us = per_op_us(best(&mut || {
                for ai in &a {
                    pa.pack(m, k, op(ai, m, k, sh.trans_a));
                }
            }));
            let pack_b_us = per_op_us(best(&mut || {
                for bi in &b {
                    pb.pack(k, n, op(bi, k, n, sh.trans_b));
                }
            }));
            GemmRate {
                shape: *sh,
                pack_a_us,
                pack_b_us,
                f32_gflops,
                bf16_gflops,
                bf16_prepacked_b_gflops,
                bf16_kernel_gflops,
                bf16_kernel: kern.name(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gemm_rates_cover_every_shape_with_positive_rates() {
        let shapes = [GemmShape {
            name: "tiny",
            count: 2,
            m: 17,
            k: 9,
            n: 5,
            trans_a: true,
            trans_b: true,
        }];
        let r = gemm_rates(&shapes, 1, 0.0);
        assert_eq!(r.len(), 1);
        assert!(r[0].f32_gflops > 0.0 && r[0].bf16_gflops > 0.0);
        assert!(r[0].bf16_prepacked_b_gflops > 0.0 && r[0].bf16_kernel_gflops > 0.0);
        assert_eq!(paper_gemm_shapes().len(), 8);
    }

    #[test]
    fn paper_size_hmca_update_is_about_6_5_gflop() {
        let cfg = RunConfig::default();
        let layout = crate::layout_of(&cfg.scenario);
        let g = update_flops(&cfg, layout) / 1e9;
        assert!((6.2..6.8).contains(&g), "{g} GFLOP");
    }
}
