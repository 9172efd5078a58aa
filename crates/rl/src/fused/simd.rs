//! The element-wise kernels of the fused update, compiled twice: for the build's baseline and
//! with AVX-512 (chosen at run time). Without fast-math LLVM keeps the operation order, so
//! both versions give bit-identical results; the wide one is just faster.

/// Define `pub fn $name(args)`: the body inlined into a baseline and an AVX-512 copy, the
/// latter taken when the CPU has it.
macro_rules! multiversion {
    ($(#[$m:meta])* pub fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])*
        pub fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn imp($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                unsafe fn wide($($arg: $ty),*) {
                    imp($($arg),*)
                }
                if std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512vl")
                {
                    // SAFETY: the CPU has the features `wide` is compiled for.
                    return unsafe { wide($($arg),*) };
                }
            }
            imp($($arg),*)
        }
    };
}

#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    // 16 partial sums so the loop vectorises (fixed order: same result in every build).
    let mut acc = [0.0f32; 16];
    let ca = a.chunks_exact(16);
    let cb = b.chunks_exact(16);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..16 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s = 0.0f32;
    for v in acc {
        s += v;
    }
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

#[inline(always)]
pub fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

multiversion! {
    /// Each row of `dst` += `bias`, then ReLU.
    pub fn bias_relu(dst: &mut [f32], bias: &[f32]) {
        for row in dst.chunks_exact_mut(bias.len()) {
            for (v, b) in row.iter_mut().zip(bias) {
                *v = (*v + b).max(0.0);
            }
        }
    }
}

multiversion! {
    /// Each row of `dst` += `bias`.
    pub fn bias_add(dst: &mut [f32], bias: &[f32]) {
        for row in dst.chunks_exact_mut(bias.len()) {
            for (v, b) in row.iter_mut().zip(bias) {
                *v += b;
            }
        }
    }
}

multiversion! {
    /// ReLU backward: `d` = 0 where the ReLU output `act` is 0.
    pub fn relu_mask(d: &mut [f32], act: &[f32]) {
        for (d, &a) in d.iter_mut().zip(act) {
            *d = if a > 0.0 { *d } else { 0.0 };
        }
    }
}

multiversion! {
    /// Column sums of the rows of `src` into `dst` (overwritten).
    pub fn col_sums(dst: &mut [f32], src: &[f32]) {
        dst.fill(0.0);
        col_sums_add(dst, src);
    }
}

multiversion! {
    /// Column sums of the rows of `src` added to `dst`.
    pub fn col_sums_add(dst: &mut [f32], src: &[f32]) {
        for row in src.chunks_exact(dst.len()) {
            for (d, s) in dst.iter_mut().zip(row) {
                *d += s;
            }
        }
    }
}

multiversion! {
    /// `out[r] = dot(m[r, :], w) + bias` for the rows of `m` (`out.len()` rows).
    pub fn gemv_rows(out: &mut [f32], m: &[f32], w: &[f32], bias: f32) {
        for (o, row) in out.iter_mut().zip(m.chunks_exact(w.len())) {
            *o = dot(row, w) + bias;
        }
    }
}

multiversion! {
    /// f2 backward: `g = Σ_r dq[r] h[r, :]`, and `dz[r, :] = dq[r] w` where `h[r, :] > 0`
    /// (else 0).
    pub fn f2_backward(g: Option<&mut [f32]>, dz: &mut [f32], h: &[f32], dq: &[f32], w: &[f32]) {
        let n = w.len();
        if let Some(g) = g {
            g.fill(0.0);
            for (r, &d) in dq.iter().enumerate() {
                axpy(g, d, &h[r * n..(r + 1) * n]);
            }
        }
        for (r, &d) in dq.iter().enumerate() {
            let hr = &h[r * n..(r + 1) * n];
            let zr = &mut dz[r * n..(r + 1) * n];
            for ((z, &hv), &wv) in zr.iter_mut().zip(hr).zip(w) {
                let v = d * wv;
                *z = if hv > 0.0 { v } else { 0.0 };
            }
        }
    }
}

/// Sizes of the attention kernels.
#[derive(Clone, Copy)]
pub struct Att {
    pub twins: usize,
    pub agents: usize,
    pub batch: usize,
    pub dim: usize,
    pub scale: f32,
}

multiversion! {
    /// Masked softmax attention of every (twin, sample, agent): `w` `[T, B, A, A]`, `x`
    /// `[T·A, B, K]` from `q` `[T·A, B, K]`, `k`, `v` `[T, A, B, K]`.
    pub fn attention_fwd(d: Att, q: &[f32], k: &[f32], v: &[f32], w: &mut [f32], x: &mut [f32]) {
        let (na, b, kd) = (d.agents, d.batch, d.dim);
        let mut sc = [0.0f32; 64];
        for j in 0..d.twins {
            for r in 0..b {
                for m in 0..na {
                    let c = j * na + m;
                    let qrow = &q[(c * b + r) * kd..(c * b + r + 1) * kd];
                    let mut mx = f32::NEG_INFINITY;
                    for nn in 0..na {
                        if nn == m {
                            continue;
                        }
                        let kb = ((j * na + nn) * b + r) * kd;
                        let s = dot(qrow, &k[kb..kb + kd]) * d.scale;
                        sc[nn] = s;
                        mx = mx.max(s);
                    }
                    let mut sum = 0.0f32;
                    for nn in 0..na {
                        if nn == m {
                            sc[nn] = 0.0;
                        } else {
                            sc[nn] = (sc[nn] - mx).exp();
                            sum += sc[nn];
                        }
                    }
                    let wb = ((j * b + r) * na + m) * na;
                    let xrow = &mut x[(c * b + r) * kd..(c * b + r + 1) * kd];
                    xrow.fill(0.0);
                    for nn in 0..na {
                        let wt = sc[nn] / sum;
                        w[wb + nn] = wt;
                        if nn != m {
                            let vb = ((j * na + nn) * b + r) * kd;
                            axpy(xrow, wt, &v[vb..vb + kd]);
                        }
                    }
                }
            }
        }
    }
}

/// Buffers of the attention backward.
pub struct AttGrads<'a> {
    pub dq: &'a mut [f32],
    /// Key and value gradients; `None` when keys and values are constants.
    pub dkv: Option<(&'a mut [f32], &'a mut [f32])>,
}

multiversion! {
    /// Attention backward from `dx` `[T·A, B, K]`: `dq` (overwritten) and, if asked, `dk`,
    /// `dv` (overwritten).
    pub fn attention_bwd(
        d: Att,
        q: &[f32],
        k: &[f32],
        v: &[f32],
        w: &[f32],
        dx: &[f32],
        g: AttGrads<'_>,
    ) {
        let (na, b, kd) = (d.agents, d.batch, d.dim);
        let AttGrads { dq, mut dkv } = g;
        dq.fill(0.0);
        if let Some((dk, dv)) = dkv.as_mut() {
            dk.fill(0.0);
            dv.fill(0.0);
        }
        let mut dw = [0.0f32; 64];
        for j in 0..d.twins {
            for r in 0..b {
                for m in 0..na {
                    let c = j * na + m;
                    let xo = (c * b + r) * kd;
                    let dxr = &dx[xo..xo + kd];
                    let wb = ((j * b + r) * na + m) * na;
                    let mut sdot = 0.0f32;
                    for nn in 0..na {
                        if nn == m {
                            dw[nn] = 0.0;
                            continue;
                        }
                        let vb = ((j * na + nn) * b + r) * kd;
                        dw[nn] = dot(dxr, &v[vb..vb + kd]);
                        sdot += w[wb + nn] * dw[nn];
                        if let Some((_, dv)) = dkv.as_mut() {
                            axpy(&mut dv[vb..vb + kd], w[wb + nn], dxr);
                        }
                    }
                    for nn in 0..na {
                        if nn == m {
                            continue;
                        }
                        let ds = w[wb + nn] * (dw[nn] - sdot) * d.scale;
                        let kb = ((j * na + nn) * b + r) * kd;
                        axpy(&mut dq[xo..xo + kd], ds, &k[kb..kb + kd]);
                        if let Some((dk, _)) = dkv.as_mut() {
                            axpy(&mut dk[kb..kb + kd], ds, &q[xo..xo + kd]);
                        }
                    }
                }
            }
        }
    }
}

multiversion! {
    /// Adam on one tensor (the arithmetic of `optim::Adam::step`).
    pub fn adam(
        p: &mut [f32],
        g: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        c: [f32; 5],
    ) {
        let [b1, b2, eps, step_size, inv_sqrt_bc2] = c;
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= step_size * *m / ((*v).sqrt() * inv_sqrt_bc2 + eps);
        }
    }
}

multiversion! {
    /// target ← (1 − τ) target + τ source.
    pub fn polyak(target: &mut [f32], source: &[f32], tau: f32) {
        for (t, &s) in target.iter_mut().zip(source) {
            *t = (1.0 - tau) * *t + tau * s;
        }
    }
}
