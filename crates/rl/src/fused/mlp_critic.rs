//! The twin MLP critics of MASAC, SAL and MADDPG by hand (input → hidden → hidden → 1, ReLU):
//! forward with stored activations, full backward to the weights (critic step) and backward
//! to the own actions only (policy step, critic weights constant).
//!
//! Copy `c = j·A + m` is agent m of twin j, as in [`crate::nets::MlpCriticArch`]; its input
//! row is (s, joint action with block m from `own` and the rest from `others`) when
//! centralised, (s, own_m) when independent.

use super::gemm::{Bf16Ws, Parallelism, n, t};
use super::layout::MlpLayout;
use super::simd::{self, bias_relu, col_sums, relu_mask};

#[derive(Debug, Clone, Copy)]
pub struct MlpDims {
    pub agents: usize,
    pub state: usize,
    pub action: usize,
    pub hidden: usize,
    pub twins: usize,
    pub centralised: bool,
}

impl MlpDims {
    pub fn copies(&self) -> usize {
        self.twins * self.agents
    }

    /// Width of an input row, as [`crate::nets::MlpCriticArch::input_dim`].
    pub fn input(&self) -> usize {
        if self.centralised {
            self.state + self.agents * self.action
        } else {
            self.state + self.action
        }
    }

    /// First input row fed by agent m's own action.
    fn own_row(&self, m: usize) -> usize {
        if self.centralised {
            self.state + m * self.action
        } else {
            self.state
        }
    }
}

/// Activations and gradient scratch of one MLP critic pass.
pub struct MlpAct {
    pub batch: usize,
    /// `[A, B, input]`: agent m's input row (shared by its twins).
    pub x_in: Vec<f32>,
    /// `[N, B, H]` after ReLU.
    pub h1: Vec<f32>,
    pub h2: Vec<f32>,
    /// Q `[N, B]`.
    pub qv: Vec<f32>,
    /// Gradient scratch `[N, B, H]` before each ReLU.
    pub dz2: Vec<f32>,
    pub dz1: Vec<f32>,
    /// GEMM precision switch and bf16 packing buffers of this workspace.
    pub bf: Bf16Ws,
}

impl MlpAct {
    pub fn new(d: MlpDims, batch: usize) -> Self {
        let (nc, h) = (d.copies(), d.hidden);
        Self {
            batch,
            x_in: vec![0.0; d.agents * batch * d.input()],
            h1: vec![0.0; nc * batch * h],
            h2: vec![0.0; nc * batch * h],
            qv: vec![0.0; nc * batch],
            dz2: vec![0.0; nc * batch * h],
            dz1: vec![0.0; nc * batch * h],
            bf: Bf16Ws::default(),
        }
    }
}

/// Q of every copy (in `w.qv`, `[N, B]`) for state `s` `[B, S]`, `own` and `others`
/// `[A, B, D]` (agent-major).
pub fn forward(
    d: MlpDims,
    l: &MlpLayout,
    p: &[f32],
    s: &[f32],
    own: &[f32],
    others: &[f32],
    w: &mut MlpAct,
    par: Parallelism,
) {
    let (na, sd, ad, h, b) = (d.agents, d.state, d.action, d.hidden, w.batch);
    let inp = d.input();
    for m in 0..na {
        for r in 0..b {
            let row = &mut w.x_in[(m * b + r) * inp..(m * b + r + 1) * inp];
            row[..sd].copy_from_slice(&s[r * sd..(r + 1) * sd]);
            if d.centralised {
                for k in 0..na {
                    let src = if k == m { own } else { others };
                    let dst = &mut row[sd + k * ad..sd + (k + 1) * ad];
                    dst.copy_from_slice(&src[(k * b + r) * ad..(k * b + r + 1) * ad]);
                }
            } else {
                row[sd..].copy_from_slice(&own[(m * b + r) * ad..(m * b + r + 1) * ad]);
            }
        }
    }
    for c in 0..d.copies() {
        let m = c % na;
        let xm = &w.x_in[m * b * inp..(m + 1) * b * inp];
        let h1 = &mut w.h1[c * b * h..(c + 1) * b * h];
        let w1 = n(&p[l.w1 + c * inp * h..], h);
        w.bf.mm(b, h, inp, h1, h, false, n(xm, inp), w1, par);
        bias_relu(h1, &p[l.b1 + c * h..l.b1 + (c + 1) * h]);
        let h2 = &mut w.h2[c * b * h..(c + 1) * b * h];
        let w2 = n(&p[l.w2 + c * h * h..], h);
        w.bf.mm(b, h, h, h2, h, false, n(h1, h), w2, par);
        bias_relu(h2, &p[l.b2 + c * h..l.b2 + (c + 1) * h]);
        let w3 = &p[l.w3 + c * h..l.w3 + (c + 1) * h];
        simd::gemv_rows(&mut w.qv[c * b..(c + 1) * b], h2, w3, p[l.b3 + c]);
    }
}

/// Shared part of both backward passes: from `dqv` `[N, B]` to `w.dz1` (the gradient before
/// the first ReLU); with `g` also the weight gradients of out and l2.
fn backward_to_z1(
    d: MlpDims,
    l: &MlpLayout,
    p: &[f32],
    dqv: &[f32],
    w: &mut MlpAct,
    mut g: Option<&mut [f32]>,
    par: Parallelism,
) {
    let (h, b) = (d.hidden, w.batch);
    for c in 0..d.copies() {
        let h2 = &w.h2[c * b * h..(c + 1) * b * h];
        let w3 = &p[l.w3 + c * h..l.w3 + (c + 1) * h];
        let dz2 = &mut w.dz2[c * b * h..(c + 1) * b * h];
        let dqc = &dqv[c * b..(c + 1) * b];
        let g3 = g
            .as_deref_mut()
            .map(|g| &mut g[l.w3 + c * h..l.w3 + (c + 1) * h]);
        simd::f2_backward(g3, dz2, h2, dqc, w3);
        let h1 = &w.h1[c * b * h..(c + 1) * b * h];
        if let Some(g) = g.as_deref_mut() {
            g[l.b3 + c] = dqc.iter().sum();
            let g2 = &mut g[l.w2 + c * h * h..];
            w.bf.mm(h, h, b, g2, h, false, t(h1, h), n(dz2, h), par);
            col_sums(&mut g[l.b2 + c * h..l.b2 + (c + 1) * h], dz2);
        }
        let dz1 = &mut w.dz1[c * b * h..(c + 1) * b * h];
        let w2 = t(&p[l.w2 + c * h * h..], h);
        w.bf.mm(b, h, h, dz1, h, false, n(dz2, h), w2, par);
        relu_mask(dz1, h1);
    }
}

/// Full backward of the critic loss with `dqv = ∂L/∂Q` `[N, B]` into the weight gradients
/// `g` (layout of the parameters, overwritten).
pub fn backward(
    d: MlpDims,
    l: &MlpLayout,
    p: &[f32],
    dqv: &[f32],
    w: &mut MlpAct,
    g: &mut [f32],
    par: Parallelism,
) {
    let (na, h, b) = (d.agents, d.hidden, w.batch);
    let inp = d.input();
    backward_to_z1(d, l, p, dqv, w, Some(g), par);
    for c in 0..d.copies() {
        let m = c % na;
        let dz1 = &w.dz1[c * b * h..(c + 1) * b * h];
        let xm = &w.x_in[m * b * inp..(m + 1) * b * inp];
        let g1 = &mut g[l.w1 + c * inp * h..];
        w.bf.mm(inp, h, b, g1, h, false, t(xm, inp), n(dz1, h), par);
        col_sums(&mut g[l.b1 + c * h..l.b1 + (c + 1) * h], dz1);
    }
}

/// Backward to the own actions only: `down` `[A, B, D]` = Σ_twins ∂L/∂own (overwritten);
/// the critic weights are constants here.
pub fn backward_to_own(
    d: MlpDims,
    l: &MlpLayout,
    p: &[f32],
    dqv: &[f32],
    w: &mut MlpAct,
    down: &mut [f32],
    par: Parallelism,
) {
    let (na, ad, h, b) = (d.agents, d.action, d.hidden, w.batch);
    let inp = d.input();
    backward_to_z1(d, l, p, dqv, w, None, par);
    for m in 0..na {
        let dm = &mut down[m * b * ad..(m + 1) * b * ad];
        for j in 0..d.twins {
            let c = j * na + m;
            let dz1 = &w.dz1[c * b * h..(c + 1) * b * h];
            // The own-action rows of l1.w_c `[D, H]`, read transposed (k = H).
            let wa = &p[l.w1 + c * inp * h + d.own_row(m) * h..];
            w.bf.mm(b, ad, h, dm, ad, j > 0, n(dz1, h), t(wa, h), par);
        }
    }
}
