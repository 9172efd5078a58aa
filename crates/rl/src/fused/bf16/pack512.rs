//! Packing into the tile layouts with AVX-512-BF16: `vcvtne2ps2bf16` rounds 32 f32 to bf16
//! (nearest even) in one instruction, `vpermw` interleaves two K rows into VNNI pairs, and a
//! 16 × 16 transpose of 32-bit cells in registers turns the transposed storage orders'
//! tile columns into tile rows. Same layouts as the scalar packers in `super`; the only
//! difference is the instruction's treatment of f32 subnormals as zero.

use std::arch::x86_64::{
    __m512, __m512i, _mm512_cvtne2ps_pbh, _mm512_loadu_si512, _mm512_maskz_loadu_ps,
    _mm512_permutexvar_epi16, _mm512_setzero_ps, _mm512_setzero_si512, _mm512_shuffle_i32x4,
    _mm512_store_si512, _mm512_unpackhi_epi32, _mm512_unpackhi_epi64, _mm512_unpacklo_epi32,
    _mm512_unpacklo_epi64,
};

use super::{Line, PackedA, PackedB, TK, TM};
use crate::fused::gemm::Op;

/// `len ≤ 16` values of `src` from `start`, zero-padded (masked load: nothing read past
/// `len`).
///
/// # Safety
/// AVX-512F; `start + len ≤ src.len()`.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn load16(src: &[f32], start: usize, len: usize) -> __m512 {
    debug_assert!(len <= 16 && (len == 0 || start + len <= src.len()));
    if len == 0 {
        return _mm512_setzero_ps();
    }
    let mask = ((1u32 << len) - 1) as u16;
    // SAFETY: the masked-in lanes lie inside `src` (caller); masked-out ones are not read.
    unsafe { _mm512_maskz_loadu_ps(mask, src.as_ptr().add(start)) }
}

/// 16 pairs from `len ≤ 32` consecutive values (a tile row of A, or a column of B stored
/// transposed): value `2c` in cell `c`'s low half.
///
/// # Safety
/// AVX-512F + BF16; `start + len ≤ src.len()`.
#[inline]
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn pairs_of_run(src: &[f32], start: usize, len: usize) -> __m512i {
    // SAFETY: both loads stay inside `start..start + len` (caller).
    unsafe {
        let lo = load16(src, start, len.min(16));
        let hi = load16(src, start + 16.min(len), len.saturating_sub(16));
        std::mem::transmute(_mm512_cvtne2ps_pbh(hi, lo))
    }
}

/// 16 pairs from two runs of 16 (two consecutive K rows): cell `c` = `(lo[c], hi[c])`.
///
/// # Safety
/// AVX-512F + BF16 + BW.
#[inline]
#[target_feature(enable = "avx512f,avx512bf16,avx512bw")]
unsafe fn pairs_of_rows(lo: __m512, hi: __m512) -> __m512i {
    // Word 2c takes lo's c (word c of the conversion), word 2c + 1 hi's c (word 16 + c).
    const IDX: [u16; 32] = {
        let mut idx = [0u16; 32];
        let mut c = 0;
        while c < 16 {
            idx[2 * c] = c as u16;
            idx[2 * c + 1] = 16 + c as u16;
            c += 1;
        }
        idx
    };
    // SAFETY: the features are enabled; IDX is 64 readable bytes.
    unsafe {
        let v: __m512i = std::mem::transmute(_mm512_cvtne2ps_pbh(hi, lo));
        _mm512_permutexvar_epi16(_mm512_loadu_si512(IDX.as_ptr().cast()), v)
    }
}

/// Transpose 16 × 16 32-bit cells held as 16 row vectors.
///
/// # Safety
/// AVX-512F.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn transpose16(r: &mut [__m512i; 16]) {
    let mut t = [_mm512_setzero_si512(); 16];
    // 2 × 2 blocks of cells, then of pairs, within each 128-bit lane...
    for i in 0..8 {
        t[2 * i] = _mm512_unpacklo_epi32(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm512_unpackhi_epi32(r[2 * i], r[2 * i + 1]);
    }
    for i in 0..4 {
        let b = 4 * i;
        r[b] = _mm512_unpacklo_epi64(t[b], t[b + 2]);
        r[b + 1] = _mm512_unpackhi_epi64(t[b], t[b + 2]);
        r[b + 2] = _mm512_unpacklo_epi64(t[b + 1], t[b + 3]);
        r[b + 3] = _mm512_unpackhi_epi64(t[b + 1], t[b + 3]);
    }
    // ... then the 4 × 4 grid of 128-bit lanes, in two steps.
    for g in [0, 8] {
        for j in 0..4 {
            t[g + j] = _mm512_shuffle_i32x4::<0x88>(r[g + j], r[g + 4 + j]);
            t[g + 4 + j] = _mm512_shuffle_i32x4::<0xdd>(r[g + j], r[g + 4 + j]);
        }
    }
    for j in 0..8 {
        r[j] = _mm512_shuffle_i32x4::<0x88>(t[j], t[8 + j]);
        r[8 + j] = _mm512_shuffle_i32x4::<0xdd>(t[j], t[8 + j]);
    }
}

/// Store 16 cells into one tile row.
///
/// # Safety
/// AVX-512F.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn store(line: &mut Line, v: __m512i) {
    // SAFETY: a Line is 64 bytes, 64-byte aligned.
    unsafe { _mm512_store_si512((line as *mut Line).cast(), v) }
}

/// [`super::pack_a_imp`] with AVX-512.
///
/// # Safety
/// AVX-512F + BF16 + BW; `a` holds the `p.m × p.k` operand (checked by the caller).
#[target_feature(enable = "avx512f,avx512bf16,avx512bw")]
pub unsafe fn pack_a(p: &mut PackedA, a: &Op<'_>) {
    let (m, k, kt) = (p.m, p.k, p.kt);
    for i in 0..p.mt {
        let r0 = i * TM;
        let rv = m.saturating_sub(r0).min(TM);
        for q in 0..kt {
            let k0 = q * TK;
            let kv = (k - k0).min(TK);
            let tile = p.buf.tile_mut(i * kt + q);
            // SAFETY: every run read lies inside the operand (rows < m, K values < k), which
            // the caller checked fits `a.data`.
            unsafe {
                if !a.trans {
                    // Stored M × K: a stored row's 32 K values make one tile row.
                    for r in 0..TM {
                        let v = if r < rv {
                            pairs_of_run(a.data, (r0 + r) * a.ld + k0, kv)
                        } else {
                            _mm512_setzero_si512()
                        };
                        store(&mut tile[r], v);
                    }
                } else {
                    // Stored K × M: stored rows 2c, 2c + 1 give tile column c.
                    let mut cols = [_mm512_setzero_si512(); 16];
                    for (c, col) in cols.iter_mut().enumerate() {
                        let (k1, k2) = (2 * c, 2 * c + 1);
                        let lo = if k1 < kv {
                            load16(a.data, (k0 + k1) * a.ld + r0, rv)
                        } else {
                            _mm512_setzero_ps()
                        };
                        let hi = if k2 < kv {
                            load16(a.data, (k0 + k2) * a.ld + r0, rv)
                        } else {
                            _mm512_setzero_ps()
                        };
                        *col = pairs_of_rows(lo, hi);
                    }
                    transpose16(&mut cols);
                    for r in 0..TM {
                        store(&mut tile[r], cols[r]);
                    }
                }
            }
        }
    }
}

/// [`super::pack_b_imp`] with AVX-512.
///
/// # Safety
/// AVX-512F + BF16 + BW; `b` holds the `p.k × p.n` operand (checked by the caller).
#[target_feature(enable = "avx512f,avx512bf16,avx512bw")]
pub unsafe fn pack_b(p: &mut PackedB, b: &Op<'_>) {
    let (k, n, kt) = (p.k, p.n, p.kt);
    for j in 0..p.nt {
        let c0 = j * TM;
        let cv = n.saturating_sub(c0).min(TM);
        for q in 0..kt {
            let k0 = q * TK;
            let kv = (k - k0).min(TK);
            let tile = p.buf.tile_mut(j * kt + q);
            // SAFETY: as in `pack_a`.
            unsafe {
                if !b.trans {
                    // Stored K × N: rows 2r and 2r + 1 interleave into tile row r.
                    for r in 0..TM {
                        let (k1, k2) = (2 * r, 2 * r + 1);
                        let lo = if k1 < kv {
                            load16(b.data, (k0 + k1) * b.ld + c0, cv)
                        } else {
                            _mm512_setzero_ps()
                        };
                        let hi = if k2 < kv {
                            load16(b.data, (k0 + k2) * b.ld + c0, cv)
                        } else {
                            _mm512_setzero_ps()
                        };
                        store(&mut tile[r], pairs_of_rows(lo, hi));
                    }
                } else {
                    // Stored N × K: stored row c holds tile column c's pairs for all 16 rows.
                    let mut cols = [_mm512_setzero_si512(); 16];
                    for (c, col) in cols.iter_mut().enumerate().take(cv) {
                        *col = pairs_of_run(b.data, (c0 + c) * b.ld + k0, kv);
                    }
                    transpose16(&mut cols);
                    for r in 0..TM {
                        store(&mut tile[r], cols[r]);
                    }
                }
            }
        }
    }
}
