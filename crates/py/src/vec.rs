//! K environment copies stepped in Rust for `uavirs.VecEnv`.

use numpy::{PyArray1, PyArray2, PyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use uavirs_env::{ScenarioConfig, StepOut, VecEnv};

use crate::convert::{
    check_finite, copy_shaped, episode_arrays, new_array, replicate_rows, slot_arrays,
};

/// The Rust `VecEnv` itself: copy k is seeded from (seed, k) only, so its episodes are
/// bit-identical to copy k of a Rust `VecEnv::new(cfg, seed, K)` given the same actions,
/// whatever the thread count.
#[pyclass(module = "uavirs._native", name = "VecEnv")]
pub struct PyVecEnv {
    cfg: ScenarioConfig,
    env: VecEnv,
    threads: usize,
    out: StepOut,
    actions: Vec<f32>,
    /// The observation each copy acts on next (after any automatic reset).
    current: Vec<f32>,
}

/// What one step hands to Python.
type StepTuple<'py> = (
    Bound<'py, PyArray3<f32>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<bool>>,
    Option<Bound<'py, PyArray3<f32>>>,
    Bound<'py, PyDict>,
    Option<Bound<'py, PyDict>>,
);

impl PyVecEnv {
    fn build(cfg: &ScenarioConfig, seed: u64, copies: usize) -> PyResult<VecEnv> {
        VecEnv::new(cfg, seed, copies).map_err(|e| PyValueError::new_err(e.to_string()))
    }
}

#[pymethods]
impl PyVecEnv {
    #[new]
    fn new(config_json: &str, seed: u64, copies: usize, threads: usize) -> PyResult<Self> {
        let cfg = crate::config::from_json(config_json)
            .map_err(crate::config_err)?
            .scenario;
        if copies == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        if threads == 0 {
            return Err(PyValueError::new_err("threads must be at least 1"));
        }
        let mut env = Self::build(&cfg, seed, copies)?;
        env.set_threads(threads);
        let mut current = vec![0.0; copies * env.state_dim()];
        env.observe(&mut current);
        Ok(Self {
            out: StepOut::new(&env),
            actions: vec![0.0; copies * env.agents() * env.action_dim()],
            current,
            env,
            threads,
            cfg,
        })
    }

    /// Rebuild every copy from `seed` (as the constructor does).
    fn reseed(&mut self, seed: u64) -> PyResult<()> {
        let mut env = Self::build(&self.cfg, seed, self.env.copies())?;
        env.set_threads(self.threads);
        self.env = env;
        self.env.observe(&mut self.current);
        Ok(())
    }

    /// Every copy starts a fresh episode from its own random stream (Rust `VecEnv::reset`).
    fn reset(&mut self) {
        self.env.reset();
        self.env.observe(&mut self.current);
    }

    #[getter]
    fn copies(&self) -> usize {
        self.env.copies()
    }
    #[getter]
    fn agents(&self) -> usize {
        self.env.agents()
    }
    /// Normalised action values per agent (4; 5 under `uav.action_mapping = "speed_heading"`).
    #[getter]
    fn action_dim(&self) -> usize {
        self.env.action_dim()
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.env.state_dim()
    }
    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }

    /// `[copies, agents, state_dim]`: what every agent of every copy observes now.
    fn observe<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f32>> {
        let (k, n, d) = (self.env.copies(), self.env.agents(), self.env.state_dim());
        replicate_rows(py, &self.current, k, n, d)
    }

    /// `[copies, state_dim]`: the global state of every copy (centralised critics).
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        let (k, d) = (self.env.copies(), self.env.state_dim());
        new_array(py, [k, d], |o| o.copy_from_slice(&self.current))
    }

    /// One slot in every copy. `actions`: `[copies, agents, 4]`. Returns `(obs, rewards
    /// [copies, agents], ended [copies], final_obs or None, slot metrics {name: [copies]},
    /// episode metrics {name: [copies]} or None)`. `obs` is what the copies act on next, so
    /// a copy that ended shows its new episode's start there and its last state in `final_obs`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<StepTuple<'py>> {
        let (k, n, d) = (self.env.copies(), self.env.agents(), self.env.state_dim());
        let shape = [k, n, self.env.action_dim()];
        copy_shaped(actions, &shape, "actions", &mut self.actions)?;
        check_finite(&self.actions, &shape, "action")?;
        let (env, a, out, cur) = (
            &mut self.env,
            &self.actions,
            &mut self.out,
            &mut self.current,
        );
        py.detach(move || {
            env.step(a, out)?;
            env.observe(cur);
            Ok::<_, uavirs_env::EnvError>(())
        })
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let out = &self.out;
        let obs = replicate_rows(py, &self.current, k, n, d);
        let rewards = new_array(py, [k, n], |o| o.copy_from_slice(&out.rewards));
        let ended = new_array(py, [k], |o| o.copy_from_slice(&out.episode_end));
        let any_ended = out.episode_end.iter().any(|&e| e);
        let final_obs = any_ended.then(|| replicate_rows(py, &out.next_obs, k, n, d));
        let slot = slot_arrays(py, &out.slot)?;
        let episode = any_ended
            .then(|| episode_arrays(py, &out.finished))
            .transpose()?;
        Ok((obs, rewards, ended, final_obs, slot, episode))
    }
}
