//! The run directory's episode log (`metrics.jsonl`) and end-of-run `summary.json`.

use crate::ServiceError;
use crate::backend::EpisodeSummary;
use serde::Serialize;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

/// One line of `metrics.jsonl`.
#[derive(Debug, Serialize)]
struct Line<'a> {
    episode: u64,
    algo: &'a str,
    mean_reward: f64,
    total_reward: f64,
    secrecy_rate: f64,
    max_sll: f64,
    max_sll_db: f64,
    energy_j: f64,
    violations: u64,
    updates: u64,
    wall_s: f64,
}

/// Appends episodes to `metrics.jsonl`, flushing each line.
pub struct EpisodeLog {
    path: PathBuf,
    file: std::fs::File,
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
        Ok(Self { path, file })
    }

    pub fn append(
        &mut self,
        episode: u64,
        algo: &str,
        m: &EpisodeSummary,
        updates: u64,
        wall_s: f64,
    ) -> Result<(), ServiceError> {
        let line = Line {
            episode,
            algo,
            mean_reward: m.mean_reward,
            total_reward: m.total_reward,
            secrecy_rate: m.secrecy_rate,
            max_sll: m.max_sll,
            max_sll_db: m.max_sll_db,
            energy_j: m.energy_j,
            violations: m.violations,
            updates,
            wall_s,
        };
        let mut text =
            serde_json::to_string(&line).map_err(|e| ServiceError::Other(e.to_string()))?;
        text.push('\n');
        self.file
            .write_all(text.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(|e| ServiceError::io(&self.path, e))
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
    let rows: Vec<serde_json::Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let tail = rows.len().div_ceil(10).max(1).min(rows.len());
    let last = &rows[rows.len() - tail..];
    let mean = |key: &str| {
        let v: Vec<f64> = last.iter().filter_map(|r| r.get(key)?.as_f64()).collect();
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let summary = serde_json::json!({
        "algo": algo,
        "episodes": episodes,
        "updates": updates,
        "wall_s": wall_s,
        "tail_episodes": tail,
        "mean_reward": mean("mean_reward"),
        "total_reward": mean("total_reward"),
        "secrecy_rate": mean("secrecy_rate"),
        "max_sll": mean("max_sll"),
        "max_sll_db": mean("max_sll_db"),
        "energy_j": mean("energy_j"),
        "violations": mean("violations"),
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
            let m = EpisodeSummary {
                mean_reward: n as f64,
                ..EpisodeSummary::default()
            };
            log.append(n, "hmca", &m, n, 0.0).unwrap();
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
}
