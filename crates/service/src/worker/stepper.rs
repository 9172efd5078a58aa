//! The worker's stepping thread: K environment copies and the actor, batch by batch, with
//! new weights swapped in only between batches (so a batch has one policy version).

use super::Outgoing;
use crate::ServiceError;
use crate::backend::{RolloutEnv, RolloutStep};
use crate::wire;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use tokio::sync::{mpsc, watch};
use uavirs_proto::v1::{EpisodeReport, WeightsUpdate};
use uavirs_rl::api::{ActMode, Policy, PolicyWeights, TransitionLayout};
use uavirs_rl::nstep::NStep;
use uavirs_rl::trainer::{RowParts, pack_row_parts};

/// Shared between the network loop and the stepping thread.
pub(super) struct SharedProgress {
    /// Episodes the learner has counted (for the training progress ζ = n / N_E).
    pub(super) episodes: AtomicU64,
    pub(super) budget: u64,
    pub(super) stop: AtomicBool,
}

/// The stepping thread's state.
pub(super) struct Stepper {
    pub(super) env: Box<dyn RolloutEnv>,
    pub(super) policy: Box<dyn Policy>,
    pub(super) layout: TransitionLayout,
    pub(super) batch_slots: usize,
    pub(super) weights: watch::Receiver<Option<Arc<WeightsUpdate>>>,
    pub(super) shared: Arc<SharedProgress>,
    pub(super) outbox: mpsc::Sender<Outgoing>,
    pub(super) buf: Buffers,
    /// Turns each slot's one-step rows into `train.n_step`-step rows. A window may span two
    /// batches, so a row's actions can be up to n − 1 slots older than its batch's version.
    pub(super) nstep: NStep,
    /// Epoch of the learner that published the loaded weights.
    pub(super) epoch: u64,
}

/// One slot's arrays for K copies, allocated once.
pub(super) struct Buffers {
    obs: Vec<f32>,
    actions: Vec<f32>,
    logp: Vec<f32>,
    /// The K packed rows.
    rows: Vec<f32>,
    step: RolloutStep,
}

impl Buffers {
    pub(super) fn new(layout: TransitionLayout, k: usize) -> Self {
        Self {
            obs: vec![0.0; k * layout.state_dim],
            actions: vec![0.0; k * layout.agents * layout.action_dim],
            logp: vec![0.0; k * layout.agents],
            rows: vec![0.0; k * layout.width()],
            step: RolloutStep::new(layout, k),
        }
    }
}

impl Stepper {
    pub(super) fn run(mut self) -> Result<(), ServiceError> {
        while !self.shared.stop.load(Ordering::Relaxed) {
            self.swap_weights();
            let k = self.env.copies();
            let mut payload = Vec::with_capacity(self.batch_slots * k * self.layout.width() * 4);
            let mut episodes = Vec::new();
            for _ in 0..self.batch_slots {
                self.step_slot(&mut payload, &mut episodes)?;
            }
            let rows = payload.len() / (self.layout.width() * 4);
            if rows == 0 {
                // n-step windows still filling (a batch shorter than n slots at an episode's
                // start): no row, and so no episode end, to send.
                continue;
            }
            let batch = Outgoing {
                policy_version: self.policy.version(),
                rows: rows as u32,
                payload: payload.into(),
                episodes,
            };
            // Blocks while the outbox is full: backpressure from the learner reaches the env.
            if self.outbox.blocking_send(batch).is_err() {
                break;
            }
        }
        Ok(())
    }

    /// Loads the newest weights, between batches only, so a batch has one policy version.
    fn swap_weights(&mut self) {
        if !self.weights.has_changed().unwrap_or(false) {
            return;
        }
        let Some(w) = self.weights.borrow_and_update().clone() else {
            return;
        };
        // A resumed learner (a newer epoch) restarts its versions from its checkpoint: its
        // weights replace ours even when their version number is lower.
        if (w.epoch, w.version) <= (self.epoch, self.policy.version()) {
            return;
        }
        let weights = PolicyWeights {
            version: w.version,
            algo: w.algo.clone(),
            bytes: w.weights.to_vec(),
        };
        match self.policy.load(&weights) {
            Ok(()) => {
                self.epoch = w.epoch;
                tracing::info!(version = w.version, epoch = w.epoch, "applied weights");
            }
            Err(e) => tracing::error!(version = w.version, error = %e, "weights rejected"),
        }
    }

    /// One slot of all K copies, appended as K rows in copy order.
    fn step_slot(
        &mut self,
        payload: &mut Vec<u8>,
        episodes: &mut Vec<EpisodeReport>,
    ) -> Result<(), ServiceError> {
        let l = self.layout;
        let k = self.env.copies();
        let done = self.shared.episodes.load(Ordering::Relaxed) as f32;
        let progress = (done / self.shared.budget as f32).clamp(0.0, 1.0);
        let b = &mut self.buf;
        self.env.observe(&mut b.obs);
        // The policy acts uniformly at version 0 for off-policy algorithms (the warm-up) and
        // from its initial actor for MAPPO, whose importance ratio needs true log-probs.
        self.policy.act(
            &b.obs,
            k,
            ActMode::Explore { progress },
            &mut b.actions,
            &mut b.logp,
        )?;
        self.env.step(&b.actions, &mut b.step)?;
        let parts = RowParts {
            obs: &b.obs,
            actions: &b.actions,
            rewards: &b.step.rewards,
            next_obs: &b.step.next_obs,
            episode_end: &b.step.episode_end,
            logp: &b.logp,
            progress,
        };
        pack_row_parts(l, &parts, &mut b.rows);
        wire::encode_f32(self.nstep.push(&b.rows), payload);
        episodes.extend(b.step.finished.iter().map(wire::report));
        Ok(())
    }
}
