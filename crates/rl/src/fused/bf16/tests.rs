use super::*;
use crate::fused::gemm::{n as opn, t as opt};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn bf16_rounds_to_nearest_even() {
    assert_eq!(to_bf16(1.0), 0x3f80);
    assert_eq!(to_bf16(-2.0), 0xc000);
    // 1 + 2⁻⁸ is halfway between 1 and 1 + 2⁻⁷: ties go to the even mantissa (1).
    assert_eq!(to_bf16(1.0 + 2f32.powi(-8)), 0x3f80);
    // 1 + 3·2⁻⁸ is halfway between 1 + 2⁻⁷ (odd) and 1 + 2⁻⁶: rounds up to even.
    assert_eq!(to_bf16(1.0 + 3.0 * 2f32.powi(-8)), 0x3f82);
    // Just above halfway rounds up.
    assert_eq!(to_bf16(1.0 + 2f32.powi(-8) + 2f32.powi(-20)), 0x3f81);
    assert_eq!(to_bf16(f32::INFINITY), 0x7f80);
    assert_eq!(to_bf16(f32::MAX), 0x7f80, "overflows to infinity");
    assert!(from_bf16(to_bf16(f32::NAN)).is_nan());
    // A NaN whose payload sits in the low bits must not round into infinity.
    assert!(from_bf16(to_bf16(f32::from_bits(0x7f80_0001))).is_nan());
    assert_eq!(from_bf16(to_bf16(0.0)), 0.0);
    for x in [0.1f32, -3.7, 1e-20, 6.02e23] {
        let r = round_bf16(x);
        assert!(((r - x) / x).abs() <= 2f32.powi(-9), "{x} → {r}");
    }
}

/// An `rows × cols` operand stored plain or transposed with a padded leading dimension,
/// and the operand's values for the reference.
struct Operand {
    data: Vec<f32>,
    ld: usize,
    trans: bool,
    vals: Vec<f32>, // row-major rows × cols
}

impl Operand {
    fn random(rng: &mut ChaCha8Rng, rows: usize, cols: usize, trans: bool) -> Self {
        let vals: Vec<f32> = (0..rows * cols)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect();
        let (sr, sc) = if trans { (cols, rows) } else { (rows, cols) };
        let ld = sc + 3;
        let mut data = vec![f32::NAN; sr * ld];
        for r in 0..rows {
            for c in 0..cols {
                let (i, j) = if trans { (c, r) } else { (r, c) };
                data[i * ld + j] = vals[r * cols + c];
            }
        }
        Self {
            data,
            ld,
            trans,
            vals,
        }
    }
    fn op(&self) -> Op<'_> {
        if self.trans {
            opt(&self.data, self.ld)
        } else {
            opn(&self.data, self.ld)
        }
    }
}

/// Checks `got` (ld `ldd`) against C0 + A·B in f64: within bf16 input rounding of the
/// row's Σ|a||b| (1e-2), and within f32 accumulation error (1e-5) of the product of the
/// bf16-rounded inputs, which pins the layout exactly.
#[allow(clippy::too_many_arguments)]
fn assert_close(
    m: usize,
    n: usize,
    k: usize,
    a: &Operand,
    b: &Operand,
    c0: &[f32],
    got: &[f32],
    ldd: usize,
) {
    for i in 0..m {
        for j in 0..n {
            let (mut exact, mut rounded, mut mag) = (0.0f64, 0.0f64, 0.0f64);
            for p in 0..k {
                let (x, y) = (a.vals[i * k + p], b.vals[p * n + j]);
                exact += f64::from(x) * f64::from(y);
                rounded += f64::from(round_bf16(x)) * f64::from(round_bf16(y));
                mag += (f64::from(x) * f64::from(y)).abs();
            }
            let base = f64::from(c0[i * ldd + j]);
            let g = f64::from(got[i * ldd + j]);
            let tol = 1e-2 * mag + 1e-6;
            assert!(
                (g - base - exact).abs() <= tol,
                "({i},{j}) of {m}×{n}×{k}: {g} vs {} (tol {tol})",
                base + exact
            );
            assert!(
                (g - base - rounded).abs() <= 1e-5 * (mag + base.abs()) + 1e-6,
                "({i},{j}) of {m}×{n}×{k}: {g} vs bf16-exact {}",
                base + rounded
            );
        }
    }
    // Nothing outside the m × n block was written.
    for i in 0..m {
        for j in n..ldd {
            if i * ldd + j < got.len() {
                assert_eq!(got[i * ldd + j].to_bits(), c0[i * ldd + j].to_bits());
            }
        }
    }
}

const SHAPES: [(usize, usize, usize); 14] = [
    (1, 1, 1),
    (16, 16, 32),
    (32, 32, 64),
    (17, 33, 36),
    (64, 8, 64),
    (40, 1, 70),
    (5, 70, 100),
    (48, 20, 260),
    (33, 17, 1),
    (31, 64, 32),
    (64, 64, 28),
    (3, 48, 4),
    (80, 96, 48),
    (96, 40, 33),
];

fn check_kernel(kern: Kernel) {
    let mut g = Bf16Gemm::new();
    check_gemm(|m, n, k, c, ldd, acc, a, b| g.mm(kern, m, n, k, c, ldd, acc, a, b));
}

/// Every shape, transpose and accumulate mode of [`SHAPES`] through `gemm`, a bf16 GEMM
/// taking `(m, n, k, dst, ldd, acc, lhs, rhs)` as [`Bf16Gemm::mm`] does, checked by
/// [`assert_close`].
fn check_gemm(mut gemm: impl FnMut(usize, usize, usize, &mut [f32], usize, bool, Op<'_>, Op<'_>)) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for &(m, n, k) in &SHAPES {
        for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
            let a = Operand::random(&mut rng, m, k, ta);
            let b = Operand::random(&mut rng, k, n, tb);
            let ldd = n + 2;
            let c0: Vec<f32> = (0..m * ldd)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect();
            for acc in [false, true] {
                let mut c = c0.clone();
                gemm(m, n, k, &mut c, ldd, acc, a.op(), b.op());
                let base = if acc {
                    c0.clone()
                } else {
                    let mut z = c0.clone();
                    for i in 0..m {
                        z[i * ldd..i * ldd + n].fill(0.0);
                    }
                    z
                };
                assert_close(m, n, k, &a, &b, &base, &c, ldd);
            }
        }
    }
}

#[test]
fn portable_kernel_matches_f64_reference_on_ragged_shapes_and_transposes() {
    check_kernel(Kernel::portable());
}

/// The emulated kernel's two routes (the engine's rounded f32 GEMM and the tile code)
/// give the bf16-rounded product, as the tiles do.
#[test]
fn emulated_kernel_matches_f64_reference_on_ragged_shapes_and_transposes() {
    let mut r = RoundedGemm::default();
    check_gemm(|m, n, k, c, ldd, acc, a, b| {
        r.mm(
            m,
            n,
            k,
            c,
            ldd,
            acc,
            a,
            b,
            crate::fused::gemm::Parallelism::None,
        );
    });
    check_kernel(Kernel::emulated());
}

/// Runs the AMX kernel where the machine has it (says so and passes elsewhere).
#[test]
fn amx_kernel_matches_f64_reference_on_ragged_shapes_and_transposes() {
    match Kernel::amx() {
        Some(k) => check_kernel(k),
        None => eprintln!(
            "no usable AMX here ({}): AMX kernel not run",
            backend().name()
        ),
    }
}

/// Runs the AVX-512-BF16 kernel where the CPU has it (says so and passes elsewhere).
#[test]
fn avx512_kernel_matches_f64_reference_on_ragged_shapes_and_transposes() {
    match Kernel::avx512() {
        Some(k) => check_kernel(k),
        None => eprintln!("no AVX-512-BF16 here: its kernel not run"),
    }
}

/// The hardware kernels against the portable one at the engine's shapes: the same tile
/// arithmetic, so only the f32 summation order may differ.
#[test]
fn hardware_and_portable_kernels_agree_at_paper_shapes() {
    let kernels: Vec<Kernel> = [Kernel::amx(), Kernel::avx512()]
        .into_iter()
        .flatten()
        .collect();
    if kernels.is_empty() {
        eprintln!(
            "no hardware bf16 kernel here ({}): comparison not run",
            backend().name()
        );
    }
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for (m, n, k) in [(256, 256, 256), (256, 8, 256), (256, 256, 32)] {
        let a = Operand::random(&mut rng, m, k, false);
        let b = Operand::random(&mut rng, k, n, true);
        let mut want = vec![0.0; m * n];
        let mut g = Bf16Gemm::new();
        g.mm(
            Kernel::portable(),
            m,
            n,
            k,
            &mut want,
            n,
            false,
            a.op(),
            b.op(),
        );
        for &kern in &kernels {
            let mut got = vec![0.0; m * n];
            g.mm(kern, m, n, k, &mut got, n, false, a.op(), b.op());
            for (x, y) in got.iter().zip(&want) {
                assert!(
                    (x - y).abs() <= 1e-4 * (1.0 + y.abs()),
                    "{}: {x} vs {y}",
                    kern.name()
                );
            }
        }
    }
}

#[test]
fn packing_reuses_its_buffers() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let a = Operand::random(&mut rng, 64, 64, false);
    let mut p = PackedA::new();
    p.pack(64, 64, a.op());
    let (ptr, cap) = (p.buf.0.as_ptr(), p.buf.0.capacity());
    p.pack(40, 60, a.op());
    p.pack(64, 64, a.op());
    assert_eq!((p.buf.0.as_ptr(), p.buf.0.capacity()), (ptr, cap));
    // Tile rows are cache-line aligned.
    assert_eq!(ptr as usize % 64, 0);
}

#[test]
fn zero_depth_clears_or_keeps() {
    let mut g = Bf16Gemm::new();
    let (a, b) = (vec![0.0f32; 4], vec![0.0f32; 4]);
    let mut c = vec![5.0f32; 6];
    g.mm(
        Kernel::portable(),
        2,
        3,
        0,
        &mut c,
        3,
        true,
        opn(&a, 1),
        opn(&b, 3),
    );
    assert_eq!(c, vec![5.0; 6]);
    g.mm(
        Kernel::portable(),
        2,
        3,
        0,
        &mut c,
        3,
        false,
        opn(&a, 1),
        opn(&b, 3),
    );
    assert_eq!(c, vec![0.0; 6]);
}

#[test]
fn backend_is_detected_once_and_consistently() {
    let b = backend();
    assert_eq!(b, backend());
    assert_eq!(Kernel::amx().is_some(), b == Backend::Amx);
    assert_eq!(Kernel::best().is_amx(), b == Backend::Amx);
    assert_eq!(Kernel::native().is_some(), b != Backend::None);
    if b == Backend::Avx512Bf16 {
        assert_eq!(Kernel::best().name(), "avx512-bf16");
    }
}

/// The packers this CPU runs (AVX-512 where it has AVX-512-BF16) write the same tiles, bit
/// for bit, as the scalar loops, for ragged shapes in every storage order (no subnormal
/// inputs, which the AVX-512 conversion flushes).
#[test]
fn simd_packing_matches_scalar_packing_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for &(rows, cols) in &[
        (1, 1),
        (5, 7),
        (16, 32),
        (17, 33),
        (40, 70),
        (64, 256),
        (3, 100),
    ] {
        for trans in [false, true] {
            let x = Operand::random(&mut rng, rows, cols, trans);
            let (mut fast, mut slow) = (PackedA::new(), PackedA::new());
            fast.pack(rows, cols, x.op());
            slow.pack_scalar(rows, cols, x.op());
            let tiles = fast.mt * fast.kt * TM;
            assert!(
                fast.buf.0[..tiles]
                    .iter()
                    .zip(&slow.buf.0[..tiles])
                    .all(|(a, b)| a.0 == b.0),
                "A {rows}×{cols} trans {trans}"
            );
            let (mut fast, mut slow) = (PackedB::new(), PackedB::new());
            fast.pack(rows, cols, x.op());
            slow.pack_scalar(rows, cols, x.op());
            let tiles = fast.nt * fast.kt * TM;
            assert!(
                fast.buf.0[..tiles]
                    .iter()
                    .zip(&slow.buf.0[..tiles])
                    .all(|(a, b)| a.0 == b.0),
                "B {rows}×{cols} trans {trans}"
            );
        }
    }
}

/// The row-split GEMM on a 2-thread pool gives the serial one's result bit for bit, whole
/// tiles or ragged, overwriting or accumulating.
#[test]
fn row_split_gemm_matches_serial_bit_for_bit() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for (m, n, k) in [(256, 256, 256), (100, 70, 50), (33, 17, 40), (64, 8, 32)] {
        let a = Operand::random(&mut rng, m, k, false);
        let b = Operand::random(&mut rng, k, n, true);
        let (mut pa, mut pb) = (PackedA::new(), PackedB::new());
        pa.pack(m, k, a.op());
        pb.pack(k, n, b.op());
        let c0: Vec<f32> = (0..m * n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        for acc in [false, true] {
            let (mut serial, mut split) = (c0.clone(), c0.clone());
            mm_packed(Kernel::best(), &mut serial, n, acc, &pa, &pb);
            pool.install(|| mm_packed_par(Kernel::best(), &mut split, n, acc, &pa, &pb));
            assert_eq!(serial, split, "{m}×{n}×{k} acc {acc}");
        }
    }
}
