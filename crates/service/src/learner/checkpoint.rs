//! Checkpoints: the run's (`uavirs_rl::training::Training::checkpoint`, swapped in atomically
//! and only when finite) plus the service counters; resume accepts `checkpoint/` or
//! `checkpoint.old/`.

use crate::ServiceError;
use crate::state::Registry;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use uavirs_rl::RlError;
use uavirs_rl::config::RunConfig;
use uavirs_rl::run_dir;
use uavirs_rl::training::Training;

/// Service counters persisted beside the networks.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct ServiceCounters {
    pub episodes: u64,
    pub updates: u64,
    pub transitions_inserted: u64,
    pub transitions_duplicate: u64,
    pub transitions_stale: u64,
    pub policy_version: u64,
    pub wall_s: f64,
    pub config_hash: u64,
    pub registry: Registry,
    /// Random at the run's start, kept across resumes (see `RegisterReply.run_uid`).
    pub run_uid: u64,
    /// Learner processes that have served this run, this one included.
    pub epoch: u64,
    /// The first write-ahead log segment this checkpoint does not cover (see `wal`).
    pub wal_segment: u64,
}

/// A checkpoint found on disk.
pub struct Found {
    pub dir: PathBuf,
    pub config: RunConfig,
    pub counters: ServiceCounters,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ServiceError + '_ {
    move |e| ServiceError::io(path, e)
}

/// Writes the run's checkpoint (`uavirs_rl::training::Training::checkpoint`: the learner's
/// files, the run's counters and config, atomic and only when finite) with the service
/// counters merged into its `counters.json`; `counters` gets the run's counters as written.
pub fn write(run: &mut Training, counters: &mut ServiceCounters) -> Result<PathBuf, ServiceError> {
    let dir = run.checkpoint(|tmp, written| {
        counters.episodes = written.episodes;
        counters.updates = written.updates;
        counters.transitions_inserted = written.inserted;
        counters.wall_s = written.wall_s;
        write_counters(&tmp.join(uavirs_rl::checkpoint::COUNTERS_FILE), counters)
    })?;
    Ok(dir)
}

/// Whether `path` holds something that looks like a checkpoint ([`find`] checks it).
pub fn exists(path: &Path) -> bool {
    !candidates(path).is_empty()
}

/// Merges the service counters into the `counters.json` the learner may have written (the
/// learner's own fields, e.g. `algo` and `inserted`, stay; shared names such as `episodes`
/// mean the same thing), so both `Learner::load` and [`find`] read the one file.
fn write_counters(path: &Path, counters: &ServiceCounters) -> Result<(), RlError> {
    let bad = |e: serde_json::Error| RlError::Checkpoint {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let mut merged = match std::fs::read_to_string(path) {
        Ok(text) => match serde_json::from_str::<serde_json::Value>(&text).map_err(bad)? {
            serde_json::Value::Object(m) => m,
            _ => serde_json::Map::new(),
        },
        Err(_) => serde_json::Map::new(),
    };
    if let serde_json::Value::Object(ours) = serde_json::to_value(counters).map_err(bad)? {
        merged.extend(ours);
    }
    uavirs_rl::checkpoint::write_json(path, &merged)
}

/// Finds the checkpoint of `path`: a run directory (its `checkpoint/`, else
/// `checkpoint.old/`) or a checkpoint directory itself.
pub fn find(path: &Path) -> Result<Found, ServiceError> {
    let mut reasons = Vec::new();
    for dir in candidates(path) {
        match read(&dir) {
            Ok(found) => return Ok(found),
            Err(e) => reasons.push(e.to_string()),
        }
    }
    Err(ServiceError::Checkpoint(format!(
        "no usable checkpoint in {} or its checkpoint/ or checkpoint.old/ directory: {}",
        path.display(),
        reasons.join("; ")
    )))
}

/// Where a checkpoint of run directory `path` may be, best first: the current one, the
/// previous one (a crash mid-swap leaves only it), or `path` itself.
pub fn candidates(path: &Path) -> Vec<PathBuf> {
    uavirs_rl::checkpoint::candidates(path)
}

/// Reads and checks the checkpoint in `dir` (counters and config must parse).
pub fn read(dir: &Path) -> Result<Found, ServiceError> {
    let counters_path = dir.join(uavirs_rl::checkpoint::COUNTERS_FILE);
    let text = std::fs::read_to_string(&counters_path).map_err(io(&counters_path))?;
    let mut counters: ServiceCounters = serde_json::from_str(&text)
        .map_err(|e| ServiceError::Checkpoint(format!("{}: {e}", counters_path.display())))?;
    counters.registry.reindex();
    let cfg_path = dir.join(run_dir::CONFIG_FILE);
    let cfg_text = std::fs::read_to_string(&cfg_path).map_err(io(&cfg_path))?;
    let config = RunConfig::from_toml_str(&cfg_text)?;
    Ok(Found {
        dir: dir.to_path_buf(),
        config,
        counters,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stand_in::{StandIn, StandInLearner};
    use uavirs_rl::api::Learner;
    use uavirs_rl::training::TrainingOptions;

    fn run_of(dir: &Path, learner: Box<dyn Learner>) -> Training {
        let opts = TrainingOptions {
            out: Some(dir.to_path_buf()),
            ..TrainingOptions::default()
        };
        let start = uavirs_rl::checkpoint::Counters::default();
        Training::new(RunConfig::default(), learner, &start, opts).unwrap()
    }

    fn episodes(run: &mut Training, n: usize) {
        for _ in 0..n {
            run.episode(&Default::default()).unwrap().written.unwrap();
        }
    }

    #[test]
    fn write_twice_then_find() {
        let dir = std::env::temp_dir().join(format!("uavirs-ckpt-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = RunConfig::default();
        let learner = StandInLearner::new(&cfg, StandIn::default().layout(), 4);
        let mut run = run_of(&dir, Box::new(learner));
        let mut counters = ServiceCounters::default();
        counters.registry.register("w", 2, 1).unwrap();
        episodes(&mut run, 3);
        write(&mut run, &mut counters).unwrap();
        episodes(&mut run, 2);
        write(&mut run, &mut counters).unwrap();
        let found = find(&dir).unwrap();
        assert_eq!(found.counters.episodes, 5);
        assert_eq!(found.counters.registry, counters.registry);
        assert_eq!(found.config, cfg);
        assert!(!dir.join("checkpoint.tmp").exists() && !dir.join("checkpoint.old").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The stand-in learner, whose saved state holds a NaN.
    struct NanState(StandInLearner);

    impl Learner for NanState {
        fn layout(&self) -> uavirs_rl::api::TransitionLayout {
            self.0.layout()
        }
        fn on_policy(&self) -> bool {
            false
        }
        fn insert(&mut self, rows: &[f32], version: u64) -> Result<usize, RlError> {
            self.0.insert(rows, version)
        }
        fn stored(&self) -> usize {
            self.0.stored()
        }
        fn ready(&self) -> bool {
            false
        }
        fn update(&mut self) -> Result<Option<uavirs_rl::api::UpdateStats>, RlError> {
            Ok(None)
        }
        fn updates(&self) -> u64 {
            self.0.updates()
        }
        fn export_policy(&self) -> Result<uavirs_rl::api::PolicyWeights, RlError> {
            self.0.export_policy()
        }
        fn save(&self, dir: &Path, with_replay: bool) -> Result<(), RlError> {
            self.0.save(dir, with_replay)?;
            let bytes = uavirs_rl::checkpoint::flat_to_safetensors(&[("w", vec![1.0, f32::NAN])])?;
            std::fs::write(dir.join("actor.safetensors"), bytes)?;
            Ok(())
        }
        fn load(&mut self, dir: &Path) -> Result<(), RlError> {
            self.0.load(dir)
        }
    }

    #[test]
    fn a_non_finite_state_never_replaces_the_checkpoint() {
        let dir = std::env::temp_dir().join(format!("uavirs-ckpt-nan-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = RunConfig::default();
        let good = StandInLearner::new(&cfg, StandIn::default().layout(), 4);
        let mut counters = ServiceCounters::default();
        let mut run = run_of(&dir, Box::new(good));
        episodes(&mut run, 3);
        write(&mut run, &mut counters).unwrap();
        let bad = NanState(StandInLearner::new(&cfg, StandIn::default().layout(), 4));
        let mut run = run_of(&dir, Box::new(bad));
        episodes(&mut run, 5);
        let err = write(&mut run, &mut counters).unwrap_err();
        assert!(
            matches!(&err, ServiceError::Rl(RlError::NonFinite(f)) if f == "actor.safetensors"),
            "{err}"
        );
        assert_eq!(find(&dir).unwrap().counters.episodes, 3);
        assert!(!dir.join("checkpoint.tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
