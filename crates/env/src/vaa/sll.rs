//! The main lobe and the max-SLL estimator R_SL (docs/model.md §2): cut walks from u_0 to each
//! cut's first minimum, the star-shaped main-lobe membership test, and the side-lobe search
//! (seeded sampling, then ascent) outside it.

use num_complex::Complex64;

use super::{BATCH, Batch, DEGENERATE_PHASE_TOL, SllResult, Vaa, amplitude_db};
use crate::config::SllBudget;
use crate::math::{V3, add, cis, cross, dot, scale, sub, unit};

impl Vaa {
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
    pub(crate) fn cut_first_minimum(&self, e: V3, refine_rounds: usize) -> (f64, f64) {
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
    pub(crate) fn cut_passed_minimum(&self, e: V3, t: f64, refine_rounds: usize) -> bool {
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
    #[cfg(test)]
    pub(crate) fn cut_first_sidelobe(&self, e: V3, refine_rounds: usize) -> Option<(f64, f64)> {
        let h = self.cut_step();
        let (t_min, f_min) = self.cut_first_minimum(e, refine_rounds);
        let (t, ft) = self.walk(e, t_min, f_min, h, true, std::f64::consts::PI)?;
        let (tm, fm) = self.refine(e, (t - h).max(t_min), t + h, (t, ft), refine_rounds, true);
        Some((tm, fm.sqrt() / self.peak))
    }

    /// Two orthonormal tangent vectors at u_0 as docs/model.md §2 defines them.
    pub(crate) fn cut_basis(&self) -> (V3, V3) {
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

    pub(super) fn max_sll_with(
        &self,
        budget: &SllBudget,
        ws: &mut SllWorkspace,
        rule: LobeRule,
    ) -> SllResult {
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

/// Which directions count as the main lobe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum LobeRule {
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
pub(super) struct MainLobe {
    rule: LobeRule,
    /// Largest first-minimum angle over the cuts: the reported half-width.
    pub(super) widest: f64,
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
    pub(super) fn new(vaa: &Vaa, cuts: usize, refine_rounds: usize, rule: LobeRule) -> Self {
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
    pub(super) fn outside(&self, vaa: &Vaa, u: V3) -> bool {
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
pub(crate) fn fibonacci_point(i: usize, n: usize) -> V3 {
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
