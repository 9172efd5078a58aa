//! The virtual antenna array (docs/model.md §2): steered array factor, the closed-form
//! radiated-power integral and its quadrature check, the main-lobe half-width cut walk and the
//! max-SLL estimator R_SL.
//!
//! Internally every radiating UAV is stored as `q_m = k (p_m − c)` so a direction's phase is
//! one dot product: `AF(u) = Σ_m I_m exp(j (q_m·u − q_m·u_0))`.

use num_complex::Complex64;

use crate::EnvError;
use crate::config::SllBudget;
use crate::math::{V3, add, cis, cross, dot, norm, scale, sinc, sub, unit};

/// Phase (rad) below which a swarm's extent off a line / plane counts as exactly zero.
const DEGENERATE_PHASE_TOL: f64 = 1e-9;
/// Floor of the dB value so that R_SL = 0 (no side lobe at all) stays a finite number.
const DB_FLOOR: f64 = -300.0;

/// A steered swarm: radiating UAVs only (I_m > 0), relative to the VAA centre.
#[derive(Debug, Clone, Default)]
pub struct Vaa {
    k: f64,
    centre: V3,
    u0: V3,
    peak: f64,
    /// k (p_m − c) of radiating UAVs.
    q: Vec<V3>,
    /// Their weights I_m.
    w: Vec<f64>,
    /// q_m · u0, the steering phase with its sign flipped.
    phi0: Vec<f64>,
    /// Components of q in separate arrays, for the batched (vectorised) kernel.
    qx: Vec<f64>,
    qy: Vec<f64>,
    qz: Vec<f64>,
    /// k · D_max over radiating UAVs.
    k_dmax: f64,
    /// Weighted covariance of the q_m (xx, xy, xz, yy, yz, zz): near u_0,
    /// |AF(u)|² ≈ AF(u_0)² (1 − t² eᵀCe) along the cut towards e (see [`MainLobe`]).
    cov: [f64; 6],
}

/// Outcome of the max-SLL estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SllResult {
    /// R_SL ∈ [0, 1].
    pub max_sll: f64,
    /// 20 log10 R_SL (floored at −300 dB when there is no side lobe at all).
    pub max_sll_db: f64,
    /// Largest first-minimum angle over the cuts (rad).
    pub mainlobe_halfwidth: f64,
}

/// `20 log10(x)`, floored so that 0 stays finite.
pub fn amplitude_db(x: f64) -> f64 {
    if x > 0.0 {
        (20.0 * x.log10()).max(DB_FLOOR)
    } else {
        DB_FLOOR
    }
}

impl Vaa {
    /// A VAA steered from the centre of `positions` at `target` (the IRS).
    pub fn new(positions: &[V3], weights: &[f64], target: V3, k: f64) -> Result<Self, EnvError> {
        let mut v = Self::default();
        v.update(positions, weights, target, k)?;
        Ok(v)
    }

    /// Refill this VAA in place (no allocation once the buffers have grown).
    pub fn update(
        &mut self,
        positions: &[V3],
        weights: &[f64],
        target: V3,
        k: f64,
    ) -> Result<(), EnvError> {
        let centre = centre_of(positions)?;
        let u0 = unit(sub(target, centre))
            .ok_or_else(|| EnvError::Input("the VAA centre coincides with its target".into()))?;
        self.update_with_direction(positions, weights, u0, k)
    }

    /// Refill with an explicit main-lobe direction `u0` (unit), e.g. for textbook arrays.
    pub fn update_with_direction(
        &mut self,
        positions: &[V3],
        weights: &[f64],
        u0: V3,
        k: f64,
    ) -> Result<(), EnvError> {
        check_swarm(positions, weights)?;
        if !(k.is_finite() && k > 0.0) {
            return Err(EnvError::Input(format!(
                "wavenumber must be positive, got {k}"
            )));
        }
        let centre = centre_of(positions)?;
        self.k = k;
        self.centre = centre;
        self.u0 = u0;
        self.q.clear();
        self.w.clear();
        self.phi0.clear();
        self.qx.clear();
        self.qy.clear();
        self.qz.clear();
        for (p, &i) in positions.iter().zip(weights) {
            if i > 0.0 {
                let q = scale(sub(*p, centre), k);
                self.q.push(q);
                self.qx.push(q[0]);
                self.qy.push(q[1]);
                self.qz.push(q[2]);
                self.w.push(i);
                self.phi0.push(dot(q, u0));
            }
        }
        self.peak = self.w.iter().sum();
        self.k_dmax = 0.0;
        for a in 0..self.q.len() {
            for b in a + 1..self.q.len() {
                self.k_dmax = self.k_dmax.max(norm(sub(self.q[a], self.q[b])));
            }
        }
        let mean = scale(
            self.q
                .iter()
                .zip(&self.w)
                .fold([0.0; 3], |acc, (q, &w)| add(acc, scale(*q, w))),
            1.0 / self.peak,
        );
        self.cov = [0.0; 6];
        for (q, &w) in self.q.iter().zip(&self.w) {
            let d = sub(*q, mean);
            let c = &mut self.cov;
            let w = w / self.peak;
            c[0] += w * d[0] * d[0];
            c[1] += w * d[0] * d[1];
            c[2] += w * d[0] * d[2];
            c[3] += w * d[1] * d[1];
            c[4] += w * d[1] * d[2];
            c[5] += w * d[2] * d[2];
        }
        Ok(())
    }

    pub fn centre(&self) -> V3 {
        self.centre
    }
    /// Main-lobe direction u_0.
    pub fn steering(&self) -> V3 {
        self.u0
    }
    /// AF(u_0) = Σ I_m.
    pub fn peak(&self) -> f64 {
        self.peak
    }
    pub fn radiating(&self) -> usize {
        self.q.len()
    }

    /// AF(u) for a unit direction u.
    pub fn af(&self, u: V3) -> Complex64 {
        let (mut re, mut im) = (0.0, 0.0);
        for ((q, w), p0) in self.q.iter().zip(&self.w).zip(&self.phi0) {
            let (c, s) = cis(dot(*q, u) - p0);
            re += w * c;
            im += w * s;
        }
        Complex64::new(re, im)
    }

    /// |AF(u)|², the hot function of the side-lobe search.
    #[inline]
    pub fn af_abs2(&self, u: V3) -> f64 {
        let (mut re, mut im) = (0.0, 0.0);
        self.for_each_phasor(u, |_, c, s| {
            re += c;
            im += s;
        });
        re * re + im * im
    }

    /// Calls `f(m, Re, Im)` with I_m e^{j(q_m·u − q_m·u_0)} for every radiating UAV. The
    /// exponentials are computed [`BATCH`] UAVs at a time by the vectorised [`cis_lanes`].
    #[inline]
    fn for_each_phasor(&self, u: V3, mut f: impl FnMut(usize, f64, f64)) {
        let n = self.qx.len();
        let mut ph = [0.0; BATCH];
        let mut c = [0.0; BATCH];
        let mut s = [0.0; BATCH];
        for start in (0..n).step_by(BATCH) {
            let len = BATCH.min(n - start);
            for j in 0..len {
                let m = start + j;
                ph[j] = self.qx[m] * u[0] + self.qy[m] * u[1] + self.qz[m] * u[2] - self.phi0[m];
            }
            cis_lanes(&ph, &mut c, &mut s);
            for j in 0..len {
                let w = self.w[start + j];
                f(start + j, w * c[j], w * s[j]);
            }
        }
    }

    /// |AF|² at [`BATCH`] directions given by components, vectorised across the directions.
    #[inline]
    pub fn af_abs2_batch(&self, dirs: &Batch, out: &mut [f64; BATCH]) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked above). AVX2 only widens the lanes:
                // no FMA, so every lane rounds exactly as the portable path does.
                unsafe { batch_avx2(self, dirs, out) };
                return;
            }
        }
        batch_kernel(self, dirs, out);
    }

    /// D_int = ∫ |AF|² dΩ in closed form: 4π Σ_mn I_m I_n cos(ψ_m − ψ_n) sinc(k‖p_m − p_n‖).
    pub fn directivity_integral(&self) -> f64 {
        let n = self.q.len();
        let mut sum = 0.0;
        for a in 0..n {
            sum += self.w[a] * self.w[a];
            for b in a + 1..n {
                let dist = norm(sub(self.q[a], self.q[b]));
                sum +=
                    2.0 * self.w[a] * self.w[b] * (self.phi0[a] - self.phi0[b]).cos() * sinc(dist);
            }
        }
        4.0 * std::f64::consts::PI * sum
    }

    /// D_int by Gauss-Legendre quadrature in cos θ (`n_theta` nodes) and the trapezoid rule in
    /// φ (`n_phi` points, spectrally accurate for periodic integrands). Used by tests only.
    pub fn directivity_quadrature(&self, n_theta: usize, n_phi: usize) -> f64 {
        let (nodes, weights) = gauss_legendre(n_theta);
        let dphi = 2.0 * std::f64::consts::PI / n_phi as f64;
        let mut total = 0.0;
        for (mu, wt) in nodes.iter().zip(&weights) {
            let rho = (1.0 - mu * mu).max(0.0).sqrt();
            let mut ring = 0.0;
            for j in 0..n_phi {
                let phi = j as f64 * dphi;
                ring += self.af_abs2([rho * phi.cos(), rho * phi.sin(), *mu]);
            }
            total += wt * ring * dphi;
        }
        total
    }

    /// Cut-walk step: at most λ / (8 D_max) = π / (4 k D_max) (docs/model.md §2), and at most 0.05
    /// rad.
    fn cut_step(&self) -> f64 {
        if self.k_dmax > 0.0 {
            (std::f64::consts::PI / (4.0 * self.k_dmax)).min(0.05)
        } else {
            0.05
        }
    }

    /// |AF|² at the cut angles `t` (one batch).
    fn cut_batch(&self, e: V3, t: &[f64; BATCH], out: &mut [f64; BATCH]) {
        let mut b = Batch::default();
        for (j, &tj) in t.iter().enumerate() {
            let (c, s) = cis(tj);
            b.set(j, add(scale(self.u0, c), scale(e, s)));
        }
        self.af_abs2_batch(&b, out);
    }

    /// eᵀCe: the curvature of |AF|² / AF(u_0)² at u_0 along the cut towards the tangent e.
    fn curvature(&self, e: V3) -> f64 {
        let c = &self.cov;
        c[0] * e[0] * e[0]
            + c[3] * e[1] * e[1]
            + c[5] * e[2] * e[2]
            + 2.0 * (c[1] * e[0] * e[1] + c[2] * e[0] * e[2] + c[4] * e[1] * e[2])
    }

    /// Walk outward from `t0` (value `f0`) in steps of `h`, a batch of steps at a time, until
    /// |AF|² stops decreasing (`rising` = false) or rising (`rising` = true). Returns the last
    /// point of the monotone run, or `None` once a step passes `limit` (at most π).
    fn walk(
        &self,
        e: V3,
        t0: f64,
        f0: f64,
        h: f64,
        rising: bool,
        limit: f64,
    ) -> Option<(f64, f64)> {
        let (mut t, mut ft) = (t0, f0);
        let mut ts = [0.0; BATCH];
        let mut fs = [0.0; BATCH];
        loop {
            for (j, x) in ts.iter_mut().enumerate() {
                *x = t + (j + 1) as f64 * h;
            }
            self.cut_batch(e, &ts, &mut fs);
            for j in 0..BATCH {
                if ts[j] > limit {
                    return None;
                }
                let turned = if rising { fs[j] <= ft } else { fs[j] >= ft };
                if turned {
                    return Some((t, ft));
                }
                t = ts[j];
                ft = fs[j];
            }
        }
    }

    /// Shrink a bracket [a, b] around an extremum: each round evaluates a batch of interior
    /// points and keeps the two intervals around the best, a factor (BATCH + 1) / 2 narrower.
    fn refine(
        &self,
        e: V3,
        mut a: f64,
        mut b: f64,
        best: (f64, f64),
        rounds: usize,
        maximise: bool,
    ) -> (f64, f64) {
        let mut best = best;
        let mut ts = [0.0; BATCH];
        let mut fs = [0.0; BATCH];
        for _ in 0..rounds {
            let h = (b - a) / (BATCH + 1) as f64;
            for (j, x) in ts.iter_mut().enumerate() {
                *x = a + (j + 1) as f64 * h;
            }
            self.cut_batch(e, &ts, &mut fs);
            let mut jb = 0;
            for j in 1..BATCH {
                if (maximise && fs[j] > fs[jb]) || (!maximise && fs[j] < fs[jb]) {
                    jb = j;
                }
            }
            if (maximise && fs[jb] > best.1) || (!maximise && fs[jb] < best.1) {
                best = (ts[jb], fs[jb]);
            }
            a = ts[jb] - h;
            b = ts[jb] + h;
        }
        best
    }

    /// First minimum of |AF| along the cut towards `e`: walk outward until |AF| stops
    /// decreasing, then refine. Returns (angle, |AF|²).
    pub fn cut_first_minimum(&self, e: V3, refine_rounds: usize) -> (f64, f64) {
        let h = self.cut_step();
        let f0 = self.peak * self.peak;
        match self.walk(e, 0.0, f0, h, false, std::f64::consts::PI) {
            Some((t, ft)) => self.refine(e, (t - h).max(0.0), t + h, (t, ft), refine_rounds, false),
            None => (std::f64::consts::PI, self.af_abs2(scale(self.u0, -1.0))),
        }
    }

    /// Whether the cut towards `e` has passed its first minimum at angle `t`, i.e.
    /// `t > cut_first_minimum(e, refine_rounds).0`, the main-lobe rule of docs/model.md §2. Walks
    /// no further than `t` plus two steps, so a point just past a narrow cut's minimum is cheap.
    pub fn cut_passed_minimum(&self, e: V3, t: f64, refine_rounds: usize) -> bool {
        let h = self.cut_step();
        let f0 = self.peak * self.peak;
        // Still decreasing at every step up to t + 2h: the run ends at t' > t + h and the
        // refined minimum lies in [t' − h, t' + h], beyond t.
        let limit = (t + 2.0 * h).min(std::f64::consts::PI);
        let Some((tk, fk)) = self.walk(e, 0.0, f0, h, false, limit) else {
            return false;
        };
        if t > tk + h {
            return true; // the refined minimum lies in [tk − h, tk + h]
        }
        t > self
            .refine(e, (tk - h).max(0.0), tk + h, (tk, fk), refine_rounds, false)
            .0
    }

    /// The first side lobe along the cut towards `e`: past the first minimum, walk while |AF|
    /// rises, then refine the maximum. Returns (angle, |AF| / AF(u_0)).
    pub fn cut_first_sidelobe(&self, e: V3, refine_rounds: usize) -> Option<(f64, f64)> {
        let h = self.cut_step();
        let (t_min, f_min) = self.cut_first_minimum(e, refine_rounds);
        let (t, ft) = self.walk(e, t_min, f_min, h, true, std::f64::consts::PI)?;
        let (tm, fm) = self.refine(e, (t - h).max(t_min), t + h, (t, ft), refine_rounds, true);
        Some((tm, fm.sqrt() / self.peak))
    }

    /// Two orthonormal tangent vectors at u_0 as docs/model.md §2 defines them.
    pub fn cut_basis(&self) -> (V3, V3) {
        let u0 = self.u0;
        let up = if u0[2].abs() > 0.99 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 0.0, 1.0]
        };
        let e1 = unit(sub(up, scale(u0, dot(up, u0)))).unwrap_or([1.0, 0.0, 0.0]);
        (e1, cross(u0, e1))
    }

    /// Largest first-minimum angle over `cuts` equally spaced azimuthal cuts (docs/model.md §2).
    pub fn mainlobe_halfwidth(&self, cuts: usize, refine_iterations: usize) -> f64 {
        if self.q.len() <= 1 || self.k_dmax == 0.0 {
            return 0.0;
        }
        MainLobe::new(self, cuts, refine_iterations, LobeRule::Star).widest
    }

    /// R_SL with the given budget (docs/model.md §2). `ws` holds reusable buffers.
    pub fn max_sll(&self, budget: &SllBudget, ws: &mut SllWorkspace) -> SllResult {
        self.max_sll_with(budget, ws, LobeRule::Star)
    }

    fn max_sll_with(&self, budget: &SllBudget, ws: &mut SllWorkspace, rule: LobeRule) -> SllResult {
        if self.q.len() <= 1 || self.k_dmax == 0.0 {
            // One radiating UAV (or all at one point): the pattern is constant.
            return SllResult {
                max_sll: 1.0,
                max_sll_db: 0.0,
                mainlobe_halfwidth: 0.0,
            };
        }
        let lobe = MainLobe::new(self, budget.cuts, budget.refine_iterations, rule);
        let search = SideLobeSearch::new(self, &lobe);
        let (exact, seeds) = self.symmetry_images(&search);
        let best = if exact {
            self.peak * self.peak
        } else {
            // The plane mirror and the line's ring image matter most; the rest when affordable.
            let n = if budget.ascents >= 64 { 6 } else { 2 };
            let ordered = [seeds[4], seeds[1], seeds[0], seeds[2], seeds[3], seeds[5]];
            search.run(budget, ws, &ordered[..n])
        };
        let ratio = (best.sqrt() / self.peak).min(1.0);
        SllResult {
            max_sll: ratio,
            max_sll_db: amplitude_db(ratio),
            mainlobe_halfwidth: lobe.widest,
        }
    }

    /// Images of u_0 under the swarm's near-symmetries: the mirror through each principal plane
    /// and the opposite point of the ring about each principal axis. For an exactly coplanar
    /// (collinear) swarm the plane mirror (ring opposite) has |AF| = AF(u_0): returns `true`
    /// when such an exact image lies outside the main lobe. The images also seed the ascent,
    /// since nearly flat swarms (UAVs at one altitude) have near-copies of the main lobe there.
    fn symmetry_images(&self, search: &SideLobeSearch) -> (bool, [V3; 6]) {
        let (axes, spread) = principal_axes(&self.q);
        let u0 = self.u0;
        let mut seeds = [u0; 6];
        for (i, a) in axes.iter().enumerate() {
            seeds[2 * i] = sub(u0, scale(*a, 2.0 * dot(u0, *a)));
            seeds[2 * i + 1] = sub(scale(*a, 2.0 * dot(u0, *a)), u0);
        }
        // axes sorted by decreasing spread: axes[2] is the plane normal, axes[0] the line.
        let planar = spread[2] < DEGENERATE_PHASE_TOL;
        let collinear = planar && spread[1] < DEGENERATE_PHASE_TOL;
        let outside = |u: V3| search.lobe.outside(self, u);
        let exact = (planar && outside(seeds[4])) || (collinear && outside(seeds[1]));
        (exact, seeds)
    }
}

/// Directions evaluated together by the batched kernel.
pub const BATCH: usize = 8;

/// [`BATCH`] unit directions as separate component arrays.
#[derive(Debug, Clone, Copy, Default)]
pub struct Batch {
    pub x: [f64; BATCH],
    pub y: [f64; BATCH],
    pub z: [f64; BATCH],
}

impl Batch {
    #[inline]
    pub fn set(&mut self, j: usize, u: V3) {
        self.x[j] = u[0];
        self.y[j] = u[1];
        self.z[j] = u[2];
    }
    #[inline]
    pub fn get(&self, j: usize) -> V3 {
        [self.x[j], self.y[j], self.z[j]]
    }
}

#[inline(always)]
fn batch_kernel(v: &Vaa, d: &Batch, out: &mut [f64; BATCH]) {
    let mut re = [0.0; BATCH];
    let mut im = [0.0; BATCH];
    for m in 0..v.qx.len() {
        let (a, b, c, w, p) = (v.qx[m], v.qy[m], v.qz[m], v.w[m], v.phi0[m]);
        for j in 0..BATCH {
            let (co, si) = cis(a * d.x[j] + b * d.y[j] + c * d.z[j] - p);
            re[j] += w * co;
            im[j] += w * si;
        }
    }
    for j in 0..BATCH {
        out[j] = re[j] * re[j] + im[j] * im[j];
    }
}

/// `(cos, sin)` of [`BATCH`] phases at once (AVX2 when the CPU has it; same rounding).
#[inline]
pub fn cis_lanes(ph: &[f64; BATCH], c: &mut [f64; BATCH], s: &mut [f64; BATCH]) {
    #[inline(always)]
    fn lanes(ph: &[f64; BATCH], c: &mut [f64; BATCH], s: &mut [f64; BATCH]) {
        for j in 0..BATCH {
            let (cj, sj) = cis(ph[j]);
            c[j] = cj;
            s[j] = sj;
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        unsafe fn lanes_avx2(ph: &[f64; BATCH], c: &mut [f64; BATCH], s: &mut [f64; BATCH]) {
            lanes(ph, c, s)
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is available (checked); no FMA, so rounding matches `lanes`.
            unsafe { lanes_avx2(ph, c, s) };
            return;
        }
    }
    lanes(ph, c, s)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn batch_avx2(v: &Vaa, d: &Batch, out: &mut [f64; BATCH]) {
    batch_kernel(v, d, out)
}

/// Which directions count as the main lobe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LobeRule {
    /// docs/model.md §2: u is in the main lobe iff its own cut from u_0 has not yet passed its
    /// first minimum when it reaches u.
    Star,
    /// The cap of radius `widest` around u_0: the rule before 2026-12-15, kept so that tests
    /// can show what it throws away.
    #[cfg_attr(not(test), allow(dead_code))]
    Cone,
}

/// The main lobe of one evaluation and its membership test.
///
/// The star-shaped rule needs a walk along the candidate's own cut. Most candidates are
/// decided without one: the cut walks of the budget give the narrowest (t_lo) and widest
/// (t_hi) first-minimum angles, and near u_0 the first minimum along the tangent e scales as
/// r / sqrt(eᵀCe) (|AF|² ≈ AF(u_0)² (1 − t² eᵀCe), C the weighted covariance of the q_m),
/// with r calibrated on the cuts (r_i = t_i sqrt(e_iᵀCe_i)). A candidate at angle t from
/// u_0 is
/// - inside when t ≤ 0.9 t_lo (no cut is much narrower than the narrowest sampled one:
///   with ≥ 8 cuts the quadratic model puts the true minimum within 8 % of it);
/// - outside when t > t_hi and t sqrt(eᵀCe) > 1.5 max_i r_i (well beyond the first minimum
///   the model predicts for its direction; never inside the old cone, so the test is at
///   least as strict as it was);
/// - otherwise decided by [`Vaa::cut_passed_minimum`], which stops at the cut's first
///   minimum or at t, whichever comes first.
///
/// On spread swarms the main lobe is a tiny fraction of the sphere and almost no candidate
/// needs a walk. Near-collinear swarms (a main lobe long across the line, narrow along it)
/// are where the walks happen and where the rule matters.
struct MainLobe {
    rule: LobeRule,
    /// Largest first-minimum angle over the cuts: the reported half-width.
    widest: f64,
    e1: V3,
    e2: V3,
    /// Chord² of 0.9 t_lo: inside at or below.
    chord2_in: f64,
    /// Chord² of t_hi.
    chord2_widest: f64,
    /// Chord² beyond which every direction is outside by the model test.
    chord2_out: f64,
    /// (1.5 max_i r_i)².
    model_out2: f64,
    /// Tangent curvature form [[k11, k12], [k12, k22]] in the basis (e1, e2).
    k11: f64,
    k12: f64,
    k22: f64,
    refine_rounds: usize,
}

/// Fast "inside" below this fraction of the narrowest cut's first minimum.
const INSIDE_MARGIN: f64 = 0.9;
/// Fast "outside" beyond this multiple of the model's first minimum.
const OUTSIDE_MARGIN: f64 = 2.0;

/// Squared chord of an angle t: 4 sin²(t/2), exact also for tiny angles; 4 at t ≥ π.
fn chord2(t: f64) -> f64 {
    let h = (0.5 * t.min(std::f64::consts::PI)).sin();
    4.0 * h * h
}

impl MainLobe {
    fn new(vaa: &Vaa, cuts: usize, refine_rounds: usize, rule: LobeRule) -> Self {
        let (e1, e2) = vaa.cut_basis();
        let (mut lo, mut hi, mut r_hi) = (f64::INFINITY, 0.0f64, 0.0f64);
        for i in 0..cuts {
            let a = 2.0 * std::f64::consts::PI * i as f64 / cuts as f64;
            let e = add(scale(e1, a.cos()), scale(e2, a.sin()));
            let t = vaa.cut_first_minimum(e, refine_rounds).0;
            lo = lo.min(t);
            hi = hi.max(t);
            r_hi = r_hi.max(t * vaa.curvature(e).max(0.0).sqrt());
        }
        let (k11, k22) = (vaa.curvature(e1), vaa.curvature(e2));
        let k12 = 0.5 * (vaa.curvature(add(e1, e2)) - k11 - k22);
        // Smallest curvature over tangent directions: the model's widest first minimum.
        let mean = 0.5 * (k11 + k22);
        let kmin = mean - (0.25 * (k11 - k22).powi(2) + k12 * k12).sqrt();
        let model_out = OUTSIDE_MARGIN * r_hi;
        let far = if kmin > 0.0 {
            (model_out / kmin.sqrt()).max(hi)
        } else {
            std::f64::consts::PI
        };
        Self {
            rule,
            widest: hi,
            e1,
            e2,
            chord2_in: chord2(INSIDE_MARGIN * lo),
            chord2_widest: chord2(hi),
            chord2_out: if far >= std::f64::consts::PI {
                f64::INFINITY
            } else {
                chord2(far)
            },
            model_out2: model_out * model_out,
            k11,
            k12,
            k22,
            refine_rounds,
        }
    }

    /// Cheap test: inside without a walk.
    #[inline]
    fn surely_inside(&self, vaa: &Vaa, u: V3) -> bool {
        let d = sub(u, vaa.u0);
        let c2 = dot(d, d);
        match self.rule {
            LobeRule::Star => c2 <= self.chord2_in,
            LobeRule::Cone => c2 <= self.chord2_widest,
        }
    }

    /// Whether the unit direction u lies outside the main lobe.
    #[inline]
    fn outside(&self, vaa: &Vaa, u: V3) -> bool {
        let d = sub(u, vaa.u0);
        let c2 = dot(d, d);
        if self.rule == LobeRule::Cone {
            return c2 > self.chord2_widest;
        }
        if c2 > self.chord2_out {
            return true;
        }
        if c2 <= self.chord2_in {
            return false;
        }
        self.outside_slow(vaa, c2, d)
    }

    #[cold]
    fn outside_slow(&self, vaa: &Vaa, c2: f64, d: V3) -> bool {
        // e1, e2 ⟂ u_0, so these are the tangent components of u − u_0.
        let (x, y) = (dot(d, self.e1), dot(d, self.e2));
        let s2 = x * x + y * y;
        if s2 == 0.0 {
            return c2 > self.chord2_widest; // the antipode: no cut singled out
        }
        let t = 2.0 * (0.5 * c2.sqrt()).min(1.0).asin();
        let curv = (self.k11 * x * x + 2.0 * self.k12 * x * y + self.k22 * y * y) / s2;
        if c2 > self.chord2_widest && t * t * curv > self.model_out2 {
            return true;
        }
        let inv = 1.0 / s2.sqrt();
        let e = add(scale(self.e1, x * inv), scale(self.e2, y * inv));
        vaa.cut_passed_minimum(e, t, self.refine_rounds)
    }
}

/// The sphere sample and local ascent of one evaluation.
struct SideLobeSearch<'a> {
    vaa: &'a Vaa,
    lobe: &'a MainLobe,
    /// Trust radius of one ascent step: about half a lobe width.
    trust: f64,
}

impl<'a> SideLobeSearch<'a> {
    fn new(vaa: &'a Vaa, lobe: &'a MainLobe) -> Self {
        let trust = (std::f64::consts::PI / vaa.k_dmax).min(0.2);
        Self { vaa, lobe, trust }
    }

    #[inline]
    fn outside(&self, u: V3) -> bool {
        self.lobe.outside(self.vaa, u)
    }

    /// Sample the sphere, keep the best `ascents` samples outside the main lobe, climb each.
    /// Returns the largest |AF|² actually evaluated at a point outside the main lobe.
    fn run(&self, budget: &SllBudget, ws: &mut SllWorkspace, seeds: &[V3]) -> f64 {
        let SllWorkspace { top, path } = ws;
        let n = budget.samples;
        let keep = budget.ascents.max(1);
        top.reset(keep);
        let mut best: f64 = 0.0;
        let mut dirs = Batch::default();
        let mut vals = [0.0; BATCH];
        for start in (0..n).step_by(BATCH) {
            for j in 0..BATCH {
                // The last batch repeats its first point instead of running past n.
                let i = if start + j < n { start + j } else { start };
                dirs.set(j, fibonacci_point(i, n));
            }
            self.vaa.af_abs2_batch(&dirs, &mut vals);
            for j in 0..BATCH.min(n - start) {
                // Only a sample that would enter the top list (whose threshold never
                // exceeds `best`) needs its membership decided, which may cost a cut walk.
                if vals[j] > top.threshold && self.outside(dirs.get(j)) {
                    best = best.max(vals[j]);
                    top.offer(vals[j], (start + j) as u32);
                }
            }
        }
        for &s in seeds {
            if self.outside(s) {
                best = best.max(self.climb(s, budget.ascent_iterations, path));
            }
        }
        if budget.ascents == 0 {
            return best;
        }
        for &(_, i) in top.finish() {
            let u = fibonacci_point(i as usize, n);
            best = best.max(self.climb(u, budget.ascent_iterations, path));
        }
        best
    }

    /// Newton ascent of |AF|² on the sphere from `u` (outside the main lobe), with a trust
    /// region and backtracking. Returns the best value seen outside the main lobe.
    ///
    /// |AF|² rises along the path, so the best value outside is at the last point outside:
    /// membership is decided once at the end (walking back if needed) instead of at every
    /// step, and the climb stops early only on entering the main lobe's sure core.
    fn climb(&self, mut u: V3, iterations: usize, path: &mut Vec<(V3, f64)>) -> f64 {
        let mut f = self.vaa.af_abs2(u);
        path.clear();
        path.push((u, f));
        for _ in 0..iterations {
            let (t1, t2) = tangent_basis(u);
            let (g, h) = self.local_model(u, t1, t2);
            let step = newton_or_gradient(g, h, self.trust);
            let mut accepted = false;
            let mut s = step;
            for _ in 0..4 {
                let cand = unit(add(u, add(scale(t1, s[0]), scale(t2, s[1])))).unwrap_or(u);
                let fc = self.vaa.af_abs2(cand);
                if fc > f {
                    u = cand;
                    f = fc;
                    accepted = true;
                    break;
                }
                s = [0.5 * s[0], 0.5 * s[1]];
            }
            if !accepted || self.lobe.surely_inside(self.vaa, u) {
                break; // converged, or climbed back into the main lobe: discard the rest.
            }
            path.push((u, f));
            if (s[0] * s[0] + s[1] * s[1]).sqrt() < 1e-7 * self.trust {
                break;
            }
        }
        path.iter()
            .rev()
            .find(|&&(p, _)| self.outside(p))
            .map_or(0.0, |&(_, fp)| fp)
    }

    /// Gradient and Hessian of |AF|² in the chart u(α, β) = unit(u + α t1 + β t2) at 0.
    fn local_model(&self, u: V3, t1: V3, t2: V3) -> ([f64; 2], [f64; 3]) {
        let v = self.vaa;
        let mut a0 = Complex64::new(0.0, 0.0);
        let (mut da, mut db) = (a0, a0);
        let (mut daa, mut dbb, mut dab) = (a0, a0, a0);
        v.for_each_phasor(u, |m, re, im| {
            let q = [v.qx[m], v.qy[m], v.qz[m]];
            let (qa, qb, qc) = (dot(q, t1), dot(q, t2), dot(q, u));
            let e = Complex64::new(re, im);
            a0 += e;
            da += e * Complex64::new(0.0, qa);
            db += e * Complex64::new(0.0, qb);
            daa += e * Complex64::new(-qa * qa, -qc);
            dbb += e * Complex64::new(-qb * qb, -qc);
            dab += e * (-qa * qb);
        });
        let ac = a0.conj();
        let g = [2.0 * (ac * da).re, 2.0 * (ac * db).re];
        let haa = 2.0 * (ac * daa).re + 2.0 * da.norm_sqr();
        let hbb = 2.0 * (ac * dbb).re + 2.0 * db.norm_sqr();
        let hab = 2.0 * (ac * dab).re + 2.0 * (da * db.conj()).re;
        (g, [haa, hab, hbb])
    }
}

/// The Newton step −H⁻¹g when H is negative definite, else a gradient step; clipped to `trust`.
fn newton_or_gradient(g: [f64; 2], h: [f64; 3], trust: f64) -> [f64; 2] {
    let [haa, hab, hbb] = h;
    let det = haa * hbb - hab * hab;
    let mut s = if haa < 0.0 && det > 0.0 {
        [
            -(hbb * g[0] - hab * g[1]) / det,
            -(-hab * g[0] + haa * g[1]) / det,
        ]
    } else {
        let gn = (g[0] * g[0] + g[1] * g[1]).sqrt();
        if gn > 0.0 {
            [g[0] / gn * trust, g[1] / gn * trust]
        } else {
            [trust, 0.0]
        }
    };
    let len = (s[0] * s[0] + s[1] * s[1]).sqrt();
    if len > trust {
        s = [s[0] * trust / len, s[1] * trust / len];
    }
    s
}

fn tangent_basis(u: V3) -> (V3, V3) {
    let helper = if u[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let t1 = unit(cross(u, helper)).unwrap_or([0.0, 0.0, 1.0]);
    (t1, cross(u, t1))
}

/// Point i of an n-point Fibonacci lattice on the unit sphere (quasi-uniform).
#[inline]
pub fn fibonacci_point(i: usize, n: usize) -> V3 {
    const GOLDEN_ANGLE: f64 = 2.399_963_229_728_653;
    let z = 1.0 - (2 * i + 1) as f64 / n as f64;
    let rho = (1.0 - z * z).max(0.0).sqrt();
    let (c, s) = cis(i as f64 * GOLDEN_ANGLE);
    [rho * c, rho * s, z]
}

/// Reusable buffers of the side-lobe search.
#[derive(Debug, Default, Clone)]
pub struct SllWorkspace {
    top: TopK,
    /// The points of one ascent.
    path: Vec<(V3, f64)>,
}

/// The k largest (value, index) pairs of a stream, with O(1) amortised cost per offer.
#[derive(Debug, Default, Clone)]
struct TopK {
    k: usize,
    threshold: f64,
    buf: Vec<(f64, u32)>,
}

impl TopK {
    fn reset(&mut self, k: usize) {
        self.k = k;
        self.threshold = f64::NEG_INFINITY;
        self.buf.clear();
        self.buf.reserve(2 * k + 1);
    }

    #[inline]
    fn offer(&mut self, value: f64, index: u32) {
        if value <= self.threshold {
            return;
        }
        self.buf.push((value, index));
        if self.buf.len() >= 2 * self.k {
            self.shrink();
        }
    }

    fn shrink(&mut self) {
        if self.buf.len() > self.k {
            let k = self.k;
            self.buf
                .select_nth_unstable_by(k - 1, |a, b| b.0.total_cmp(&a.0));
            self.buf.truncate(k);
            self.threshold = self.buf[k - 1].0;
        }
    }

    fn finish(&mut self) -> &[(f64, u32)] {
        self.shrink();
        &self.buf
    }
}

/// Principal axes of a point set (sorted by decreasing spread) and the largest |projection|
/// of the points on each axis, in the points' own units.
fn principal_axes(q: &[V3]) -> ([V3; 3], [f64; 3]) {
    let n = q.len() as f64;
    let mean = scale(q.iter().fold([0.0; 3], |s, p| add(s, *p)), 1.0 / n);
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    for p in q {
        let d = nalgebra::Vector3::from(sub(*p, mean));
        cov += d * d.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let mut axes = [[0.0; 3]; 3];
    let mut spread = [0.0; 3];
    for (slot, &i) in order.iter().enumerate() {
        let col = eig.eigenvectors.column(i);
        let a = unit([col[0], col[1], col[2]]).unwrap_or([0.0, 0.0, 1.0]);
        axes[slot] = a;
        spread[slot] = q
            .iter()
            .map(|p| dot(sub(*p, mean), a).abs())
            .fold(0.0, f64::max);
    }
    (axes, spread)
}

/// Gauss-Legendre nodes and weights on [−1, 1] by Newton iteration on P_n.
pub fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut nodes = vec![0.0; n];
    let mut weights = vec![0.0; n];
    for i in 0..n {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for j in 2..=n {
                let p2 = ((2 * j - 1) as f64 * x * p1 - (j - 1) as f64 * p0) / j as f64;
                p0 = p1;
                p1 = p2;
            }
            let pn = if n == 0 { 1.0 } else { p1 };
            let pn1 = if n == 1 { 1.0 } else { p0 };
            dp = n as f64 * (x * pn - pn1) / (x * x - 1.0);
            let dx = pn / dp;
            x -= dx;
            if dx.abs() < 1e-15 {
                break;
            }
        }
        nodes[i] = x;
        weights[i] = 2.0 / ((1.0 - x * x) * dp * dp);
    }
    (nodes, weights)
}

fn centre_of(positions: &[V3]) -> Result<V3, EnvError> {
    if positions.is_empty() {
        return Err(EnvError::Input("the swarm has no UAV".into()));
    }
    let s = positions.iter().fold([0.0; 3], |s, p| add(s, *p));
    Ok(scale(s, 1.0 / positions.len() as f64))
}

fn check_swarm(positions: &[V3], weights: &[f64]) -> Result<(), EnvError> {
    if positions.is_empty() {
        return Err(EnvError::Input("the swarm has no UAV".into()));
    }
    if positions.len() != weights.len() {
        return Err(EnvError::Input(format!(
            "{} UAV positions but {} weights",
            positions.len(),
            weights.len()
        )));
    }
    if positions.iter().flatten().any(|v| !v.is_finite()) {
        return Err(EnvError::Input("a UAV position is not finite".into()));
    }
    if weights
        .iter()
        .any(|w| !(w.is_finite() && (0.0..=1.0).contains(w)))
    {
        return Err(EnvError::Input("weights must lie in [0, 1]".into()));
    }
    if weights.iter().all(|&w| w == 0.0) {
        return Err(EnvError::Input(
            "all weights are zero: nothing radiates".into(),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::angle_between;
    use rand::{Rng, SeedableRng};

    const LAMBDA: f64 = 299_792_458.0 / 2.4e9;

    fn k() -> f64 {
        2.0 * std::f64::consts::PI / LAMBDA
    }

    fn ula(n: usize, spacing: f64) -> Vec<V3> {
        (0..n).map(|i| [i as f64 * spacing, 0.0, 0.0]).collect()
    }

    #[test]
    fn af_peak_is_sum_of_weights() {
        let p = vec![[0.0, 0.0, 80.0], [3.0, 1.0, 85.0], [7.0, 2.0, 90.0]];
        let w = vec![1.0, 0.5, 0.25];
        let v = Vaa::new(&p, &w, [110.0, 50.0, 20.0], k()).unwrap();
        assert!((v.af(v.steering()).norm() - 1.75).abs() < 1e-12);
        assert_eq!(v.peak(), 1.75);
    }

    #[test]
    fn half_wavelength_ula_directivity_is_n() {
        for n in [2usize, 8, 16] {
            let p = ula(n, LAMBDA / 2.0);
            let v = Vaa::new(&p, &vec![1.0; n], [0.0, 0.0, 1e3], k()).unwrap();
            let d = 4.0 * std::f64::consts::PI * v.peak().powi(2) / v.directivity_integral();
            assert!((d - n as f64).abs() < 1e-9, "N = {n}: directivity {d}");
        }
    }

    #[test]
    fn closed_form_matches_quadrature() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let p: Vec<V3> = (0..5)
            .map(|_| {
                [
                    rng.random_range(0.0..0.4),
                    rng.random_range(0.0..0.4),
                    rng.random_range(0.0..0.3),
                ]
            })
            .collect();
        let w: Vec<f64> = (0..5).map(|_| rng.random_range(0.2..1.0)).collect();
        let v = Vaa::new(&p, &w, [5.0, 3.0, -2.0], k()).unwrap();
        let closed = v.directivity_integral();
        let quad = v.directivity_quadrature(96, 192);
        assert!(
            (closed - quad).abs() < 1e-8 * closed,
            "closed {closed} vs quadrature {quad}"
        );
    }

    #[test]
    fn ula_first_sidelobe_along_axis() {
        for (n, expected) in [(8usize, -12.80), (16, -13.15)] {
            let p = ula(n, LAMBDA / 2.0);
            let mut v = Vaa::default();
            v.update_with_direction(&p, &vec![1.0; n], [0.0, 0.0, 1.0], k())
                .unwrap();
            let (_, level) = v.cut_first_sidelobe([1.0, 0.0, 0.0], 20).unwrap();
            let db = amplitude_db(level);
            assert!((db - expected).abs() < 0.005, "N = {n}: {db} dB");
        }
    }

    #[test]
    fn collinear_swarm_has_unit_sll() {
        let p: Vec<V3> = (0..6)
            .map(|i| [10.0 + 7.3 * i as f64, 20.0 + 3.1 * i as f64, 80.0])
            .collect();
        let v = Vaa::new(&p, &[1.0; 6], [110.0, 50.0, 20.0], k()).unwrap();
        let r = v.max_sll(&SllBudget::fast(), &mut SllWorkspace::default());
        assert_eq!(r.max_sll, 1.0);
        assert_eq!(r.max_sll_db, 0.0);
    }

    #[test]
    fn coplanar_swarm_has_unit_sll() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let p: Vec<V3> = (0..8)
            .map(|_| {
                [
                    rng.random_range(0.0..100.0),
                    rng.random_range(0.0..100.0),
                    85.0,
                ]
            })
            .collect();
        let v = Vaa::new(&p, &[1.0; 8], [110.0, 50.0, 20.0], k()).unwrap();
        let r = v.max_sll(&SllBudget::fast(), &mut SllWorkspace::default());
        assert_eq!(r.max_sll, 1.0);
        // A tilted plane too.
        let tilted: Vec<V3> = p.iter().map(|q| [q[0], q[1], 75.0 + 0.1 * q[0]]).collect();
        let v = Vaa::new(&tilted, &[1.0; 8], [110.0, 50.0, 20.0], k()).unwrap();
        assert_eq!(
            v.max_sll(&SllBudget::fast(), &mut SllWorkspace::default())
                .max_sll,
            1.0
        );
    }

    #[test]
    fn single_radiator_is_flat() {
        let p = vec![[0.0, 0.0, 80.0], [5.0, 0.0, 80.0]];
        let v = Vaa::new(&p, &[1.0, 0.0], [110.0, 50.0, 20.0], k()).unwrap();
        let r = v.max_sll(&SllBudget::thorough(), &mut SllWorkspace::default());
        assert_eq!((r.max_sll, r.mainlobe_halfwidth), (1.0, 0.0));
    }

    #[test]
    fn ascent_finds_higher_lobes_than_sampling_and_stays_bounded() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let p: Vec<V3> = (0..8)
            .map(|_| {
                [
                    rng.random_range(0.0..2.0),
                    rng.random_range(0.0..2.0),
                    80.0 + rng.random_range(0.0..2.0),
                ]
            })
            .collect();
        let v = Vaa::new(&p, &[1.0; 8], [110.0, 50.0, 20.0], k()).unwrap();
        let mut ws = SllWorkspace::default();
        let small = SllBudget {
            samples: 2048,
            ascents: 64,
            ascent_iterations: 20,
            cuts: 16,
            refine_iterations: 30,
        };
        let no_ascent = SllBudget {
            ascents: 0,
            ..small.clone()
        };
        let a = v.max_sll(&small, &mut ws).max_sll;
        let b = v.max_sll(&no_ascent, &mut ws).max_sll;
        assert!(a >= b && a <= 1.0 && b > 0.0, "{a} {b}");
    }

    /// 8 UAVs on a line along ŷ, 2 m apart with ±10 cm errors, and ±7 cm lateral jitter:
    /// the main lobe is narrow along the line and wide across it, and the first grating lobe
    /// (a·u ≈ λ / 2 m, 0.06 rad from u_0) nearly repeats the main lobe.
    fn near_collinear_swarm() -> Vec<V3> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        (0..8)
            .map(|i| {
                [
                    50.0 + rng.random_range(-0.07..0.07),
                    40.0 + 2.0 * i as f64 + rng.random_range(-0.1..0.1),
                    85.0 + rng.random_range(-0.07..0.07),
                ]
            })
            .collect()
    }

    /// Dense search near u_0 with the main lobe decided by the definition itself (the full
    /// walk of each point's own cut), and, on the same points, by the old cone. Points lie on
    /// a grid in the tangent plane: fine along the line's projection `a`, coarser across.
    /// Returns (star max, cone max, angle of the star max), amplitudes relative to AF(u_0).
    fn brute_force_near_u0(v: &Vaa, line: V3, radius: f64, cone: f64) -> (f64, f64, f64) {
        let u0 = v.steering();
        let a = unit(sub(line, scale(u0, dot(line, u0)))).unwrap();
        let b = cross(u0, a);
        let (mut star, mut cone_best, mut at) = (0.0f64, 0.0f64, 0.0);
        let (na, nb) = (1200, 60);
        for i in 0..=2 * na {
            let alpha = radius * (i as f64 / na as f64 - 1.0);
            for j in 0..=2 * nb {
                let beta = radius * (j as f64 / nb as f64 - 1.0);
                let u = unit(add(u0, add(scale(a, alpha), scale(b, beta)))).unwrap();
                let t = angle_between(u0, u);
                if t == 0.0 {
                    continue;
                }
                let f = v.af_abs2(u).sqrt() / v.peak();
                if t > cone {
                    cone_best = cone_best.max(f);
                }
                if f > star {
                    let e = unit(sub(u, scale(u0, dot(u, u0)))).unwrap();
                    if t > v.cut_first_minimum(e, 8).0 {
                        star = f;
                        at = t;
                    }
                }
            }
        }
        (star, cone_best, at)
    }

    #[test]
    fn star_shaped_main_lobe_keeps_near_grating_lobes() {
        let v = Vaa::new(&near_collinear_swarm(), &[1.0; 8], [110.0, 50.0, 20.0], k()).unwrap();
        let budget = SllBudget {
            samples: 1 << 16,
            ascents: 256,
            ascent_iterations: 12,
            cuts: 16,
            refine_iterations: 8,
        };
        let mut ws = SllWorkspace::default();
        let star = v.max_sll(&budget, &mut ws);
        let cone = v.max_sll_with(&budget, &mut ws, LobeRule::Cone);
        let widest = star.mainlobe_halfwidth;
        let (reference, cone_reference, at) =
            brute_force_near_u0(&v, [0.0, 1.0, 0.0], 1.2 * widest, widest);
        let reference_db = amplitude_db(reference);
        // The highest lobe is a near-grating lobe inside the widest cut's angle.
        assert!(
            at < 0.5 * widest,
            "lobe at {at} rad, widest cut {widest} rad"
        );
        assert!(reference_db > -0.2, "reference {reference_db} dB");
        // The estimator finds it (ascent may top the grid's value a little) ...
        assert!(
            (star.max_sll_db - reference_db).abs() < 0.05,
            "star {} dB vs reference {reference_db} dB",
            star.max_sll_db
        );
        // ... and the cone, which discards every direction nearer than the widest cut's first
        // minimum, reports more than 1 dB less, here and on the dense grid alike.
        assert!(
            cone.max_sll_db < reference_db - 1.0,
            "cone {} dB vs reference {reference_db} dB",
            cone.max_sll_db
        );
        assert!(amplitude_db(cone_reference) < reference_db - 1.0);
    }

    /// The fast paths of [`MainLobe::outside`] against the definition (a full walk of every
    /// point's own cut) on a grid around u_0: where they disagree, |AF| is far below any side
    /// lobe that could matter (the disagreements sit near the first minimum).
    #[test]
    fn fast_membership_agrees_with_the_definition() {
        let mut swarms = vec![(near_collinear_swarm(), [0.0, 1.0, 0.0])];
        for (seed, side) in [(0u64, 100.0f64), (2, 100.0), (1, 2.0)] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let p: Vec<V3> = (0..8)
                .map(|_| {
                    [
                        rng.random_range(0.0..side),
                        rng.random_range(0.0..side),
                        75.0 + rng.random_range(0.0..side.min(20.0)),
                    ]
                })
                .collect();
            swarms.push((p, [1.0, 0.0, 0.0]));
        }
        for (p, line) in swarms {
            let v = Vaa::new(&p, &[1.0; 8], [110.0, 50.0, 20.0], k()).unwrap();
            for (cuts, rounds) in [(16, 8), (8, 2)] {
                let lobe = MainLobe::new(&v, cuts, rounds, LobeRule::Star);
                let u0 = v.steering();
                let a = unit(sub(line, scale(u0, dot(line, u0)))).unwrap();
                let b = cross(u0, a);
                let radius = 2.5 * lobe.widest;
                let (mut disagree, mut worst) = (0, 0.0f64);
                let n = 60;
                for i in 0..=2 * n {
                    for j in 0..=2 * n {
                        let alpha = radius * (i as f64 / n as f64 - 1.0);
                        let beta = radius * (j as f64 / n as f64 - 1.0);
                        let u = unit(add(u0, add(scale(a, alpha), scale(b, beta)))).unwrap();
                        let t = angle_between(u0, u);
                        let Some(e) = unit(sub(u, scale(u0, dot(u, u0)))) else {
                            continue;
                        };
                        let exact = t > v.cut_first_minimum(e, rounds).0;
                        if lobe.outside(&v, u) != exact {
                            disagree += 1;
                            worst = worst.max(v.af_abs2(u).sqrt() / v.peak());
                        }
                    }
                }
                assert!(
                    worst < 0.3,
                    "{cuts} cuts: {disagree} disagreements, |AF| up to {worst:.3} AF(u_0)"
                );
            }
        }
    }

    #[test]
    fn bad_swarms_are_refused() {
        assert!(Vaa::new(&[], &[], [0.0; 3], k()).is_err());
        assert!(Vaa::new(&[[0.0; 3]], &[0.0], [1.0, 0.0, 0.0], k()).is_err());
        assert!(Vaa::new(&[[0.0; 3]], &[1.5], [1.0, 0.0, 0.0], k()).is_err());
        assert!(Vaa::new(&[[f64::NAN, 0.0, 0.0]], &[1.0], [1.0, 0.0, 0.0], k()).is_err());
    }
}
