//! Conversions between protocol messages and the service's own types, and batch validation.
//!
//! Payloads travel as little-endian `f32` bytes: prost decodes a `bytes` field without a
//! per-element loop, and the learner checks length and finiteness once here.

use crate::backend::EpisodeMetrics;
use uavirs_proto::v1::{EpisodeReport, RegisterReply, TransitionBatch};
use uavirs_rl::api::TransitionLayout;

/// Appends the little-endian bytes of `values` to `out`.
pub fn encode_f32(values: &[f32], out: &mut Vec<u8>) {
    out.reserve(values.len() * 4);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Decodes `bytes` (a multiple of 4 long, checked by [`validate_batch`]) into `out`.
pub fn decode_f32(bytes: &[u8], out: &mut Vec<f32>) {
    out.clear();
    out.extend(
        bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
    );
}

/// The transition layout a learner announces at registration.
pub fn reply_layout(reply: &RegisterReply) -> TransitionLayout {
    TransitionLayout {
        state_dim: reply.state_dim as usize,
        agents: reply.agents as usize,
        action_dim: reply.action_dim as usize,
    }
}

/// `rows` packed rows of `value` that pass [`validate_batch`] (no episode ends), as payload
/// bytes: the filler of benchmarks and protocol tests.
pub fn filler_payload(layout: TransitionLayout, rows: usize, value: f32) -> Vec<u8> {
    let mut row = vec![value; layout.width()];
    row[layout.episode_end()] = 0.0;
    row[layout.progress()] = value.clamp(0.0, 1.0);
    let mut payload = Vec::with_capacity(rows * row.len() * 4);
    for _ in 0..rows {
        encode_f32(&row, &mut payload);
    }
    payload
}

/// Largest magnitude a packed value may have. Observations are normalised and rewards are
/// O(1) per slot (model §7), so anything near this is corrupt or forged; bounding it keeps a
/// client from driving the critics' targets (and Adam's second moments) to infinity.
pub const MAX_ABS_VALUE: f32 = 1e4;

/// Largest secrecy rate (bit/s) a report may give: 10^12, thousands of times a 1 MHz
/// channel's capacity at any SNR the model produces.
pub const MAX_ABS_RATE: f64 = 1e12;

/// What the learner accepts in one batch.
#[derive(Debug, Clone, Copy)]
pub struct BatchLimits {
    pub layout: TransitionLayout,
    pub max_rows: usize,
    /// Slots of one episode (a report of more is forged).
    pub episode_slots: u64,
}

/// Checks a batch's shape and contents; the error is the reason given to the worker.
///
/// Besides the shape: every value finite and bounded by [`MAX_ABS_VALUE`], the episode-end
/// flag 0 or 1, the training progress in [0, 1], and no more episode reports than rows that
/// end an episode, each within what one episode can be (a forged report must not be able to
/// spend the episode budget or write summary.json).
pub fn validate_batch(batch: &TransitionBatch, limits: &BatchLimits) -> Result<(), String> {
    let rows = batch.rows as usize;
    let seq = batch.sequence;
    if rows == 0 || rows > limits.max_rows {
        return Err(format!(
            "batch {seq}: {rows} rows (allowed 1..={})",
            limits.max_rows
        ));
    }
    let l = limits.layout;
    let width = l.width();
    let expected = rows * width * 4;
    if batch.payload.len() != expected {
        return Err(format!(
            "batch {seq}: payload is {} bytes, {rows} rows of width {width} need {expected}",
            batch.payload.len()
        ));
    }
    let mut ends = 0usize;
    let mut row = vec![0f32; width];
    for bytes in batch.payload.chunks_exact(width * 4) {
        for (v, b) in row.iter_mut().zip(bytes.chunks_exact(4)) {
            *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        if !row
            .iter()
            .all(|v| v.is_finite() && v.abs() <= MAX_ABS_VALUE)
        {
            return Err(format!(
                "batch {seq}: a value is non-finite or beyond ±{MAX_ABS_VALUE:e}"
            ));
        }
        let end = row[l.episode_end()];
        if end != 0.0 && end != 1.0 {
            return Err(format!("batch {seq}: episode-end flag {end} is not 0 or 1"));
        }
        ends += usize::from(end == 1.0);
        if !(0.0..=1.0).contains(&row[l.progress()]) {
            return Err(format!("batch {seq}: training progress outside [0, 1]"));
        }
    }
    if batch.episodes.len() > ends {
        return Err(format!(
            "batch {seq}: {} episode reports but only {ends} rows end an episode",
            batch.episodes.len()
        ));
    }
    batch
        .episodes
        .iter()
        .try_for_each(|e| check_report(e, limits))
        .map_err(|why| format!("batch {seq}: episode report {why}"))
}

fn check_report(e: &EpisodeReport, limits: &BatchLimits) -> Result<(), String> {
    let bound = f64::from(MAX_ABS_VALUE);
    let values = [
        e.mean_reward,
        e.total_reward,
        e.secrecy_rate,
        e.max_sll,
        e.max_sll_db,
        e.energy_j,
    ];
    if values.iter().any(|v| !v.is_finite()) {
        return Err("with a non-finite metric".into());
    }
    if e.slots == 0 || e.slots > limits.episode_slots {
        return Err(format!(
            "of {} slots (episodes have {})",
            e.slots, limits.episode_slots
        ));
    }
    // Per slot: at most one boundary violation per UAV and one collision per pair (model §5).
    let n = limits.layout.agents as u64;
    let most = e.slots * (n + n * n.saturating_sub(1) / 2);
    if e.violations > most {
        return Err(format!(
            "with {} violations in {} slots of {n} UAVs (at most {most})",
            e.violations, e.slots
        ));
    }
    if e.mean_reward.abs() > bound || e.total_reward.abs() > bound * e.slots as f64 {
        return Err("with a reward no slot can earn".into());
    }
    // The secrecy rate is signed (R_u - R_e before the positive part, model §3).
    if e.secrecy_rate.abs() > MAX_ABS_RATE {
        return Err("with a rate beyond any channel's".into());
    }
    if e.max_sll < 0.0 || e.energy_j < 0.0 {
        return Err("with a negative side-lobe level or energy".into());
    }
    Ok(())
}

/// A worker's report of a finished episode.
pub fn report(e: &EpisodeMetrics) -> EpisodeReport {
    EpisodeReport {
        episode: e.episode,
        slots: u64::from(e.slots),
        mean_reward: e.mean_reward,
        total_reward: e.total_reward,
        secrecy_rate: e.secrecy_rate,
        max_sll: e.max_sll,
        max_sll_db: e.max_sll_db,
        energy_j: e.energy_j,
        violations: u64::from(e.violations),
    }
}

/// The learner's side of an episode report; counts beyond `u32` saturate.
pub fn metrics(e: &EpisodeReport) -> EpisodeMetrics {
    let count = |n: u64| u32::try_from(n).unwrap_or(u32::MAX);
    EpisodeMetrics {
        episode: e.episode,
        slots: count(e.slots),
        mean_reward: e.mean_reward,
        total_reward: e.total_reward,
        secrecy_rate: e.secrecy_rate,
        max_sll: e.max_sll,
        max_sll_db: e.max_sll_db,
        energy_j: e.energy_j,
        violations: count(e.violations),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 1 agent, 1 state, 1 action: width 2 + 1 + 2 + 2 = 7.
    const LAYOUT: TransitionLayout = TransitionLayout {
        state_dim: 1,
        agents: 1,
        action_dim: 1,
    };
    const LIMITS: BatchLimits = BatchLimits {
        layout: LAYOUT,
        max_rows: 8,
        episode_slots: 10,
    };

    fn row(end: bool) -> [f32; 7] {
        let mut r = [0.5; 7];
        r[LAYOUT.episode_end()] = f32::from(u8::from(end));
        r
    }

    fn batch(rows: u32, values: &[f32]) -> TransitionBatch {
        let mut payload = Vec::new();
        encode_f32(values, &mut payload);
        TransitionBatch {
            rows,
            payload: payload.into(),
            ..TransitionBatch::default()
        }
    }

    fn report() -> EpisodeReport {
        EpisodeReport {
            slots: 10,
            mean_reward: -2.0,
            total_reward: -20.0,
            secrecy_rate: 3e6,
            max_sll: 0.2,
            max_sll_db: -7.0,
            energy_j: 1e5,
            ..EpisodeReport::default()
        }
    }

    #[test]
    fn round_trip_and_validation() {
        let values: Vec<f32> = [row(false), row(true)].concat();
        let mut b = batch(2, &values);
        b.episodes = vec![report()];
        assert_eq!(validate_batch(&b, &LIMITS), Ok(()));
        let mut out = Vec::new();
        decode_f32(&b.payload, &mut out);
        assert_eq!(out, values);
    }

    #[test]
    fn refuses_wrong_length_nan_huge_values_and_too_many_rows() {
        let refused = |b: &TransitionBatch| validate_batch(b, &LIMITS).is_err();
        assert!(refused(&batch(3, &row(false))));
        let mut nan = row(false);
        nan[0] = f32::NAN;
        assert!(refused(&batch(1, &nan)));
        let mut huge = row(false);
        huge[LAYOUT.rewards().start] = 1e30;
        assert!(refused(&batch(1, &huge)));
        let mut flag = row(false);
        flag[LAYOUT.episode_end()] = 0.5;
        assert!(refused(&batch(1, &flag)));
        assert!(refused(&batch(9, &[row(false); 9].concat())));
        assert!(refused(&batch(0, &[])));
    }

    #[test]
    fn refuses_forged_episode_reports() {
        let forged = |reports: Vec<EpisodeReport>| {
            let mut b = batch(1, &row(true));
            b.episodes = reports;
            validate_batch(&b, &LIMITS).is_err()
        };
        assert!(!forged(vec![report()]));
        assert!(forged(vec![report(); 2]), "more reports than episode ends");
        for bad in [
            EpisodeReport {
                mean_reward: 1e300,
                ..report()
            },
            EpisodeReport {
                secrecy_rate: f64::INFINITY,
                ..report()
            },
            EpisodeReport {
                slots: 11,
                ..report()
            },
            EpisodeReport {
                violations: 11,
                ..report()
            },
            EpisodeReport {
                energy_j: -1.0,
                ..report()
            },
        ] {
            assert!(forged(vec![bad]), "{bad:?}");
        }
    }

    /// Collisions count per pair, so 4 UAVs can rack up 4 + 6 violations in one slot.
    #[test]
    fn violations_count_boundaries_and_colliding_pairs() {
        let limits = BatchLimits {
            layout: TransitionLayout {
                agents: 4,
                ..LAYOUT
            },
            ..LIMITS
        };
        let with = |violations| EpisodeReport {
            slots: 2,
            violations,
            ..report()
        };
        assert_eq!(check_report(&with(20), &limits), Ok(()));
        assert!(check_report(&with(21), &limits).is_err());
    }
}
