//! The twin self-attention critics (docs/model.md §8, Eq. (28)) by hand: forward with stored
//! activations, full backward to the weights (critic step) and backward to the own actions
//! only (policy step, critic weights constant).
//!
//! Copy `c = j·A + m` is agent m of twin j, as in [`crate::nets::AttentionCriticArch`].

use super::gemm::{Bf16Ws, Parallelism, n, t};
use super::layout::Layout;
use super::simd::{self, Att, AttGrads, bias_relu, col_sums, relu_mask};
use crate::RlError;

#[derive(Debug, Clone, Copy)]
pub struct CriticDims {
    pub agents: usize,
    pub state: usize,
    pub action: usize,
    pub hidden: usize,
    pub att: usize,
    pub twins: usize,
}

impl CriticDims {
    pub fn copies(&self) -> usize {
        self.twins * self.agents
    }
    pub fn input(&self) -> usize {
        self.state + self.action
    }
}

/// Offsets of `critic.g.w`, `.g.b`, `.wq`, `.wk`, `.wv`, `.f1.w`, `.f1.b`, `.f2.w`, `.f2.b`
/// in a flat buffer.
#[derive(Debug, Clone, Copy)]
pub struct CriticLayout {
    pub gw: usize,
    pub gb: usize,
    pub wq: usize,
    pub wk: usize,
    pub wv: usize,
    pub f1w: usize,
    pub f1b: usize,
    pub f2w: usize,
    pub f2b: usize,
}

impl CriticLayout {
    pub fn new(l: &Layout) -> Result<Self, RlError> {
        let o = |t: &str| l.offset(&format!("critic.{t}"));
        Ok(Self {
            gw: o("g.w")?,
            gb: o("g.b")?,
            wq: o("wq")?,
            wk: o("wk")?,
            wv: o("wv")?,
            f1w: o("f1.w")?,
            f1b: o("f1.b")?,
            f2w: o("f2.w")?,
            f2b: o("f2.b")?,
        })
    }
}

/// Activations and gradient scratch of one critic pass.
pub struct CriticAct {
    pub batch: usize,
    /// `[A, B, S + D]`: (s, own_m).
    pub x_in: Vec<f32>,
    /// `[N, B, H]` after ReLU.
    pub e: Vec<f32>,
    /// `[N, B, K]`.
    pub q: Vec<f32>,
    /// `[T, A, B, K]` keys and values of the `others` actions.
    pub k: Vec<f32>,
    pub v: Vec<f32>,
    /// Attention weights `[T, B, A, A]`.
    pub w: Vec<f32>,
    /// Attention output `[N, B, K]`.
    pub x: Vec<f32>,
    /// `[N, B, H]` after ReLU.
    pub h: Vec<f32>,
    /// Q `[N, B]`.
    pub qv: Vec<f32>,
    // gradient scratch
    pub dz1: Vec<f32>,
    pub dx: Vec<f32>,
    pub dq: Vec<f32>,
    pub dk: Vec<f32>,
    pub dv: Vec<f32>,
    pub de: Vec<f32>,
    /// GEMM precision switch and bf16 packing buffers of this workspace.
    pub bf: Bf16Ws,
}

impl CriticAct {
    pub fn new(d: CriticDims, batch: usize) -> Self {
        let (nc, h, k) = (d.copies(), d.hidden, d.att);
        let ta = d.twins * d.agents;
        Self {
            batch,
            x_in: vec![0.0; d.agents * batch * d.input()],
            e: vec![0.0; nc * batch * h],
            q: vec![0.0; nc * batch * k],
            k: vec![0.0; ta * batch * k],
            v: vec![0.0; ta * batch * k],
            w: vec![0.0; d.twins * batch * d.agents * d.agents],
            x: vec![0.0; nc * batch * k],
            h: vec![0.0; nc * batch * h],
            qv: vec![0.0; nc * batch],
            dz1: vec![0.0; nc * batch * h],
            dx: vec![0.0; nc * batch * k],
            dq: vec![0.0; nc * batch * k],
            dk: vec![0.0; ta * batch * k],
            dv: vec![0.0; ta * batch * k],
            de: vec![0.0; nc * batch * h],
            bf: Bf16Ws::default(),
        }
    }
}

/// Q of every copy (in `w.qv`, `[N, B]`) for state `s` `[B, S]`, `own` and `others`
/// `[A, B, D]` (agent-major).
#[allow(clippy::too_many_arguments)]
pub fn forward(
    d: CriticDims,
    l: &CriticLayout,
    p: &[f32],
    s: &[f32],
    own: &[f32],
    others: &[f32],
    w: &mut CriticAct,
    par: Parallelism,
) {
    let (na, sd, ad, h, kd, b) = (d.agents, d.state, d.action, d.hidden, d.att, w.batch);
    let inp = d.input();
    for m in 0..na {
        for r in 0..b {
            let row = &mut w.x_in[(m * b + r) * inp..(m * b + r + 1) * inp];
            row[..sd].copy_from_slice(&s[r * sd..(r + 1) * sd]);
            row[sd..].copy_from_slice(&own[(m * b + r) * ad..(m * b + r + 1) * ad]);
        }
    }
    for j in 0..d.twins {
        for m in 0..na {
            let c = j * na + m;
            let e = &mut w.e[c * b * h..(c + 1) * b * h];
            let xm = &w.x_in[m * b * inp..(m + 1) * b * inp];
            w.bf.mm(
                b,
                h,
                inp,
                e,
                h,
                false,
                n(xm, inp),
                n(&p[l.gw + c * inp * h..], h),
                par,
            );
            bias_relu(e, &p[l.gb + c * h..l.gb + (c + 1) * h]);
        }
    }
    let scale = (1.0 / (kd as f64).sqrt()) as f32;
    if na > 1 {
        let ab = na * b;
        for j in 0..d.twins {
            let ej = &w.e[j * ab * h..(j + 1) * ab * h];
            let qj = &mut w.q[j * ab * kd..(j + 1) * ab * kd];
            w.bf.mm(
                ab,
                kd,
                h,
                qj,
                kd,
                false,
                n(ej, h),
                n(&p[l.wq + j * h * kd..], kd),
                par,
            );
            let kj = &mut w.k[j * ab * kd..(j + 1) * ab * kd];
            w.bf.mm(
                ab,
                kd,
                ad,
                kj,
                kd,
                false,
                n(others, ad),
                n(&p[l.wk + j * ad * kd..], kd),
                par,
            );
            let vj = &mut w.v[j * ab * kd..(j + 1) * ab * kd];
            w.bf.mm(
                ab,
                kd,
                ad,
                vj,
                kd,
                false,
                n(others, ad),
                n(&p[l.wv + j * ad * kd..], kd),
                par,
            );
        }
        let att = Att {
            twins: d.twins,
            agents: na,
            batch: b,
            dim: kd,
            scale,
        };
        simd::attention_fwd(att, &w.q, &w.k, &w.v, &mut w.w, &mut w.x);
    } else {
        w.x.fill(0.0);
        w.w.fill(0.0);
    }
    for c in 0..d.copies() {
        let hc = &mut w.h[c * b * h..(c + 1) * b * h];
        let f1 = l.f1w + c * (h + kd) * h;
        let ec = &w.e[c * b * h..(c + 1) * b * h];
        w.bf.mm(b, h, h, hc, h, false, n(ec, h), n(&p[f1..], h), par);
        if na > 1 {
            let xc = &w.x[c * b * kd..(c + 1) * b * kd];
            w.bf.mm(
                b,
                h,
                kd,
                hc,
                h,
                true,
                n(xc, kd),
                n(&p[f1 + h * h..], h),
                par,
            );
        }
        bias_relu(hc, &p[l.f1b + c * h..l.f1b + (c + 1) * h]);
        let f2 = &p[l.f2w + c * h..l.f2w + (c + 1) * h];
        simd::gemv_rows(&mut w.qv[c * b..(c + 1) * b], hc, f2, p[l.f2b + c]);
    }
}

/// Shared first half of both backward passes: from `dqv` `[N, B]` to `de` (through f2, f1
/// and the attention's query); with `g` also the weight gradients of f1, f2, wq, wk, wv.
fn backward_to_e(
    d: CriticDims,
    l: &CriticLayout,
    p: &[f32],
    others: &[f32],
    dqv: &[f32],
    w: &mut CriticAct,
    mut g: Option<&mut [f32]>,
    par: Parallelism,
) {
    let (na, ad, h, kd, b) = (d.agents, d.action, d.hidden, d.att, w.batch);
    for c in 0..d.copies() {
        let hc = &w.h[c * b * h..(c + 1) * b * h];
        let f2 = &p[l.f2w + c * h..l.f2w + (c + 1) * h];
        let dz = &mut w.dz1[c * b * h..(c + 1) * b * h];
        let dqc = &dqv[c * b..(c + 1) * b];
        let gf2 = g
            .as_deref_mut()
            .map(|g| &mut g[l.f2w + c * h..l.f2w + (c + 1) * h]);
        simd::f2_backward(gf2, dz, hc, dqc, f2);
        if let Some(g) = g.as_deref_mut() {
            let mut gb = 0.0f32;
            for &dq in dqc {
                gb += dq;
            }
            g[l.f2b + c] = gb;
        }
        let f1 = l.f1w + c * (h + kd) * h;
        if let Some(g) = g.as_deref_mut() {
            let ec = &w.e[c * b * h..(c + 1) * b * h];
            w.bf.mm(h, h, b, &mut g[f1..], h, false, t(ec, h), n(dz, h), par);
            let xc = &w.x[c * b * kd..(c + 1) * b * kd];
            w.bf.mm(
                kd,
                h,
                b,
                &mut g[f1 + h * h..],
                h,
                false,
                t(xc, kd),
                n(dz, h),
                par,
            );
            col_sums(&mut g[l.f1b + c * h..l.f1b + (c + 1) * h], dz);
        }
        let de = &mut w.de[c * b * h..(c + 1) * b * h];
        w.bf.mm(b, h, h, de, h, false, n(dz, h), t(&p[f1..], h), par);
        if na > 1 {
            let dx = &mut w.dx[c * b * kd..(c + 1) * b * kd];
            w.bf.mm(
                b,
                kd,
                h,
                dx,
                kd,
                false,
                n(dz, h),
                t(&p[f1 + h * h..], h),
                par,
            );
        }
    }
    if na == 1 {
        return;
    }
    let att = Att {
        twins: d.twins,
        agents: na,
        batch: b,
        dim: kd,
        scale: (1.0 / (kd as f64).sqrt()) as f32,
    };
    let grads = AttGrads {
        dq: &mut w.dq,
        dkv: if g.is_some() {
            Some((&mut w.dk[..], &mut w.dv[..]))
        } else {
            None
        },
    };
    simd::attention_bwd(att, &w.q, &w.k, &w.v, &w.w, &w.dx, grads);
    let ab = na * b;
    for j in 0..d.twins {
        let dqj = &w.dq[j * ab * kd..(j + 1) * ab * kd];
        if let Some(g) = g.as_deref_mut() {
            let ej = &w.e[j * ab * h..(j + 1) * ab * h];
            w.bf.mm(
                h,
                kd,
                ab,
                &mut g[l.wq + j * h * kd..],
                kd,
                false,
                t(ej, h),
                n(dqj, kd),
                par,
            );
            let dkj = &w.dk[j * ab * kd..(j + 1) * ab * kd];
            w.bf.mm(
                ad,
                kd,
                ab,
                &mut g[l.wk + j * ad * kd..],
                kd,
                false,
                t(others, ad),
                n(dkj, kd),
                par,
            );
            let dvj = &w.dv[j * ab * kd..(j + 1) * ab * kd];
            w.bf.mm(
                ad,
                kd,
                ab,
                &mut g[l.wv + j * ad * kd..],
                kd,
                false,
                t(others, ad),
                n(dvj, kd),
                par,
            );
        }
        let dej = &mut w.de[j * ab * h..(j + 1) * ab * h];
        w.bf.mm(
            ab,
            h,
            kd,
            dej,
            h,
            true,
            n(dqj, kd),
            t(&p[l.wq + j * h * kd..], kd),
            par,
        );
    }
}

/// Full backward of the critic loss with `dqv = ∂L/∂Q` `[N, B]` into the weight gradients
/// `g` (layout of the parameters, overwritten; with one agent wq/wk/wv stay untouched).
#[allow(clippy::too_many_arguments)]
pub fn backward(
    d: CriticDims,
    l: &CriticLayout,
    p: &[f32],
    others: &[f32],
    dqv: &[f32],
    w: &mut CriticAct,
    g: &mut [f32],
    par: Parallelism,
) {
    let (na, h, b) = (d.agents, d.hidden, w.batch);
    let inp = d.input();
    backward_to_e(d, l, p, others, dqv, w, Some(g), par);
    relu_mask(&mut w.de, &w.e);
    for j in 0..d.twins {
        for m in 0..na {
            let c = j * na + m;
            let dze = &w.de[c * b * h..(c + 1) * b * h];
            let xm = &w.x_in[m * b * inp..(m + 1) * b * inp];
            w.bf.mm(
                inp,
                h,
                b,
                &mut g[l.gw + c * inp * h..],
                h,
                false,
                t(xm, inp),
                n(dze, h),
                par,
            );
            col_sums(&mut g[l.gb + c * h..l.gb + (c + 1) * h], dze);
        }
    }
}

/// Backward to the own actions only: `down` `[A, B, D]` = Σ_twins ∂L/∂own (overwritten);
/// the critic weights are constants here.
#[allow(clippy::too_many_arguments)]
pub fn backward_to_own(
    d: CriticDims,
    l: &CriticLayout,
    p: &[f32],
    others: &[f32],
    dqv: &[f32],
    w: &mut CriticAct,
    down: &mut [f32],
    par: Parallelism,
) {
    let (na, sd, ad, h, b) = (d.agents, d.state, d.action, d.hidden, w.batch);
    let inp = d.input();
    backward_to_e(d, l, p, others, dqv, w, None, par);
    relu_mask(&mut w.de, &w.e);
    for m in 0..na {
        let dm = &mut down[m * b * ad..(m + 1) * b * ad];
        for j in 0..d.twins {
            let c = j * na + m;
            let dze = &w.de[c * b * h..(c + 1) * b * h];
            // rows S..S+D of g.w_c, read transposed: [H, D] → operand D... (k = H).
            let wa = &p[l.gw + c * inp * h + sd * h..];
            w.bf.mm(b, ad, h, dm, ad, j > 0, n(dze, h), t(wa, h), par);
        }
    }
}
