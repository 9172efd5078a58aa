//! The scenario configuration: every default of docs/model.md §1–7 in one serde struct, loadable
//! from TOML, with validation that names the offending field.

use serde::{Deserialize, Serialize};

use crate::EnvError;

mod validate;

/// Speed of light used to turn the carrier into a wavelength (m/s).
pub(crate) const SPEED_OF_LIGHT: f64 = 299_792_458.0;

/// The whole scenario: geometry, radio, IRS, UAVs, ground nodes, episode, reward, SLL budgets.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScenarioConfig {
    pub uav: UavConfig,
    pub radio: RadioConfig,
    pub irs: IrsConfig,
    pub ground: GroundConfig,
    pub episode: EpisodeConfig,
    pub reward: RewardConfig,
    pub propulsion: PropulsionConfig,
    pub sll: SllConfig,
    pub observation: ObservationConfig,
}

/// What the state holds beyond the paper's positions (Eq. (20)).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObservationConfig {
    /// Append each UAV's velocity over the last slot, (v_x, v_y) / v_max and v_z / l_max.
    /// The slot energy depends on the previous slot's speed (the kinetic term of Eq. (19)),
    /// so without it the state is not Markov; and a deterministic policy cannot keep cruising
    /// along a wall without knowing which way it was flying **[choice]**.
    pub velocity: bool,
}

/// UAV swarm: count, flyable box, separation, power and speed limits (docs/model.md §1, §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UavConfig {
    /// N_M.
    pub count: usize,
    /// Horizontal box x, y ∈ [area_min, area_max] (m).
    pub area_min: f64,
    pub area_max: f64,
    /// Altitude bounds (m).
    pub h_min: f64,
    pub h_max: f64,
    /// Minimum pairwise separation D_min (m).
    pub d_min: f64,
    /// Transmit power per UAV P_m (W); total P_t = N_M · P_m.
    pub power_per_uav_w: f64,
    /// Maximum horizontal speed v_max (m/s).
    pub v_max: f64,
    /// Maximum vertical speed l_max (m/s).
    pub l_max: f64,
    /// Attempts at drawing a start with all pairs ≥ D_min apart before giving up.
    pub start_attempts: usize,
    /// How the network's horizontal outputs become a velocity (docs/model.md §5) **[choice]**.
    pub action_mapping: ActionMapping,
    /// How the network's first output becomes the transmit weight I_m (docs/model.md §5)
    /// **[choice]**.
    pub weight_mapping: WeightMapping,
    /// What stops a UAV at the box's walls: the paper's penalty or an autopilot geofence
    /// (docs/model.md §5) **[choice]**.
    pub boundary: Boundary,
    /// Residual control on the scripted controller (docs/model.md §5; not in the paper): with
    /// β > 0 a UAV executes clip(h(s) + β a, −1, 1), where h(s) is the `heuristic`'s
    /// normalised action for the current positions and a the policy's. A policy then learns a
    /// correction to the heuristic instead of the whole controller; a = 0 flies the heuristic.
    /// 0 (the default) executes the policy's action as it is.
    pub residual_scale: f64,
}

/// How the first normalised output x_1 ∈ [−1, 1] maps onto the transmit weight I_m ∈ [0, 1]
/// (docs/model.md §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightMapping {
    /// I = (x_1 + 1)/2: an untrained policy (x_1 ≈ 0) radiates at 0.5, and full radiation
    /// lies at the saturated end of the tanh.
    #[default]
    Affine,
    /// I = min(1, x_1 + 1): every x_1 ≥ 0 radiates fully, so an untrained policy does, and
    /// full radiation is a half of the output range instead of its edge.
    Saturating,
}

impl WeightMapping {
    /// I_m of a normalised output (clamped to [−1, 1]).
    pub fn weight(self, x: f64) -> f64 {
        let x = x.clamp(-1.0, 1.0);
        match self {
            Self::Affine => 0.5 * (x + 1.0),
            Self::Saturating => (x + 1.0).min(1.0),
        }
    }

    /// A normalised output that gives weight `w` (clamped to [0, 1]).
    pub fn output(self, w: f64) -> f64 {
        let w = w.clamp(0.0, 1.0);
        match self {
            Self::Affine => 2.0 * w - 1.0,
            Self::Saturating => w - 1.0,
        }
    }
}

/// What happens to a UAV whose move would leave the flyable box (docs/model.md §5).
///
/// Either way the UAV ends the slot inside the box, clipped per axis; the two differ in
/// whether that counts as breaking constraint (23b).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Boundary {
    /// The paper's: a clipped UAV is flagged (Z¹_m = 1) and gets only the penalty −η_1.
    #[default]
    Penalty,
    /// The autopilot keeps the UAV inside the box (a geofence, as flight controllers have):
    /// the move is clipped, the UAV slides along the wall, and nothing is flagged. The
    /// constraint then holds for every action, so the policy need not learn it.
    Geofence,
}

/// How the two horizontal action coordinates map onto a horizontal velocity (docs/model.md §5).
///
/// Both describe the same action set; they differ in where an untrained policy (outputs ≈ 0)
/// flies and where the heading wraps around.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMapping {
    /// (u_x, u_y) ↦ v = v_max · min(1, ‖u‖), φ = atan2(u_y, u_x): outputs 0 hover, no wrap.
    Cartesian,
    /// The paper's v = v_max (a_v + 1)/2, φ = (a_φ + 1)π: outputs 0 fly due west at v_max/2,
    /// and the heading wraps at φ = 0, the IRS's bearing in the default scenario.
    Polar,
    /// Five outputs: (h_x, h_y) give the heading φ = atan2(h_y, h_x) (a direction, no wrap)
    /// and a fifth output a_v the speed v = v_max (a_v + 1)/2, so the mean of a policy is a
    /// speed (outputs 0 fly at v_max/2 towards φ = 0) instead of a hover. The default: see
    /// docs/model.md §5 for the evidence.
    #[default]
    SpeedHeading,
}

impl ActionMapping {
    pub const ALL: [Self; 3] = [Self::Cartesian, Self::Polar, Self::SpeedHeading];

    /// Normalised outputs per UAV: (I, h_1, h_2, l), plus a_v under `SpeedHeading`.
    pub fn action_dim(self) -> usize {
        match self {
            Self::Cartesian | Self::Polar => 4,
            Self::SpeedHeading => 5,
        }
    }
}

impl Default for UavConfig {
    fn default() -> Self {
        Self {
            count: 8,
            area_min: 0.0,
            area_max: 100.0,
            h_min: 75.0,
            h_max: 95.0,
            d_min: 0.5,
            power_per_uav_w: 0.1,
            v_max: 20.0,
            l_max: 5.0,
            start_attempts: 10_000,
            action_mapping: ActionMapping::SpeedHeading,
            weight_mapping: WeightMapping::Affine,
            boundary: Boundary::Penalty,
            residual_scale: 0.0,
        }
    }
}

/// Small-scale fading of the ground links (docs/model.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FadingMode {
    /// Rician IRS→ground, Rayleigh UAV→ground, drawn fresh every slot.
    #[default]
    Rician,
    /// Deterministic means: n_g = 0, h̃_g = 1.
    Mean,
}

/// Whether the direct UAV→ground links exist.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DirectLink {
    /// h_Ag as docs/model.md §3 defines it.
    #[default]
    On,
    /// h_Ag = 0 for every ground node: the IRS-only link (not in the paper; for the IRS tests).
    Blocked,
}

/// Carrier, bandwidth, noise, path loss (docs/model.md §1, §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RadioConfig {
    pub carrier_hz: f64,
    pub bandwidth_hz: f64,
    pub noise_dbm_per_hz: f64,
    /// Path loss at 1 m, ρ (dB).
    pub rho_db: f64,
    /// UAV→IRS exponent α_AR.
    pub alpha_ar: f64,
    /// IRS→ground exponent α_r.
    pub alpha_r: f64,
    /// UAV→ground exponent α_d.
    pub alpha_d: f64,
    /// Rician factor β of IRS→ground (linear).
    pub rician_k: f64,
    /// Array efficiency η.
    pub efficiency: f64,
    pub fading: FadingMode,
    /// `on` (default) or `blocked` (no direct UAV→ground path for anyone).
    pub direct_link: DirectLink,
}

impl Default for RadioConfig {
    fn default() -> Self {
        Self {
            carrier_hz: 2.4e9,
            bandwidth_hz: 2e7,
            noise_dbm_per_hz: -155.0,
            rho_db: -40.0,
            alpha_ar: 2.0,
            alpha_r: 2.7,
            alpha_d: 3.6,
            rician_k: 10.0,
            efficiency: 1.0,
            fading: FadingMode::Rician,
            direct_link: DirectLink::On,
        }
    }
}

impl RadioConfig {
    pub(crate) fn wavelength(&self) -> f64 {
        SPEED_OF_LIGHT / self.carrier_hz
    }
    pub fn wavenumber(&self) -> f64 {
        2.0 * std::f64::consts::PI / self.wavelength()
    }
    /// σ² = N_0 · B (W).
    pub(crate) fn noise_power_w(&self) -> f64 {
        dbm_to_w(self.noise_dbm_per_hz) * self.bandwidth_hz
    }
    /// ρ as a linear power ratio.
    pub(crate) fn rho_linear(&self) -> f64 {
        10f64.powf(self.rho_db / 10.0)
    }
}

/// dBm → W: `W = 10^((dBm − 30)/10)`.
pub(crate) fn dbm_to_w(dbm: f64) -> f64 {
    10f64.powf((dbm - 30.0) / 10.0)
}

/// How the IRS chooses its phases inside the environment (docs/model.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IrsPolicyKind {
    /// Positions only, the paper's Eq. (21).
    #[default]
    Geometric,
    /// Full CSI, Wu & Zhang; `phase_bits` > 0 restricts to 2^b levels.
    Csi,
    /// Uniform random phases (lower bound).
    Random,
    /// Ascent over the phases on R_U − max_e R_E from the geometric start.
    Secrecy,
}

/// IRS placement, layout and control (docs/model.md §1, §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IrsConfig {
    pub position: [f64; 3],
    /// N_R (along e_r = x̂).
    pub rows: usize,
    /// N_C (along e_c = ŷ).
    pub cols: usize,
    /// Element spacing d_r = d_c in wavelengths.
    pub spacing_wavelengths: f64,
    pub policy: IrsPolicyKind,
    /// For `csi`: 0 = continuous phases, b > 0 = 2^b discrete levels.
    pub phase_bits: u32,
    /// For `secrecy`: coordinate-ascent sweeps over all elements.
    pub secrecy_sweeps: usize,
    /// For `secrecy`: candidate phases tried per element and sweep.
    pub secrecy_levels: usize,
    /// For `csi`: the IRS sees ĥ = h + e, e ~ CN(0, σ_e² · mean |h|²) per coefficient (the
    /// mean over the user's cascade coefficients for those, |h_AU|² for the direct one);
    /// this is σ_e². 0 = perfect estimates. Rates always use the true channel.
    pub csi_error_variance: f64,
    /// For `csi`: the IRS uses the channel of this many slots ago (the first slot's within
    /// the first slots of an episode). 0 = the current one. Must be below `episode.slots`.
    pub csi_delay_slots: usize,
}

impl Default for IrsConfig {
    fn default() -> Self {
        Self {
            position: [110.0, 50.0, 20.0],
            rows: 6,
            cols: 10,
            spacing_wavelengths: 0.5,
            policy: IrsPolicyKind::Geometric,
            phase_bits: 0,
            secrecy_sweeps: 3,
            secrecy_levels: 16,
            csi_error_variance: 0.0,
            csi_delay_slots: 0,
        }
    }
}

/// Ground region, starts and Gauss-Markov mobility of the user and eavesdroppers (docs/model.md §1,
/// §6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundConfig {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
    /// User start (x, y); z = 0.
    pub user_start: [f64; 2],
    /// One start (x, y) per known eavesdropper; the count N_E is the length (may be 0).
    pub eavesdroppers: Vec<[f64; 2]>,
    /// Memory κ of the Gauss-Markov process.
    pub kappa: f64,
    /// Mean speed s̄ (m/s).
    pub mean_speed: f64,
    /// Speed deviation σ_s (m/s).
    pub sigma_speed: f64,
    /// Heading deviation σ_d (rad).
    pub sigma_heading: f64,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            x_min: 110.0,
            x_max: 170.0,
            y_min: 20.0,
            y_max: 80.0,
            user_start: [150.0, 50.0],
            eavesdroppers: vec![[135.0, 35.0]],
            kappa: 0.8,
            mean_speed: 1.0,
            sigma_speed: 0.5,
            sigma_heading: 0.5,
        }
    }
}

/// Episode length and slot duration (docs/model.md §1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeConfig {
    /// T.
    pub slots: usize,
    /// Δt (s).
    pub dt: f64,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            slots: 100,
            dt: 1.0,
        }
    }
}

/// Reward weights (docs/model.md §7, Eqs. (22)–(23)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// ε_1: secrecy spectral efficiency.
    pub secrecy_weight: f64,
    /// ε_2: max side-lobe level.
    pub sll_weight: f64,
    /// ε_3: normalised energy.
    pub energy_weight: f64,
    /// η_1: boundary penalty.
    pub boundary_penalty: f64,
    /// η_2: collision penalty per close pair.
    pub collision_penalty: f64,
    /// ζ_1: heading-towards-IRS incentive.
    pub direction_weight: f64,
    /// ζ_2: distance-from-box-centre cost. **[choice]** 0 by default: the box centre lies
    /// 60 m from the IRS, so the term pays a policy for staying away from where the secrecy
    /// is (docs/model.md §7); 0.5 was the default until 2026-12-22.
    pub centre_weight: f64,
    /// In which space the heading incentive's cosine is taken (docs/model.md §7) **[choice]**.
    pub direction_term: DirectionTerm,
    /// Whose energy each UAV's reward pays for (docs/model.md §7).
    pub energy_credit: EnergyCredit,
    /// Which terms of the slot energy E_m the reward charges (docs/model.md §7); the
    /// reported energy is always the whole of Eq. (19).
    pub energy_terms: EnergyTerms,
}

/// The terms of Eq. (19) the reward's energy term charges (docs/model.md §7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnergyTerms {
    /// The paper's: P(v̄) Δt + ½ m (v̄² − v̄_prev²) + m g Δz.
    #[default]
    Full,
    /// P(v̄) Δt alone. The kinetic and potential terms are differences of a function of the
    /// state, so over an episode they sum to its end minus its start: leaving them out of the
    /// reward is a potential-based change (Ng, Harada & Russell 1999) that keeps which
    /// policies are best (exactly at γ = 1), and removes an immediate cost of accelerating
    /// (up to 400 J, 2.4× a hover's slot) whose refund arrives only in the next slot.
    Propulsion,
}

/// How the energy term of the reward is split among the UAVs (docs/model.md §7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnergyCredit {
    /// The paper's: the swarm's mean normalised energy, in the shared Ψ.
    #[default]
    Shared,
    /// Each UAV pays its own, −ε_3 E_m / (P(0) Δt), in b_m. The agents' mean reward is the
    /// same whenever no UAV is penalised; an agent's own hover no longer costs it 1/N_M of
    /// what it costs the swarm.
    Own,
}

/// The space of the heading incentive ζ_1 cos(w_mR, d_m) (docs/model.md §7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum DirectionTerm {
    /// Both vectors projected on the horizontal plane: the IRS lies 55–75 m below the
    /// altitude band, and the 3-D cosine pays for descending straight through H_min.
    #[default]
    #[serde(rename = "horizontal")]
    Horizontal,
    /// The paper's 3-D cosine.
    #[serde(rename = "3d")]
    ThreeD,
    /// Not a cosine but the horizontal distance to the IRS gained in the slot, over the
    /// most one slot can gain (v_max Δt): (‖w_h(t−1)‖ − ‖w_h(t)‖) / (v_max Δt) ∈ [−1, 1].
    /// Pays for progress, not for a direction: a UAV creeping or pressed against the wall
    /// earns nothing, and over an episode the sum telescopes to the distance gained from
    /// start to end (a potential-based shaping, Ng, Harada & Russell 1999, with γ = 1).
    #[serde(rename = "progress")]
    Progress,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            secrecy_weight: 1.0,
            sll_weight: 1.0,
            energy_weight: 1.0,
            boundary_penalty: 5.0,
            collision_penalty: 5.0,
            direction_weight: 0.5,
            centre_weight: 0.0,
            direction_term: DirectionTerm::Horizontal,
            energy_credit: EnergyCredit::Shared,
            energy_terms: EnergyTerms::Full,
        }
    }
}

/// Rotary-wing propulsion model (docs/model.md §5, Eq. (18), Zeng, Xu & Zhang 2019).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PropulsionConfig {
    /// Blade profile power P_B (W).
    pub blade_power_w: f64,
    /// Induced power P_I (W).
    pub induced_power_w: f64,
    /// Rotor tip speed (m/s).
    pub tip_speed: f64,
    /// Mean rotor induced velocity in hover v_0 (m/s).
    pub hover_induced_velocity: f64,
    /// Fuselage drag ratio d_0.
    pub drag_ratio: f64,
    /// Air density (kg/m³).
    pub air_density: f64,
    /// Rotor solidity s.
    pub solidity: f64,
    /// Rotor disc area A (m²).
    pub disc_area: f64,
    /// UAV mass m_M (kg).
    pub mass_kg: f64,
    /// Gravity (m/s²).
    pub gravity: f64,
}

impl Default for PropulsionConfig {
    fn default() -> Self {
        Self {
            blade_power_w: 79.86,
            induced_power_w: 88.63,
            tip_speed: 120.0,
            hover_induced_velocity: 4.03,
            drag_ratio: 0.6,
            air_density: 1.225,
            solidity: 0.05,
            disc_area: 0.503,
            mass_kg: 2.0,
            gravity: 9.81,
        }
    }
}

/// Which of the two SLL budgets a computation uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BudgetName {
    #[default]
    Fast,
    Thorough,
}

/// Effort of the max-SLL estimator (docs/model.md §2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SllBudget {
    /// Directions of the Fibonacci sphere sample.
    pub samples: usize,
    /// Best samples (outside the main lobe) refined by local ascent.
    pub ascents: usize,
    /// Newton/gradient iterations per ascent.
    pub ascent_iterations: usize,
    /// Azimuthal cuts walked to find the main-lobe half-width (default 16; ≥ 8 accepted).
    pub cuts: usize,
    /// Refinement rounds of each cut's first minimum (each narrows the bracket 4.5x).
    pub refine_iterations: usize,
}

impl SllBudget {
    /// The budget used for the reward during training.
    pub fn fast() -> Self {
        Self {
            samples: 256,
            ascents: 6,
            ascent_iterations: 6,
            cuts: 8,
            refine_iterations: 2,
        }
    }
    /// The budget used by `physics` and evaluation.
    pub fn thorough() -> Self {
        Self {
            samples: 1 << 22,
            ascents: 16_384,
            ascent_iterations: 12,
            cuts: 16,
            refine_iterations: 8,
        }
    }
}

impl Default for SllBudget {
    fn default() -> Self {
        Self::fast()
    }
}

/// The two SLL budgets and which one the training reward uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SllConfig {
    /// Budget of the per-slot reward inside the environment.
    pub reward_budget: BudgetName,
    pub fast: SllBudget,
    pub thorough: SllBudget,
}

impl Default for SllConfig {
    fn default() -> Self {
        Self {
            reward_budget: BudgetName::Fast,
            fast: SllBudget::fast(),
            thorough: SllBudget::thorough(),
        }
    }
}

impl SllConfig {
    pub fn budget(&self, name: BudgetName) -> &SllBudget {
        match name {
            BudgetName::Fast => &self.fast,
            BudgetName::Thorough => &self.thorough,
        }
    }
}

impl ScenarioConfig {
    /// Parse TOML (missing fields take the defaults) and validate.
    pub fn from_toml_str(s: &str) -> Result<Self, EnvError> {
        let cfg: Self = toml::from_str(s).map_err(|e| EnvError::Parse(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn to_toml_string(&self) -> String {
        toml::to_string_pretty(self).expect("a scenario config always serialises to TOML")
    }

    pub fn num_uavs(&self) -> usize {
        self.uav.count
    }

    pub fn num_eavesdroppers(&self) -> usize {
        self.ground.eavesdroppers.len()
    }

    /// 3 N_M + 2 + 2 N_E (docs/model.md §7), plus 3 N_M with `observation.velocity`.
    pub fn state_dim(&self) -> usize {
        let velocity = if self.observation.velocity {
            3 * self.num_uavs()
        } else {
            0
        };
        3 * self.num_uavs() + 2 + 2 * self.num_eavesdroppers() + velocity
    }

    pub fn slots_per_episode(&self) -> usize {
        self.episode.slots
    }

    pub fn max_speed(&self) -> f64 {
        self.uav.v_max
    }

    /// Normalised action values per UAV (4, or 5 under the speed-heading mapping).
    pub fn action_dim(&self) -> usize {
        self.uav.action_mapping.action_dim()
    }

    /// The horizontal speed (m/s) a normalised action of one UAV asks for, under the
    /// configured mapping.
    pub fn action_speed(&self, action: &[f32]) -> f64 {
        crate::mobility::UavAction::from_normalised(action, &self.uav).speed
    }

    /// Rewrite one UAV's normalised action so that it asks for horizontal speed `v` (clamped
    /// to [0, v_max]) while keeping its heading; under the Cartesian mapping an action with no
    /// heading (u = 0) takes `fallback_heading` (rad).
    pub fn set_action_speed(&self, action: &mut [f32], v: f64, fallback_heading: f64) {
        crate::mobility::set_speed(action, v, fallback_heading, &self.uav);
    }

    /// v_me: the speed minimising propulsion power, found numerically (≈ 10.21 m/s).
    pub fn min_power_speed(&self) -> f64 {
        crate::power::PowerModel::new(&self.propulsion).min_power_speed()
    }

    pub(crate) fn wavelength(&self) -> f64 {
        self.radio.wavelength()
    }

    /// IRS element spacing in metres.
    pub(crate) fn irs_spacing_m(&self) -> f64 {
        self.irs.spacing_wavelengths * self.wavelength()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_mappings_map_untrained_outputs_and_invert() {
        assert_eq!(WeightMapping::Affine.weight(0.0), 0.5);
        assert_eq!(WeightMapping::Saturating.weight(0.0), 1.0);
        assert_eq!(WeightMapping::Saturating.weight(0.7), 1.0);
        assert_eq!(WeightMapping::Saturating.weight(-0.25), 0.75);
        for m in [WeightMapping::Affine, WeightMapping::Saturating] {
            assert_eq!(
                (m.weight(-1.0), m.weight(1.0), m.weight(-3.0)),
                (0.0, 1.0, 0.0)
            );
            for w in [0.0, 0.3, 1.0] {
                assert!((m.weight(m.output(w)) - w).abs() < 1e-12, "{m:?} {w}");
            }
        }
    }

    #[test]
    fn default_round_trips_through_toml() {
        let cfg = ScenarioConfig::default();
        let text = cfg.to_toml_string();
        let back = ScenarioConfig::from_toml_str(&text).unwrap();
        assert_eq!(cfg, back);
        assert_eq!(cfg.state_dim(), 3 * 8 + 2 + 2);
    }

    #[test]
    fn partial_toml_takes_defaults() {
        let cfg = ScenarioConfig::from_toml_str("[uav]\ncount = 4\n").unwrap();
        assert_eq!(cfg.num_uavs(), 4);
        assert_eq!(cfg.uav.v_max, 20.0);
    }

    #[test]
    fn rejects_nonsense_with_field_name() {
        let e = ScenarioConfig::from_toml_str("[uav]\ncount = 0\n").unwrap_err();
        assert!(e.to_string().contains("uav.count"), "{e}");
        let e =
            ScenarioConfig::from_toml_str("[uav]\narea_min = 10.0\narea_max = 10.0\n").unwrap_err();
        assert!(e.to_string().contains("uav.area_min"), "{e}");
        let e = ScenarioConfig::from_toml_str("[uav]\nd_min = -1.0\n").unwrap_err();
        assert!(e.to_string().contains("uav.d_min"), "{e}");
        let e = ScenarioConfig::from_toml_str("[radio]\ncarrier_hz = nan\n").unwrap_err();
        assert!(e.to_string().contains("radio.carrier_hz"), "{e}");
        let e = ScenarioConfig::from_toml_str("[uav]\nbogus = 1\n").unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
    }

    #[test]
    fn imperfect_csi_and_blocked_link_options() {
        let cfg = ScenarioConfig::from_toml_str(
            "[radio]\ndirect_link = \"blocked\"\n[irs]\npolicy = \"csi\"\ncsi_error_variance = 0.5\ncsi_delay_slots = 5\n",
        )
        .unwrap();
        assert_eq!(cfg.radio.direct_link, DirectLink::Blocked);
        assert_eq!(
            (cfg.irs.csi_error_variance, cfg.irs.csi_delay_slots),
            (0.5, 5)
        );
        let d = ScenarioConfig::default();
        assert_eq!(d.radio.direct_link, DirectLink::On);
        assert_eq!((d.irs.csi_error_variance, d.irs.csi_delay_slots), (0.0, 0));
        for (text, field) in [
            ("[radio]\ndirect_link = \"sometimes\"\n", "direct_link"),
            (
                "[irs]\ncsi_error_variance = -0.1\n",
                "irs.csi_error_variance",
            ),
            (
                "[irs]\ncsi_error_variance = inf\n",
                "irs.csi_error_variance",
            ),
            ("[irs]\ncsi_delay_slots = 100\n", "irs.csi_delay_slots"),
        ] {
            let e = ScenarioConfig::from_toml_str(text).unwrap_err();
            assert!(e.to_string().contains(field), "{text}: {e}");
        }
    }

    #[test]
    fn set_speed_then_read_it_back_under_every_mapping() {
        for mapping in ActionMapping::ALL {
            let mut cfg = ScenarioConfig::default();
            cfg.uav.action_mapping = mapping;
            for v in [0.0, 5.0, 10.21, 20.0] {
                let mut a = [1.0, 0.3, -0.4, 0.0, 0.2];
                cfg.set_action_speed(&mut a, v, 1.0);
                assert!((cfg.action_speed(&a) - v).abs() < 1e-5, "{mapping:?} {v}");
            }
            let mut a = [1.0, 0.0, 0.0, 0.0, 0.0];
            cfg.set_action_speed(&mut a, 25.0, 1.0);
            assert!((cfg.action_speed(&a) - 20.0).abs() < 1e-5);
        }
    }

    #[test]
    fn enums_use_the_documented_names() {
        let mut cfg = ScenarioConfig::default();
        cfg.uav.action_mapping = ActionMapping::Polar;
        cfg.reward.direction_term = DirectionTerm::ThreeD;
        let text = cfg.to_toml_string();
        let mut five = ScenarioConfig::default();
        five.uav.action_mapping = ActionMapping::SpeedHeading;
        assert!(
            five.to_toml_string()
                .contains("action_mapping = \"speed_heading\"")
        );
        assert_eq!((five.action_dim(), cfg.action_dim()), (5, 4));
        assert!(text.contains("action_mapping = \"polar\""), "{text}");
        assert!(text.contains("direction_term = \"3d\""), "{text}");
        assert_eq!(ScenarioConfig::from_toml_str(&text).unwrap(), cfg);
    }
}
