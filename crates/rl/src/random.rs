//! The `random` baseline's learner: stores nothing, learns nothing, counts what it is fed.

use std::path::Path;

use crate::RlError;
use crate::api::{Learner, PolicyWeights, TransitionLayout, UpdateStats};
use crate::config::{Algo, RunConfig};

pub struct RandomLearner {
    layout: TransitionLayout,
    inserted: u64,
}

impl RandomLearner {
    pub fn new(_cfg: &RunConfig, layout: TransitionLayout) -> Result<Self, RlError> {
        Ok(Self {
            layout,
            inserted: 0,
        })
    }
}

impl Learner for RandomLearner {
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
            algo: Algo::Random.name().to_string(),
            bytes: Vec::new(),
        })
    }
    fn save(&self, dir: &Path, _with_replay: bool) -> Result<(), RlError> {
        std::fs::create_dir_all(dir)?;
        crate::checkpoint::write_counters(dir, Algo::Random, 0, self.inserted)
    }
    fn load(&mut self, dir: &Path) -> Result<(), RlError> {
        let c = crate::checkpoint::read_counters(dir)?;
        if c.algo != Algo::Random.name() {
            return Err(RlError::Checkpoint {
                path: dir.display().to_string(),
                reason: format!("checkpoint is for '{}', not 'random'", c.algo),
            });
        }
        self.inserted = c.inserted;
        Ok(())
    }
}
