//! The virtual antenna array (docs/model.md §2): steered array factor, the closed-form
//! radiated-power integral and its quadrature check, the main-lobe half-width cut walk and the
//! max-SLL estimator R_SL.
//!
//! Internally every radiating UAV is stored as `q_m = k (p_m − c)` so a direction's phase is
//! one dot product: `AF(u) = Σ_m I_m exp(j (q_m·u − q_m·u_0))`.

use num_complex::Complex64;

use crate::EnvError;
use crate::math::{V3, add, cis, dot, norm, scale, sinc, sub, unit};

mod sll;
#[cfg(test)]
mod tests;

pub use sll::SllWorkspace;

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
    /// |AF(u)|² ≈ AF(u_0)² (1 − t² eᵀCe) along the cut towards e (see `sll::MainLobe`).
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
pub(crate) fn amplitude_db(x: f64) -> f64 {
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
    pub(crate) fn update_with_direction(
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
    #[cfg(test)]
    pub(crate) fn steering(&self) -> V3 {
        self.u0
    }
    /// AF(u_0) = Σ I_m.
    pub(crate) fn peak(&self) -> f64 {
        self.peak
    }
    /// AF(u) for a unit direction u.
    pub(crate) fn af(&self, u: V3) -> Complex64 {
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
    pub(crate) fn af_abs2(&self, u: V3) -> f64 {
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
    pub(crate) fn af_abs2_batch(&self, dirs: &Batch, out: &mut [f64; BATCH]) {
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
}

/// Directions evaluated together by the batched kernel.
pub(crate) const BATCH: usize = 8;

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
pub(crate) fn cis_lanes(ph: &[f64; BATCH], c: &mut [f64; BATCH], s: &mut [f64; BATCH]) {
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
            lanes(ph, c, s);
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is available (checked); no FMA, so rounding matches `lanes`.
            unsafe { lanes_avx2(ph, c, s) };
            return;
        }
    }
    lanes(ph, c, s);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn batch_avx2(v: &Vaa, d: &Batch, out: &mut [f64; BATCH]) {
    batch_kernel(v, d, out);
}

/// Gauss-Legendre nodes and weights on [−1, 1] by Newton iteration on P_n.
pub(crate) fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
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
