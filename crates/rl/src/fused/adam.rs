//! Adam and Polyak in single passes over flat parameter buffers.
//!
//! The moments stay in [`crate::optim::Adam`]'s per-tensor buffers (so checkpoints and
//! `to_flat` are those of the candle path); the parameters and gradients are flat, tensor `i`
//! at `offsets[i]..offsets[i + 1]`.

use crate::optim::Adam;

/// One Adam step, exactly the arithmetic of [`Adam::step`]; tensors with `has_grad(i) ==
/// false` are left alone (candle's GradStore has no entry for them).
pub fn adam_step(
    opt: &mut Adam,
    params: &mut [f32],
    grads: &[f32],
    offsets: &[usize],
    has_grad: impl Fn(usize) -> bool,
) {
    opt.step += 1;
    let t = opt.step as i32;
    let bc1 = 1.0 - opt.beta1.powi(t);
    let bc2 = 1.0 - opt.beta2.powi(t);
    let (b1, b2, eps) = (opt.beta1, opt.beta2, opt.eps);
    let step_size = opt.lr / bc1;
    let inv_sqrt_bc2 = 1.0 / bc2.sqrt();
    for i in 0..opt.m.len() {
        if !has_grad(i) {
            continue;
        }
        let (lo, hi) = (offsets[i], offsets[i + 1]);
        let p = &mut params[lo..hi];
        let g = &grads[lo..hi];
        let c = [b1, b2, eps, step_size, inv_sqrt_bc2];
        super::simd::adam(p, g, &mut opt.m[i], &mut opt.v[i], c);
    }
}

/// target ← (1 − τ) target + τ source, as [`crate::optim::polyak`].
pub fn polyak(target: &mut [f32], source: &[f32], tau: f32) {
    super::simd::polyak(target, source, tau);
}
