//! MAPPO checkpoints: the networks, both Adam states and the held rollout as safetensors,
//! the counters, RNG position and return statistics as JSON.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::state::{DropCounts, ValueNorm};
use super::{ALGO, MappoLearner};
use crate::RlError;
use crate::api::TransitionLayout;
use crate::checkpoint::{flat_from_safetensors, flat_to_safetensors, write_counters};
use crate::config::Algo;

/// Counters persisted beside the networks.
#[derive(Debug, Serialize, Deserialize)]
struct SavedState {
    algo: String,
    layout: TransitionLayout,
    updates: u64,
    inserted: u64,
    dropped: DropCounts,
    rng_seed: [u8; 32],
    /// `u128` as a decimal string (JSON numbers are not 128-bit safe).
    rng_word_pos: String,
    value_clip: Option<f32>,
    /// Absent in checkpoints written before value normalisation (then: fresh statistics).
    #[serde(default)]
    value_norm: Option<ValueNorm>,
}

const STATE_FILE: &str = "mappo.state.json";
const ACTOR_FILE: &str = "mappo.actor.safetensors";
const VALUE_FILE: &str = "mappo.value.safetensors";
const OPTIM_FILE: &str = "mappo.optim.safetensors";
const ROLLOUT_FILE: &str = "mappo.rollout.safetensors";

impl MappoLearner {
    pub(super) fn save_to(&self, dir: &Path, with_replay: bool) -> Result<(), RlError> {
        std::fs::create_dir_all(dir)?;
        std::fs::write(dir.join(ACTOR_FILE), self.actor.to_safetensors(None)?)?;
        std::fs::write(dir.join(VALUE_FILE), self.value.to_safetensors(None)?)?;
        let optim = [
            ("actor_adam", self.actor_opt.to_flat()),
            ("value_adam", self.value_opt.to_flat()),
        ];
        std::fs::write(dir.join(OPTIM_FILE), flat_to_safetensors(&optim)?)?;
        let rollout_path = dir.join(ROLLOUT_FILE);
        if with_replay && self.rollout.len() > 0 {
            let rows = [("rows", self.rollout.rows.clone())];
            std::fs::write(&rollout_path, flat_to_safetensors(&rows)?)?;
        } else if rollout_path.exists() {
            // A stale rollout from an earlier save must not be resurrected by `load`.
            std::fs::remove_file(&rollout_path)?;
        }
        // The trainer reads (and extends) the counters every learner writes.
        write_counters(dir, Algo::Mappo, self.updates, self.inserted)?;
        self.save_state(dir)
    }

    pub(super) fn load_from(&mut self, dir: &Path) -> Result<(), RlError> {
        self.load_state(dir)?;
        self.actor
            .load_safetensors(&std::fs::read(dir.join(ACTOR_FILE))?)?;
        self.value
            .load_safetensors(&std::fs::read(dir.join(VALUE_FILE))?)?;
        let optim = flat_from_safetensors(&std::fs::read(dir.join(OPTIM_FILE))?)?;
        for (name, opt) in [
            ("actor_adam", &mut self.actor_opt),
            ("value_adam", &mut self.value_opt),
        ] {
            let flat = flat_named(&optim, name)
                .ok_or_else(|| checkpoint(dir, format!("{OPTIM_FILE} lacks {name}")))?;
            opt.load_flat(flat)?;
        }
        self.rollout.clear();
        let rollout_path = dir.join(ROLLOUT_FILE);
        if rollout_path.exists() {
            let saved = flat_from_safetensors(&std::fs::read(&rollout_path)?)?;
            let rows = flat_named(&saved, "rows")
                .ok_or_else(|| checkpoint(dir, format!("{ROLLOUT_FILE} lacks rows")))?;
            if !rows.len().is_multiple_of(self.layout.width()) {
                return Err(checkpoint(dir, "rollout rows do not match the layout"));
            }
            for row in rows.chunks_exact(self.layout.width()) {
                self.rollout.push(row);
            }
        }
        Ok(())
    }

    fn save_state(&self, dir: &Path) -> Result<(), RlError> {
        let state = SavedState {
            algo: ALGO.into(),
            layout: self.layout,
            updates: self.updates,
            inserted: self.inserted,
            dropped: self.dropped,
            rng_seed: self.rng.get_seed(),
            rng_word_pos: self.rng.get_word_pos().to_string(),
            value_clip: self.value_clip,
            value_norm: Some(self.value_norm.clone()),
        };
        let json = serde_json::to_string_pretty(&state).map_err(|e| checkpoint(dir, e))?;
        std::fs::write(dir.join(STATE_FILE), json)?;
        Ok(())
    }

    fn load_state(&mut self, dir: &Path) -> Result<(), RlError> {
        let text = std::fs::read_to_string(dir.join(STATE_FILE))?;
        let state: SavedState = serde_json::from_str(&text).map_err(|e| checkpoint(dir, e))?;
        if state.algo != ALGO || state.layout != self.layout {
            return Err(checkpoint(
                dir,
                format!(
                    "holds {} with layout {:?}, this learner is {ALGO} with {:?}",
                    state.algo, state.layout, self.layout
                ),
            ));
        }
        let word_pos: u128 = state
            .rng_word_pos
            .parse()
            .map_err(|e| checkpoint(dir, format!("rng_word_pos: {e}")))?;
        self.updates = state.updates;
        self.inserted = state.inserted;
        self.dropped = state.dropped;
        self.value_clip = state.value_clip;
        self.value_norm = match state.value_norm {
            Some(v) if v.mean.len() == self.layout.agents && v.mean_sq.len() == v.mean.len() => v,
            Some(_) => return Err(checkpoint(dir, "value_norm does not match the layout")),
            None => ValueNorm::new(self.layout.agents),
        };
        self.rng = ChaCha8Rng::from_seed(state.rng_seed);
        self.rng.set_word_pos(word_pos);
        Ok(())
    }
}

fn checkpoint(dir: &Path, reason: impl std::fmt::Display) -> RlError {
    RlError::Checkpoint {
        path: dir.display().to_string(),
        reason: reason.to_string(),
    }
}

fn flat_named<'a>(items: &'a [(String, Vec<f32>)], name: &str) -> Option<&'a [f32]> {
    items
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, v)| v.as_slice())
}
