//! Adam and Polyak in single passes over flat parameter buffers.
//!
//! The moments stay in [`crate::optim::Adam`]'s per-tensor buffers (so checkpoints and
//! `to_flat` are those of the candle path); the parameters and gradients are flat, laid out
//! by a [`Layout`] of the same `shapes()` (its i-th tensor has the i-th moments).

use super::Layout;
use super::gemm::Parallelism;
use crate::optim::Adam;

/// Tensors from this many values on are stepped in two halves on two threads (below it the
/// join costs more than it saves). Element-wise, so the halves give the whole's bits.
const SPLIT_FROM: usize = 1 << 14;

fn two_threads(par: Parallelism) -> bool {
    matches!(par, Parallelism::Rayon(n) if n > 1)
}

/// One Adam step, exactly the arithmetic of [`Adam::step`]; tensors with `has_grad(name) ==
/// false` are left alone (candle's GradStore has no entry for them).
pub fn adam_step(
    opt: &mut Adam,
    params: &mut [f32],
    grads: &[f32],
    layout: &Layout,
    has_grad: impl Fn(&str) -> bool,
    par: Parallelism,
) {
    opt.step += 1;
    let t = opt.step as i32;
    let bc1 = 1.0 - opt.beta1.powi(t);
    let bc2 = 1.0 - opt.beta2.powi(t);
    let (b1, b2, eps) = (opt.beta1, opt.beta2, opt.eps);
    let step_size = opt.lr / bc1;
    let inv_sqrt_bc2 = 1.0 / bc2.sqrt();
    debug_assert_eq!(opt.m.len(), layout.tensors().count());
    for (i, (name, range)) in layout.tensors().enumerate() {
        if !has_grad(name) {
            continue;
        }
        let p = &mut params[range.clone()];
        let g = &grads[range];
        let c = [b1, b2, eps, step_size, inv_sqrt_bc2];
        let (m, v) = (&mut opt.m[i][..], &mut opt.v[i][..]);
        if two_threads(par) && p.len() >= SPLIT_FROM {
            let mid = p.len() / 2;
            let (p0, p1) = p.split_at_mut(mid);
            let (g0, g1) = g.split_at(mid);
            let (m0, m1) = m.split_at_mut(mid);
            let (v0, v1) = v.split_at_mut(mid);
            rayon::join(
                || super::simd::adam(p0, g0, m0, v0, c),
                || super::simd::adam(p1, g1, m1, v1, c),
            );
        } else {
            super::simd::adam(p, g, m, v, c);
        }
    }
}

/// target ← (1 − τ) target + τ source, as [`crate::optim::polyak`].
pub fn polyak(target: &mut [f32], source: &[f32], tau: f32, par: Parallelism) {
    if two_threads(par) && target.len() >= SPLIT_FROM {
        let mid = target.len() / 2;
        let (t0, t1) = target.split_at_mut(mid);
        let (s0, s1) = source.split_at(mid);
        rayon::join(
            || super::simd::polyak(t0, s0, tau),
            || super::simd::polyak(t1, s1, tau),
        );
    } else {
        super::simd::polyak(target, source, tau);
    }
}
