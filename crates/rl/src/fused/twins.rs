//! Two threads, two twins: a critic's twin copies (`c = j·A + m`, twin-major) are two
//! independent one-twin critics in the same flat buffers, so with two threads each twin runs
//! whole on one thread (its own activations and bf16 packing buffers, every GEMM unsplit)
//! instead of both threads splitting every GEMM. Per twin the arithmetic is the one-pass
//! arithmetic, so the results are bit-identical to one thread's.

use super::gemm::Parallelism;

/// Whether a pass of a critic with `twins` copies per agent runs them side by side.
pub fn splits(twins: usize, par: Parallelism) -> bool {
    twins == 2 && matches!(par, Parallelism::Rayon(n) if n > 1)
}

/// The two one-twin workspaces (each knows its one-twin layout into the full flat buffers,
/// offsets at the twin's first copy).
pub struct Halves<A> {
    pub acts: [A; 2],
    /// Twin 1's weight gradients at the flat layout's offsets (twin 0 writes the caller's
    /// buffer), copied over after the pass.
    g1: Vec<f32>,
    /// Twin 1's share of ∂L/∂own in the policy step.
    down1: Vec<f32>,
}

impl<A: Send> Halves<A> {
    pub fn new(acts: [A; 2], down_len: usize) -> Self {
        Self {
            acts,
            g1: Vec::new(),
            down1: vec![0.0; down_len],
        }
    }

    /// Both twins' forward passes; their Q `[A, B]` (from `q_of`) into `qv` `[2A, B]`.
    pub fn forward(
        &mut self,
        qv: &mut [f32],
        pass: impl Fn(&mut A) + Sync,
        q_of: impl Fn(&A) -> &[f32],
    ) {
        let [a0, a1] = &mut self.acts;
        rayon::join(|| pass(a0), || pass(a1));
        let half = qv.len() / 2;
        qv[..half].copy_from_slice(q_of(a0));
        qv[half..].copy_from_slice(q_of(a1));
    }

    /// Both twins' weight gradients into `g`, from `dqv` `[2A, B]`; `twin1` lists the
    /// (offset, length) of twin 1's share of each tensor that has a gradient.
    pub fn backward(
        &mut self,
        dqv: &[f32],
        g: &mut [f32],
        twin1: &[(usize, usize)],
        pass: impl Fn(&[f32], &mut A, &mut [f32]) + Sync,
    ) {
        self.g1.resize(g.len(), 0.0);
        let [a0, a1] = &mut self.acts;
        let (dq0, dq1) = dqv.split_at(dqv.len() / 2);
        let g1 = &mut self.g1;
        rayon::join(|| pass(dq0, a0, g), || pass(dq1, a1, g1));
        for &(off, len) in twin1 {
            g[off..off + len].copy_from_slice(&self.g1[off..off + len]);
        }
    }

    /// `down` = Σ_twins ∂L/∂own from `dqv` `[2A, B]`.
    pub fn backward_to_own(
        &mut self,
        dqv: &[f32],
        down: &mut [f32],
        pass: impl Fn(&[f32], &mut A, &mut [f32]) + Sync,
    ) {
        let [a0, a1] = &mut self.acts;
        let (dq0, dq1) = dqv.split_at(dqv.len() / 2);
        let down1 = &mut self.down1;
        rayon::join(|| pass(dq0, a0, down), || pass(dq1, a1, down1));
        for (x, y) in down.iter_mut().zip(self.down1.iter()) {
            *x += y;
        }
    }
}
