//! Trained policies (loaded exactly as `uavirs eval` loads them) and the uniform random
//! actions of `uavirs simulate` / `bench env`.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use numpy::{PyArray, PyArray3, PyArrayDyn, PyArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;
use uavirs_env::mdp::UniformActions;
use uavirs_rl::RlError;
use uavirs_rl::api::{ActMode, Policy};
use uavirs_rl::config::RunConfig;

use crate::convert::{as_f32_array, check_finite, new_array, shape_str};

fn rl_err(e: RlError, dir: &Path) -> PyErr {
    match e {
        RlError::Io(io) if io.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(format!(
                "checkpoint {} is incomplete: {io}",
                dir.display()
            ))
        }
        other => PyValueError::new_err(format!("checkpoint {}: {other}", dir.display())),
    }
}

/// The checkpoint of a run directory (or DIR itself), as `uavirs eval --checkpoint` finds it.
pub fn checkpoint_dir(dir: &Path) -> PathBuf {
    uavirs_rl::checkpoint::locate(dir)
}

/// The actors of a checkpoint: the same loading path as `uavirs eval` (learner restored from
/// the checkpoint, its exported weights loaded into a fresh policy), so the same observations
/// give the same actions bit for bit, at the same batch size.
#[pyclass(module = "uavirs._native", name = "Policy")]
pub struct PyPolicy {
    policy: Mutex<Box<dyn Policy>>,
    cfg: RunConfig,
    dir: PathBuf,
    obs: Vec<f32>,
    actions: Vec<f32>,
    logp: Vec<f32>,
}

#[pymethods]
impl PyPolicy {
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let dir = checkpoint_dir(&path);
        let config = dir.join(uavirs_rl::run_dir::CONFIG_FILE);
        if !config.is_file() {
            return Err(PyFileNotFoundError::new_err(format!(
                "no checkpoint at {}: {} not found (give a run directory or its checkpoint/)",
                path.display(),
                config.display()
            )));
        }
        let text = std::fs::read_to_string(&config)
            .map_err(|e| PyValueError::new_err(format!("reading {}: {e}", config.display())))?;
        let cfg = RunConfig::from_toml_str(&text)
            .map_err(|e| crate::ConfigError::new_err(format!("{}: {e}", config.display())))?;
        let policy = py
            .detach(|| uavirs_rl::evaluation::trained_policy(&cfg, &dir))
            .map_err(|e| rl_err(e, &dir))?;
        Ok(Self {
            policy: Mutex::new(policy),
            cfg,
            dir,
            obs: Vec::new(),
            actions: Vec::new(),
            logp: Vec::new(),
        })
    }

    /// `hmca`, `masac`, `maddpg`, `mappo`, `sal`, `random`, `heuristic` or `es`.
    #[getter]
    fn algorithm(&self) -> &'static str {
        self.cfg.train.algo.name()
    }

    /// Updates the weights reflect (the `policy_version` of `uavirs eval`).
    #[getter]
    fn version(&mut self) -> u64 {
        self.policy.get_mut().map(|p| p.version()).unwrap_or(0)
    }

    #[getter]
    fn agents(&self) -> usize {
        self.cfg.scenario.num_uavs()
    }

    #[getter]
    fn state_dim(&self) -> usize {
        self.cfg.scenario.state_dim()
    }

    /// The checkpoint directory actually read.
    #[getter]
    fn directory(&self) -> PathBuf {
        self.dir.clone()
    }

    /// The run config the policy was trained with, as JSON.
    fn config_json(&self) -> String {
        crate::config::to_json(&self.cfg)
    }

    /// Reseed the exploration noise (only `deterministic=False` draws from it).
    fn seed(&mut self, seed: u64) -> PyResult<()> {
        self.lock()?.set_seed(seed);
        Ok(())
    }

    /// Actions `[n, agents, action_dim]` for `obs` `[n, state_dim]` (float32). Batch 1 runs the
    /// batch-1 inference path exactly as a one-copy `uavirs eval` does, larger batches the
    /// batched one as `uavirs eval --envs n` does.
    #[pyo3(signature = (obs, deterministic = true, progress = 1.0))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        deterministic: bool,
        progress: f32,
    ) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let (agents, d) = (self.cfg.scenario.num_uavs(), self.cfg.scenario.state_dim());
        let arr = as_f32_array(obs, "observations")?;
        let view = arr.as_array();
        let n = match view.shape() {
            [rows, cols] if *cols == d => *rows,
            other => {
                return Err(PyValueError::new_err(format!(
                    "observations have shape {}, expected (n, {d}) (state_dim = {d})",
                    shape_str(other)
                )));
            }
        };
        if n == 0 {
            return Err(PyValueError::new_err("observations hold no row"));
        }
        self.obs.clear();
        self.obs.extend(view.iter());
        check_finite(&self.obs, &[n, d], "observation")?;
        let dim = self.cfg.scenario.action_dim();
        self.actions.resize(n * agents * dim, 0.0);
        self.logp.resize(n * agents, 0.0);
        if !progress.is_finite() {
            return Err(PyValueError::new_err("progress must be finite"));
        }
        let mode = if deterministic {
            ActMode::Deterministic
        } else {
            ActMode::Explore { progress }
        };
        let policy = self
            .policy
            .get_mut()
            .map_err(|_| PyValueError::new_err("the policy is unusable after a panic"))?;
        let (o, a, l) = (&self.obs, &mut self.actions, &mut self.logp);
        py.detach(move || policy.act(o, n, mode, a, l))
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(new_array(py, [n, agents, dim], |out| {
            out.copy_from_slice(&self.actions);
        }))
    }
}

impl PyPolicy {
    fn lock(&mut self) -> PyResult<&mut Box<dyn Policy>> {
        self.policy
            .get_mut()
            .map_err(|_| PyValueError::new_err("the policy is unusable after a panic"))
    }
}

/// Uniform actions in [−1, 1] from their own seeded stream: the random policy of `uavirs
/// simulate --seed S` and `uavirs bench env`, value for value.
#[pyclass(module = "uavirs._native", name = "UniformActions")]
pub struct PyUniformActions {
    inner: UniformActions,
}

#[pymethods]
impl PyUniformActions {
    #[new]
    fn new(seed: u64) -> Self {
        Self {
            inner: UniformActions::new(seed),
        }
    }

    /// The next `prod(shape)` values of the stream as a float32 array of `shape`.
    fn sample<'py>(&mut self, py: Python<'py>, shape: Vec<usize>) -> Bound<'py, PyArrayDyn<f32>> {
        let arr = PyArray::<f32, _>::zeros(py, shape, false);
        // SAFETY: fresh, contiguous, not yet shared.
        let s = unsafe { arr.as_slice_mut() }.expect("a fresh array is contiguous");
        self.inner.fill(s);
        arr
    }
}
