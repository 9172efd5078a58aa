//! The tanh-squashed actors (all agents) by hand: forward with stored activations, backward
//! to the flat weight gradients. Gaussian heads (the SAC family) sample with reparameterised
//! noise; deterministic heads (MADDPG) output tanh of the head.

use super::gemm::{Bf16Ws, Parallelism, n, t};
use super::layout::MlpLayout;
use super::simd::{bias_add, bias_relu, col_sums, relu_mask};
use crate::tanh_gaussian;

/// Sizes of the stacked actors; tensor order as [`crate::nets::TanhActorArch::shapes`].
#[derive(Debug, Clone, Copy)]
pub struct ActorDims {
    pub agents: usize,
    pub state: usize,
    pub hidden: usize,
    pub action: usize,
    /// Gaussian head (mean, log σ) or, `false`, a deterministic one (pre-tanh action).
    pub stochastic: bool,
}

impl ActorDims {
    /// Width of the head: 2D (mean, log σ) or D.
    pub fn head(&self) -> usize {
        if self.stochastic {
            2 * self.action
        } else {
            self.action
        }
    }
}

/// Activations of one actor pass over a batch (all agents), agent-major.
pub struct ActorAct {
    pub batch: usize,
    /// `[A, B, H]` after ReLU.
    pub h1: Vec<f32>,
    pub h2: Vec<f32>,
    /// Head output `[A, B, 2D]` (mean, raw log σ), or `[A, B, D]` (deterministic).
    pub out: Vec<f32>,
    /// Squashed action tanh(u) `[A, B, D]`.
    pub act: Vec<f32>,
    /// log π `[A, B]` (0 for a deterministic head).
    pub logp: Vec<f32>,
    /// Gradient scratch: head `[A, B, head]`, hidden `[A, B, H]` ×2.
    pub dout: Vec<f32>,
    pub dh2: Vec<f32>,
    pub dh1: Vec<f32>,
    /// GEMM precision switch and bf16 packing buffers of this workspace.
    pub bf: Bf16Ws,
}

impl ActorAct {
    pub fn new(d: ActorDims, batch: usize) -> Self {
        let (a, h, k) = (d.agents, d.hidden, d.action);
        Self {
            batch,
            h1: vec![0.0; a * batch * h],
            h2: vec![0.0; a * batch * h],
            out: vec![0.0; a * batch * d.head()],
            act: vec![0.0; a * batch * k],
            logp: vec![0.0; a * batch],
            dout: vec![0.0; a * batch * d.head()],
            dh2: vec![0.0; a * batch * h],
            dh1: vec![0.0; a * batch * h],
            bf: Bf16Ws::default(),
        }
    }
}

/// Forward of all actors on `obs` `[B, S]` with noise `eps` `[A, B, D]` (read by Gaussian
/// heads only): actions, log π.
pub fn forward(
    d: ActorDims,
    l: &MlpLayout,
    p: &[f32],
    obs: &[f32],
    eps: &[f32],
    w: &mut ActorAct,
    par: Parallelism,
) {
    let (s, h, k, b) = (d.state, d.hidden, d.action, w.batch);
    let o2 = d.head();
    for m in 0..d.agents {
        let h1 = &mut w.h1[m * b * h..(m + 1) * b * h];
        w.bf.mm(
            b,
            h,
            s,
            h1,
            h,
            false,
            n(obs, s),
            n(&p[l.w1 + m * s * h..], h),
            par,
        );
        bias_relu(h1, &p[l.b1 + m * h..l.b1 + (m + 1) * h]);
        let h2 = &mut w.h2[m * b * h..(m + 1) * b * h];
        w.bf.mm(
            b,
            h,
            h,
            h2,
            h,
            false,
            n(h1, h),
            n(&p[l.w2 + m * h * h..], h),
            par,
        );
        bias_relu(h2, &p[l.b2 + m * h..l.b2 + (m + 1) * h]);
        let out = &mut w.out[m * b * o2..(m + 1) * b * o2];
        w.bf.mm(
            b,
            o2,
            h,
            out,
            o2,
            false,
            n(h2, h),
            n(&p[l.w3 + m * h * o2..], o2),
            par,
        );
        bias_add(out, &p[l.b3 + m * o2..l.b3 + (m + 1) * o2]);
        if !d.stochastic {
            let act = &mut w.act[m * b * k..(m + 1) * b * k];
            for (a, &u) in act.iter_mut().zip(&*out) {
                *a = u.tanh();
            }
            w.logp[m * b..(m + 1) * b].fill(0.0);
            continue;
        }
        for r in 0..b {
            let row = &out[r * o2..(r + 1) * o2];
            let base = (m * b + r) * k;
            let mut lp = 0.0f32;
            for j in 0..k {
                let c = tanh_gaussian::sample(row[j], row[k + j], eps[base + j]);
                w.act[base + j] = c.action;
                lp += c.logp;
            }
            w.logp[m * b + r] = lp;
        }
    }
}

/// Backward from `dact` `[A, B, D]` (loss gradient w.r.t. the squashed actions) and
/// `dlogp[m]` to the weight gradients `g` (same layout as the parameters, overwritten).
/// `dlogp[m]` is the gradient w.r.t. each log π of agent m (Gaussian head), or, for a
/// deterministic head, w.r.t. Σ head² (MADDPG's pre-activation penalty); the same for every
/// sample.
#[allow(clippy::too_many_arguments)]
pub fn backward(
    d: ActorDims,
    l: &MlpLayout,
    p: &[f32],
    obs: &[f32],
    eps: &[f32],
    dact: &[f32],
    dlogp: &[f32],
    w: &mut ActorAct,
    g: &mut [f32],
    par: Parallelism,
) {
    let (s, h, k, b) = (d.state, d.hidden, d.action, w.batch);
    let o2 = d.head();
    for m in 0..d.agents {
        let dl = dlogp[m];
        let dout = &mut w.dout[m * b * o2..(m + 1) * b * o2];
        let out = &w.out[m * b * o2..(m + 1) * b * o2];
        for r in 0..b {
            if !d.stochastic {
                for j in 0..k {
                    let i = r * k + j;
                    let a = w.act[m * b * k + i];
                    dout[i] = -(dact[m * b * k + i] * (a * a - 1.0)) + out[i] * dl * 2.0;
                }
                continue;
            }
            let base = (m * b + r) * k;
            for j in 0..k {
                let (mean, raw_ls) = (out[r * o2 + j], out[r * o2 + k + j]);
                let (a, e) = (w.act[base + j], eps[base + j]);
                let (dmean, dls) = tanh_gaussian::backward(mean, raw_ls, e, a, dact[base + j], dl);
                dout[r * o2 + j] = dmean;
                dout[r * o2 + k + j] = dls;
            }
        }
        let h2 = &w.h2[m * b * h..(m + 1) * b * h];
        let h1 = &w.h1[m * b * h..(m + 1) * b * h];
        // out layer
        w.bf.mm(
            h,
            o2,
            b,
            &mut g[l.w3 + m * h * o2..],
            o2,
            false,
            t(h2, h),
            n(dout, o2),
            par,
        );
        col_sums(&mut g[l.b3 + m * o2..l.b3 + (m + 1) * o2], dout);
        let dh2 = &mut w.dh2[m * b * h..(m + 1) * b * h];
        w.bf.mm(
            b,
            h,
            o2,
            dh2,
            h,
            false,
            n(dout, o2),
            t(&p[l.w3 + m * h * o2..], o2),
            par,
        );
        relu_mask(dh2, h2);
        w.bf.mm(
            h,
            h,
            b,
            &mut g[l.w2 + m * h * h..],
            h,
            false,
            t(h1, h),
            n(dh2, h),
            par,
        );
        col_sums(&mut g[l.b2 + m * h..l.b2 + (m + 1) * h], dh2);
        let dh1 = &mut w.dh1[m * b * h..(m + 1) * b * h];
        w.bf.mm(
            b,
            h,
            h,
            dh1,
            h,
            false,
            n(dh2, h),
            t(&p[l.w2 + m * h * h..], h),
            par,
        );
        relu_mask(dh1, h1);
        w.bf.mm(
            s,
            h,
            b,
            &mut g[l.w1 + m * s * h..],
            h,
            false,
            t(obs, s),
            n(dh1, h),
            par,
        );
        col_sums(&mut g[l.b1 + m * h..l.b1 + (m + 1) * h], dh1);
    }
}
