//! The twin self-attention critics (docs/model.md §8, Eq. (28)) by hand: forward with stored
//! activations, full backward to the weights (critic step) and backward to the own actions
//! only (policy step, critic weights constant).
//!
//! Copy `c = j·A + m` is agent m of twin j, as in [`crate::nets::AttentionCriticArch`].
//!
//! Keys and values come from the `others` actions (the paper's Eq. (28)) or, with
//! `kv_embeddings` (MAAC's choice), from the embeddings e_n = ReLU(g_n([s, a_n])) of those
//! actions: a second pass of the g layers over `others`, whose gradient in the critic step
//! joins that of the own pass (one shared g per copy).

use super::gemm::{Bf16Ws, Parallelism, n, t};
use super::layout::Layout;
use super::simd::{self, Att, AttGrads, bias_relu, col_sums, col_sums_add, relu_mask};
use crate::RlError;

#[derive(Debug, Clone, Copy)]
pub struct CriticDims {
    pub agents: usize,
    pub state: usize,
    pub action: usize,
    pub hidden: usize,
    pub att: usize,
    pub twins: usize,
    /// Keys and values from the embeddings of `others` (MAAC) instead of the actions.
    pub kv_embeddings: bool,
}

impl CriticDims {
    pub fn copies(&self) -> usize {
        self.twins * self.agents
    }
    pub fn input(&self) -> usize {
        self.state + self.action
    }
    /// Width of what the keys and values are computed from.
    pub fn kv_input(&self) -> usize {
        if self.kv_embeddings {
            self.hidden
        } else {
            self.action
        }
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

impl CriticLayout {
    /// Twin `j` of a critic with dims `d` as a one-twin critic in the same flat buffer: every
    /// offset moved to that twin's first copy (copies are twin-major, `c = j·A + m`).
    pub fn twin(&self, d: CriticDims, j: usize) -> Self {
        let (na, h, kd, inp, kvi) = (d.agents, d.hidden, d.att, d.input(), d.kv_input());
        Self {
            gw: self.gw + j * na * inp * h,
            gb: self.gb + j * na * h,
            wq: self.wq + j * h * kd,
            wk: self.wk + j * kvi * kd,
            wv: self.wv + j * kvi * kd,
            f1w: self.f1w + j * na * (h + kd) * h,
            f1b: self.f1b + j * na * h,
            f2w: self.f2w + j * na * h,
            f2b: self.f2b + j * na,
        }
    }

    /// (offset, length) of every tensor's share of one twin, at this (one-twin) layout.
    pub fn twin_ranges(&self, d: CriticDims) -> [(usize, usize); 9] {
        let (na, h, kd, inp, kvi) = (d.agents, d.hidden, d.att, d.input(), d.kv_input());
        [
            (self.gw, na * inp * h),
            (self.gb, na * h),
            (self.wq, h * kd),
            (self.wk, kvi * kd),
            (self.wv, kvi * kd),
            (self.f1w, na * (h + kd) * h),
            (self.f1b, na * h),
            (self.f2w, na * h),
            (self.f2b, na),
        ]
    }
}

/// Activations and gradient scratch of one critic pass.
pub struct CriticAct {
    pub batch: usize,
    /// `[A, B, S + D]`: (s, own_m).
    pub x_in: Vec<f32>,
    /// `[N, B, H]` after ReLU.
    pub e: Vec<f32>,
    /// With `kv_embeddings` (else empty): `[A, B, S + D]` (s, others_m), and the embeddings
    /// of those rows `[N, B, H]` after ReLU, with their gradient scratch.
    pub x_o: Vec<f32>,
    pub e_o: Vec<f32>,
    pub de_o: Vec<f32>,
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
        let kv = usize::from(d.kv_embeddings);
        Self {
            batch,
            x_in: vec![0.0; d.agents * batch * d.input()],
            e: vec![0.0; nc * batch * h],
            x_o: vec![0.0; kv * d.agents * batch * d.input()],
            e_o: vec![0.0; kv * nc * batch * h],
            de_o: vec![0.0; kv * nc * batch * h],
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
    let (na, h, kd, b) = (d.agents, d.hidden, d.att, w.batch);
    let kvi = d.kv_input();
    fill_inputs(d, s, own, b, &mut w.x_in);
    embed(d, l, p, &w.x_in, &mut w.e, &mut w.bf, b, par);
    if d.kv_embeddings {
        fill_inputs(d, s, others, b, &mut w.x_o);
        embed(d, l, p, &w.x_o, &mut w.e_o, &mut w.bf, b, par);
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
            let kv_in = if d.kv_embeddings {
                &w.e_o[j * ab * h..(j + 1) * ab * h]
            } else {
                others
            };
            let kj = &mut w.k[j * ab * kd..(j + 1) * ab * kd];
            w.bf.mm(
                ab,
                kd,
                kvi,
                kj,
                kd,
                false,
                n(kv_in, kvi),
                n(&p[l.wk + j * kvi * kd..], kd),
                par,
            );
            let vj = &mut w.v[j * ab * kd..(j + 1) * ab * kd];
            w.bf.mm(
                ab,
                kd,
                kvi,
                vj,
                kd,
                false,
                n(kv_in, kvi),
                n(&p[l.wv + j * kvi * kd..], kd),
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
    let (na, h, kd, b) = (d.agents, d.hidden, d.att, w.batch);
    let kvi = d.kv_input();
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
            let kv_in = if d.kv_embeddings {
                &w.e_o[j * ab * h..(j + 1) * ab * h]
            } else {
                others
            };
            let dkj = &w.dk[j * ab * kd..(j + 1) * ab * kd];
            w.bf.mm(
                kvi,
                kd,
                ab,
                &mut g[l.wk + j * kvi * kd..],
                kd,
                false,
                t(kv_in, kvi),
                n(dkj, kd),
                par,
            );
            let dvj = &w.dv[j * ab * kd..(j + 1) * ab * kd];
            w.bf.mm(
                kvi,
                kd,
                ab,
                &mut g[l.wv + j * kvi * kd..],
                kd,
                false,
                t(kv_in, kvi),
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
    let (na, h, kd, b) = (d.agents, d.hidden, d.att, w.batch);
    backward_to_e(d, l, p, others, dqv, w, Some(g), par);
    relu_mask(&mut w.de, &w.e);
    embed_backward(d, l, &w.x_in, &w.de, &mut w.bf, g, b, false, par);
    if d.kv_embeddings && na > 1 {
        // The keys' and values' share of the g layers: dk·W_kᵀ + dv·W_vᵀ into e_o.
        let ab = na * b;
        for j in 0..d.twins {
            let deo = &mut w.de_o[j * ab * h..(j + 1) * ab * h];
            let (dkj, dvj) = (
                &w.dk[j * ab * kd..(j + 1) * ab * kd],
                &w.dv[j * ab * kd..(j + 1) * ab * kd],
            );
            let (wk, wv) = (&p[l.wk + j * h * kd..], &p[l.wv + j * h * kd..]);
            w.bf.mm(ab, h, kd, deo, h, false, n(dkj, kd), t(wk, kd), par);
            w.bf.mm(ab, h, kd, deo, h, true, n(dvj, kd), t(wv, kd), par);
        }
        relu_mask(&mut w.de_o, &w.e_o);
        embed_backward(d, l, &w.x_o, &w.de_o, &mut w.bf, g, b, true, par);
    }
}

/// `x` `[A, B, S + D]` = (s, `acts`_m) for every agent m; `acts` `[A, B, D]`.
fn fill_inputs(d: CriticDims, s: &[f32], acts: &[f32], b: usize, x: &mut [f32]) {
    let (sd, ad, inp) = (d.state, d.action, d.input());
    for m in 0..d.agents {
        for r in 0..b {
            let row = &mut x[(m * b + r) * inp..(m * b + r + 1) * inp];
            row[..sd].copy_from_slice(&s[r * sd..(r + 1) * sd]);
            row[sd..].copy_from_slice(&acts[(m * b + r) * ad..(m * b + r + 1) * ad]);
        }
    }
}

/// `e` `[N, B, H]` = ReLU(g_c(x_m)) for every copy c = (twin j, agent m).
#[allow(clippy::too_many_arguments)]
fn embed(
    d: CriticDims,
    l: &CriticLayout,
    p: &[f32],
    x: &[f32],
    e: &mut [f32],
    bf: &mut Bf16Ws,
    b: usize,
    par: Parallelism,
) {
    let (na, h, inp) = (d.agents, d.hidden, d.input());
    for j in 0..d.twins {
        for m in 0..na {
            let c = j * na + m;
            let ec = &mut e[c * b * h..(c + 1) * b * h];
            let xm = &x[m * b * inp..(m + 1) * b * inp];
            let gw = &p[l.gw + c * inp * h..];
            bf.mm(b, h, inp, ec, h, false, n(xm, inp), n(gw, h), par);
            bias_relu(ec, &p[l.gb + c * h..l.gb + (c + 1) * h]);
        }
    }
}

/// The g layers' weight gradients from `dze` (∂L/∂ pre-ReLU embeddings `[N, B, H]`) of
/// inputs `x` `[A, B, S + D]`, written into `g` (`acc`: added).
#[allow(clippy::too_many_arguments)]
fn embed_backward(
    d: CriticDims,
    l: &CriticLayout,
    x: &[f32],
    dze: &[f32],
    bf: &mut Bf16Ws,
    g: &mut [f32],
    b: usize,
    acc: bool,
    par: Parallelism,
) {
    let (na, h, inp) = (d.agents, d.hidden, d.input());
    for j in 0..d.twins {
        for m in 0..na {
            let c = j * na + m;
            let dzc = &dze[c * b * h..(c + 1) * b * h];
            let xm = &x[m * b * inp..(m + 1) * b * inp];
            let gw = &mut g[l.gw + c * inp * h..];
            bf.mm(inp, h, b, gw, h, acc, t(xm, inp), n(dzc, h), par);
            let gb = &mut g[l.gb + c * h..l.gb + (c + 1) * h];
            if acc {
                col_sums_add(gb, dzc);
            } else {
                col_sums(gb, dzc);
            }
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
