//! One training run, whoever feeds it: the state and the rules `uavirs train` and `learner
//! serve` share (Acme's idea: the same agent runs local or distributed).
//!
//! A feeder inserts transition rows ([`Training::insert`]), reports finished episodes
//! ([`Training::episode`]), runs the updates that are due ([`Training::update`]), publishes
//! the acting policy when [`Training::publish_due`] says so ([`Training::export`]) and
//! checkpoints when an episode reached the interval ([`Training::take_checkpoint_due`],
//! [`Training::checkpoint`]). `uavirs train` ([`crate::trainer::Trainer`]) feeds it from its
//! own environment copies; the service's training thread from workers' batches, adding its
//! write-ahead log, worker registry and metrics.
//!
//! Owned here, once: the replay-ratio limiter and the publication rule
//! ([`crate::schedule`]), the episode counter and budget, the checkpoint interval, the episode
//! log, the behaviour lag, the rollback after a non-finite update, the checkpoint (learner +
//! counters + config, atomic and finite) and the summary.

use std::path::{Path, PathBuf};
use std::time::Instant;

use uavirs_env::EpisodeMetrics;

use crate::RlError;
use crate::api::{Learner, PolicyWeights, UpdateStats};
use crate::checkpoint::{self, Counters};
use crate::config::RunConfig;
use crate::run_dir::{self, EpisodeLog, EpisodeRecord, RunTotals, Summary};
use crate::schedule::{PublishSchedule, RateLimiter};

/// Options of a run that do not change its result.
#[derive(Debug, Clone, Default)]
pub struct TrainingOptions {
    /// The run directory; `None` trains without writing anything (tests, benchmarks).
    pub out: Option<PathBuf>,
    /// Put the replay buffer into checkpoints too (large: width × 4 bytes per transition).
    pub save_replay: bool,
    /// Episodes after which the run is over; `None`: the config's `episodes`.
    pub budget: Option<u64>,
}

/// What one call of [`Training::update`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Update {
    /// The learner had nothing to update on (not ready, or an on-policy batch not full).
    Nothing,
    Done(UpdateStats),
    /// The update's losses are not finite: roll back ([`Training::roll_back`]) before
    /// anything of the learner is published or saved.
    NonFinite,
}

/// What [`Training::export`] produced.
#[derive(Debug, Clone, PartialEq)]
pub enum Export {
    Weights(PolicyWeights),
    /// The weights hold a NaN or an infinity: nothing may act with them.
    NonFinite,
}

/// An episode as [`Training::episode`] recorded it, and whether its log line was written (a
/// failed write keeps the line pending for the next one).
#[derive(Debug)]
pub struct Logged {
    pub record: EpisodeRecord,
    pub written: Result<(), RlError>,
}

/// The learner and everything a run counts around it.
pub struct Training {
    cfg: RunConfig,
    learner: Box<dyn Learner>,
    out: Option<PathBuf>,
    save_replay: bool,
    budget: u64,
    log: Option<EpisodeLog>,
    /// The episodes of a run without a directory (with one, the summary reads the log).
    history: Vec<EpisodeMetrics>,
    limiter: RateLimiter,
    publish: PublishSchedule,
    episodes: u64,
    inserted: u64,
    wall_offset: f64,
    started: Instant,
    updates_at_start: u64,
    /// The policy version the latest inserted rows were acted with.
    behaviour_version: u64,
    checkpoint_due: bool,
}

impl Training {
    /// A run of `learner` (fresh, or loaded from a checkpoint whose counters are `start`).
    /// With a run directory, writes its `config.toml` and opens its episode log, keeping the
    /// `start.episodes` lines a resumed checkpoint counted.
    pub fn new(
        cfg: RunConfig,
        learner: Box<dyn Learner>,
        start: &Counters,
        opts: TrainingOptions,
    ) -> Result<Self, RlError> {
        let log = match &opts.out {
            Some(dir) => {
                run_dir::create(dir, &cfg)?;
                Some(EpisodeLog::open(dir, start.episodes)?)
            }
            None => None,
        };
        let updates = learner.updates();
        Ok(Self {
            budget: opts.budget.unwrap_or(cfg.train.episodes),
            limiter: RateLimiter::new(cfg.train.replay_ratio),
            publish: PublishSchedule::new(cfg.train.publish_every, updates),
            learner,
            out: opts.out,
            save_replay: opts.save_replay,
            log,
            history: Vec::new(),
            episodes: start.episodes,
            inserted: start.inserted,
            wall_offset: start.wall_s,
            started: Instant::now(),
            updates_at_start: updates,
            behaviour_version: updates,
            checkpoint_due: false,
            cfg,
        })
    }

    pub fn config(&self) -> &RunConfig {
        &self.cfg
    }

    pub fn learner_mut(&mut self) -> &mut dyn Learner {
        self.learner.as_mut()
    }

    pub fn learner(&self) -> &dyn Learner {
        self.learner.as_ref()
    }

    pub fn run_dir(&self) -> Option<&Path> {
        self.out.as_deref()
    }

    /// Episodes counted so far (a resumed run's include its checkpoint's).
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    pub fn budget(&self) -> u64 {
        self.budget
    }

    /// The episode budget is reached.
    pub fn finished(&self) -> bool {
        self.episodes >= self.budget
    }

    /// Transitions the learner kept, over the run's life.
    pub fn inserted(&self) -> u64 {
        self.inserted
    }

    /// Seconds trained, over the run's life.
    pub fn wall_s(&self) -> f64 {
        self.wall_offset + self.started.elapsed().as_secs_f64()
    }

    /// Updates per second in this process.
    pub fn updates_per_s(&self) -> f64 {
        let done = self.learner.updates() - self.updates_at_start;
        done as f64 / self.started.elapsed().as_secs_f64().max(1e-9)
    }

    /// Learner updates between the weights the latest inserted rows were acted with and the
    /// learner's current version (behaviour lag).
    pub fn policy_lag(&self) -> u64 {
        self.learner
            .updates()
            .saturating_sub(self.behaviour_version)
    }

    /// Log lines waiting for the disk.
    pub fn log_pending(&self) -> usize {
        self.log.as_ref().map_or(0, EpisodeLog::pending)
    }

    /// Inserts packed rows acted with `policy_version`; returns how many the learner kept.
    pub fn insert(&mut self, rows: &[f32], policy_version: u64) -> Result<usize, RlError> {
        self.behaviour_version = policy_version;
        let kept = self.learner.insert(rows, policy_version)?;
        self.inserted += kept as u64;
        self.limiter.inserted(kept, self.learner.ready());
        Ok(kept)
    }

    /// Counts a finished episode and appends it to the log; `None` once the budget is
    /// reached (a late episode is not counted). Marks a checkpoint due at the interval.
    pub fn episode(&mut self, m: &EpisodeMetrics) -> Option<Logged> {
        if self.finished() {
            return None;
        }
        let record = EpisodeRecord {
            metrics: EpisodeMetrics {
                episode: self.episodes,
                ..*m
            },
            algo: self.cfg.train.algo.name().to_string(),
            updates: self.learner.updates(),
            wall_s: self.wall_s(),
            policy_lag: self.policy_lag(),
        };
        let written = match &mut self.log {
            Some(log) => log.append(&record),
            None => {
                self.history.push(record.metrics);
                Ok(())
            }
        };
        self.episodes += 1;
        let every = self.cfg.train.checkpoint_every;
        if every > 0 && self.episodes.is_multiple_of(every) && !self.finished() {
            self.checkpoint_due = true;
        }
        Some(Logged { record, written })
    }

    /// Whether an episode reached the checkpoint interval since the last call.
    pub fn take_checkpoint_due(&mut self) -> bool {
        std::mem::take(&mut self.checkpoint_due)
    }

    /// Whether an update is due: the learner is ready and, off-policy, the replay ratio
    /// allows one.
    pub fn update_due(&self) -> bool {
        self.learner.ready() && (self.learner.on_policy() || self.limiter.due())
    }

    /// Runs one update of the learner.
    pub fn update(&mut self) -> Result<Update, RlError> {
        let Some(stats) = self.learner.update()? else {
            return Ok(Update::Nothing);
        };
        if !self.learner.on_policy() {
            self.limiter.spend();
        }
        Ok(if finite(&stats) {
            Update::Done(stats)
        } else {
            Update::NonFinite
        })
    }

    /// Whether the acting policy should be refreshed now: every `publish_every` updates, and
    /// after every update of an on-policy learner (its data must come from the newest actor).
    pub fn publish_due(&self) -> bool {
        self.learner.on_policy() || self.publish.due(self.learner.updates())
    }

    /// The learner's policy as it is now, checked finite; counts as a publication.
    pub fn export(&mut self) -> Result<Export, RlError> {
        let weights = self.learner.export_policy()?;
        if !checkpoint::finite_safetensors(&weights.bytes) {
            return Ok(Export::NonFinite);
        }
        self.publish.published(self.learner.updates());
        Ok(Export::Weights(weights))
    }

    /// The replay ratio and the publication rule count from the learner's state as it is now
    /// (after a rollback, or after re-inserting a write-ahead log: those rows owe no updates).
    pub fn restart_schedules(&mut self) {
        self.limiter = RateLimiter::new(self.cfg.train.replay_ratio);
        self.publish = PublishSchedule::new(self.cfg.train.publish_every, self.learner.updates());
    }

    /// Loads the newest checkpoint that loads ([`checkpoint::candidates`]) back into the
    /// learner after a non-finite update; the counters of the run go on (the episodes and
    /// transitions it saw are not undone, only the networks and their update count).
    pub fn roll_back(&mut self) -> Result<PathBuf, RlError> {
        let out = self.out.as_ref().ok_or_else(no_checkpoint)?;
        let mut last = None;
        for dir in checkpoint::candidates(out) {
            match self.learner.load(&dir) {
                Ok(()) => {
                    self.restart_schedules();
                    return Ok(dir);
                }
                Err(e) => last = Some(e),
            }
        }
        Err(last.unwrap_or_else(no_checkpoint))
    }

    /// Writes the pending episode-log lines (a checkpoint must not count episodes whose lines
    /// are not on disk: resume keeps exactly the first `episodes` lines).
    pub fn flush_log(&mut self) -> Result<(), RlError> {
        match &mut self.log {
            Some(log) => log.write_pending(),
            None => Ok(()),
        }
    }

    /// Writes `out/checkpoint/` atomically: the learner's files, `counters.json` with the
    /// run's counters, `config.toml`, then whatever `extra` adds (it sees the counters as
    /// written). A state with a non-finite value is refused ([`RlError::NonFinite`]) and the
    /// previous checkpoint stays. Flush the log first ([`Training::flush_log`]).
    pub fn checkpoint(
        &mut self,
        extra: impl FnOnce(&Path, &Counters) -> Result<(), RlError>,
    ) -> Result<PathBuf, RlError> {
        let out = self
            .out
            .as_ref()
            .ok_or_else(|| RlError::Config("a checkpoint needs a run directory".into()))?;
        let dir = out.join(run_dir::CHECKPOINT_DIR);
        let learner = self.learner.as_ref();
        let (episodes, inserted, wall_s) = (self.episodes, self.inserted, self.wall_s());
        let (save_replay, cfg) = (self.save_replay, &self.cfg);
        checkpoint::atomic_dir(&dir, |tmp| {
            learner.save(tmp, save_replay)?;
            let counters = Counters {
                algo: cfg.train.algo.name().to_string(),
                updates: learner.updates(),
                inserted,
                episodes,
                wall_s,
            };
            checkpoint::write_json(&tmp.join(checkpoint::COUNTERS_FILE), &counters)?;
            let config = tmp.join(run_dir::CONFIG_FILE);
            std::fs::write(&config, cfg.to_toml_string()).map_err(|e| RlError::File {
                path: config.display().to_string(),
                source: e,
            })?;
            extra(tmp, &counters)
        })?;
        Ok(dir)
    }

    /// The run's totals now.
    pub fn totals(&self) -> RunTotals {
        RunTotals {
            episodes: self.episodes,
            updates: self.learner.updates(),
            transitions: self.inserted,
            wall_s: self.wall_s(),
        }
    }

    /// The run's summary: over every logged episode of the run when it has a directory (a
    /// resumed run's too), else over this process's episodes.
    pub fn summary(&self) -> Summary {
        let logged;
        let episodes = match &self.out {
            Some(dir) => {
                logged = run_dir::read_episodes(dir);
                &logged
            }
            None => &self.history,
        };
        Summary::of(self.cfg.train.algo.name(), self.totals(), episodes)
    }

    /// The summary, written to `summary.json` when the run has a directory.
    pub fn write_summary(&self) -> Result<Summary, RlError> {
        let summary = self.summary();
        if let Some(dir) = &self.out {
            run_dir::write_summary(dir, &summary)?;
        }
        Ok(summary)
    }
}

/// Whether an update's scalars are all finite.
fn finite(s: &UpdateStats) -> bool {
    [s.critic_loss, s.actor_loss, s.alpha, s.mean_q]
        .iter()
        .all(|v| v.is_finite())
}

fn no_checkpoint() -> RlError {
    RlError::NonFinite("the learner's update; there is no checkpoint to roll back to".into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Algo;

    fn run(out: Option<PathBuf>, episodes: u64) -> Training {
        let mut cfg = RunConfig::default();
        cfg.train.algo = Algo::Random;
        cfg.train.episodes = episodes;
        cfg.train.checkpoint_every = 2;
        let layout = crate::layout_of(&cfg.scenario);
        let learner = crate::make_learner(&cfg, layout).unwrap();
        let opts = TrainingOptions {
            out,
            ..TrainingOptions::default()
        };
        Training::new(cfg, learner, &Counters::default(), opts).unwrap()
    }

    #[test]
    fn episodes_count_to_the_budget_and_mark_checkpoints_at_the_interval() {
        let mut t = run(None, 5);
        let m = EpisodeMetrics::default();
        let mut due = Vec::new();
        for _ in 0..7 {
            let logged = t.episode(&m);
            due.push(t.take_checkpoint_due());
            assert_eq!(logged.is_some(), due.len() <= 5);
        }
        assert_eq!(t.episodes(), 5);
        assert!(t.finished());
        // At 2 and 4, not at the budget (the final checkpoint covers it).
        assert_eq!(due, [false, true, false, true, false, false, false]);
        assert_eq!(t.summary().episodes, 5);
    }

    #[test]
    fn a_checkpoint_holds_the_run_counters_and_the_log_resumes_from_them() {
        let dir = std::env::temp_dir().join(format!("uavirs-training-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut t = run(Some(dir.clone()), 10);
        for _ in 0..3 {
            t.episode(&EpisodeMetrics::default())
                .unwrap()
                .written
                .unwrap();
        }
        t.flush_log().unwrap();
        let mut seen = None;
        let ckpt = t.checkpoint(|_, c| {
            seen = Some(c.clone());
            Ok(())
        });
        let ckpt = ckpt.unwrap();
        let on_disk = checkpoint::read_counters(&ckpt).unwrap();
        assert_eq!(on_disk.episodes, 3);
        assert_eq!(Some(on_disk), seen);
        // Two more lines after the checkpoint are dropped on resume.
        for _ in 0..2 {
            t.episode(&EpisodeMetrics::default()).unwrap();
        }
        t.flush_log().unwrap();
        assert_eq!(run_dir::read_episodes(&dir).len(), 5);
        let start = checkpoint::read_counters(&ckpt).unwrap();
        let resumed = Training::new(
            t.config().clone(),
            crate::make_learner(t.config(), t.learner().layout()).unwrap(),
            &start,
            TrainingOptions {
                out: Some(dir.clone()),
                ..TrainingOptions::default()
            },
        )
        .unwrap();
        assert_eq!(resumed.episodes(), 3);
        assert_eq!(run_dir::read_episodes(&dir).len(), 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn non_finite_updates_and_weights_are_recognised() {
        let good = UpdateStats {
            critic_loss: 1.0,
            actor_loss: -2.0,
            alpha: 0.01,
            mean_q: -30.0,
        };
        assert!(finite(&good));
        assert!(!finite(&UpdateStats {
            mean_q: f32::NAN,
            ..good.clone()
        }));
        let tensor = |v: f32| checkpoint::flat_to_safetensors(&[("w", vec![0.5, v])]).unwrap();
        assert!(checkpoint::finite_safetensors(&tensor(1.0)));
        assert!(!checkpoint::finite_safetensors(&tensor(f32::INFINITY)));
        assert!(
            checkpoint::finite_safetensors(&[]),
            "not safetensors: the worker judges the format"
        );
    }

    #[test]
    fn without_a_checkpoint_there_is_nothing_to_roll_back_to() {
        let mut t = run(None, 1);
        assert!(matches!(t.roll_back(), Err(RlError::NonFinite(_))));
    }
}
