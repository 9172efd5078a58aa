//! The training thread: the only owner of the run (`uavirs_rl::training::Training`, the loop
//! `uavirs train` drives too), on a dedicated OS thread.
//!
//! Updates are CPU-bound and must not run on the async runtime. The thread alternates between
//! taking one batch from the bounded ingest queue and running one update, as the run's rate
//! limiter decides; when it stops taking batches the queue fills, the gRPC handlers stop
//! reading, and HTTP/2 flow control pushes back to the workers (docs/model.md §8: N_U updates
//! per inserted transition). Around the run it adds what a service needs: de-duplication by
//! (worker, sequence), the write-ahead log, acknowledgements, publication to every `Weights`
//! stream, metrics, and checkpoint retries.

use super::checkpoint::{self, ServiceCounters};
use super::publication::Publication;
use super::wal::{self, Record, Wal};
use crate::ServiceError;
use crate::backend::EpisodeMetrics;
use crate::state::{Admission, SharedRegistry, Stats};
use crate::wire;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot, watch};
use tonic::Status;
use uavirs_proto::v1::{Ack, TransitionBatch, WeightsUpdate};
use uavirs_rl::RlError;
use uavirs_rl::training::{Export, Training, Update};

/// One batch waiting for the training thread, with where to send its acknowledgement.
pub struct IngestItem {
    pub batch: TransitionBatch,
    /// Why the batch failed validation, if it did: it is acknowledged as refused, in order.
    pub refused: Option<String>,
    /// A reserved slot of the stream's bounded ack channel: acknowledging never blocks.
    pub ack: mpsc::OwnedPermit<Result<Ack, Status>>,
}

/// Requests from the async side.
pub enum Control {
    /// Checkpoint and stop (SIGTERM / SIGINT).
    Stop(oneshot::Sender<Result<PathBuf, ServiceError>>),
}

/// How the loop ended.
#[derive(Debug, Clone, PartialEq)]
pub enum TrainerExit {
    /// The episode budget was reached: final checkpoint and summary written.
    Finished { episodes: u64, updates: u64 },
    /// Stopped on request after a checkpoint.
    Stopped { episodes: u64, updates: u64 },
}

/// Everything the training thread owns.
pub struct TrainingThread {
    /// The learner, its schedules, the episode log and the run's counters.
    pub run: Training,
    pub stats: Arc<Stats>,
    pub registry: Arc<SharedRegistry>,
    /// Latest-wins publications, each encoded once for every `Weights` stream.
    pub weights: watch::Sender<Arc<Publication>>,
    /// The run directory (also the run's).
    pub out: PathBuf,
    /// What the service adds to the run's counters; its copies of the run's (episodes,
    /// transitions, wall time) are filled in at each checkpoint.
    pub counters: ServiceCounters,
    pub scratch: Vec<f32>,
    /// When to try again after a failed periodic checkpoint, and the back-off that led there.
    pub checkpoint_retry: Option<(Instant, Duration)>,
    /// The learner's state went non-finite with no checkpoint to roll back to: nothing it
    /// holds may be published or checkpointed any more.
    pub poisoned: bool,
    /// The write-ahead log; lock it before the registry where both are held.
    pub wal: Arc<Mutex<Wal>>,
}

/// Back-off of checkpoint retries: first, and at most.
const CHECKPOINT_RETRY_FIRST: Duration = Duration::from_secs(1);
const CHECKPOINT_RETRY_MAX: Duration = Duration::from_secs(300);
/// Attempts at the final checkpoint (1 + 2 + 4 + 8 s of back-off, inside a container's
/// 30 s stop grace period).
const FINAL_CHECKPOINT_ATTEMPTS: u32 = 5;

enum Next {
    Batch(Option<IngestItem>),
    Control(Option<Control>),
}

impl TrainingThread {
    /// Runs until the budget is reached or a stop is requested.
    pub fn run(
        mut self,
        rt: tokio::runtime::Handle,
        mut ingest: mpsc::Receiver<IngestItem>,
        mut control: mpsc::UnboundedReceiver<Control>,
    ) -> Result<TrainerExit, ServiceError> {
        self.publish()?;
        // A checkpoint of the state as started (and, on resume, as replayed from the log), so
        // every later batch has a checkpoint and a log segment to be recovered from.
        self.periodic_checkpoint();
        loop {
            if self.run.finished() {
                return self.finish();
            }
            if let Ok(c) = control.try_recv() {
                return self.stop(c);
            }
            if self.run.update_due() && self.update_once()? {
                continue;
            }
            let waiting = Instant::now();
            let next = rt.block_on(async {
                tokio::select! {
                    biased;
                    c = control.recv() => Next::Control(c),
                    b = ingest.recv() => Next::Batch(b),
                }
            });
            self.stats
                .trainer_idle_ns
                .fetch_add(waiting.elapsed().as_nanos() as u64, Ordering::Relaxed);
            match next {
                Next::Batch(Some(item)) => self.apply(item)?,
                Next::Control(Some(c)) => return self.stop(c),
                // Every sender is gone: the server is shutting down without a request.
                Next::Batch(None) | Next::Control(None) => return self.stop_quietly(),
            }
        }
    }

    fn update_once(&mut self) -> Result<bool, ServiceError> {
        match self.run.update()? {
            Update::Nothing => return Ok(false),
            Update::NonFinite => self.on_nonfinite("loss"),
            Update::Done(_) => {
                let learner = self.run.learner();
                self.stats
                    .updates
                    .store(learner.updates(), Ordering::Relaxed);
                self.stats
                    .replay_size
                    .store(learner.stored() as u64, Ordering::Relaxed);
                if self.run.publish_due() {
                    self.publish()?;
                }
            }
        }
        Ok(true)
    }

    /// Keeps a non-finite update from reaching workers or checkpoints: rolls the learner back
    /// to the last checkpoint, or (with none yet) stops publishing and checkpointing for good.
    fn on_nonfinite(&mut self, what: &str) {
        let count = self.stats.updates_nonfinite.fetch_add(1, Ordering::Relaxed) + 1;
        // A run that keeps diverging would otherwise log every update: the 1st, 2nd, 4th, ...
        let loud = count.is_power_of_two();
        if self.poisoned {
            return;
        }
        match self.run.roll_back() {
            Ok(_) => {
                // The update counter went back with the networks.
                let updates = self.run.learner().updates();
                self.stats.updates.store(updates, Ordering::Relaxed);
                if loud {
                    tracing::error!(
                        what,
                        count,
                        updates,
                        "non-finite update: rolled back to the last checkpoint"
                    );
                }
            }
            Err(e) => {
                self.poisoned = true;
                tracing::error!(what, error = %e, "non-finite update and no checkpoint to roll back to: \
                    publishing and checkpointing stop; workers keep the last good weights");
            }
        }
    }

    fn publish(&mut self) -> Result<(), ServiceError> {
        if self.poisoned {
            return Ok(());
        }
        let w = match self.run.export()? {
            Export::Weights(w) => w,
            Export::NonFinite => {
                self.on_nonfinite("weights");
                return Ok(());
            }
        };
        // Weights older than those out already (a rollback's) wait for newer ones.
        if w.version < self.weights.borrow().update.version {
            return Ok(());
        }
        self.counters.policy_version = w.version;
        self.stats
            .policy_version
            .store(w.version, Ordering::Relaxed);
        self.weights
            .send_replace(Arc::new(Publication::new(WeightsUpdate {
                version: w.version,
                algo: w.algo,
                weights: w.bytes.into(),
                shutdown: false,
                epoch: self.counters.epoch,
            })));
        Ok(())
    }

    /// Records a batch's (worker, run, sequence) in the registry; counts gaps.
    fn admit(&mut self, b: &TransitionBatch) -> Result<Admission, ServiceError> {
        let (admission, gap) = self
            .registry
            .lock()
            .map_err(|_| ServiceError::Other("registry lock poisoned".into()))?
            .admit(b.worker_id, b.run_id, b.sequence);
        if gap {
            self.stats.sequence_gaps.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(
                worker = b.worker_id,
                sequence = b.sequence,
                "sequence gap: earlier batches were lost"
            );
        }
        Ok(admission)
    }

    /// De-duplicates, logs, inserts and acknowledges one batch; counts its episodes; then
    /// checkpoints if one is due (between batches, never inside one).
    fn apply(&mut self, item: IngestItem) -> Result<(), ServiceError> {
        let b = &item.batch;
        let admission = self.admit(b)?;
        let mut ack = Ack {
            sequence: b.sequence,
            ..Ack::default()
        };
        match (admission, &item.refused) {
            (Admission::Apply, None) => {
                self.log_ahead(|w| w.append_batch(b));
                ack.inserted = self.insert(b)? as u32;
            }
            // Refused batches consume their sequence number, so the stream has no gap.
            (Admission::Apply, Some(why)) => {
                self.log_ahead(|w| w.append_refused(b));
                (ack.refused, ack.reason) = (true, why.clone());
            }
            (Admission::BadSequence, _) => {
                self.stats.batches_rejected.fetch_add(1, Ordering::Relaxed);
                ack.refused = true;
                ack.reason = format!(
                    "sequence number {} is impossible for this worker (expected about the last \
                     acknowledged + 1)",
                    b.sequence
                );
            }
            (Admission::Duplicate, _) => {
                ack.duplicate = true;
                self.counters.transitions_duplicate += u64::from(b.rows);
                self.stats
                    .transitions_duplicate
                    .fetch_add(u64::from(b.rows), Ordering::Relaxed);
            }
            // Never acknowledge what was not inserted: a superseded process learns that its
            // stream is over instead.
            (Admission::Superseded | Admission::UnknownWorker, _) => {
                item.ack.send(Err(Status::failed_precondition(
                    "this worker id now belongs to another process: register again",
                )));
                return Ok(());
            }
        }
        ack.episodes_done = self.run.episodes();
        ack.policy_version = self.counters.policy_version;
        ack.shutdown = self.run.finished();
        // The worker may have gone; its batch is applied regardless.
        item.ack.send(Ok(ack));
        let retry_due = self
            .checkpoint_retry
            .is_some_and(|(at, _)| Instant::now() >= at);
        if self.run.take_checkpoint_due() || retry_due {
            self.periodic_checkpoint();
        }
        Ok(())
    }

    /// Writes to the log before the acknowledgement. A log that cannot be written (disk full)
    /// is counted and reported, and training goes on: what it failed to hold is then as safe
    /// as in a run without a log, i.e. until the next checkpoint.
    fn log_ahead(&mut self, write: impl FnOnce(&mut Wal) -> Result<(), ServiceError>) {
        let result = match self.wal.lock() {
            Ok(mut w) => {
                let r = write(&mut w);
                self.stats.wal_bytes.store(w.bytes(), Ordering::Relaxed);
                r
            }
            Err(_) => Err(ServiceError::Other("write-ahead log lock poisoned".into())),
        };
        if let Err(e) = result {
            let failures = self.stats.wal_failures.fetch_add(1, Ordering::Relaxed);
            if failures.is_multiple_of(1000) {
                tracing::error!(error = %e, failures = failures + 1, "write-ahead log append failed; \
                    batches since the last checkpoint are not durable until it works again");
            }
        }
    }

    /// Re-applies the log written since the checkpoint this process resumed from.
    pub fn replay_log(&mut self) -> Result<(), ServiceError> {
        let from = self.counters.wal_segment;
        let out = self.out.clone();
        let (episodes, inserted) = (self.run.episodes(), self.run.inserted());
        let seen = wal::replay(&out, from, |record| self.redo(record))?;
        // The start-up checkpoint follows at once and covers what was replayed. The networks
        // are the checkpoint's; the replayed rows do not owe updates (as on any resume, the
        // replay ratio counts from this process's first ready point).
        self.run.take_checkpoint_due();
        self.run.restart_schedules();
        self.stats
            .wal_records_replayed
            .store(seen.records, Ordering::Relaxed);
        if seen.records > 0 {
            tracing::info!(
                records = seen.records,
                episodes = self.run.episodes() - episodes,
                transitions = self.run.inserted() - inserted,
                "replayed the write-ahead log"
            );
        }
        Ok(())
    }

    /// Applies one logged change again, without acknowledging anything.
    fn redo(&mut self, record: Record) -> Result<(), ServiceError> {
        match record {
            Record::Register(r) => {
                // A name logged as registered was valid then; live streams are none now.
                let _ = self
                    .registry
                    .lock()
                    .map_err(|_| ServiceError::Other("registry lock poisoned".into()))?
                    .register(&r.name, r.envs, r.run_id);
            }
            // What the checkpoint already holds is admitted as a duplicate and skipped.
            Record::Batch(b) => {
                if self.admit(&b)? == Admission::Apply {
                    self.insert(&b)?;
                }
            }
            Record::Refused(b) => {
                self.admit(&b)?;
            }
        }
        Ok(())
    }

    fn insert(&mut self, b: &TransitionBatch) -> Result<usize, ServiceError> {
        wire::decode_f32(&b.payload, &mut self.scratch);
        let kept = self.run.insert(&self.scratch, b.policy_version)?;
        self.stats
            .policy_lag
            .store(self.run.policy_lag(), Ordering::Relaxed);
        let stale = (b.rows as usize).saturating_sub(kept) as u64;
        self.counters.transitions_stale += stale;
        self.stats
            .transitions_ingested
            .fetch_add(kept as u64, Ordering::Relaxed);
        self.stats
            .transitions_stale
            .fetch_add(stale, Ordering::Relaxed);
        self.stats
            .replay_size
            .store(self.run.learner().stored() as u64, Ordering::Relaxed);
        for e in &b.episodes {
            self.episode(&wire::metrics(e));
        }
        Ok(kept)
    }

    fn episode(&mut self, m: &EpisodeMetrics) {
        let Some(logged) = self.run.episode(m) else {
            return;
        };
        self.note_log_write(logged.written);
        let s = &self.stats;
        s.episodes.store(self.run.episodes(), Ordering::Relaxed);
        s.last_secrecy_rate.set(m.secrecy_rate);
        s.last_max_sll_db.set(m.max_sll_db);
        s.last_energy_j.set(m.energy_j);
        s.last_mean_reward.set(m.mean_reward);
    }

    /// A full disk must not end the run: the line waits in memory and is counted.
    fn note_log_write(&mut self, result: Result<(), RlError>) {
        let pending = self.run.log_pending() as u64;
        self.stats
            .log_lines_pending
            .store(pending, Ordering::Relaxed);
        if let Err(e) = result {
            let failures = self
                .stats
                .log_write_failures
                .fetch_add(1, Ordering::Relaxed);
            if failures == 0 || pending == 1 {
                tracing::error!(error = %e, pending, "metrics.jsonl append failed; lines kept in memory");
            }
        }
    }

    /// A checkpoint between batches whose failure (disk full, I/O error) is retried with
    /// back-off while training goes on.
    fn periodic_checkpoint(&mut self) {
        match self.checkpoint() {
            Ok(_) => {
                if self.checkpoint_retry.take().is_some() {
                    tracing::info!("checkpoint written after earlier failures");
                }
            }
            Err(e) => {
                self.stats
                    .checkpoint_failures
                    .fetch_add(1, Ordering::Relaxed);
                let backoff = self
                    .checkpoint_retry
                    .map_or(CHECKPOINT_RETRY_FIRST, |(_, b)| {
                        (b * 2).min(CHECKPOINT_RETRY_MAX)
                    });
                self.checkpoint_retry = Some((Instant::now() + backoff, backoff));
                tracing::error!(error = %e, retry_in_s = backoff.as_secs(), "checkpoint failed; training goes on");
            }
        }
    }

    /// The last checkpoint of a process: retried a few times, since nothing comes after it.
    fn final_checkpoint(&mut self) -> Result<PathBuf, ServiceError> {
        let mut backoff = CHECKPOINT_RETRY_FIRST;
        let mut attempt = 1;
        loop {
            match self.checkpoint() {
                Ok(dir) => return Ok(dir),
                Err(e) if attempt < FINAL_CHECKPOINT_ATTEMPTS && !self.poisoned => {
                    self.stats
                        .checkpoint_failures
                        .fetch_add(1, Ordering::Relaxed);
                    tracing::error!(error = %e, attempt, retry_in_s = backoff.as_secs(), "final checkpoint failed");
                    std::thread::sleep(backoff);
                    backoff *= 2;
                    attempt += 1;
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Writes the checkpoint with the counters as of now.
    pub fn checkpoint(&mut self) -> Result<PathBuf, ServiceError> {
        if self.poisoned {
            return Err(ServiceError::Checkpoint(
                "the learner's state is non-finite: the last good checkpoint is kept".into(),
            ));
        }
        // Lines logged before the checkpoint must be on disk with it: resume keeps exactly the
        // first `episodes` lines. A log still failing does not stop the checkpoint.
        let flushed = self.run.flush_log();
        self.note_log_write(flushed);
        let mut c = self.counters.clone();
        c.config_hash = self.run.config().hash();
        (c.registry, c.wal_segment) = self.snapshot_registry()?;
        let written = checkpoint::write(&mut self.run, &mut c);
        if let Err(ServiceError::Rl(RlError::NonFinite(_))) = &written {
            // The checkpoint in place is the last good state: go back to it.
            self.on_nonfinite("checkpoint");
        }
        let dir = written?;
        self.counters.wal_segment = c.wal_segment;
        // The checkpoint in place covers the older segments (and `checkpoint.old/` is gone).
        match self.wal.lock() {
            Ok(mut w) => {
                if let Err(e) = w.prune(c.wal_segment) {
                    tracing::warn!(error = %e, "could not delete write-ahead log segments the checkpoint covers");
                }
                self.stats.wal_bytes.store(w.bytes(), Ordering::Relaxed);
            }
            Err(_) => tracing::warn!("write-ahead log lock poisoned"),
        }
        tracing::info!(episodes = c.episodes, updates = c.updates, dir = %dir.display(), "checkpoint written");
        Ok(dir)
    }

    /// The registry and the log segment a checkpoint taken now covers up to, read together:
    /// a registration is logged under the log's lock, so it is either in this copy of the
    /// registry or in the new segment, never lost between the two.
    fn snapshot_registry(&mut self) -> Result<(crate::state::Registry, u64), ServiceError> {
        let mut wal = self
            .wal
            .lock()
            .map_err(|_| ServiceError::Other("write-ahead log lock poisoned".into()))?;
        let registry = self
            .registry
            .lock()
            .map_err(|_| ServiceError::Other("registry lock poisoned".into()))?
            .clone();
        let segment = wal.rotate()?;
        Ok((registry, segment))
    }

    fn finish(mut self) -> Result<TrainerExit, ServiceError> {
        self.final_checkpoint()?;
        let summary = self.run.write_summary()?;
        self.tell_workers_to_stop();
        tracing::info!(
            episodes = summary.episodes,
            updates = summary.updates,
            "episode budget reached"
        );
        Ok(TrainerExit::Finished {
            episodes: summary.episodes,
            updates: summary.updates,
        })
    }

    fn tell_workers_to_stop(&self) {
        self.stats.done.store(true, Ordering::Relaxed);
        let last = self.weights.borrow().clone();
        self.weights
            .send_replace(Arc::new(Publication::new(WeightsUpdate {
                shutdown: true,
                ..last.update.clone()
            })));
    }

    fn stop(mut self, c: Control) -> Result<TrainerExit, ServiceError> {
        let Control::Stop(reply) = c;
        let result = self.final_checkpoint();
        let failed = result.as_ref().err().map(ToString::to_string);
        let _ = reply.send(result);
        if let Some(e) = failed {
            return Err(ServiceError::Checkpoint(e));
        }
        Ok(TrainerExit::Stopped {
            episodes: self.run.episodes(),
            updates: self.run.learner().updates(),
        })
    }

    fn stop_quietly(mut self) -> Result<TrainerExit, ServiceError> {
        self.final_checkpoint()?;
        Ok(TrainerExit::Stopped {
            episodes: self.run.episodes(),
            updates: self.run.learner().updates(),
        })
    }
}
