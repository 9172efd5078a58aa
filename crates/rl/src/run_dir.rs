//! The run directory, the one contract `uavirs train`, `learner serve`, the experiments,
//! `uavirs plot` and Python share:
//!
//! | file | what | written by |
//! |---|---|---|
//! | `config.toml` | the run config | the trainer, at start |
//! | `metrics.jsonl` | one [`EpisodeRecord`] per finished episode, in episode order | [`EpisodeLog`] |
//! | `checkpoint/` | learner state and counters, swapped atomically ([`crate::checkpoint::atomic_dir`]); `checkpoint.old/` while a swap is under way | the trainer |
//! | `summary.json` | [`Summary`]: the last 10 % of the episodes, and the run's totals | [`write_summary`], at the end |
//!
//! A resumed run keeps exactly the first `episodes` lines of `metrics.jsonl` (the episodes its
//! checkpoint counted): later lines were logged after the checkpoint and are logged again.

use std::collections::VecDeque;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use uavirs_env::EpisodeMetrics;

use crate::RlError;
use crate::config::RunConfig;

pub const CONFIG_FILE: &str = "config.toml";
pub const METRICS_FILE: &str = "metrics.jsonl";
pub const SUMMARY_FILE: &str = "summary.json";
pub const CHECKPOINT_DIR: &str = "checkpoint";
/// The previous checkpoint, present only while [`crate::checkpoint::atomic_dir`] swaps.
pub const CHECKPOINT_OLD_DIR: &str = "checkpoint.old";

/// Lines kept in memory while `metrics.jsonl` cannot be written (a full disk); beyond that
/// the oldest are dropped, so a long outage costs log lines, not the trainer's memory.
const MAX_PENDING_LINES: usize = 100_000;

/// One line of `metrics.jsonl` (written by `uavirs train` and `learner serve`, read by the
/// experiments and `uavirs plot`): the episode's [`EpisodeMetrics`], flattened, whose
/// `episode` is the global, 0-based number in the order the trainer counted it, plus the run's
/// state at that point. Reads the metrics' fields through `Deref`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    #[serde(flatten)]
    pub metrics: EpisodeMetrics,
    #[serde(default)]
    pub algo: String,
    #[serde(default)]
    pub updates: u64,
    #[serde(default)]
    pub wall_s: f64,
    /// Learner updates between the weights the latest inserted transitions were acted with
    /// and the learner's version when the episode was logged (behaviour lag).
    #[serde(default)]
    pub policy_lag: u64,
}

impl std::ops::Deref for EpisodeRecord {
    type Target = EpisodeMetrics;
    fn deref(&self) -> &EpisodeMetrics {
        &self.metrics
    }
}

/// One record as a JSON line.
fn encode_record(r: &EpisodeRecord) -> serde_json::Result<Vec<u8>> {
    let mut line = serde_json::to_vec(r)?;
    line.push(b'\n');
    Ok(line)
}

/// Mean docs/model.md §7 figures over a set of episodes (`summary.json`, `uavirs eval --json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MeanMetrics {
    pub episodes: u64,
    pub mean_reward: f64,
    pub total_reward: f64,
    pub secrecy_rate: f64,
    pub max_sll: f64,
    pub max_sll_db: f64,
    pub energy_j: f64,
    pub violations: f64,
}

impl MeanMetrics {
    pub fn of(eps: &[EpisodeMetrics]) -> Self {
        let n = eps.len().max(1) as f64;
        let mean = |f: fn(&EpisodeMetrics) -> f64| eps.iter().map(f).sum::<f64>() / n;
        Self {
            episodes: eps.len() as u64,
            mean_reward: mean(|e| e.mean_reward),
            total_reward: mean(|e| e.total_reward),
            secrecy_rate: mean(|e| e.secrecy_rate),
            max_sll: mean(|e| e.max_sll),
            max_sll_db: mean(|e| e.max_sll_db),
            energy_j: mean(|e| e.energy_j),
            violations: mean(|e| f64::from(e.violations)),
        }
    }
}

/// `summary.json`: mean metrics of the last 10 % of episodes plus run totals.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub algo: String,
    pub episodes: u64,
    pub updates: u64,
    pub transitions: u64,
    pub wall_s: f64,
    pub last_10pct: MeanMetrics,
}

impl Summary {
    /// The summary of a run whose episodes are `episodes` (in order): their last 10 %, at
    /// least one, averaged.
    pub fn of(algo: &str, totals: RunTotals, episodes: &[EpisodeMetrics]) -> Self {
        Self {
            algo: algo.to_string(),
            episodes: totals.episodes,
            updates: totals.updates,
            transitions: totals.transitions,
            wall_s: totals.wall_s,
            last_10pct: MeanMetrics::of(last_tenth(episodes)),
        }
    }
}

/// The last 10 % of a run's episodes, rounded up, at least one (none of none): what
/// `summary.json` and the experiments' final scores average.
pub fn last_tenth<T>(episodes: &[T]) -> &[T] {
    let n = episodes.len();
    &episodes[n - n.div_ceil(10).max(1).min(n)..]
}

/// A run's totals when it ends.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunTotals {
    pub episodes: u64,
    pub updates: u64,
    pub transitions: u64,
    pub wall_s: f64,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RlError + '_ {
    move |e| RlError::File {
        path: path.display().to_string(),
        source: e,
    }
}

/// Creates the run directory and writes its `config.toml`.
pub fn create(dir: &Path, cfg: &RunConfig) -> Result<(), RlError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let path = dir.join(CONFIG_FILE);
    std::fs::write(&path, cfg.to_toml_string()).map_err(io(&path))
}

/// The episodes of `dir/metrics.jsonl`, in file order; lines that do not parse are skipped
/// (a run caught mid-write).
pub fn read_episodes(dir: &Path) -> Vec<EpisodeMetrics> {
    let text = std::fs::read_to_string(dir.join(METRICS_FILE)).unwrap_or_default();
    text.lines()
        .filter_map(|l| serde_json::from_str::<EpisodeRecord>(l).ok())
        .map(|r| r.metrics)
        .collect()
}

/// Writes `dir/summary.json`.
pub fn write_summary(dir: &Path, summary: &Summary) -> Result<(), RlError> {
    crate::checkpoint::write_json(&dir.join(SUMMARY_FILE), summary)
}

/// Appends episodes to `metrics.jsonl`, one write per line. A line that cannot be written
/// stays pending and goes out, in order, with the next append that succeeds.
pub struct EpisodeLog {
    path: PathBuf,
    file: std::fs::File,
    pending: VecDeque<Vec<u8>>,
    /// Lines dropped because too many were pending.
    pub dropped: u64,
}

impl EpisodeLog {
    /// Opens `dir/metrics.jsonl` for appending, first dropping lines at or past `keep`
    /// episodes (on resume those were logged after the checkpoint and will be logged again).
    pub fn open(dir: &Path, keep: u64) -> Result<Self, RlError> {
        let path = dir.join(METRICS_FILE);
        if path.exists() {
            truncate_to(&path, keep)?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        Ok(Self {
            path,
            file,
            pending: VecDeque::new(),
            dropped: 0,
        })
    }

    /// Lines not yet written.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    pub fn append(&mut self, record: &EpisodeRecord) -> Result<(), RlError> {
        let line = encode_record(record).map_err(|e| RlError::Checkpoint {
            path: self.path.display().to_string(),
            reason: e.to_string(),
        })?;
        if self.pending.len() >= MAX_PENDING_LINES {
            self.pending.pop_front();
            self.dropped += 1;
        }
        self.pending.push_back(line);
        self.write_pending()
    }

    /// Writes the pending lines in order; on an error the rest stay pending.
    pub fn write_pending(&mut self) -> Result<(), RlError> {
        while let Some(line) = self.pending.front() {
            self.file.write_all(line).map_err(io(&self.path))?;
            self.pending.pop_front();
        }
        Ok(())
    }
}

fn truncate_to(path: &Path, keep: u64) -> Result<(), RlError> {
    let file = std::fs::File::open(path).map_err(io(path))?;
    let kept: Vec<String> = std::io::BufReader::new(file)
        .lines()
        .map_while(Result::ok)
        .filter(|l| episode_of(l).is_some_and(|n| n < keep))
        .collect();
    let mut text = kept.join("\n");
    if !text.is_empty() {
        text.push('\n');
    }
    std::fs::write(path, text).map_err(io(path))
}

fn episode_of(line: &str) -> Option<u64> {
    serde_json::from_str::<serde_json::Value>(line)
        .ok()?
        .get("episode")?
        .as_u64()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("uavirs-rundir-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn record(episode: u64, mean_reward: f64) -> EpisodeRecord {
        EpisodeRecord {
            metrics: EpisodeMetrics {
                episode,
                mean_reward,
                ..EpisodeMetrics::default()
            },
            algo: "hmca".into(),
            ..EpisodeRecord::default()
        }
    }

    #[test]
    fn resume_truncates_and_summary_uses_the_tail() {
        let dir = scratch("tail");
        let mut log = EpisodeLog::open(&dir, 0).unwrap();
        for n in 0..20 {
            log.append(&record(n, n as f64)).unwrap();
        }
        drop(log);
        EpisodeLog::open(&dir, 15).unwrap();
        let episodes = read_episodes(&dir);
        assert_eq!(episodes.len(), 15);
        let s = Summary::of("hmca", RunTotals::default(), &episodes);
        // 15 lines kept; the last 2 (episodes 13, 14) average 13.5.
        assert_eq!(s.last_10pct.mean_reward, 13.5);
        assert_eq!(s.last_10pct.episodes, 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn lines_keep_their_field_names() {
        let dir = scratch("keys");
        let mut log = EpisodeLog::open(&dir, 0).unwrap();
        let r = EpisodeRecord {
            metrics: EpisodeMetrics {
                episode: 7,
                slots: 100,
                violations: 3,
                ..EpisodeMetrics::default()
            },
            algo: "masac".into(),
            updates: 5,
            wall_s: 1.5,
            policy_lag: 3,
        };
        log.append(&r).unwrap();
        drop(log);
        let text = std::fs::read_to_string(dir.join(METRICS_FILE)).unwrap();
        let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
        let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "algo",
                "energy_j",
                "episode",
                "max_sll",
                "max_sll_db",
                "mean_reward",
                "policy_lag",
                "secrecy_rate",
                "slots",
                "total_reward",
                "updates",
                "violations",
                "wall_s"
            ]
        );
        assert_eq!(v["episode"], 7);
        assert_eq!(v["violations"], 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
