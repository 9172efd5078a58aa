//! Reading a run directory (the run-directory contract shared by `uavirs train`,
//! `learner serve`, `uavirs plot` and the experiments): `metrics.jsonl` (one
//! [`EpisodeRecord`] per finished episode) and `summary.json`.
//!
//! A run may still be writing its metrics while we read them, so a last line that does not
//! parse (half written) is skipped rather than treated as an error; a bad line elsewhere is an
//! error because it means the file is not what the contract says.

use anyhow::{Context, Result, bail};
use std::path::Path;

use uavirs_env::EpisodeMetrics;
/// One finished episode as `metrics.jsonl` records it: the writers' own type (episode
/// metrics flattened, plus algorithm, updates and wall time). Unknown fields are ignored so
/// the writers may add more; `episode`, `mean_reward`, `secrecy_rate`, `max_sll_db` and
/// `energy_j` are required, the rest default.
pub use uavirs_rl::run_dir::EpisodeRecord;

/// The file names of the contract (owned by `uavirs_rl::run_dir`).
pub use uavirs_rl::run_dir::{CHECKPOINT_DIR, METRICS_FILE, SUMMARY_FILE};

/// Parse the text of a `metrics.jsonl`, sorted by episode. A malformed final line (a run
/// caught mid-write) is dropped; any other malformed line is an error naming its line.
pub fn parse_metrics(text: &str) -> Result<Vec<EpisodeRecord>> {
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .collect();
    let mut records = Vec::with_capacity(lines.len());
    for (i, (number, line)) in lines.iter().enumerate() {
        match serde_json::from_str::<EpisodeRecord>(line) {
            Ok(r) => records.push(r),
            Err(_) if i + 1 == lines.len() => break,
            Err(e) => bail!("line {}: not an episode record: {e}", number + 1),
        }
    }
    records.sort_by_key(|r| r.episode);
    Ok(records)
}

/// Read `DIR/metrics.jsonl`.
pub fn read_metrics(run_dir: &Path) -> Result<Vec<EpisodeRecord>> {
    let path = run_dir.join(METRICS_FILE);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    parse_metrics(&text).with_context(|| format!("parsing {}", path.display()))
}

/// The mean of the last 10 % of the episodes (`uavirs_rl::run_dir::last_tenth`): the end-of-training
/// figure `summary.json` carries too, recomputed here so a run without a summary (killed,
/// still training) can be reported.
pub fn tail_mean(records: &[EpisodeRecord]) -> Option<EpisodeRecord> {
    let last = records.last()?;
    let tail: Vec<EpisodeMetrics> = uavirs_rl::run_dir::last_tenth(records)
        .iter()
        .map(|r| r.metrics)
        .collect();
    let m = uavirs_rl::run_dir::MeanMetrics::of(&tail);
    Some(EpisodeRecord {
        metrics: EpisodeMetrics {
            episode: last.episode,
            slots: last.slots,
            mean_reward: m.mean_reward,
            total_reward: m.total_reward,
            secrecy_rate: m.secrecy_rate,
            max_sll: m.max_sll,
            max_sll_db: m.max_sll_db,
            energy_j: m.energy_j,
            violations: m.violations.round() as u32,
        },
        ..last.clone()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(ep: u64, reward: f64) -> String {
        format!(
            r#"{{"episode":{ep},"algo":"hmca","mean_reward":{reward},"total_reward":1.0,"secrecy_rate":2e6,"max_sll":0.99,"max_sll_db":-0.05,"energy_j":130000.0,"violations":0,"updates":10,"wall_s":1.5,"extra":true}}"#
        )
    }

    #[test]
    fn parses_sorts_and_ignores_unknown_fields() {
        let text = format!("{}\n{}\n\n", line(1, 2.0), line(0, 1.0));
        let r = parse_metrics(&text).unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].episode, 0);
        assert_eq!(r[1].mean_reward, 2.0);
        assert_eq!(r[0].algo, "hmca");
    }

    #[test]
    fn drops_a_half_written_last_line_only() {
        let text = format!("{}\n{{\"episode\":1,\"mean_rew", line(0, 1.0));
        assert_eq!(parse_metrics(&text).unwrap().len(), 1);
        let bad_middle = format!("garbage\n{}\n", line(0, 1.0));
        let err = parse_metrics(&bad_middle).unwrap_err().to_string();
        assert!(err.contains("line 1"), "{err}");
    }

    #[test]
    fn tail_mean_averages_the_last_tenth_as_the_summary_does() {
        let text: String = (0..30).map(|e| line(e, e as f64) + "\n").collect();
        let r = parse_metrics(&text).unwrap();
        // 3 of 30, as summary.json counts.
        assert_eq!(tail_mean(&r).unwrap().mean_reward, 28.0);
        assert_eq!(tail_mean(&r[..5]).unwrap().mean_reward, 4.0);
        assert!(tail_mean(&[]).is_none());
    }
}
