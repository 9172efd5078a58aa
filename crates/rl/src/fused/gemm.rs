//! A thin, bounds-checked wrapper over the `gemm` crate's f32 GEMM.
//!
//! Every matrix is row-major in a slice with a leading dimension; `trans` reads the stored
//! matrix transposed (strides swapped, no copy).

pub use gemm::Parallelism;

/// A matrix operand: `data` holds it row-major with leading dimension `ld`; with `trans` the
/// operand is the transpose of the stored matrix.
#[derive(Clone, Copy)]
pub struct Op<'a> {
    pub data: &'a [f32],
    pub ld: usize,
    pub trans: bool,
}

/// Plain (row-major, leading dimension `ld`) operand.
pub fn n(data: &[f32], ld: usize) -> Op<'_> {
    Op {
        data,
        ld,
        trans: false,
    }
}

/// Transposed operand: the stored matrix is `cols × rows` of the operand, leading dim `ld`.
pub fn t(data: &[f32], ld: usize) -> Op<'_> {
    Op {
        data,
        ld,
        trans: true,
    }
}

impl Op<'_> {
    /// (row stride, column stride) of the operand.
    fn strides(&self) -> (isize, isize) {
        if self.trans {
            (1, self.ld as isize)
        } else {
            (self.ld as isize, 1)
        }
    }

    /// Panics unless the operand of `rows × cols` fits in `data`.
    fn check(&self, rows: usize, cols: usize) {
        let (r, c) = if self.trans {
            (cols, rows)
        } else {
            (rows, cols)
        };
        assert!(c <= self.ld, "gemm: leading dimension {} < {c}", self.ld);
        if r > 0 && c > 0 {
            assert!(
                (r - 1) * self.ld + c <= self.data.len(),
                "gemm: operand {r}×{c} (ld {}) exceeds {} values",
                self.ld,
                self.data.len()
            );
        }
    }
}

/// `dst (m×n, ld ldd) = [dst +] lhs (m×k) · rhs (k×n)`; `acc` adds to dst.
#[allow(clippy::too_many_arguments)]
pub fn mm(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    ldd: usize,
    acc: bool,
    lhs: Op<'_>,
    rhs: Op<'_>,
    par: Parallelism,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(
        n <= ldd && (m - 1) * ldd + n <= dst.len(),
        "gemm: dst too small"
    );
    if k == 0 {
        if !acc {
            for r in 0..m {
                dst[r * ldd..r * ldd + n].fill(0.0);
            }
        }
        return;
    }
    lhs.check(m, k);
    rhs.check(k, n);
    let (lrs, lcs) = lhs.strides();
    let (rrs, rcs) = rhs.strides();
    // SAFETY: all three operands were bounds-checked above for the given shapes and strides;
    // dst is a unique borrow, the operands shared ones, so nothing aliases dst.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            ldd as isize,
            acc,
            lhs.data.as_ptr(),
            lcs,
            lrs,
            rhs.data.as_ptr(),
            rcs,
            rrs,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            par,
        );
    }
}

/// A workspace's GEMM switch: with a bf16 kernel, shapes where bf16 tiles pay off run as
/// bf16 × bf16 → f32 (operands packed into `g`; with threads in `par` the two packs run side
/// by side and the kernel splits its rows); all others, and everything without a kernel, run
/// [`mm`] in f32.
#[derive(Default)]
pub struct Bf16Ws {
    pub kern: Option<super::bf16::Kernel>,
    pub g: super::bf16::Bf16Gemm,
    /// The emulated kernel's rounded operands.
    pub r: super::bf16::RoundedGemm,
}

/// Where bf16 tiles are used: K padded to 32 and N, M to 16 waste most of a tile below
/// these sizes, so the action-sized products (K or N or M = action dim) and the Q head
/// (N = 1) stay f32. From oneDNN's figures on Sapphire Rapids (bf16 ahead from K = 32 and
/// N = 8 on); re-tune with `uavirs bench gemm` on an AMX machine.
pub fn bf16_worth(m: usize, n: usize, k: usize) -> bool {
    m >= 8 && n >= 8 && k >= 16
}

impl Bf16Ws {
    /// As [`mm`].
    #[allow(clippy::too_many_arguments)]
    pub fn mm(
        &mut self,
        m: usize,
        n: usize,
        k: usize,
        dst: &mut [f32],
        ldd: usize,
        acc: bool,
        lhs: Op<'_>,
        rhs: Op<'_>,
        par: Parallelism,
    ) {
        match self.kern {
            Some(kern) if kern.is_emulated() && bf16_worth(m, n, k) => {
                self.r.mm(m, n, k, dst, ldd, acc, lhs, rhs, par);
            }
            Some(kern) if bf16_worth(m, n, k) => {
                let (a, b) = (&mut self.g.a, &mut self.g.b);
                if matches!(par, Parallelism::Rayon(t) if t > 1) {
                    // The two packs are independent, and so are the two row halves.
                    rayon::join(|| a.pack(m, k, lhs), || b.pack(k, n, rhs));
                    super::bf16::mm_packed_par(kern, dst, ldd, acc, a, b);
                } else {
                    a.pack(m, k, lhs);
                    b.pack(k, n, rhs);
                    super::bf16::mm_packed(kern, dst, ldd, acc, a, b);
                }
            }
            _ => mm(m, n, k, dst, ldd, acc, lhs, rhs, par),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, n: usize, k: usize, a: &[f32], b: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                out[i * n + j] = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
            }
        }
        out
    }

    #[test]
    fn matches_naive_with_transposes_and_accumulation() {
        let (m, n, k) = (5, 7, 3);
        let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.3).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.7).cos()).collect();
        let want = naive(m, n, k, &a, &b);
        let mut c = vec![0.0; m * n];
        mm(
            m,
            n,
            k,
            &mut c,
            n,
            false,
            super::n(&a, k),
            super::n(&b, n),
            Parallelism::None,
        );
        for (x, y) in c.iter().zip(&want) {
            assert!((x - y).abs() < 1e-5);
        }
        // Transposed storage of both operands, accumulated twice.
        let at: Vec<f32> = (0..k * m).map(|i| a[(i % m) * k + i / m]).collect();
        let bt: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
        mm(
            m,
            n,
            k,
            &mut c,
            n,
            true,
            t(&at, m),
            t(&bt, k),
            Parallelism::None,
        );
        for (x, y) in c.iter().zip(&want) {
            assert!((x - 2.0 * y).abs() < 1e-5);
        }
    }
}
