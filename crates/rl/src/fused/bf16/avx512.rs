//! The AVX-512-BF16 kernel: the 2 × 2 C tiles of the AMX kernel from the same packed tiles,
//! for CPUs with `vdpbf16ps` but no AMX (AMD Zen 4/5, Intel Cooper Lake).
//!
//! A C tile row (16 f32) is one zmm accumulator. An A tile row's cell `p` (the bf16 pair
//! `A[m][2p..2p+2]`) is broadcast to all 16 lanes and `vdpbf16ps` adds its products with
//! B tile row `p` (the same pair index of 16 columns, VNNI layout) to the accumulator: the
//! tile instruction's arithmetic, one row at a time. A pass keeps 8 rows × 2 C tiles (16
//! accumulators) in registers while it walks all of K, so each loaded B row feeds 8 rows.

use std::arch::x86_64::{
    __m512bh, _mm512_dpbf16_ps, _mm512_load_si512, _mm512_loadu_ps, _mm512_set1_epi32,
    _mm512_setzero_ps, _mm512_storeu_ps,
};

use super::{CTiles, TM};

/// Rows of one pass: 8 rows × 2 C tiles = 16 accumulators (+ 2 B rows + 1 broadcast of the
/// 32 zmm registers).
const ROWS: usize = 8;
/// Bytes of one tile (16 rows of 64).
const TILE: usize = 1024;

/// As [`super::amx::kernel_2x2`]: C tiles (0,0) (0,1) (1,0) (1,1) at `ct` [+]= the
/// products of A tiles `a[0..2]` with B tiles `b[0..2]` over `kt` K tiles.
///
/// # Safety
/// The CPU has AVX-512F and AVX-512-BF16; `a[i]`, `b[i]` point at `kt` consecutive,
/// 64-byte-aligned 1 KiB tiles; every `ct.ptr[t]` at 16 rows of 64 readable and writable
/// bytes at `ct.stride[t]`.
#[target_feature(enable = "avx512f,avx512bf16")]
pub unsafe fn kernel_2x2(ct: &CTiles, a: [*const u8; 2], b: [*const u8; 2], kt: usize, acc: bool) {
    for (di, &a_tiles) in a.iter().enumerate() {
        for r0 in (0..TM).step_by(ROWS) {
            // SAFETY: forwarded from the caller (rows r0..r0 + 8 of C tiles 2di, 2di + 1).
            unsafe { rows_pass(ct, 2 * di, a_tiles, b, r0, kt, acc) };
        }
    }
}

/// Rows `r0..r0 + ROWS` of C tiles `t` and `t + 1` (one A tile row block, both B tiles).
///
/// # Safety
/// As [`kernel_2x2`].
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn rows_pass(
    ct: &CTiles,
    t: usize,
    a: *const u8,
    b: [*const u8; 2],
    r0: usize,
    kt: usize,
    acc: bool,
) {
    // SAFETY: every pointer below stays inside the tiles and C rows the caller vouched for:
    // C rows r0 + r < 16 at their stride; A tile q's row r0 + r (64 bytes) and B tile q's
    // row p (64 bytes, 64-byte aligned) for q < kt, p < 16.
    unsafe {
        let c_row = |tt: usize, r: usize| ct.ptr[tt].add((r0 + r) * ct.stride[tt]) as *mut f32;
        let mut c0 = [_mm512_setzero_ps(); ROWS];
        let mut c1 = [_mm512_setzero_ps(); ROWS];
        if acc {
            for r in 0..ROWS {
                c0[r] = _mm512_loadu_ps(c_row(t, r));
                c1[r] = _mm512_loadu_ps(c_row(t + 1, r));
            }
        }
        for q in 0..kt {
            let at = a.add(q * TILE + r0 * 64);
            let (b0, b1) = (b[0].add(q * TILE), b[1].add(q * TILE));
            for p in 0..16 {
                let v0: __m512bh = std::mem::transmute(_mm512_load_si512(b0.add(p * 64).cast()));
                let v1: __m512bh = std::mem::transmute(_mm512_load_si512(b1.add(p * 64).cast()));
                for r in 0..ROWS {
                    let pair = (at.add(r * 64 + p * 4) as *const i32).read_unaligned();
                    let av: __m512bh = std::mem::transmute(_mm512_set1_epi32(pair));
                    c0[r] = _mm512_dpbf16_ps(c0[r], av, v0);
                    c1[r] = _mm512_dpbf16_ps(c1[r], av, v1);
                }
            }
        }
        for r in 0..ROWS {
            _mm512_storeu_ps(c_row(t, r), c0[r]);
            _mm512_storeu_ps(c_row(t + 1, r), c1[r]);
        }
    }
}
