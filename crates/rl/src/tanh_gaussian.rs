//! The tanh-squashed diagonal Gaussian of the SAC-family actors, one action component at a
//! time on plain `f32`s: written once for the fused engine ([`crate::fused::actor`]) and the
//! batch-1 policy ([`crate::policy`]). The tensor version is [`crate::nets::tanh_gaussian_sample`];
//! the arithmetic here is its operation for operation (constants rounded from `f64` as
//! candle's `affine` rounds them), so the engine matches candle's autograd.

use crate::nets::{LOG_STD_MAX, LOG_STD_MIN};

/// ½ ln(2π), rounded from `f64`.
pub const HALF_LOG_2PI: f32 = 0.918_938_533_204_672_7_f64 as f32;
/// 2 ln 2, rounded from `f64`.
const LN_2_X2: f32 = (2.0 * std::f64::consts::LN_2) as f32;

/// Numerically stable softplus, as [`crate::nets::softplus`]: max(x, 0) + ln(1 + e^{−|x|}).
#[inline(always)]
pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + ((-x.abs()).exp() + 1.0).ln()
}

/// d softplus / dx = σ(x), stable on both sides.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// The head's raw log σ clamped into [`LOG_STD_MIN`], [`LOG_STD_MAX`].
#[inline(always)]
pub fn clamp_log_std(raw: f32) -> f32 {
    raw.clamp(LOG_STD_MIN, LOG_STD_MAX)
}

/// Gradient factor of [`clamp_log_std`] in candle (maximum then minimum): 1 inside, ½ on a
/// bound (tie), 0 outside.
#[inline(always)]
pub fn clamp_grad(raw: f32) -> f32 {
    if raw > LOG_STD_MIN && raw < LOG_STD_MAX {
        1.0
    } else if raw == LOG_STD_MIN || raw == LOG_STD_MAX {
        0.5
    } else {
        0.0
    }
}

/// The pre-tanh sample u = μ + e^{log σ} ε (`log_std` clamped).
#[inline(always)]
pub fn pre_tanh(mean: f32, log_std: f32, eps: f32) -> f32 {
    mean + log_std.exp() * eps
}

/// One component of a reparameterised sample.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// Squashed action tanh(u).
    pub action: f32,
    /// This component's term of log π (sum them over the action).
    pub logp: f32,
}

/// Sample component from the head's `mean` and raw log σ with noise `eps`: the action tanh(u)
/// and its log-density term, log N(u; μ, σ) − log(1 − tanh²u), the latter as
/// 2(log 2 − u − softplus(−2u)) (exact and finite for any u).
#[inline(always)]
pub fn sample(mean: f32, raw_log_std: f32, eps: f32) -> Sample {
    let log_std = clamp_log_std(raw_log_std);
    let u = pre_tanh(mean, log_std, eps);
    let normal = (eps * eps) * -0.5 + -HALF_LOG_2PI - log_std;
    let corr = (softplus(u * -2.0) + u) * -2.0 + LN_2_X2;
    Sample {
        action: u.tanh(),
        logp: normal - corr,
    }
}

/// Gradients w.r.t. the head's mean and raw log σ of one [`sample`] component, from `dact`
/// (the loss gradient w.r.t. the squashed `action`) and `dlogp` (w.r.t. log π).
#[inline(always)]
pub fn backward(
    mean: f32,
    raw_log_std: f32,
    eps: f32,
    action: f32,
    dact: f32,
    dlogp: f32,
) -> (f32, f32) {
    let log_std = clamp_log_std(raw_log_std);
    let u = pre_tanh(mean, log_std, eps);
    // ∂ log π / ∂u through the correction: 2 − 4σ(−2u).
    let du_logp = 2.0 - 4.0 * sigmoid(-2.0 * u);
    let du = -(dact * (action * action - 1.0)) + dlogp * du_logp;
    let dls = du * eps * log_std.exp() - dlogp;
    (du, dls * clamp_grad(raw_log_std))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constants_are_the_rounded_f64_values() {
        assert_eq!(
            HALF_LOG_2PI,
            (0.5 * (2.0 * std::f64::consts::PI).ln()) as f32
        );
        assert_eq!(LN_2_X2, 2.0 * std::f32::consts::LN_2);
    }

    #[test]
    fn sample_matches_the_tensor_path() {
        use candle_core::{Device, Tensor};
        let (mean, raw, eps) = (
            [0.3f32, -1.2, 4.0],
            [-0.7f32, 3.0, -25.0],
            [0.5f32, -1.5, 2.0],
        );
        let t = |v: &[f32]| Tensor::from_slice(v, (1, 3), &Device::Cpu).unwrap();
        let ls = t(&raw).clamp(LOG_STD_MIN, LOG_STD_MAX).unwrap();
        let (act, logp) = crate::nets::tanh_gaussian_sample(&t(&mean), &ls, &t(&eps)).unwrap();
        let act: Vec<Vec<f32>> = act.to_vec2().unwrap();
        let logp: Vec<f32> = logp.to_vec1().unwrap();
        let mut lp = 0.0f32;
        for j in 0..3 {
            let s = sample(mean[j], raw[j], eps[j]);
            assert_eq!(s.action, act[0][j]);
            lp += s.logp;
        }
        assert!((lp - logp[0]).abs() <= 1e-5 * (1.0 + logp[0].abs()));
    }
}
