//! Run configurations for Python: JSON text (what the Python layer makes of a dict) or a TOML
//! file, parsed into the same [`RunConfig`] the command-line programs use and validated by the
//! same code, so the messages name the same fields.

use std::path::Path;

use uavirs_env::ScenarioConfig;
use uavirs_rl::config::RunConfig;

/// Why a configuration was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum ConfigFailure {
    /// The file does not exist (Python: `FileNotFoundError`).
    NotFound(String),
    /// Anything else: unreadable, unparsable, unknown field, out-of-range value (`ConfigError`).
    Invalid(String),
}

impl std::fmt::Display for ConfigFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ConfigFailure::NotFound(m) | ConfigFailure::Invalid(m) => f.write_str(m),
        }
    }
}

/// Both halves validated, with the command-line programs' messages: the scenario's name the
/// field (`uav.count (N_M) must be at least 1`), the training half's are `TrainConfig`'s.
fn validate(cfg: &RunConfig) -> Result<(), ConfigFailure> {
    cfg.scenario
        .validate()
        .map_err(|e| ConfigFailure::Invalid(e.to_string()))?;
    cfg.train
        .validate()
        .map_err(|e| ConfigFailure::Invalid(e.to_string()))
}

/// A run config from JSON text holding either a run config (`scenario` and/or `train` tables) or
/// a bare scenario. Missing fields take the defaults; unknown ones are refused with their path.
pub fn from_json(text: &str) -> Result<RunConfig, ConfigFailure> {
    let value: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| ConfigFailure::Invalid(format!("config is not valid JSON: {e}")))?;
    let is_run = value
        .as_object()
        .is_some_and(|m| m.contains_key("scenario") || m.contains_key("train"));
    let cfg = if is_run {
        deserialize::<RunConfig>(value)?
    } else {
        RunConfig {
            scenario: deserialize::<ScenarioConfig>(value)?,
            ..RunConfig::default()
        }
    };
    validate(&cfg)?;
    Ok(cfg)
}

/// serde with the path of the offending field in the message (`scenario.uav.count: invalid
/// type: string "x", expected usize`).
fn deserialize<T: serde::de::DeserializeOwned>(
    value: serde_json::Value,
) -> Result<T, ConfigFailure> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        if path == "." || path.is_empty() {
            ConfigFailure::Invalid(format!("invalid config: {inner}"))
        } else {
            ConfigFailure::Invalid(format!("invalid config at {path}: {inner}"))
        }
    })
}

/// A run config from a TOML file: a run config (`[scenario]` / `[train]` tables, as
/// `uavirs config` prints and run directories hold) or a bare scenario, as the CLI accepts.
pub fn from_toml_file(path: &Path) -> Result<RunConfig, ConfigFailure> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        let msg = format!("cannot read config {}: {e}", path.display());
        if e.kind() == std::io::ErrorKind::NotFound {
            ConfigFailure::NotFound(msg)
        } else {
            ConfigFailure::Invalid(msg)
        }
    })?;
    from_toml_str(&text).map_err(|e| match e {
        ConfigFailure::Invalid(m) => ConfigFailure::Invalid(format!("{}: {m}", path.display())),
        other => other,
    })
}

/// [`from_toml_file`] on text: the parsers of `RunConfig` / `ScenarioConfig` themselves, so
/// the messages are the CLI's.
pub fn from_toml_str(text: &str) -> Result<RunConfig, ConfigFailure> {
    let table: toml::Table = toml::from_str(text)
        .map_err(|e| ConfigFailure::Invalid(format!("cannot parse TOML: {e}")))?;
    let cfg = if table.contains_key("scenario") || table.contains_key("train") {
        RunConfig::from_toml_str(text).map_err(|e| ConfigFailure::Invalid(e.to_string()))?
    } else {
        RunConfig {
            scenario: ScenarioConfig::from_toml_str(text)
                .map_err(|e| ConfigFailure::Invalid(e.to_string()))?,
            ..RunConfig::default()
        }
    };
    validate(&cfg)?;
    Ok(cfg)
}

/// The canonical JSON of a run config (every field, defaults filled in).
pub fn to_json(cfg: &RunConfig) -> String {
    serde_json::to_string(cfg).expect("a run config always serialises to JSON")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_round_trips_and_takes_defaults() {
        let cfg = RunConfig::default();
        assert_eq!(from_json(&to_json(&cfg)).unwrap(), cfg);
        let partial = from_json(r#"{"scenario": {"uav": {"count": 4}}}"#).unwrap();
        assert_eq!(partial.scenario.uav.count, 4);
        assert_eq!(partial.train, cfg.train);
        let bare = from_json(r#"{"uav": {"count": 3}, "episode": {"slots": 7}}"#).unwrap();
        assert_eq!(
            (bare.scenario.uav.count, bare.scenario.episode.slots),
            (3, 7)
        );
    }

    #[test]
    fn json_errors_name_the_field() {
        let e = from_json(r#"{"scenario": {"uav": {"count": 0}}}"#).unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid scenario config: uav.count (N_M) must be at least 1"
        );
        let e = from_json(r#"{"scenario": {"uav": {"bogus": 1}}}"#).unwrap_err();
        let m = e.to_string();
        assert!(m.contains("scenario.uav") && m.contains("bogus"), "{m}");
        let e = from_json(r#"{"uav": {"count": "many"}}"#).unwrap_err();
        assert!(e.to_string().contains("uav.count"), "{e}");
        let e = from_json(r#"{"train": {"episodes": 0}}"#).unwrap_err();
        assert!(e.to_string().contains("episodes must be at least 1"), "{e}");
        assert!(from_json("[1, 2").is_err());
    }

    #[test]
    fn toml_accepts_run_and_bare_scenario() {
        let run = RunConfig::default().to_toml_string();
        assert_eq!(from_toml_str(&run).unwrap(), RunConfig::default());
        let bare = from_toml_str("[uav]\ncount = 5\n").unwrap();
        assert_eq!(bare.scenario.uav.count, 5);
        let e = from_toml_str("[uav]\ncount = 0\n").unwrap_err();
        assert!(e.to_string().contains("uav.count"), "{e}");
        let e = from_toml_str("[scenario.uav]\ncount = 0\n").unwrap_err();
        assert!(e.to_string().contains("uav.count"), "{e}");
        let missing = from_toml_file(Path::new("/nonexistent/run.toml")).unwrap_err();
        assert!(matches!(missing, ConfigFailure::NotFound(_)));
    }
}
