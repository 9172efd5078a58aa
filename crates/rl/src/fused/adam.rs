//! Adam and Polyak in single passes over flat parameter buffers.
//!
//! The moments stay in [`crate::optim::Adam`]'s per-tensor buffers (so checkpoints and
//! `to_flat` are those of the candle path); the parameters and gradients are flat, laid out
//! by a [`Layout`] of the same `shapes()` (its i-th tensor has the i-th moments).

use super::Layout;
use crate::optim::Adam;

/// One Adam step, exactly the arithmetic of [`Adam::step`]; tensors with `has_grad(name) ==
/// false` are left alone (candle's GradStore has no entry for them).
pub fn adam_step(
    opt: &mut Adam,
    params: &mut [f32],
    grads: &[f32],
    layout: &Layout,
    has_grad: impl Fn(&str) -> bool,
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
        super::simd::adam(p, g, &mut opt.m[i], &mut opt.v[i], c);
    }
}

/// target ← (1 − τ) target + τ source, as [`crate::optim::polyak`].
pub fn polyak(target: &mut [f32], source: &[f32], tau: f32) {
    super::simd::polyak(target, source, tau);
}
