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

/// Mean wall time per phase of the fused HMCA update (ms per update) over `iters` updates
/// after 3 warm-up ones, on random batches at the sizes of `cfg` (fused_update forced on).
pub fn fused_phase_times(
    cfg: &RunConfig,
    layout: TransitionLayout,
    iters: usize,
) -> Result<crate::fused::PhaseTimes, crate::RlError> {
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
    Ok(crate::fused::PhaseTimes {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// `cargo test --release -p uavirs-rl --lib fused_phase_breakdown -- --ignored --nocapture`
    /// prints where the time of one paper-size fused update goes (not a timing assertion).
    #[test]
    #[ignore]
    fn fused_phase_breakdown() {
        let cfg = RunConfig::default();
        let layout = crate::layout_of(&cfg.scenario);
        let t = fused_phase_times(&cfg, layout, 20).unwrap();
        let total = t.target
            + t.critic_fwd
            + t.critic_bwd
            + t.critic_adam
            + t.actor_fwd
            + t.actor_critic_fwd
            + t.actor_critic_bwd
            + t.actor_bwd
            + t.actor_adam
            + t.polyak;
        println!("{}", serde_json::to_string_pretty(&t).unwrap());
        println!("total {total:.1} ms/update");
        println!(
            "full flat → ParamSet sync: {:.2} ms",
            sync_ms(&cfg, layout).unwrap()
        );
    }

    #[test]
    fn paper_size_hmca_update_is_about_6_5_gflop() {
        let cfg = RunConfig::default();
        let layout = crate::layout_of(&cfg.scenario);
        let g = update_flops(&cfg, layout) / 1e9;
        assert!((6.2..6.8).contains(&g), "{g} GFLOP");
    }
}
