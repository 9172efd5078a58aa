//! The `physics` snapshot (docs/model.md §10): one JSON object in, every model quantity out, so
//! other implementations can be checked against this one. Always the `mean` fading mode, always the
//! thorough SLL budget. Field names follow docs/model.md §10 to the letter.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::EnvError;
use crate::channel::{Channels, IrsGeometry, LinkParams, SecrecyRates};
use crate::config::{FadingMode, ScenarioConfig};
use crate::irs;
use crate::math::{V3, norm, sub};
use crate::power::PowerModel;
use crate::vaa::{SllWorkspace, Vaa};

/// The input object. Optional fields default to the scenario of docs/model.md §1.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsInput {
    pub uavs: Vec<Vec<f64>>,
    #[serde(default)]
    pub weights: Option<Vec<f64>>,
    pub user: Vec<f64>,
    #[serde(default)]
    pub eavesdroppers: Vec<Vec<f64>>,
    #[serde(default)]
    pub irs: Option<IrsInput>,
    #[serde(default)]
    pub irs_policy: Option<Value>,
    #[serde(default)]
    pub params: Option<ParamsInput>,
    #[serde(default)]
    pub moves: Vec<MoveInput>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IrsInput {
    pub position: Option<Vec<f64>>,
    pub rows: Option<usize>,
    pub cols: Option<usize>,
    /// Element spacing (m); default λ/2 of the carrier.
    pub spacing: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamsInput {
    pub carrier_hz: Option<f64>,
    pub bandwidth_hz: Option<f64>,
    pub noise_dbm_per_hz: Option<f64>,
    pub power_per_uav_w: Option<f64>,
    pub rho_db: Option<f64>,
    pub alpha_ar: Option<f64>,
    pub alpha_r: Option<f64>,
    pub alpha_d: Option<f64>,
    pub rician_k: Option<f64>,
    pub efficiency: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoveInput {
    pub from: Vec<f64>,
    pub to: Vec<f64>,
    #[serde(default)]
    pub prev_speed: f64,
    #[serde(default)]
    pub dt: Option<f64>,
}

/// The output object of docs/model.md §10.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhysicsOutput {
    pub af_peak: f64,
    pub directivity_integral: f64,
    pub irs_phases: Vec<f64>,
    pub gain_user: f64,
    pub gains_eavesdroppers: Vec<f64>,
    pub rate_user: f64,
    pub rates_eavesdroppers: Vec<f64>,
    pub secrecy_rate: f64,
    pub max_sll: f64,
    pub max_sll_db: f64,
    pub mainlobe_halfwidth: f64,
    pub power: Vec<f64>,
    pub energy: Vec<f64>,
}

/// The IRS policies the snapshot accepts.
#[derive(Debug, Clone, PartialEq)]
pub enum SnapshotPolicy {
    Geometric,
    Csi {
        bits: u32,
    },
    /// Beyond docs/model.md §10's list: the secrecy-aware ascent of docs/model.md §4.
    Secrecy,
    Phases(Vec<f64>),
}

fn bad<T>(msg: impl Into<String>) -> Result<T, EnvError> {
    Err(EnvError::Input(msg.into()))
}

/// Parse and evaluate one snapshot given as JSON text.
pub fn evaluate_json(text: &str, cfg: &ScenarioConfig) -> Result<PhysicsOutput, EnvError> {
    let input: PhysicsInput = serde_json::from_str(text)
        .map_err(|e| EnvError::Input(format!("not a valid snapshot: {e}")))?;
    evaluate(&input, cfg)
}

fn point(name: &str, v: &[f64]) -> Result<V3, EnvError> {
    if v.len() != 3 {
        return bad(format!(
            "{name} must have 3 coordinates [x, y, z], got {}",
            v.len()
        ));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return bad(format!("{name} has a non-finite coordinate"));
    }
    Ok([v[0], v[1], v[2]])
}

fn finite_or(name: &str, v: Option<f64>, default: f64) -> Result<f64, EnvError> {
    let x = v.unwrap_or(default);
    if x.is_finite() {
        Ok(x)
    } else {
        bad(format!("{name} is not finite"))
    }
}

fn positive_or(name: &str, v: Option<f64>, default: f64) -> Result<f64, EnvError> {
    let x = finite_or(name, v, default)?;
    if x > 0.0 {
        Ok(x)
    } else {
        bad(format!("{name} must be positive, got {x}"))
    }
}

/// Largest IRS (rows x cols) a physics snapshot may ask for: a 256 x 256 surface, 455 times the
/// paper's 12 x 12, so that hostile input cannot make one evaluation exhaust memory.
pub const MAX_SNAPSHOT_IRS_ELEMENTS: usize = 1 << 16;

/// Scenario config with the snapshot's `params` and `irs` overrides applied.
fn snapshot_config(
    input: &PhysicsInput,
    base: &ScenarioConfig,
) -> Result<ScenarioConfig, EnvError> {
    let mut cfg = base.clone();
    let p = input.params.clone().unwrap_or_default();
    let r = &mut cfg.radio;
    r.carrier_hz = positive_or("params.carrier_hz", p.carrier_hz, r.carrier_hz)?;
    r.bandwidth_hz = positive_or("params.bandwidth_hz", p.bandwidth_hz, r.bandwidth_hz)?;
    r.noise_dbm_per_hz = finite_or(
        "params.noise_dbm_per_hz",
        p.noise_dbm_per_hz,
        r.noise_dbm_per_hz,
    )?;
    r.rho_db = finite_or("params.rho_db", p.rho_db, r.rho_db)?;
    r.alpha_ar = finite_or("params.alpha_ar", p.alpha_ar, r.alpha_ar)?;
    r.alpha_r = finite_or("params.alpha_r", p.alpha_r, r.alpha_r)?;
    r.alpha_d = finite_or("params.alpha_d", p.alpha_d, r.alpha_d)?;
    r.rician_k = finite_or("params.rician_k", p.rician_k, r.rician_k)?;
    if r.rician_k < 0.0 {
        return bad("params.rician_k must be non-negative");
    }
    r.efficiency = positive_or("params.efficiency", p.efficiency, r.efficiency)?;
    r.fading = FadingMode::Mean;
    cfg.uav.power_per_uav_w = positive_or(
        "params.power_per_uav_w",
        p.power_per_uav_w,
        cfg.uav.power_per_uav_w,
    )?;
    cfg.uav.count = input.uavs.len().max(1);
    let irs = input.irs.clone().unwrap_or_default();
    if let Some(pos) = &irs.position {
        cfg.irs.position = point("irs.position", pos)?;
    }
    cfg.irs.rows = irs.rows.unwrap_or(cfg.irs.rows);
    cfg.irs.cols = irs.cols.unwrap_or(cfg.irs.cols);
    if cfg.irs.rows == 0 || cfg.irs.cols == 0 {
        return bad("irs.rows and irs.cols must be at least 1");
    }
    // A snapshot is one evaluation: bound what it may make us allocate and compute.
    let elements = cfg.irs.rows.checked_mul(cfg.irs.cols);
    if elements.is_none_or(|n| n > MAX_SNAPSHOT_IRS_ELEMENTS) {
        return bad(format!(
            "irs.rows x irs.cols = {} x {} exceeds the {MAX_SNAPSHOT_IRS_ELEMENTS} elements a \
             snapshot may have",
            cfg.irs.rows, cfg.irs.cols
        ));
    }
    if let Some(d) = irs.spacing {
        let d = positive_or("irs.spacing", Some(d), d)?;
        cfg.irs.spacing_wavelengths = d / cfg.radio.wavelength();
    }
    Ok(cfg)
}

/// Interpret `irs_policy`: "geometric" | "csi" | {"csi_bits": b} | {"phases": [...]}.
pub(crate) fn parse_policy(v: Option<&Value>, elements: usize) -> Result<SnapshotPolicy, EnvError> {
    let Some(v) = v else {
        return Ok(SnapshotPolicy::Geometric);
    };
    match v {
        Value::String(s) => match s.as_str() {
            "geometric" => Ok(SnapshotPolicy::Geometric),
            "csi" => Ok(SnapshotPolicy::Csi { bits: 0 }),
            "secrecy" => Ok(SnapshotPolicy::Secrecy),
            other => bad(format!(
                "unknown irs_policy \"{other}\" (expected \"geometric\", \"csi\", \"secrecy\", {{\"csi_bits\": b}} or {{\"phases\": [...]}})"
            )),
        },
        Value::Object(map) if map.len() == 1 && map.contains_key("csi_bits") => {
            let b = map["csi_bits"].as_u64().filter(|b| (1..=16).contains(b));
            match b {
                Some(b) => Ok(SnapshotPolicy::Csi { bits: b as u32 }),
                None => bad("irs_policy.csi_bits must be an integer from 1 to 16"),
            }
        }
        Value::Object(map) if map.len() == 1 && map.contains_key("phases") => {
            let Some(arr) = map["phases"].as_array() else {
                return bad("irs_policy.phases must be an array");
            };
            if arr.len() != elements {
                return bad(format!(
                    "irs_policy.phases has {} values, the IRS has {elements} elements",
                    arr.len()
                ));
            }
            let phases: Option<Vec<f64>> = arr
                .iter()
                .map(|x| x.as_f64().filter(|x| x.is_finite()))
                .collect();
            phases
                .map(SnapshotPolicy::Phases)
                .ok_or_else(|| EnvError::Input("irs_policy.phases must be finite numbers".into()))
        }
        other => bad(format!("unknown irs_policy {other}")),
    }
}

/// Evaluate every model quantity of one snapshot.
pub fn evaluate(input: &PhysicsInput, base: &ScenarioConfig) -> Result<PhysicsOutput, EnvError> {
    if input.uavs.is_empty() {
        return bad("uavs must hold at least one UAV");
    }
    let cfg = snapshot_config(input, base)?;
    let uavs: Vec<V3> = input
        .uavs
        .iter()
        .enumerate()
        .map(|(i, p)| point(&format!("uavs[{i}]"), p))
        .collect::<Result<_, _>>()?;
    let weights = snapshot_weights(input, uavs.len())?;
    let user = point("user", &input.user)?;
    let eaves: Vec<V3> = input
        .eavesdroppers
        .iter()
        .enumerate()
        .map(|(i, p)| point(&format!("eavesdroppers[{i}]"), p))
        .collect::<Result<_, _>>()?;
    let geometry = IrsGeometry::from_config(&cfg);
    let policy = parse_policy(input.irs_policy.as_ref(), geometry.elements())?;
    let params = LinkParams::from_config(&cfg);
    let vaa = Vaa::new(&uavs, &weights, geometry.position, params.k)?;
    let mut nodes = vec![user];
    nodes.extend_from_slice(&eaves);
    let mut ch = Channels::default();
    ch.compute::<rand_chacha::ChaCha8Rng>(&vaa, &geometry, &nodes, &params, FadingMode::Mean, None);
    let d_int = vaa.directivity_integral();
    let phases = snapshot_phases(&policy, &geometry, &ch, &params, d_int, &cfg);
    let gains: Vec<f64> = (0..nodes.len())
        .map(|g| ch.gain(g, &phases, params.eta, d_int))
        .collect();
    let rates: Vec<f64> = gains.iter().map(|&g| params.rate(g)).collect();
    let sec = SecrecyRates::from_rates(rates[0], rates[1..].iter().copied());
    let sll = vaa.max_sll(&cfg.sll.thorough, &mut SllWorkspace::default());
    let (power, energy) = snapshot_moves(&input.moves, &cfg)?;
    Ok(PhysicsOutput {
        af_peak: vaa.peak(),
        directivity_integral: d_int,
        irs_phases: phases,
        gain_user: gains[0],
        gains_eavesdroppers: gains[1..].to_vec(),
        rate_user: rates[0],
        rates_eavesdroppers: rates[1..].to_vec(),
        secrecy_rate: sec.secrecy_rate,
        max_sll: sll.max_sll,
        max_sll_db: sll.max_sll_db,
        mainlobe_halfwidth: sll.mainlobe_halfwidth,
        power,
        energy,
    })
}

fn snapshot_weights(input: &PhysicsInput, n: usize) -> Result<Vec<f64>, EnvError> {
    let Some(w) = &input.weights else {
        return Ok(vec![1.0; n]);
    };
    if w.len() != n {
        return bad(format!("weights has {} values for {n} UAVs", w.len()));
    }
    if w.iter()
        .any(|x| !(x.is_finite() && (0.0..=1.0).contains(x)))
    {
        return bad("weights must be finite numbers in [0, 1]");
    }
    if w.iter().all(|&x| x == 0.0) {
        return bad("weights are all zero: no UAV radiates");
    }
    Ok(w.clone())
}

fn snapshot_phases(
    policy: &SnapshotPolicy,
    geometry: &IrsGeometry,
    ch: &Channels,
    params: &LinkParams,
    d_int: f64,
    cfg: &ScenarioConfig,
) -> Vec<f64> {
    let mut phases = vec![0.0; geometry.elements()];
    match policy {
        SnapshotPolicy::Geometric => {
            irs::geometric(geometry, params.k, ch.u_a, ch.u_nodes[0], &mut phases);
        }
        SnapshotPolicy::Csi { bits } => irs::csi_discrete(ch, 0, *bits, &mut phases),
        SnapshotPolicy::Secrecy => {
            irs::geometric(geometry, params.k, ch.u_a, ch.u_nodes[0], &mut phases);
            let mut sums = Vec::new();
            let (sweeps, levels) = (cfg.irs.secrecy_sweeps, cfg.irs.secrecy_levels);
            irs::secrecy_ascent(ch, params, d_int, sweeps, levels, &mut sums, &mut phases);
        }
        SnapshotPolicy::Phases(p) => phases.copy_from_slice(p),
    }
    phases
}

/// P(v̄) and E for every move, v̄ = ‖to − from‖ / dt.
fn snapshot_moves(
    moves: &[MoveInput],
    cfg: &ScenarioConfig,
) -> Result<(Vec<f64>, Vec<f64>), EnvError> {
    let model = PowerModel::new(&cfg.propulsion);
    let mut power = Vec::with_capacity(moves.len());
    let mut energy = Vec::with_capacity(moves.len());
    for (i, m) in moves.iter().enumerate() {
        let from = point(&format!("moves[{i}].from"), &m.from)?;
        let to = point(&format!("moves[{i}].to"), &m.to)?;
        let dt = positive_or(&format!("moves[{i}].dt"), m.dt, cfg.episode.dt)?;
        if !(m.prev_speed.is_finite() && m.prev_speed >= 0.0) {
            return bad(format!(
                "moves[{i}].prev_speed must be a finite non-negative speed"
            ));
        }
        let v = norm(sub(to, from)) / dt;
        power.push(model.power(v));
        energy.push(model.slot_energy(v, m.prev_speed, to[2] - from[2], dt));
    }
    Ok((power, energy))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default scenario with a small thorough budget: these tests check plumbing, the
    /// budget's accuracy is measured by the benchmark.
    fn quick() -> ScenarioConfig {
        let mut cfg = ScenarioConfig::default();
        cfg.sll.thorough.samples = 1 << 14;
        cfg.sll.thorough.ascents = 256;
        cfg
    }

    fn snapshot(extra: &str) -> String {
        format!(
            r#"{{"uavs": [[10, 20, 80], [30, 60, 85], [70, 40, 90], [50, 50, 78]], "user": [150, 50, 0],
               "eavesdroppers": [[135, 35, 0]]{extra}}}"#
        )
    }

    #[test]
    fn default_snapshot_has_every_field() {
        let out = evaluate_json(
            &snapshot(r#", "moves": [{"from": [0,0,80], "to": [10.21,0,80]}]"#),
            &quick(),
        )
        .unwrap();
        assert_eq!(out.af_peak, 4.0);
        assert_eq!(out.irs_phases.len(), 60);
        assert_eq!(out.gains_eavesdroppers.len(), 1);
        assert!((out.secrecy_rate - (out.rate_user - out.rates_eavesdroppers[0])).abs() < 1e-6);
        assert!(out.max_sll > 0.0 && out.max_sll <= 1.0);
        assert!((out.power[0] - 126.0).abs() < 0.05);
        let json = serde_json::to_value(&out).unwrap();
        for key in [
            "af_peak",
            "directivity_integral",
            "irs_phases",
            "gain_user",
            "gains_eavesdroppers",
            "rate_user",
            "rates_eavesdroppers",
            "secrecy_rate",
            "max_sll",
            "max_sll_db",
            "mainlobe_halfwidth",
            "power",
            "energy",
        ] {
            assert!(json.get(key).is_some(), "{key}");
        }
    }

    #[test]
    fn csi_beats_geometric_and_bits_approach_continuous() {
        let cfg = quick();
        let g = evaluate_json(&snapshot(r#", "irs_policy": "geometric""#), &cfg)
            .unwrap()
            .gain_user;
        let c = evaluate_json(&snapshot(r#", "irs_policy": "csi""#), &cfg)
            .unwrap()
            .gain_user;
        assert!(c >= g * (1.0 - 1e-9), "csi {c} < geometric {g}");
        let mut last = 0.0;
        for b in 1..=4 {
            let gb = evaluate_json(
                &snapshot(&format!(r#", "irs_policy": {{"csi_bits": {b}}}"#)),
                &cfg,
            )
            .unwrap()
            .gain_user;
            assert!(gb <= c * (1.0 + 1e-9), "{b} bits beat continuous");
            assert!(
                gb >= last * (1.0 - 1e-9),
                "{b} bits worse than {} bits",
                b - 1
            );
            last = gb;
        }
        assert!(last > 0.9 * c);
    }

    #[test]
    fn secrecy_policy_never_worse_than_geometric() {
        let cfg = quick();
        let g = evaluate_json(&snapshot(r#", "irs_policy": "geometric""#), &cfg)
            .unwrap()
            .secrecy_rate;
        let s = evaluate_json(&snapshot(r#", "irs_policy": "secrecy""#), &cfg)
            .unwrap()
            .secrecy_rate;
        assert!(s >= g - 1e-6, "secrecy {s} < geometric {g}");
    }

    #[test]
    fn bad_snapshots_are_refused() {
        let cfg = quick();
        for text in [
            "not json",
            r#"{"uavs": [], "user": [1, 2, 0]}"#,
            r#"{"uavs": [[1, 2]], "user": [1, 2, 0]}"#,
            r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "weights": [1.5]}"#,
            r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "weights": [0]}"#,
            r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "weights": [1, 1]}"#,
            r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "irs_policy": "magic"}"#,
            r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "irs_policy": {"phases": [0, 1]}}"#,
            r#"{"uavs": [[1, 2, 1e999]], "user": [1, 2, 0]}"#,
            r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "surprise": 1}"#,
            r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "irs": {"rows": 100000, "cols": 100000}}"#,
            r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "irs": {"rows": 4294967296, "cols": 4294967296}}"#,
        ] {
            assert!(evaluate_json(text, &cfg).is_err(), "accepted {text}");
        }
    }
}
