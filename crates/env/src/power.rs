//! Rotary-wing propulsion power (docs/model.md §5, Eq. (18), Zeng, Xu & Zhang, TWC 2019) and the
//! per-slot energy of Eq. (19).

use crate::config::PropulsionConfig;

/// The propulsion model with its parameters copied out of the config.
#[derive(Debug, Clone, PartialEq)]
pub struct PowerModel {
    p: PropulsionConfig,
}

impl PowerModel {
    pub fn new(p: &PropulsionConfig) -> Self {
        Self { p: p.clone() }
    }

    /// P(v) in W for horizontal-equivalent speed v (m/s).
    pub fn power(&self, v: f64) -> f64 {
        let p = &self.p;
        let v2 = v * v;
        let v0sq = p.hover_induced_velocity * p.hover_induced_velocity;
        let blade = p.blade_power_w * (1.0 + 3.0 * v2 / (p.tip_speed * p.tip_speed));
        let inner = (1.0 + v2 * v2 / (4.0 * v0sq * v0sq)).sqrt() - v2 / (2.0 * v0sq);
        // `inner` is positive analytically; guard the subtraction's rounding at large v.
        let induced = p.induced_power_w * inner.max(0.0).sqrt();
        let parasite = 0.5 * p.drag_ratio * p.air_density * p.solidity * p.disc_area * v2 * v;
        blade + induced + parasite
    }

    /// Eq. (19): E = P(v̄) Δt + ½ m (v̄² − v̄_prev²) + m g Δz.
    pub(crate) fn slot_energy(
        &self,
        mean_speed: f64,
        prev_mean_speed: f64,
        dz: f64,
        dt: f64,
    ) -> f64 {
        let m = self.p.mass_kg;
        self.power(mean_speed) * dt
            + 0.5 * m * (mean_speed * mean_speed - prev_mean_speed * prev_mean_speed)
            + m * self.p.gravity * dz
    }

    /// v_me = argmin P(v): golden-section search on [0, 4 v_tip / 10] (P is unimodal there).
    pub fn min_power_speed(&self) -> f64 {
        golden_min(|v| self.power(v), 0.0, 0.4 * self.p.tip_speed)
    }

    /// The range-maximising speed argmin P(v)/v.
    #[cfg(test)]
    pub(crate) fn max_range_speed(&self) -> f64 {
        golden_min(|v| self.power(v) / v, 1e-3, 0.4 * self.p.tip_speed)
    }
}

/// Golden-section minimisation of a unimodal function on [a, b] to ~1e-10 relative.
pub(crate) fn golden_min(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    const INV_PHI: f64 = 0.618_033_988_749_894_9;
    let mut c = b - INV_PHI * (b - a);
    let mut d = a + INV_PHI * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..200 {
        if (b - a).abs() < 1e-10 * (1.0 + a.abs()) {
            break;
        }
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - INV_PHI * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + INV_PHI * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> PowerModel {
        PowerModel::new(&PropulsionConfig::default())
    }

    #[test]
    fn hover_power_is_168_49() {
        assert!((model().power(0.0) - 168.49).abs() < 5e-3);
    }

    #[test]
    fn min_power_speed_is_10_21() {
        let m = model();
        let v = m.min_power_speed();
        assert!((v - 10.21).abs() < 5e-3, "v_me = {v}");
        assert!(
            (m.power(v) - 126.0).abs() < 0.05,
            "P(v_me) = {}",
            m.power(v)
        );
    }

    #[test]
    fn max_range_speed_is_18_30() {
        let v = model().max_range_speed();
        assert!((v - 18.30).abs() < 5e-3, "v_mr = {v}");
    }

    #[test]
    fn energy_adds_kinetic_and_potential_terms() {
        let m = model();
        let e = m.slot_energy(3.0, 1.0, 2.0, 1.0);
        let expected = m.power(3.0) + 0.5 * 2.0 * (9.0 - 1.0) + 2.0 * 9.81 * 2.0;
        assert!((e - expected).abs() < 1e-9);
        assert!((m.slot_energy(0.0, 0.0, 0.0, 1.0) - m.power(0.0)).abs() < 1e-12);
    }
}
