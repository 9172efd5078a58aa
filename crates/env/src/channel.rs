//! IRS array response and the UAV→IRS→ground / UAV→ground channels, gains, rates and the
//! secrecy rate (docs/model.md §3).

use num_complex::Complex64;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::{FadingMode, ScenarioConfig};
use crate::math::{V3, cis, norm, sub, unit};
use crate::vaa::Vaa;

/// The IRS: a rows × cols planar array in the horizontal plane, e_r = x̂, e_c = ŷ.
#[derive(Debug, Clone, PartialEq)]
pub struct IrsGeometry {
    pub position: V3,
    pub rows: usize,
    pub cols: usize,
    /// Element spacing d_r = d_c (m).
    pub spacing: f64,
}

impl IrsGeometry {
    pub fn from_config(cfg: &ScenarioConfig) -> Self {
        Self {
            position: cfg.irs.position,
            rows: cfg.irs.rows,
            cols: cfg.irs.cols,
            spacing: cfg.irs_spacing_m(),
        }
    }

    /// N_S.
    pub fn elements(&self) -> usize {
        self.rows * self.cols
    }

    /// a(u)_s = exp(−j k (r d (u·e_r) + c d (u·e_c))), row-major s = r·N_C + c. The phase is
    /// separable, so this costs rows + cols exponentials, not rows · cols.
    pub fn response(&self, u: V3, k: f64, out: &mut [Complex64]) {
        let (ar, ac) = (k * self.spacing * u[0], k * self.spacing * u[1]);
        for r in 0..self.rows {
            let (cr, sr) = cis(-(r as f64) * ar);
            let row = Complex64::new(cr, sr);
            for c in 0..self.cols {
                let (cc, sc) = cis(-(c as f64) * ac);
                out[r * self.cols + c] = row * Complex64::new(cc, sc);
            }
        }
    }
}

/// Link-budget numbers, resolved to linear units once.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkParams {
    /// Wavenumber k = 2π/λ.
    pub k: f64,
    pub rho: f64,
    pub alpha_ar: f64,
    pub alpha_r: f64,
    pub alpha_d: f64,
    /// Rician factor β.
    pub beta: f64,
    /// Array efficiency η.
    pub eta: f64,
    /// P_t = N_M · P_m (W).
    pub total_power: f64,
    /// σ² = N_0 B (W).
    pub noise: f64,
    pub bandwidth: f64,
}

impl LinkParams {
    pub fn from_config(cfg: &ScenarioConfig) -> Self {
        let r = &cfg.radio;
        Self {
            k: r.wavenumber(),
            rho: r.rho_linear(),
            alpha_ar: r.alpha_ar,
            alpha_r: r.alpha_r,
            alpha_d: r.alpha_d,
            beta: r.rician_k,
            eta: r.efficiency,
            total_power: cfg.num_uavs() as f64 * cfg.uav.power_per_uav_w,
            noise: r.noise_power_w(),
            bandwidth: r.bandwidth_hz,
        }
    }

    /// R = B log2(1 + P_t G / σ²) (bit/s).
    pub fn rate(&self, gain: f64) -> f64 {
        self.bandwidth * (1.0 + self.total_power * gain / self.noise).log2()
    }
}

/// Per-slot channels of every ground node (node 0 the user, then the eavesdroppers), kept in
/// reusable buffers. `cascade[g][s] = h_AR,s · h_Rg,s`, `direct[g] = h_Ag`.
#[derive(Debug, Clone, Default)]
pub struct Channels {
    n_s: usize,
    cascade: Vec<Complex64>,
    direct: Vec<Complex64>,
    /// unit(c − p_IRS): towards the VAA.
    pub u_a: V3,
    /// unit(p_g − p_IRS) per node.
    pub u_nodes: Vec<V3>,
    h_ar: Vec<Complex64>,
    a_g: Vec<Complex64>,
}

impl Channels {
    /// Build every node's channels for this slot. `fading` draws n_g and h̃_g in
    /// [`FadingMode::Rician`]; `None` (or [`FadingMode::Mean`]) uses their means.
    pub fn compute<R: Rng + ?Sized>(
        &mut self,
        vaa: &Vaa,
        irs: &IrsGeometry,
        nodes: &[V3],
        p: &LinkParams,
        mode: FadingMode,
        mut rng: Option<&mut R>,
    ) {
        let n_s = irs.elements();
        self.n_s = n_s;
        self.cascade
            .resize(n_s * nodes.len(), Complex64::new(0.0, 0.0));
        self.direct.resize(nodes.len(), Complex64::new(0.0, 0.0));
        self.h_ar.resize(n_s, Complex64::new(0.0, 0.0));
        self.a_g.resize(n_s, Complex64::new(0.0, 0.0));
        self.u_nodes.clear();
        let c = vaa.centre();
        let to_vaa = sub(c, irs.position);
        self.u_a = unit(to_vaa).unwrap_or([0.0, 0.0, 1.0]);
        let d_ar = norm(to_vaa).max(1e-9);
        irs.response(self.u_a, p.k, &mut self.h_ar);
        let amp_ar = vaa.peak() * (p.rho * d_ar.powf(-p.alpha_ar)).sqrt();
        for h in &mut self.h_ar {
            *h *= amp_ar;
        }
        let los = (p.beta / (1.0 + p.beta)).sqrt();
        let nlos = (1.0 / (1.0 + p.beta)).sqrt();
        let fading = mode == FadingMode::Rician;
        for (g, &pg) in nodes.iter().enumerate() {
            let from_irs = sub(pg, irs.position);
            let u_g = unit(from_irs).unwrap_or([0.0, 0.0, -1.0]);
            self.u_nodes.push(u_g);
            let amp_rg = (p.rho * norm(from_irs).max(1e-9).powf(-p.alpha_r)).sqrt();
            irs.response(u_g, p.k, &mut self.a_g);
            let row = &mut self.cascade[g * n_s..(g + 1) * n_s];
            for s in 0..n_s {
                let mut h_rg = self.a_g[s] * los;
                if let (true, Some(r)) = (fading, rng.as_deref_mut()) {
                    h_rg += complex_normal(r) * nlos;
                }
                row[s] = self.h_ar[s] * h_rg * amp_rg;
            }
            let from_vaa = sub(pg, c);
            let u_cg = unit(from_vaa).unwrap_or([0.0, 0.0, -1.0]);
            let amp_ag = (p.rho * norm(from_vaa).max(1e-9).powf(-p.alpha_d)).sqrt();
            let mut h = vaa.af(u_cg) * amp_ag;
            if let (true, Some(r)) = (fading, rng.as_deref_mut()) {
                h *= complex_normal(r);
            }
            self.direct[g] = h;
        }
    }

    pub fn elements(&self) -> usize {
        self.n_s
    }
    pub(crate) fn nodes(&self) -> usize {
        self.direct.len()
    }
    /// h_AR,s · h_Rg,s for node g.
    pub(crate) fn cascade(&self, g: usize) -> &[Complex64] {
        &self.cascade[g * self.n_s..(g + 1) * self.n_s]
    }
    /// h_Ag.
    pub fn direct(&self, g: usize) -> Complex64 {
        self.direct[g]
    }

    /// Remove every node's direct UAV→ground path (h_Ag = 0): the IRS-only link.
    pub(crate) fn block_direct(&mut self) {
        self.direct.fill(Complex64::new(0.0, 0.0));
    }

    /// The received amplitude Σ_s cascade_s e^{j w_s} + direct.
    pub(crate) fn combined(&self, g: usize, phases: &[f64]) -> Complex64 {
        let mut sum = self.direct[g];
        for (h, &w) in self.cascade(g).iter().zip(phases) {
            let (c, s) = cis(w);
            sum += h * Complex64::new(c, s);
        }
        sum
    }

    /// G_g = 4π η |Σ_s h_AR,s e^{j w_s} h_Rg,s + h_Ag|² / D_int (Eqs. (9), (11)).
    pub fn gain(&self, g: usize, phases: &[f64], eta: f64, d_int: f64) -> f64 {
        4.0 * std::f64::consts::PI * eta * self.combined(g, phases).norm_sqr() / d_int
    }
}

/// CN(0, 1): real and imaginary parts N(0, 1/2).
pub(crate) fn complex_normal<R: Rng + ?Sized>(rng: &mut R) -> Complex64 {
    let re: f64 = StandardNormal.sample(rng);
    let im: f64 = StandardNormal.sample(rng);
    Complex64::new(re, im) * std::f64::consts::FRAC_1_SQRT_2
}

/// Rates and the secrecy rate of one slot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SecrecyRates {
    pub rate_user: f64,
    /// max_e R_E,e, 0 with no eavesdropper.
    pub rate_eavesdropper_max: f64,
    /// R_U − max_e R_E,e (may be negative; equals R_U with no eavesdropper).
    pub secrecy_rate: f64,
}

impl SecrecyRates {
    pub(crate) fn from_rates(
        rate_user: f64,
        eavesdropper_rates: impl Iterator<Item = f64>,
    ) -> Self {
        let worst = eavesdropper_rates.fold(f64::NEG_INFINITY, f64::max);
        let worst_or_zero = if worst.is_finite() { worst } else { 0.0 };
        let secrecy = if worst.is_finite() {
            rate_user - worst
        } else {
            rate_user
        };
        Self {
            rate_user,
            rate_eavesdropper_max: worst_or_zero,
            secrecy_rate: secrecy,
        }
    }

    /// [R_sec]⁺.
    #[cfg(test)]
    pub(crate) fn secrecy_rate_positive(&self) -> f64 {
        self.secrecy_rate.max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn response_is_unit_modulus_and_separable() {
        let irs = IrsGeometry {
            position: [110.0, 50.0, 20.0],
            rows: 3,
            cols: 4,
            spacing: 0.06,
        };
        let mut a = vec![Complex64::new(0.0, 0.0); 12];
        let u = [0.3, -0.5, (1.0f64 - 0.34).sqrt()];
        irs.response(u, 50.0, &mut a);
        for (s, h) in a.iter().enumerate() {
            let (r, c) = (s / 4, s % 4);
            let phase = -50.0 * (r as f64 * 0.06 * u[0] + c as f64 * 0.06 * u[1]);
            assert!((h - Complex64::from_polar(1.0, phase)).norm() < 1e-10);
        }
    }

    #[test]
    fn secrecy_rate_without_eavesdropper_is_user_rate() {
        let r = SecrecyRates::from_rates(5.0, std::iter::empty());
        assert_eq!((r.secrecy_rate, r.rate_eavesdropper_max), (5.0, 0.0));
        let r = SecrecyRates::from_rates(5.0, [2.0, 7.0].into_iter());
        assert_eq!(r.secrecy_rate, -2.0);
        assert_eq!(r.secrecy_rate_positive(), 0.0);
    }
}
