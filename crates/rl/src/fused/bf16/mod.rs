//! bf16 × bf16 → f32 GEMM on AMX matrix tiles, for the fused engine's mixed precision.
//!
//! `C (f32) [+]= A · B` with both operands rounded to bf16 (round to nearest even) and the
//! products accumulated in f32. The f32 operands are packed into reusable tile buffers
//! ([`PackedA`], [`PackedB`]); transposed operands are absorbed by the packing, so the
//! kernel only ever sees the two tile layouts:
//!
//! - A: tiles of 16 rows × 32 k-values (64 bytes a row), row-major; K padded to 32s.
//! - B: VNNI tiles of 16 k-pairs × 16 columns, each 32-bit cell holding the bf16 pair
//!   `(B[2p][n], B[2p + 1][n])` (low half first), which is what `tdpbf16ps` multiplies
//!   against an A row's pair `(A[m][2p], A[m][2p + 1])`.
//!
//! Both are stored as one 1 KiB block per tile (64-byte aligned), tile rows contiguous, so
//! every tile load has a 64-byte stride and walks memory linearly along K. Tile counts are
//! padded to even numbers with zero tiles: the kernel always computes 2 × 2 C tiles (4
//! accumulators, 2 A and 2 B tiles: all 8 tile registers); C tiles that stick out of the
//! matrix go through a scratch tile and only their valid part is copied.
//!
//! Three kernels run the same driver over the same packed buffers: the AMX one (`asm!`, taken
//! only after CPUID and the Linux permission request succeeded: see [`backend`]), the
//! AVX-512-BF16 one (`vdpbf16ps` on zmm registers, one C tile row per accumulator, for CPUs
//! without AMX) and a portable one that computes exactly the tile semantics in Rust. The
//! portable kernel is no faster than f32 GEMM; it exists so the packing, the edge handling
//! and the engine's bf16 routing are tested on every machine.

#![allow(clippy::needless_range_loop)]

use std::sync::OnceLock;

use super::gemm::Op;

#[cfg(test)]
mod tests;

/// f32 values along K in one tile row (64 bytes of bf16).
pub const TK: usize = 32;
/// Rows (A, C) or columns (B, C) of one tile.
pub const TM: usize = 16;

/// What the CPU and OS offer for bf16 GEMM, best first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// AMX-TILE + AMX-BF16, and Linux granted the tile data permission.
    Amx,
    /// AVX-512-BF16 (`vdpbf16ps`) but no usable AMX: the zmm kernel.
    Avx512Bf16,
    /// Neither.
    None,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Amx => "amx",
            Backend::Avx512Bf16 => "avx512-bf16",
            Backend::None => "none",
        }
    }
}

/// The bf16 backend of this machine, detected once per process.
pub fn backend() -> Backend {
    static B: OnceLock<Backend> = OnceLock::new();
    *B.get_or_init(detect)
}

#[cfg(target_arch = "x86_64")]
#[allow(unused_unsafe)] // CPUID is a safe intrinsic on newer toolchains only
fn detect() -> Backend {
    use std::arch::x86_64::__cpuid_count;
    // SAFETY: CPUID exists on every x86_64 CPU; leaf 7 is only read when the max leaf has it.
    let max_leaf = unsafe { __cpuid_count(0, 0) }.eax;
    let (amx_bf16, amx_tile) = if max_leaf >= 7 {
        // SAFETY: the max leaf said leaf 7 exists.
        let l7 = unsafe { __cpuid_count(7, 0) };
        (l7.edx & (1 << 22) != 0, l7.edx & (1 << 24) != 0)
    } else {
        (false, false)
    };
    if amx_bf16 && amx_tile && request_tile_permission() {
        return Backend::Amx;
    }
    if has_avx512_bf16() {
        return Backend::Avx512Bf16;
    }
    Backend::None
}

#[cfg(not(target_arch = "x86_64"))]
fn detect() -> Backend {
    Backend::None
}

/// Linux hands out the 8 KiB tile register state per process on request
/// (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`); without it the first tile
/// instruction faults. True when the permission is granted (and confirmed).
#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn request_tile_permission() -> bool {
    const SYS_ARCH_PRCTL: i64 = 158;
    const ARCH_GET_XCOMP_PERM: u64 = 0x1022;
    const ARCH_REQ_XCOMP_PERM: u64 = 0x1023;
    const XFEATURE_XTILEDATA: u64 = 18;
    // SAFETY: arch_prctl with these codes only reads its integer argument or writes one u64
    // through the pointer we pass; syscall clobbers rcx and r11, declared below.
    unsafe fn arch_prctl(code: u64, arg: u64) -> i64 {
        let ret: i64;
        // SAFETY: the syscall's inputs and clobbers are declared; see the function's comment.
        unsafe {
            std::arch::asm!(
                "syscall",
                inlateout("rax") SYS_ARCH_PRCTL => ret,
                in("rdi") code,
                in("rsi") arg,
                lateout("rcx") _,
                lateout("r11") _,
                options(nostack),
            );
        }
        ret
    }
    let mut perm: u64 = 0;
    // SAFETY: arch_prctl only reads its arguments or writes one u64 into `perm` (see above).
    unsafe {
        if arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA) != 0 {
            return false;
        }
        if arch_prctl(ARCH_GET_XCOMP_PERM, &mut perm as *mut u64 as u64) != 0 {
            return false;
        }
    }
    perm & (1 << XFEATURE_XTILEDATA) != 0
}

#[cfg(all(target_arch = "x86_64", not(target_os = "linux")))]
fn request_tile_permission() -> bool {
    false
}

/// f32 → bf16 bits, round to nearest even; NaN stays a (quiet) NaN.
#[inline(always)]
pub fn to_bf16(x: f32) -> u16 {
    let b = x.to_bits();
    let rounded = b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16;
    let nan = (b >> 16) | 0x40;
    (if b & 0x7fff_ffff > 0x7f80_0000 {
        nan
    } else {
        rounded
    }) as u16
}

/// bf16 bits → f32 (exact).
#[inline(always)]
pub fn from_bf16(h: u16) -> f32 {
    f32::from_bits(u32::from(h) << 16)
}

/// x rounded to bf16 and back (what the GEMM multiplies).
#[cfg(test)]
#[inline(always)]
pub fn round_bf16(x: f32) -> f32 {
    from_bf16(to_bf16(x))
}

/// Two f32 → one 32-bit cell `(lo, hi)` of bf16.
#[inline(always)]
fn pair(lo: f32, hi: f32) -> u32 {
    u32::from(to_bf16(lo)) | u32::from(to_bf16(hi)) << 16
}

/// One tile row: 64 bytes, cache-line aligned.
#[derive(Clone, Copy, Default)]
#[repr(C, align(64))]
struct Line([u32; 16]);

/// A buffer of whole tiles (16 lines each) that only grows.
#[derive(Default)]
struct Tiles(Vec<Line>);

impl Tiles {
    fn ensure(&mut self, tiles: usize) {
        if self.0.len() < tiles * TM {
            self.0.resize(tiles * TM, Line::default());
        }
    }
    fn tile(&self, t: usize) -> &[Line] {
        &self.0[t * TM..(t + 1) * TM]
    }
    fn tile_mut(&mut self, t: usize) -> &mut [Line] {
        &mut self.0[t * TM..(t + 1) * TM]
    }
    fn ptr(&self, t: usize) -> *const u8 {
        self.0[t * TM..].as_ptr() as *const u8
    }
}

fn tiles_for(len: usize, per: usize) -> usize {
    len.div_ceil(per)
}

fn even(n: usize) -> usize {
    n + (n & 1)
}

/// The left operand (`m × k`) in A tiles: `mt` row tiles (even) × `kt` K tiles, tile
/// `(i, p)` at `i · kt + p`.
#[derive(Default)]
pub struct PackedA {
    m: usize,
    k: usize,
    mt: usize,
    kt: usize,
    buf: Tiles,
}

/// The right operand (`k × n`) in VNNI B tiles: `nt` column tiles (even) × `kt` K tiles,
/// tile `(j, p)` at `j · kt + p`.
#[derive(Default)]
pub struct PackedB {
    k: usize,
    n: usize,
    nt: usize,
    kt: usize,
    buf: Tiles,
}

/// Panics unless the `rows × cols` operand fits in its slice (as `gemm::mm` checks).
fn check(op: &Op<'_>, rows: usize, cols: usize) {
    let (r, c) = if op.trans { (cols, rows) } else { (rows, cols) };
    assert!(c <= op.ld, "bf16 gemm: leading dimension {} < {c}", op.ld);
    if r > 0 && c > 0 {
        assert!(
            (r - 1) * op.ld + c <= op.data.len(),
            "bf16 gemm: operand {r}×{c} (ld {}) exceeds {} values",
            op.ld,
            op.data.len()
        );
    }
}

impl PackedA {
    pub fn new() -> Self {
        Self::default()
    }

    /// Pack the `m × k` operand `a` (reusing the buffer).
    pub fn pack(&mut self, m: usize, k: usize, a: Op<'_>) {
        check(&a, m, k);
        self.m = m;
        self.k = k;
        self.mt = even(tiles_for(m, TM));
        self.kt = tiles_for(k, TK);
        self.buf.ensure(self.mt * self.kt);
        pack_a_dispatch(self, &a);
    }

    /// As [`Self::pack`] through the scalar loops (tests compare the SIMD packers to them).
    #[cfg(test)]
    fn pack_scalar(&mut self, m: usize, k: usize, a: Op<'_>) {
        self.pack(m, k, a);
        pack_a_imp(self, &a);
    }
}

impl PackedB {
    pub fn new() -> Self {
        Self::default()
    }

    /// Pack the `k × n` operand `b` (reusing the buffer).
    pub fn pack(&mut self, k: usize, n: usize, b: Op<'_>) {
        check(&b, k, n);
        self.k = k;
        self.n = n;
        self.nt = even(tiles_for(n, TM));
        self.kt = tiles_for(k, TK);
        self.buf.ensure(self.nt * self.kt);
        pack_b_dispatch(self, &b);
    }

    /// As [`Self::pack`] through the scalar loops.
    #[cfg(test)]
    fn pack_scalar(&mut self, k: usize, n: usize, b: Op<'_>) {
        self.pack(k, n, b);
        pack_b_imp(self, &b);
    }
}

/// The packing loops: AVX-512-BF16 instructions where the CPU has them ([`pack512`]; AMX
/// machines have them too), else the scalar loops inlined into a baseline and an AVX2 copy
/// (written so the row-contiguous cases vectorise).
macro_rules! with_avx2 {
    ($name:ident, $imp:ident, $wide512:path, $t:ty) => {
        fn $name(p: &mut $t, op: &Op<'_>) {
            #[cfg(target_arch = "x86_64")]
            {
                if has_avx512_bf16() {
                    // SAFETY: the CPU has the features the packer is compiled for; the caller
                    // checked that the operand fits its slice.
                    return unsafe { $wide512(p, op) };
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn wide(p: &mut $t, op: &Op<'_>) {
                    $imp(p, op)
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    // SAFETY: the CPU has the features `wide` is compiled for.
                    return unsafe { wide(p, op) };
                }
            }
            $imp(p, op)
        }
    };
}

with_avx2!(pack_a_dispatch, pack_a_imp, pack512::pack_a, PackedA);
with_avx2!(pack_b_dispatch, pack_b_imp, pack512::pack_b, PackedB);

/// 16 pairs from 32 consecutive values (a tile row of A, or a column of B stored transposed).
#[inline(always)]
fn pairs_of_run(src: &[f32; TK]) -> [u32; 16] {
    let mut out = [0u32; 16];
    for c in 0..16 {
        out[c] = pair(src[2 * c], src[2 * c + 1]);
    }
    out
}

/// 16 pairs from two runs of 16 values (two consecutive K rows, interleaved).
#[inline(always)]
fn pairs_of_rows(lo: &[f32; TM], hi: &[f32; TM]) -> [u32; TM] {
    let mut out = [0u32; TM];
    for c in 0..TM {
        out[c] = pair(lo[c], hi[c]);
    }
    out
}

/// `len ≤ N` values of `src` from `start` (nothing past the slice or `len`), zero-padded.
#[inline(always)]
fn run<const N: usize>(src: &[f32], start: usize, len: usize) -> [f32; N] {
    let mut buf = [0.0f32; N];
    if len > 0 {
        buf[..len].copy_from_slice(&src[start..start + len]);
    }
    buf
}

/// Every tile through one path per storage order: the valid part of each stored run is
/// copied into a zero-padded stack buffer and converted 16 pairs at a time (vectorised);
/// the transposed orders write the converted pairs down a tile column.
#[inline(always)]
fn pack_a_imp(p: &mut PackedA, a: &Op<'_>) {
    let (m, k, kt) = (p.m, p.k, p.kt);
    for i in 0..p.mt {
        let r0 = i * TM;
        let rv = m.saturating_sub(r0).min(TM);
        for q in 0..kt {
            let k0 = q * TK;
            let kv = (k - k0).min(TK);
            let tile = p.buf.tile_mut(i * kt + q);
            if !a.trans {
                // Stored M × K: a stored row's 32 K values make one tile row.
                for r in 0..TM {
                    tile[r].0 = if r < rv {
                        pairs_of_run(&run::<TK>(a.data, (r0 + r) * a.ld + k0, kv))
                    } else {
                        [0; 16]
                    };
                }
            } else {
                // Stored K × M: stored rows 2c and 2c + 1 give tile column c.
                for c in 0..16 {
                    let (k1, k2) = (2 * c, 2 * c + 1);
                    let lo = run::<TM>(a.data, (k0 + k1) * a.ld + r0, if k1 < kv { rv } else { 0 });
                    let hi = run::<TM>(a.data, (k0 + k2) * a.ld + r0, if k2 < kv { rv } else { 0 });
                    let col = pairs_of_rows(&lo, &hi);
                    for r in 0..TM {
                        tile[r].0[c] = col[r];
                    }
                }
            }
        }
    }
}

#[inline(always)]
fn pack_b_imp(p: &mut PackedB, b: &Op<'_>) {
    let (k, n, kt) = (p.k, p.n, p.kt);
    for j in 0..p.nt {
        let c0 = j * TM;
        let cv = n.saturating_sub(c0).min(TM);
        for q in 0..kt {
            let k0 = q * TK;
            let kv = (k - k0).min(TK);
            let tile = p.buf.tile_mut(j * kt + q);
            if !b.trans {
                // Stored K × N: rows 2r and 2r + 1 interleave into tile row r.
                for r in 0..16 {
                    let (k1, k2) = (2 * r, 2 * r + 1);
                    let lo = run::<TM>(b.data, (k0 + k1) * b.ld + c0, if k1 < kv { cv } else { 0 });
                    let hi = run::<TM>(b.data, (k0 + k2) * b.ld + c0, if k2 < kv { cv } else { 0 });
                    tile[r].0 = pairs_of_rows(&lo, &hi);
                }
            } else {
                // Stored N × K: stored row c holds tile column c's pairs for all 16 rows.
                for c in 0..TM {
                    let col = if c < cv {
                        pairs_of_run(&run::<TK>(b.data, (c0 + c) * b.ld + k0, kv))
                    } else {
                        [0; 16]
                    };
                    for r in 0..16 {
                        tile[r].0[c] = col[r];
                    }
                }
            }
        }
    }
}

/// Which tile kernel runs the GEMM. The AMX kernel can only be obtained on a machine where
/// [`backend`] found it usable, so the safe API never executes a tile instruction elsewhere.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kernel(Kind);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Amx,
    Avx512,
    Portable,
    Emulated,
}

impl Kernel {
    /// AMX if usable here, else none.
    pub fn amx() -> Option<Kernel> {
        (backend() == Backend::Amx).then_some(Kernel(Kind::Amx))
    }
    /// The AVX-512-BF16 kernel if this CPU has the instructions (whether or not it has AMX).
    pub fn avx512() -> Option<Kernel> {
        has_avx512_bf16().then_some(Kernel(Kind::Avx512))
    }
    /// The fastest hardware bf16 kernel here (AMX, else AVX-512-BF16), if any.
    pub fn native() -> Option<Kernel> {
        Self::amx().or_else(Self::avx512)
    }
    /// The tile semantics in plain Rust (every machine; slow).
    pub fn portable() -> Kernel {
        Kernel(Kind::Portable)
    }
    /// bf16 numerics at f32 speed: both operands rounded to bf16 (held in f32), then the
    /// f32 GEMM. The products of bf16 values are exact in f32 and accumulate in f32, as on
    /// the tiles (only the order of the sums differs), so learning with it shows what bf16
    /// does to learning on machines without AMX. [`Bf16Gemm`] runs it through the portable
    /// tile code; the engine's [`super::gemm::Bf16Ws`] through [`RoundedGemm`].
    pub fn emulated() -> Kernel {
        Kernel(Kind::Emulated)
    }
    /// The fastest kernel of this machine.
    pub fn best() -> Kernel {
        Self::native().unwrap_or_else(Self::portable)
    }
    /// `amx`, `avx512-bf16`, `portable` or `emulated`.
    pub fn name(self) -> &'static str {
        match self.0 {
            Kind::Amx => "amx",
            Kind::Avx512 => "avx512-bf16",
            Kind::Portable => "portable",
            Kind::Emulated => "emulated",
        }
    }
    pub fn is_amx(self) -> bool {
        self.0 == Kind::Amx
    }
    pub fn is_emulated(self) -> bool {
        self.0 == Kind::Emulated
    }
}

/// Where the kernel reads and writes one C tile: a pointer and a row stride in bytes.
#[derive(Clone, Copy)]
#[repr(C)]
struct CTiles {
    ptr: [*mut u8; 4],
    stride: [usize; 4],
}

/// One C tile's worth of f32, aligned like a tile row.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Scratch([f32; TM * TM]);

/// `dst (m × n, leading dim ldd) [+]= A · B` from packed operands (`acc` adds).
/// Panics if the shapes disagree or `dst` is too small.
pub fn mm_packed(kern: Kernel, dst: &mut [f32], ldd: usize, acc: bool, a: &PackedA, b: &PackedB) {
    mm_packed_rows(kern, dst, ldd, acc, a, b, 0, a.mt);
}

/// [`mm_packed`] with the rows split in two halves (at an A tile pair) run on the rayon
/// pool, when there are at least two tile pairs; same arithmetic, so the same result.
pub fn mm_packed_par(
    kern: Kernel,
    dst: &mut [f32],
    ldd: usize,
    acc: bool,
    a: &PackedA,
    b: &PackedB,
) {
    let mid = a.mt / 4 * 2; // A tiles in the first half: a whole number of pairs
    let split = mid * TM * ldd;
    if mid == 0 || mid * TM >= a.m || split >= dst.len() {
        return mm_packed(kern, dst, ldd, acc, a, b);
    }
    let (top, bottom) = dst.split_at_mut(split);
    rayon::join(
        || mm_packed_rows(kern, top, ldd, acc, a, b, 0, mid),
        || mm_packed_rows(kern, bottom, ldd, acc, a, b, mid, a.mt),
    );
}

/// The rows of A tiles `i_lo..i_hi` (both even) of `A · B` into `dst`, whose row 0 is A's
/// row `i_lo · 16`.
#[allow(clippy::too_many_arguments)]
fn mm_packed_rows(
    kern: Kernel,
    dst: &mut [f32],
    ldd: usize,
    acc: bool,
    a: &PackedA,
    b: &PackedB,
    i_lo: usize,
    i_hi: usize,
) {
    let n = b.n;
    assert_eq!(a.k, b.k, "bf16 gemm: inner dimensions differ");
    let (row0, m_end) = (i_lo * TM, a.m.min(i_hi * TM));
    if m_end <= row0 || n == 0 {
        return;
    }
    let m = m_end - row0;
    assert!(
        n <= ldd && (m - 1) * ldd + n <= dst.len(),
        "bf16 gemm: dst too small"
    );
    if a.k == 0 {
        if !acc {
            for r in 0..m {
                dst[r * ldd..r * ldd + n].fill(0.0);
            }
        }
        return;
    }
    let kt = a.kt;
    let mut scratch = [Scratch([0.0; TM * TM]); 4];
    // Every access to dst below goes through this pointer: rows r < m, columns c < n, at
    // r · ldd + c, inside dst by the assertion above.
    let base = dst.as_mut_ptr();
    #[cfg(target_arch = "x86_64")]
    if kern.is_amx() {
        // SAFETY: `Kernel::amx` exists only where CPUID reports AMX and Linux granted the
        // tile permission.
        unsafe { amx::load_config() };
    }
    for i in (i_lo..i_hi).step_by(2) {
        for j in (0..b.nt).step_by(2) {
            let mut ct = CTiles {
                ptr: [std::ptr::null_mut(); 4],
                stride: [0; 4],
            };
            // C tile t = 2·di + dj: rows (i + di)·16.., columns (j + dj)·16...
            for t in 0..4 {
                // Rows relative to dst's first row.
                let (r0, c0) = ((i + t / 2) * TM - row0, (j + t % 2) * TM);
                if r0 + TM <= m && c0 + TM <= n {
                    // SAFETY: the whole 16 × 16 tile lies inside dst.
                    ct.ptr[t] = unsafe { base.add(r0 * ldd + c0) } as *mut u8;
                    ct.stride[t] = ldd * 4;
                } else {
                    let s = &mut scratch[t].0;
                    s.fill(0.0);
                    if acc {
                        for r in r0..m.min(r0 + TM) {
                            for c in c0..n.min(c0 + TM) {
                                // SAFETY: r < m and c < n, so r * ldd + c lies inside the m × ldd output `base` points at.
                                s[(r - r0) * TM + c - c0] = unsafe { *base.add(r * ldd + c) };
                            }
                        }
                    }
                    ct.ptr[t] = s.as_mut_ptr() as *mut u8;
                    ct.stride[t] = TM * 4;
                }
            }
            // The A tile rows i, i + 1 and the B tile columns j, j + 1, each `kt` tiles long.
            let tiles_a = [a.buf.ptr(i * kt), a.buf.ptr((i + 1) * kt)];
            let tiles_b = [b.buf.ptr(j * kt), b.buf.ptr((j + 1) * kt)];
            match kern.0 {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: AMX is usable (see above) and configured; the A/B pointers start
                // `kt` consecutive tiles inside their buffers; each C pointer addresses 16
                // rows of 64 bytes at its stride, inside dst (interior tiles) or a scratch
                // tile.
                Kind::Amx => unsafe { amx::kernel_2x2(&ct, tiles_a, tiles_b, kt, acc) },
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `Kernel::avx512` exists only where the CPU has AVX-512-BF16 (which
                // implies AVX-512F); pointers as for AMX; tile buffers are 64-byte aligned.
                Kind::Avx512 => unsafe { avx512::kernel_2x2(&ct, tiles_a, tiles_b, kt, acc) },
                #[cfg(not(target_arch = "x86_64"))]
                Kind::Amx | Kind::Avx512 => unreachable!("x86 kernel on a non-x86 build"),
                Kind::Portable | Kind::Emulated => portable_2x2(&ct, a, b, i, j, acc),
            }
            for t in 0..4 {
                let (r0, c0) = ((i + t / 2) * TM - row0, (j + t % 2) * TM);
                if !(r0 + TM <= m && c0 + TM <= n) {
                    let s = &scratch[t].0;
                    for r in r0..m.min(r0 + TM) {
                        for c in c0..n.min(c0 + TM) {
                            // SAFETY: r < m and c < n, so r * ldd + c lies inside the m × ldd output `base` points at.
                            unsafe { *base.add(r * ldd + c) = s[(r - r0) * TM + c - c0] };
                        }
                    }
                }
            }
        }
    }
    #[cfg(target_arch = "x86_64")]
    if kern.is_amx() {
        // SAFETY: as above; returns the tile state to its initial (unused) state.
        unsafe { amx::release() };
    }
}

/// The 2 × 2 block of C tiles at A row tiles `i, i+1` and B column tiles `j, j+1` in plain
/// Rust: each product of a bf16 pair is added in f32, pair by pair, as `tdpbf16ps` does.
fn portable_2x2(ct: &CTiles, a: &PackedA, b: &PackedB, i: usize, j: usize, acc: bool) {
    let kt = a.kt;
    for t in 0..4 {
        let (ii, jj) = (i + t / 2, j + t % 2);
        let mut c = [[0.0f32; TM]; TM];
        // SAFETY (reads/writes below): `ct` holds 16 rows of 16 f32 at the given stride,
        // set up by `mm_packed` inside `dst` or a scratch tile, not aliased by `a` or `b`.
        // SAFETY: `ct.ptr[t]` plus 16 strides stays inside the tile's buffer (see above).
        let row = |r: usize| unsafe { ct.ptr[t].add(r * ct.stride[t]) as *mut f32 };
        if acc {
            for r in 0..TM {
                for n in 0..TM {
                    // SAFETY: `row(r)` points at 16 readable f32 of this C tile (see `row` above).
                    c[r][n] = unsafe { *row(r).add(n) };
                }
            }
        }
        for q in 0..kt {
            let at = a.buf.tile(ii * kt + q);
            let bt = b.buf.tile(jj * kt + q);
            for r in 0..TM {
                for p in 0..16 {
                    let cell = at[r].0[p];
                    let (lo, hi) = (from_bf16(cell as u16), from_bf16((cell >> 16) as u16));
                    let brow = &bt[p].0;
                    for n in 0..TM {
                        let bc = brow[n];
                        c[r][n] += lo * from_bf16(bc as u16);
                        c[r][n] += hi * from_bf16((bc >> 16) as u16);
                    }
                }
            }
        }
        for r in 0..TM {
            for n in 0..TM {
                // SAFETY: `row(r)` points at 16 writable f32 of this C tile (see `row` above).
                unsafe { *row(r).add(n) = c[r][n] };
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod amx;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
mod pack512;

/// AVX-512F, -BW and -BF16 (the zmm kernel's and packers' instructions), detected by the
/// standard library once per process.
fn has_avx512_bf16() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512bw")
            && std::is_x86_feature_detected!("avx512bf16")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Packed operands reused across calls, for GEMMs whose operands are both f32 slices.
#[derive(Default)]
pub struct Bf16Gemm {
    pub a: PackedA,
    pub b: PackedB,
}

impl Bf16Gemm {
    pub fn new() -> Self {
        Self::default()
    }

    /// `dst (m×n, ld ldd) = [dst +] lhs (m×k) · rhs (k×n)` in bf16 × bf16 → f32, both
    /// operands packed into this workspace (no allocation once it has grown).
    #[allow(clippy::too_many_arguments)]
    pub fn mm(
        &mut self,
        kern: Kernel,
        m: usize,
        n: usize,
        k: usize,
        dst: &mut [f32],
        ldd: usize,
        acc: bool,
        lhs: Op<'_>,
        rhs: Op<'_>,
    ) {
        self.a.pack(m, k, lhs);
        self.b.pack(k, n, rhs);
        mm_packed(kern, dst, ldd, acc, &self.a, &self.b);
    }

    /// `dst = [dst +] lhs · B` with `B` already packed (e.g. weights packed once per update).
    #[allow(clippy::too_many_arguments)]
    pub fn mm_b(
        &mut self,
        kern: Kernel,
        m: usize,
        dst: &mut [f32],
        ldd: usize,
        acc: bool,
        lhs: Op<'_>,
        b: &PackedB,
    ) {
        self.a.pack(m, b.k, lhs);
        mm_packed(kern, dst, ldd, acc, &self.a, b);
    }
}

/// The emulated kernel's workspace: each operand rounded to bf16 into a row-major f32 copy
/// (buffers only grow), then the f32 GEMM, multi-threaded as `par` says.
#[derive(Default)]
pub struct RoundedGemm {
    a: Vec<f32>,
    b: Vec<f32>,
}

impl RoundedGemm {
    /// `dst (m×n, ld ldd) = [dst +] round(lhs) (m×k) · round(rhs) (k×n)` in f32.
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
        par: super::gemm::Parallelism,
    ) {
        round_into(&mut self.a, m, k, lhs);
        round_into(&mut self.b, k, n, rhs);
        let (a, b) = (super::gemm::n(&self.a, k), super::gemm::n(&self.b, n));
        super::gemm::mm(m, n, k, dst, ldd, acc, a, b, par);
    }
}

/// `out[..rows·cols]` = the operand (`rows × cols`, possibly transposed) rounded to bf16.
fn round_into(out: &mut Vec<f32>, rows: usize, cols: usize, op: Op<'_>) {
    if out.len() < rows * cols {
        out.resize(rows * cols, 0.0);
    }
    for r in 0..rows {
        let row = &mut out[r * cols..(r + 1) * cols];
        for (c, x) in row.iter_mut().enumerate() {
            let v = if op.trans {
                op.data[c * op.ld + r]
            } else {
                op.data[r * op.ld + c]
            };
            *x = from_bf16(to_bf16(v));
        }
    }
}
