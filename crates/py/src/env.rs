//! One environment copy for `uavirs.parallel_env` (the PettingZoo wrapper is Python).

use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use uavirs_env::ScenarioConfig;
use uavirs_env::mdp::Env;

use crate::convert::{episode_dict, new_array, read_actions, slot_dict};

/// One copy of the decision process (copy index 0 of the given seed, like a one-copy Rust
/// `VecEnv`). Stepping past slot T resets it automatically, as in Rust.
#[pyclass(module = "uavirs._native", name = "Env")]
pub struct PyEnv {
    cfg: ScenarioConfig,
    env: Env,
    agents: usize,
    state_dim: usize,
    // Buffers reused every step.
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    seen: Vec<bool>,
}

#[pymethods]
impl PyEnv {
    /// `config_json`: a run config or scenario as JSON (see `uavirs.load_config`).
    #[new]
    fn new(config_json: &str, seed: u64) -> PyResult<Self> {
        let cfg = crate::config::from_json(config_json)
            .map_err(crate::config_err)?
            .scenario;
        let (agents, state_dim) = (cfg.num_uavs(), cfg.state_dim());
        Ok(Self {
            env: Env::new(&cfg, seed, 0),
            actions: vec![0.0; agents * cfg.action_dim()],
            rewards: vec![0.0; agents],
            next_obs: vec![0.0; state_dim],
            seen: vec![false; agents],
            cfg,
            agents,
            state_dim,
        })
    }

    /// Start over from `seed`: the copy as freshly built (its first episode's start).
    fn reseed(&mut self, seed: u64) {
        self.env = Env::new(&self.cfg, seed, 0);
    }

    /// A fresh episode drawn from the copy's random stream (Rust `Env::reset`).
    fn reset(&mut self) {
        self.env.reset();
    }

    /// Slots already played in the current episode (0 right after a reset).
    #[getter]
    fn slot(&self) -> usize {
        self.env.slot()
    }

    #[getter]
    fn agents(&self) -> usize {
        self.agents
    }

    #[getter]
    fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// Normalised action values per agent (4; 5 under `uav.action_mapping = "speed_heading"`).
    #[getter]
    fn action_dim(&self) -> usize {
        self.cfg.action_dim()
    }

    /// T, the slots of an episode.
    #[getter]
    fn slots(&self) -> usize {
        self.cfg.episode.slots
    }

    /// The normalised state, `[state_dim]` float32.
    fn observe<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        new_array(py, [self.state_dim], |o| self.env.observe(o))
    }

    /// Play one slot. `actions`: `{"uav_m": [4]}` for every agent, or one `[agents, 4]` array.
    /// Returns `(next_obs [agents, state_dim], rewards list, slot metrics dict, episode dict or
    /// None)`; the episode dict comes on slot T, after which the copy has already reset.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Vec<f64>,
        Bound<'py, PyDict>,
        Option<Bound<'py, PyDict>>,
    )> {
        read_actions(actions, self.agents, &mut self.seen, &mut self.actions)?;
        let slot = self.env.slot() + 1;
        let (env, a, r, o) = (
            &mut self.env,
            &self.actions,
            &mut self.rewards,
            &mut self.next_obs,
        );
        let (metrics, finished) = py.detach(move || env.step(a, r, o));
        let d = self.state_dim;
        let obs = new_array(py, [self.agents, d], |out| {
            for row in out.chunks_exact_mut(d) {
                row.copy_from_slice(&self.next_obs);
            }
        });
        let rewards = self.rewards.iter().map(|&x| f64::from(x)).collect();
        let info = slot_dict(py, &metrics, slot)?;
        let episode = finished.map(|e| episode_dict(py, &e)).transpose()?;
        Ok((obs, rewards, info, episode))
    }
}
