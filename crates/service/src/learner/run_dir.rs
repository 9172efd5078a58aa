//! The run directory's episode log (`metrics.jsonl`) and end-of-run `summary.json`.

use crate::ServiceError;
use crate::backend::EpisodeMetrics;
use std::collections::VecDeque;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use uavirs_rl::trainer::{EpisodeRecord, MeanMetrics, write_record};

/// Lines kept in memory while `metrics.jsonl` cannot be written (a full disk); beyond that
/// the oldest are dropped, so a long outage costs log lines, not the learner's memory.
const MAX_PENDING_LINES: usize = 100_000;

/// Appends episodes to `metrics.jsonl`, one write per line; the lines are `uavirs train`'s
/// ([`EpisodeRecord`]). A line that cannot be written stays pending and goes out, in order,
/// with the next append that succeeds.
pub struct EpisodeLog {
    path: PathBuf,
    file: std::fs::File,
    pending: VecDeque<Vec<u8>>,
    /// Lines dropped because too many were pending.
    pub dropped: u64,
}

impl EpisodeLog {
    /// Opens the log for appending, first dropping lines at or past `keep` episodes: on resume
    /// those were logged after the checkpoint and will be counted again.
    pub fn open(dir: &Path, keep: u64) -> Result<Self, ServiceError> {
        let path = dir.join("metrics.jsonl");
        if path.exists() {
            truncate_to(&path, keep)?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| ServiceError::io(&path, e))?;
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

    pub fn append(
        &mut self,
        episode: u64,
        algo: &str,
        m: &EpisodeMetrics,
        updates: u64,
        wall_s: f64,
        policy_lag: u64,
    ) -> Result<(), ServiceError> {
        let record = EpisodeRecord {
            metrics: EpisodeMetrics { episode, ..*m },
            algo: algo.to_string(),
            updates,
            wall_s,
            policy_lag,
        };
        let mut line = Vec::with_capacity(256);
        write_record(&mut line, &record).map_err(|e| ServiceError::io(&self.path, e))?;
        if self.pending.len() >= MAX_PENDING_LINES {
            self.pending.pop_front();
            self.dropped += 1;
        }
        self.pending.push_back(line);
        self.write_pending()
    }

    /// Writes the pending lines in order; on an error the rest stay pending.
    pub fn write_pending(&mut self) -> Result<(), ServiceError> {
        while let Some(line) = self.pending.front() {
            self.file
                .write_all(line)
                .map_err(|e| ServiceError::io(&self.path, e))?;
            self.pending.pop_front();
        }
        Ok(())
    }
}

fn truncate_to(path: &Path, keep: u64) -> Result<(), ServiceError> {
    let file = std::fs::File::open(path).map_err(|e| ServiceError::io(path, e))?;
    let kept: Vec<String> = std::io::BufReader::new(file)
        .lines()
        .map_while(Result::ok)
        .filter(|l| episode_of(l).is_some_and(|n| n < keep))
        .collect();
    let mut text = kept.join("\n");
    if !text.is_empty() {
        text.push('\n');
    }
    std::fs::write(path, text).map_err(|e| ServiceError::io(path, e))
}

fn episode_of(line: &str) -> Option<u64> {
    serde_json::from_str::<serde_json::Value>(line)
        .ok()?
        .get("episode")?
        .as_u64()
}

/// Writes `summary.json`: mean metrics over the last 10 % of the logged episodes.
pub fn write_summary(
    dir: &Path,
    algo: &str,
    episodes: u64,
    updates: u64,
    wall_s: f64,
) -> Result<(), ServiceError> {
    let path = dir.join("metrics.jsonl");
    let text = std::fs::read_to_string(&path).unwrap_or_default();
    let rows: Vec<EpisodeMetrics> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<EpisodeRecord>(l).ok())
        .map(|r| r.metrics)
        .collect();
    let tail = rows.len().div_ceil(10).max(1).min(rows.len());
    let m = MeanMetrics::of(&rows[rows.len() - tail..]);
    let summary = serde_json::json!({
        "algo": algo,
        "episodes": episodes,
        "updates": updates,
        "wall_s": wall_s,
        "tail_episodes": tail,
        "mean_reward": m.mean_reward,
        "total_reward": m.total_reward,
        "secrecy_rate": m.secrecy_rate,
        "max_sll": m.max_sll,
        "max_sll_db": m.max_sll_db,
        "energy_j": m.energy_j,
        "violations": m.violations,
    });
    let out = dir.join("summary.json");
    std::fs::write(
        &out,
        serde_json::to_string_pretty(&summary).unwrap_or_default(),
    )
    .map_err(|e| ServiceError::io(&out, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resume_truncates_and_summary_uses_the_tail() {
        let dir = std::env::temp_dir().join(format!("uavirs-rundir-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let _ = std::fs::remove_file(dir.join("metrics.jsonl"));
        let mut log = EpisodeLog::open(&dir, 0).unwrap();
        for n in 0..20 {
            let m = EpisodeMetrics {
                mean_reward: n as f64,
                ..EpisodeMetrics::default()
            };
            log.append(n, "hmca", &m, n, 0.0, 0).unwrap();
        }
        drop(log);
        EpisodeLog::open(&dir, 15).unwrap();
        write_summary(&dir, "hmca", 15, 15, 1.0).unwrap();
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        // 15 lines kept; the last 2 (episodes 13, 14) average 13.5.
        assert_eq!(s["mean_reward"].as_f64().unwrap(), 13.5);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn lines_keep_the_field_names_of_uavirs_train() {
        let dir = std::env::temp_dir().join(format!("uavirs-rundir-keys-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let _ = std::fs::remove_file(dir.join("metrics.jsonl"));
        let mut log = EpisodeLog::open(&dir, 0).unwrap();
        let m = EpisodeMetrics {
            episode: 99,
            slots: 100,
            violations: 3,
            ..EpisodeMetrics::default()
        };
        log.append(7, "masac", &m, 5, 1.5, 3).unwrap();
        drop(log);
        let text = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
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
        // The learner's global number, not the copy's.
        assert_eq!(v["episode"], 7);
        assert_eq!(v["violations"], 3);
        assert_eq!(v["algo"], "masac");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
