//! State shared between the gRPC handlers, the training thread and the metrics endpoint.
//!
//! Counters are atomics (read without locks by `/metrics` and `Status`); the worker registry
//! sits behind a mutex because registration and de-duplication must agree on it.

use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};

/// A gauge holding an `f64` as bits.
#[derive(Debug, Default)]
pub struct GaugeF64(AtomicU64);

impl GaugeF64 {
    pub fn set(&self, v: f64) {
        self.0.store(v.to_bits(), Ordering::Relaxed);
    }
    pub fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// Live counters of a learner run.
#[derive(Debug, Default)]
pub struct Stats {
    pub policy_version: AtomicU64,
    pub replay_size: AtomicU64,
    pub transitions_ingested: AtomicU64,
    /// Rows read off the ingest streams and validated (before queueing and de-duplication).
    pub transitions_received: AtomicU64,
    pub transitions_duplicate: AtomicU64,
    pub transitions_stale: AtomicU64,
    pub batches_rejected: AtomicU64,
    pub sequence_gaps: AtomicU64,
    pub updates: AtomicU64,
    pub episodes: AtomicU64,
    pub episode_budget: AtomicU64,
    pub workers_connected: AtomicU32,
    pub ingest_queue_full: AtomicU64,
    /// Nanoseconds the training thread spent waiting for a batch.
    pub trainer_idle_ns: AtomicU64,
    pub last_secrecy_rate: GaugeF64,
    pub last_max_sll_db: GaugeF64,
    pub last_energy_j: GaugeF64,
    pub last_mean_reward: GaugeF64,
    /// Learner updates between the weights the latest batch was acted with and the learner.
    pub policy_lag: AtomicU64,
    /// Updates whose losses or weights came out non-finite (each rolled back or skipped).
    pub updates_nonfinite: AtomicU64,
    /// Periodic checkpoints that failed (disk full, I/O error) and were retried later.
    pub checkpoint_failures: AtomicU64,
    /// Appends to metrics.jsonl that failed; their lines wait in memory.
    pub log_write_failures: AtomicU64,
    pub log_lines_pending: AtomicU64,
    /// TCP connections holding a slot on the gRPC port.
    pub connections_open: AtomicU64,
    /// Connections closed at once: over the cap, or silent past the greeting timeout.
    pub connections_refused: AtomicU64,
    pub accept_errors: AtomicU64,
    /// Open `Weights` streams (each can hold one publication in its send buffer).
    pub weights_streams: AtomicU64,
    /// Bytes of write-ahead log not yet covered by a checkpoint.
    pub wal_bytes: AtomicU64,
    /// Appends to the write-ahead log that failed (those batches are safe only from the next
    /// checkpoint on).
    pub wal_failures: AtomicU64,
    /// Records this process replayed from the log at start.
    pub wal_records_replayed: AtomicU64,
    pub done: AtomicBool,
}

impl Stats {
    pub fn get(c: &AtomicU64) -> u64 {
        c.load(Ordering::Relaxed)
    }
}

/// What the learner remembers about one worker name.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct WorkerEntry {
    pub id: u32,
    pub name: String,
    pub first_copy: u64,
    pub envs: u32,
    /// Registrations by a new process under this name (seeds a fresh env stream each time).
    pub incarnation: u64,
    /// Run id of the process that registered last; batches of older processes are dropped.
    pub run_id: u64,
    /// Highest contiguous sequence applied + 1.
    pub next_sequence: u64,
    /// The registry's clock at this name's last registration (the least recent name without a
    /// live stream is forgotten when the registry is full).
    #[serde(default)]
    pub last_registered: u64,
    /// Open ingest streams of the process that registered last (not persisted: after a
    /// restart no stream is open). A name with a live stream cannot be taken over.
    #[serde(skip)]
    pub live_streams: u32,
}

/// Longest worker name accepted (bytes).
pub const MAX_NAME_BYTES: usize = 128;
/// Most worker names one run remembers. A new name beyond it takes the id of the name
/// registered least recently that has no live stream; with every name live it is refused.
pub const MAX_WORKERS: usize = 4096;
/// How far a batch's sequence number may run ahead of the one expected. An ordered stream of
/// one process never skips (refused batches are acknowledged and consumed too), so a jump is
/// a forged or corrupted number, and accepting it would make the real batches duplicates.
pub const MAX_SEQUENCE_JUMP: u64 = 1 << 16;

/// Why a registration was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RegisterRefusal {
    #[error(
        "worker name must be 1..={MAX_NAME_BYTES} bytes of letters, digits and -_.:@ (got {0:?})"
    )]
    BadName(String),
    #[error(
        "worker name {0:?} is in use by a live process: give each worker its own --id (a          restarted worker gets the name back once the learner sees the old connection close)"
    )]
    NameInUse(String),
    #[error("the run already has {MAX_WORKERS} worker names, all of them live")]
    Full,
}

/// Whether `name` may name a worker (also what keeps logs and counters.json free of what a
/// client should not be able to write there).
pub fn valid_name(name: &str) -> bool {
    (1..=MAX_NAME_BYTES).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_.:@".contains(&b))
}

/// Workers by id, with the allocation of global env copy indices.
#[derive(Debug, Default, Serialize, Deserialize, Clone, PartialEq)]
pub struct Registry {
    pub workers: Vec<WorkerEntry>,
    pub next_copy: u64,
    /// Registrations so far (orders names by recency).
    #[serde(default)]
    pub clock: u64,
    #[serde(skip)]
    by_name: HashMap<String, u32>,
}

/// The outcome of applying a batch's (worker, run, sequence) to the registry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    Apply,
    Duplicate,
    /// From a worker process that has since been replaced by a new one of the same name.
    Superseded,
    UnknownWorker,
    /// The sequence number is impossible for this worker (see [`MAX_SEQUENCE_JUMP`]).
    BadSequence,
}

impl Registry {
    /// Rebuilds the name index after deserialisation.
    pub fn reindex(&mut self) {
        self.by_name = self
            .workers
            .iter()
            .map(|w| (w.name.clone(), w.id))
            .collect();
    }

    /// Registers (or re-registers) `name`; returns its entry. A new process may take over a
    /// name only once the previous one has no open stream.
    pub fn register(
        &mut self,
        name: &str,
        envs: u32,
        run_id: u64,
    ) -> Result<WorkerEntry, RegisterRefusal> {
        if !valid_name(name) {
            let shown: String = name.chars().take(MAX_NAME_BYTES).collect();
            return Err(RegisterRefusal::BadName(shown.escape_debug().to_string()));
        }
        self.clock += 1;
        let clock = self.clock;
        if let Some(&id) = self.by_name.get(name) {
            let next_copy = &mut self.next_copy;
            let w = &mut self.workers[id as usize];
            w.last_registered = clock;
            if w.run_id != run_id {
                if w.live_streams > 0 {
                    return Err(RegisterRefusal::NameInUse(name.to_string()));
                }
                w.incarnation += 1;
                w.run_id = run_id;
            }
            if envs > w.envs {
                // More copies than reserved: move to a fresh range so no two copies share an index.
                w.first_copy = *next_copy;
                w.envs = envs;
                *next_copy += u64::from(envs);
            }
            return Ok(w.clone());
        }
        let id = if self.workers.len() < MAX_WORKERS {
            self.workers.len() as u32
        } else {
            self.forget_least_recent()?
        };
        let entry = WorkerEntry {
            id,
            name: name.to_string(),
            first_copy: self.next_copy,
            envs,
            incarnation: 0,
            run_id,
            next_sequence: 0,
            last_registered: clock,
            live_streams: 0,
        };
        self.next_copy += u64::from(envs);
        self.by_name.insert(name.to_string(), id);
        match self.workers.get_mut(id as usize) {
            Some(slot) => *slot = entry.clone(),
            None => self.workers.push(entry.clone()),
        }
        Ok(entry)
    }

    /// Frees the id of the name registered least recently that has no live stream. Batches
    /// its process may still send carry its run id, not the new one's: they are superseded.
    fn forget_least_recent(&mut self) -> Result<u32, RegisterRefusal> {
        let oldest = self
            .workers
            .iter()
            .filter(|w| w.live_streams == 0)
            .min_by_key(|w| w.last_registered)
            .ok_or(RegisterRefusal::Full)?;
        let (id, name) = (oldest.id, oldest.name.clone());
        self.by_name.remove(&name);
        tracing::info!(
            id,
            "worker registry full: forgetting the least recently registered name"
        );
        Ok(id)
    }

    /// Counts an ingest stream of worker `id` opening (`true`) or closing.
    pub fn stream(&mut self, id: u32, open: bool) {
        if let Some(w) = self.workers.get_mut(id as usize) {
            w.live_streams = if open {
                w.live_streams.saturating_add(1)
            } else {
                w.live_streams.saturating_sub(1)
            };
        }
    }

    pub fn get(&self, id: u32) -> Option<&WorkerEntry> {
        self.workers.get(id as usize)
    }

    /// Decides whether a batch is new, and if so records it as applied. A sequence above the
    /// expected one (a gap) is applied too: the missing batches can no longer arrive on an
    /// ordered stream, and waiting for them would stall the worker forever.
    pub fn admit(&mut self, id: u32, run_id: u64, sequence: u64) -> (Admission, bool) {
        let Some(w) = self.workers.get_mut(id as usize) else {
            return (Admission::UnknownWorker, false);
        };
        if w.run_id != run_id {
            return (Admission::Superseded, false);
        }
        if sequence < w.next_sequence {
            return (Admission::Duplicate, false);
        }
        if sequence == u64::MAX || sequence - w.next_sequence > MAX_SEQUENCE_JUMP {
            return (Admission::BadSequence, false);
        }
        let gap = sequence > w.next_sequence;
        w.next_sequence = sequence + 1;
        (Admission::Apply, gap)
    }
}

/// Thread-safe registry.
pub type SharedRegistry = Mutex<Registry>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_keep_their_id_and_sequence() {
        let mut r = Registry::default();
        let a = r.register("a", 4, 1).unwrap();
        let b = r.register("b", 2, 2).unwrap();
        assert_eq!((a.id, a.first_copy, b.id, b.first_copy), (0, 0, 1, 4));
        assert_eq!(r.admit(0, 1, 0), (Admission::Apply, false));
        assert_eq!(r.admit(0, 1, 0), (Admission::Duplicate, false));
        let again = r.register("a", 4, 1).unwrap();
        assert_eq!(
            (again.id, again.next_sequence, again.incarnation),
            (0, 1, 0)
        );
        let restarted = r.register("a", 4, 9).unwrap();
        assert_eq!(restarted.incarnation, 1);
        assert_eq!(r.admit(0, 1, 1).0, Admission::Superseded);
        assert_eq!(r.admit(0, 9, 3), (Admission::Apply, true));
        assert_eq!(r.admit(7, 9, 0).0, Admission::UnknownWorker);
    }

    #[test]
    fn survives_serialisation() {
        let mut r = Registry::default();
        r.register("w", 3, 5).unwrap();
        let mut back: Registry = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        back.reindex();
        assert_eq!(back.register("w", 3, 5).unwrap().id, 0);
        assert_eq!(back.next_copy, 3);
    }

    #[test]
    fn a_live_name_cannot_be_taken_over() {
        let mut r = Registry::default();
        let a = r.register("a", 1, 1).unwrap();
        r.stream(a.id, true);
        assert_eq!(
            r.register("a", 1, 2),
            Err(RegisterRefusal::NameInUse("a".into()))
        );
        // The same process reconnecting is fine, and so is a new one once the stream closed.
        assert!(r.register("a", 1, 1).is_ok());
        r.stream(a.id, false);
        assert_eq!(r.register("a", 1, 2).unwrap().incarnation, 1);
    }

    #[test]
    fn a_full_registry_forgets_the_least_recent_idle_name() {
        let mut r = Registry::default();
        for i in 0..MAX_WORKERS {
            let w = r.register(&format!("w{i}"), 1, i as u64).unwrap();
            if i != 1 {
                r.stream(w.id, true);
            }
        }
        // w1 is the only idle name: the newcomer takes its id, and w1's old batches are
        // superseded instead of being counted as the newcomer's.
        let fresh = r.register("newcomer", 2, 999).unwrap();
        assert_eq!(
            (fresh.id, fresh.next_sequence, fresh.incarnation),
            (1, 0, 0)
        );
        assert_eq!(r.admit(1, 1, 0).0, Admission::Superseded);
        assert_eq!(r.admit(1, 999, 0).0, Admission::Apply);
        assert_eq!(r.workers.len(), MAX_WORKERS);
        r.stream(fresh.id, true);
        assert_eq!(r.register("one-too-many", 1, 5), Err(RegisterRefusal::Full));
        // w1 comes back as a new name.
        r.stream(0, false);
        assert_eq!(r.register("w1", 1, 1).unwrap().id, 0);
    }

    #[test]
    fn bad_names_are_refused() {
        let mut r = Registry::default();
        for bad in [
            "",
            "a b",
            "x\u{1b}[31m",
            "tab\t",
            &"n".repeat(MAX_NAME_BYTES + 1),
        ] {
            assert!(
                matches!(r.register(bad, 1, 1), Err(RegisterRefusal::BadName(_))),
                "{bad:?}"
            );
        }
        assert!(r.register("worker-12.host:3@x_y", 1, 1).is_ok());
    }

    #[test]
    fn impossible_sequence_numbers_are_refused_without_moving_the_counter() {
        let mut r = Registry::default();
        r.register("a", 1, 1).unwrap();
        assert_eq!(r.admit(0, 1, u64::MAX).0, Admission::BadSequence);
        assert_eq!(
            r.admit(0, 1, MAX_SEQUENCE_JUMP + 1).0,
            Admission::BadSequence
        );
        assert_eq!(r.admit(0, 1, 0), (Admission::Apply, false));
        assert_eq!(r.admit(0, 1, 5), (Admission::Apply, true));
    }
}
