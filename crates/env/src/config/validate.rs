//! Validation of a scenario: every field checked, the error naming the first offending one.

use super::{
    EpisodeConfig, GroundConfig, IrsConfig, PropulsionConfig, RadioConfig, RewardConfig,
    ScenarioConfig, SllBudget, UavConfig,
};
use crate::EnvError;

fn bad(msg: String) -> Result<(), EnvError> {
    Err(EnvError::Config(msg))
}

fn finite(name: &str, v: f64) -> Result<(), EnvError> {
    if v.is_finite() {
        Ok(())
    } else {
        bad(format!("{name} must be a finite number, got {v}"))
    }
}

fn positive(name: &str, v: f64) -> Result<(), EnvError> {
    finite(name, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        bad(format!("{name} must be positive, got {v}"))
    }
}

fn non_negative(name: &str, v: f64) -> Result<(), EnvError> {
    finite(name, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        bad(format!("{name} must be non-negative, got {v}"))
    }
}

fn interval(name_lo: &str, lo: f64, name_hi: &str, hi: f64) -> Result<(), EnvError> {
    finite(name_lo, lo)?;
    finite(name_hi, hi)?;
    if lo < hi {
        Ok(())
    } else {
        bad(format!(
            "empty range: {name_lo} = {lo} must be below {name_hi} = {hi}"
        ))
    }
}

impl UavConfig {
    fn validate(&self) -> Result<(), EnvError> {
        if self.count == 0 {
            return bad("uav.count (N_M) must be at least 1".into());
        }
        interval("uav.area_min", self.area_min, "uav.area_max", self.area_max)?;
        interval("uav.h_min", self.h_min, "uav.h_max", self.h_max)?;
        non_negative("uav.d_min", self.d_min)?;
        positive("uav.power_per_uav_w", self.power_per_uav_w)?;
        non_negative("uav.v_max", self.v_max)?;
        non_negative("uav.l_max", self.l_max)?;
        non_negative("uav.residual_scale", self.residual_scale)?;
        if self.start_attempts == 0 {
            return bad("uav.start_attempts must be at least 1".into());
        }
        Ok(())
    }
}

impl RadioConfig {
    fn validate(&self) -> Result<(), EnvError> {
        positive("radio.carrier_hz", self.carrier_hz)?;
        positive("radio.bandwidth_hz", self.bandwidth_hz)?;
        finite("radio.noise_dbm_per_hz", self.noise_dbm_per_hz)?;
        finite("radio.rho_db", self.rho_db)?;
        non_negative("radio.alpha_ar", self.alpha_ar)?;
        non_negative("radio.alpha_r", self.alpha_r)?;
        non_negative("radio.alpha_d", self.alpha_d)?;
        non_negative("radio.rician_k", self.rician_k)?;
        positive("radio.efficiency", self.efficiency)
    }
}

impl IrsConfig {
    fn validate(&self) -> Result<(), EnvError> {
        for (i, v) in self.position.iter().enumerate() {
            finite(&format!("irs.position[{i}]"), *v)?;
        }
        if self.rows == 0 || self.cols == 0 {
            return bad(format!(
                "irs.rows and irs.cols must be at least 1, got {} x {}",
                self.rows, self.cols
            ));
        }
        positive("irs.spacing_wavelengths", self.spacing_wavelengths)?;
        if self.phase_bits > 16 {
            return bad(format!(
                "irs.phase_bits must be at most 16, got {}",
                self.phase_bits
            ));
        }
        if self.secrecy_levels < 2 {
            return bad("irs.secrecy_levels must be at least 2".into());
        }
        non_negative("irs.csi_error_variance", self.csi_error_variance)
    }
}

impl EpisodeConfig {
    fn validate(&self, irs: &IrsConfig) -> Result<(), EnvError> {
        if self.slots == 0 {
            return bad("episode.slots (T) must be at least 1".into());
        }
        positive("episode.dt", self.dt)?;
        if irs.csi_delay_slots >= self.slots {
            return bad(format!(
                "irs.csi_delay_slots = {} must be below episode.slots = {}",
                irs.csi_delay_slots, self.slots
            ));
        }
        Ok(())
    }
}

impl GroundConfig {
    fn validate(&self) -> Result<(), EnvError> {
        interval("ground.x_min", self.x_min, "ground.x_max", self.x_max)?;
        interval("ground.y_min", self.y_min, "ground.y_max", self.y_max)?;
        self.inside("ground.user_start", self.user_start)?;
        for (i, e) in self.eavesdroppers.iter().enumerate() {
            self.inside(&format!("ground.eavesdroppers[{i}]"), *e)?;
        }
        finite("ground.kappa", self.kappa)?;
        if !(0.0..=1.0).contains(&self.kappa) {
            return bad(format!(
                "ground.kappa must lie in [0, 1], got {}",
                self.kappa
            ));
        }
        non_negative("ground.mean_speed", self.mean_speed)?;
        non_negative("ground.sigma_speed", self.sigma_speed)?;
        non_negative("ground.sigma_heading", self.sigma_heading)
    }

    fn inside(&self, name: &str, p: [f64; 2]) -> Result<(), EnvError> {
        finite(name, p[0])?;
        finite(name, p[1])?;
        let ok =
            (self.x_min..=self.x_max).contains(&p[0]) && (self.y_min..=self.y_max).contains(&p[1]);
        if ok {
            Ok(())
        } else {
            bad(format!(
                "{name} = ({}, {}) lies outside the ground region",
                p[0], p[1]
            ))
        }
    }
}

impl RewardConfig {
    fn validate(&self) -> Result<(), EnvError> {
        for (name, v) in [
            ("reward.secrecy_weight", self.secrecy_weight),
            ("reward.sll_weight", self.sll_weight),
            ("reward.energy_weight", self.energy_weight),
            ("reward.boundary_penalty", self.boundary_penalty),
            ("reward.collision_penalty", self.collision_penalty),
            ("reward.direction_weight", self.direction_weight),
            ("reward.centre_weight", self.centre_weight),
        ] {
            finite(name, v)?;
        }
        Ok(())
    }
}

impl PropulsionConfig {
    fn validate(&self) -> Result<(), EnvError> {
        for (name, v) in [
            ("propulsion.blade_power_w", self.blade_power_w),
            ("propulsion.induced_power_w", self.induced_power_w),
            ("propulsion.drag_ratio", self.drag_ratio),
            ("propulsion.air_density", self.air_density),
            ("propulsion.solidity", self.solidity),
            ("propulsion.disc_area", self.disc_area),
            ("propulsion.mass_kg", self.mass_kg),
            ("propulsion.gravity", self.gravity),
        ] {
            non_negative(name, v)?;
        }
        positive("propulsion.tip_speed", self.tip_speed)?;
        positive(
            "propulsion.hover_induced_velocity",
            self.hover_induced_velocity,
        )
    }
}

impl SllBudget {
    fn validate(&self, name: &str) -> Result<(), EnvError> {
        if self.samples == 0 {
            return bad(format!("sll.{name}.samples must be at least 1"));
        }
        if self.ascents > self.samples {
            return bad(format!(
                "sll.{name}.ascents must not exceed sll.{name}.samples"
            ));
        }
        if self.cuts == 0 {
            return bad(format!("sll.{name}.cuts must be at least 1"));
        }
        Ok(())
    }
}

impl ScenarioConfig {
    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), EnvError> {
        self.uav.validate()?;
        self.radio.validate()?;
        self.irs.validate()?;
        self.ground.validate()?;
        self.episode.validate(&self.irs)?;
        self.reward.validate()?;
        self.propulsion.validate()?;
        self.sll.fast.validate("fast")?;
        self.sll.thorough.validate("thorough")?;
        self.check_start_feasible()
    }

    /// The start sampler needs room for N_M points D_min apart; refuse hopeless boxes early.
    fn check_start_feasible(&self) -> Result<(), EnvError> {
        let u = &self.uav;
        let side = u.area_max - u.area_min;
        let volume = side * side * (u.h_max - u.h_min);
        let ball = std::f64::consts::PI / 6.0 * u.d_min.powi(3);
        if u.count as f64 * ball > 0.25 * volume {
            return bad(format!(
                "uav.count = {} UAVs do not fit {} m apart in the flyable box",
                u.count, u.d_min
            ));
        }
        Ok(())
    }
}
