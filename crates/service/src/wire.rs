//! Conversions between protocol messages and the service's own types, and batch validation.
//!
//! Payloads travel as little-endian `f32` bytes: prost decodes a `bytes` field without a
//! per-element loop, and the learner checks length and finiteness once here.

use crate::backend::EpisodeMetrics;
use tonic::Status;
use uavirs_proto::v1::{EpisodeReport, TransitionBatch};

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

/// Checks what can be checked without the learner's state: shape and finiteness.
pub fn validate_batch(
    batch: &TransitionBatch,
    width: usize,
    max_rows: usize,
) -> Result<(), Status> {
    let rows = batch.rows as usize;
    if rows == 0 || rows > max_rows {
        return Err(Status::invalid_argument(format!(
            "batch {}: {rows} rows (allowed 1..={max_rows})",
            batch.sequence
        )));
    }
    let expected = rows * width * 4;
    if batch.payload.len() != expected {
        return Err(Status::invalid_argument(format!(
            "batch {}: payload is {} bytes, {rows} rows of width {width} need {expected}",
            batch.sequence,
            batch.payload.len()
        )));
    }
    let finite = batch
        .payload
        .chunks_exact(4)
        .all(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite());
    if !finite {
        return Err(Status::invalid_argument(format!(
            "batch {}: payload holds a non-finite number",
            batch.sequence
        )));
    }
    for e in &batch.episodes {
        let values = [
            e.mean_reward,
            e.total_reward,
            e.secrecy_rate,
            e.max_sll,
            e.max_sll_db,
            e.energy_j,
        ];
        if values.iter().any(|v| !v.is_finite()) {
            return Err(Status::invalid_argument(format!(
                "batch {}: episode report with a non-finite metric",
                batch.sequence
            )));
        }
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

    fn batch(rows: u32, values: &[f32]) -> TransitionBatch {
        let mut payload = Vec::new();
        encode_f32(values, &mut payload);
        TransitionBatch {
            rows,
            payload: payload.into(),
            ..TransitionBatch::default()
        }
    }

    #[test]
    fn round_trip_and_validation() {
        let b = batch(2, &[1.0, 2.0, 3.0, 4.0]);
        assert!(validate_batch(&b, 2, 8).is_ok());
        let mut out = Vec::new();
        decode_f32(&b.payload, &mut out);
        assert_eq!(out, [1.0, 2.0, 3.0, 4.0]);
    }

    #[test]
    fn refuses_wrong_length_nan_and_too_many_rows() {
        let code = |b: &TransitionBatch, max| validate_batch(b, 2, max).unwrap_err().code();
        assert_eq!(code(&batch(3, &[1.0; 4]), 8), tonic::Code::InvalidArgument);
        assert_eq!(
            code(&batch(2, &[1.0, f32::NAN, 0.0, 0.0]), 8),
            tonic::Code::InvalidArgument
        );
        assert_eq!(code(&batch(2, &[1.0; 4]), 1), tonic::Code::InvalidArgument);
        assert_eq!(code(&batch(0, &[]), 8), tonic::Code::InvalidArgument);
    }
}
