//! The learner of the baselines with nothing to learn (`random`, `heuristic`): stores
//! nothing, updates nothing, counts what it is fed.

use std::path::Path;

use crate::RlError;
use crate::api::{Learner, PolicyWeights, TransitionLayout, UpdateStats};
use crate::config::{Algo, RunConfig};

pub struct NoLearner {
    algo: Algo,
    layout: TransitionLayout,
    inserted: u64,
}

impl NoLearner {
    pub fn new(cfg: &RunConfig, layout: TransitionLayout) -> Result<Self, RlError> {
        Ok(Self {
            algo: cfg.train.algo,
            layout,
            inserted: 0,
        })
    }
}

impl Learner for NoLearner {
    fn layout(&self) -> TransitionLayout {
        self.layout
    }
    fn on_policy(&self) -> bool {
        false
    }
    fn insert(&mut self, rows: &[f32], _policy_version: u64) -> Result<usize, RlError> {
        let w = self.layout.width();
        if !rows.len().is_multiple_of(w) {
            return Err(RlError::Shape(format!(
                "{} values is not a multiple of {w}",
                rows.len()
            )));
        }
        self.inserted += (rows.len() / w) as u64;
        Ok(rows.len() / w)
    }
    fn stored(&self) -> usize {
        0
    }
    /// Never ready: there is nothing to update.
    fn ready(&self) -> bool {
        false
    }
    fn update(&mut self) -> Result<Option<UpdateStats>, RlError> {
        Ok(None)
    }
    fn updates(&self) -> u64 {
        0
    }
    fn export_policy(&self) -> Result<PolicyWeights, RlError> {
        Ok(PolicyWeights {
            version: 0,
            algo: self.algo.name().to_string(),
            bytes: Vec::new(),
        })
    }
    fn save(&self, dir: &Path, _with_replay: bool) -> Result<(), RlError> {
        std::fs::create_dir_all(dir)?;
        crate::checkpoint::write_counters(dir, self.algo, 0, self.inserted)
    }
    fn load(&mut self, dir: &Path) -> Result<(), RlError> {
        let c = crate::checkpoint::read_counters(dir)?;
        if c.algo != self.algo.name() {
            return Err(RlError::Checkpoint {
                path: dir.display().to_string(),
                reason: format!("checkpoint is for '{}', not '{}'", c.algo, self.algo),
            });
        }
        self.inserted = c.inserted;
        Ok(())
    }
}
