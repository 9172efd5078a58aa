//! `uavirs._native`: the Rust half of the `uavirs` Python package.
//!
//! The Python package (`python/uavirs`) wraps these classes into a PettingZoo `ParallelEnv`,
//! a batched `VecEnv` and friends. Everything here is thin: the environment, the physics and
//! the policies are the Rust crates themselves, so numbers match the command-line programs bit
//! for bit. Inputs are copied into Rust buffers before the GIL is released for the heavy work;
//! outputs are fresh numpy arrays (numpy allocates them, Rust buffers are reused).

// Numeric kernels walk several parallel arrays by index.
#![allow(clippy::needless_range_loop)]

use pyo3::create_exception;
use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;

pub mod config;
pub mod convert;
pub mod env;
pub mod policy;
pub mod vec;

create_exception!(
    uavirs,
    ConfigError,
    PyValueError,
    "A configuration was refused: unknown field, wrong type or out-of-range value (the message names the field)."
);

pub(crate) fn config_err(e: config::ConfigFailure) -> PyErr {
    match e {
        config::ConfigFailure::NotFound(m) => PyFileNotFoundError::new_err(m),
        config::ConfigFailure::Invalid(m) => ConfigError::new_err(m),
    }
}

/// docs/model.md §10: one snapshot (JSON text) in, every model quantity out (JSON text), exactly as
/// `uavirs physics` computes it. Bad input raises `ValueError` with the command's message.
#[pyfunction]
fn physics_json(py: Python<'_>, snapshot: &str) -> PyResult<String> {
    let text = snapshot.to_owned();
    let out = py
        .detach(move || {
            uavirs_env::physics_io::evaluate_json(&text, &uavirs_env::ScenarioConfig::default())
        })
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(serde_json::to_string(&out).expect("physics output serialises"))
}

/// The default run config (scenario + training) as JSON: what `uavirs config` prints.
#[pyfunction]
fn default_config_json() -> String {
    config::to_json(&uavirs_rl::config::RunConfig::default())
}

/// Parse and validate a run config or bare scenario given as JSON; returns the canonical JSON
/// (every field). Raises `ConfigError` naming the field.
#[pyfunction]
fn config_from_json(text: &str) -> PyResult<String> {
    config::from_json(text)
        .map(|c| config::to_json(&c))
        .map_err(config_err)
}

/// Read and validate a TOML run config or bare scenario; returns the canonical JSON.
#[pyfunction]
fn config_from_toml_file(path: std::path::PathBuf) -> PyResult<String> {
    config::from_toml_file(&path)
        .map(|c| config::to_json(&c))
        .map_err(config_err)
}

/// The TOML text of a run config given as JSON (what `--config` files hold).
#[pyfunction]
fn config_to_toml(text: &str) -> PyResult<String> {
    config::from_json(text)
        .map(|c| c.to_toml_string())
        .map_err(config_err)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ConfigError", m.py().get_type::<ConfigError>())?;
    m.add_class::<env::PyEnv>()?;
    m.add_class::<vec::PyVecEnv>()?;
    m.add_class::<policy::PyPolicy>()?;
    m.add_class::<policy::PyUniformActions>()?;
    m.add_function(wrap_pyfunction!(physics_json, m)?)?;
    m.add_function(wrap_pyfunction!(default_config_json, m)?)?;
    m.add_function(wrap_pyfunction!(config_from_json, m)?)?;
    m.add_function(wrap_pyfunction!(config_from_toml_file, m)?)?;
    m.add_function(wrap_pyfunction!(config_to_toml, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
