//! Learning for uavirs: networks, replay, and the multi-agent algorithms of docs/model.md §8.
//!
//! The crate knows nothing of networking. Its boundary is [`api`]: a [`api::Learner`] eats
//! packed joint transitions and produces [`api::PolicyWeights`]; a [`api::Policy`] turns
//! observations into actions. The single-process trainer and the distributed learner service
//! drive exactly these two traits, so every algorithm is written once. Build them with
//! [`make_learner`] and [`make_policy`].

pub mod api;
pub mod bench;
pub mod checkpoint;
#[cfg(test)]
mod classic_tests;
pub mod config;
pub mod critic_check;
mod error;
pub mod es;
pub mod evaluation;
pub(crate) mod fused;
pub(crate) mod gae;
pub(crate) mod mappo;
pub(crate) mod nets;
pub mod nstep;
pub(crate) mod offpolicy;
pub(crate) mod optim;
pub mod policy;
pub(crate) mod random;
pub(crate) mod replay;
pub mod run_dir;
pub mod schedule;
pub(crate) mod tanh_gaussian;
pub mod trainer;
pub mod training;

pub use error::RlError;
/// Where the time of a fused update goes (`uavirs bench update --phases`).
pub use fused::PhaseTimes;
/// Which GEMM path `train.precision = "bf16"` takes on this CPU.
pub use fused::bf16::{Backend as Bf16Backend, backend as bf16_backend};

use api::{Learner, Policy, TransitionLayout};
use config::{Algo, RunConfig};

/// The learner of `cfg.train.algo`.
pub fn make_learner(
    cfg: &RunConfig,
    layout: TransitionLayout,
) -> Result<Box<dyn Learner>, RlError> {
    cfg.train.validate()?;
    Ok(match cfg.train.algo {
        Algo::Hmca | Algo::Masac | Algo::Maddpg | Algo::Sal => {
            Box::new(offpolicy::OffPolicyLearner::new(cfg, layout)?)
        }
        Algo::Mappo => Box::new(mappo::MappoLearner::new(cfg, layout)?),
        Algo::Random | Algo::Heuristic => Box::new(random::NoLearner::new(cfg, layout)?),
        Algo::Es => Box::new(es::EsLearner::new(cfg, layout)?),
    })
}

/// The rollout policy of `cfg.train.algo` (version 0: untrained).
pub fn make_policy(cfg: &RunConfig, layout: TransitionLayout) -> Result<Box<dyn Policy>, RlError> {
    cfg.train.validate()?;
    Ok(match cfg.train.algo {
        Algo::Random => Box::new(policy::RandomPolicy::new(cfg, layout)),
        Algo::Heuristic => Box::new(policy::HeuristicPolicy::new(cfg, layout)),
        _ => Box::new(policy::ActorPolicy::new(cfg, layout)?),
    })
}

/// The transition layout of a scenario.
pub fn layout_of(scenario: &uavirs_env::ScenarioConfig) -> TransitionLayout {
    TransitionLayout {
        state_dim: scenario.state_dim(),
        agents: scenario.num_uavs(),
        action_dim: scenario.action_dim(),
    }
}

/// Keep freed tensor buffers in the process heap instead of returning them to the OS.
///
/// candle allocates fresh multi-megabyte buffers for every activation and gradient of an
/// update. With glibc's defaults those above the mmap threshold are mmapped and unmapped each
/// time, so every update pays page faults and zeroing for memory it just freed (profiled:
/// ~15 % of an update). Raising the mmap and trim thresholds lets malloc reuse them. Safe to
/// call more than once; a no-op off glibc.
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        unsafe extern "C" {
            fn mallopt(param: std::ffi::c_int, value: std::ffi::c_int) -> std::ffi::c_int;
        }
        const M_TRIM_THRESHOLD: std::ffi::c_int = -1;
        const M_MMAP_THRESHOLD: std::ffi::c_int = -3;
        // SAFETY: mallopt only changes allocator tuning parameters.
        unsafe {
            mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024);
            mallopt(M_TRIM_THRESHOLD, 1 << 30);
        }
    }
}
