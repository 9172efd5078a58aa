//! Prometheus text exposition of [`Stats`] on a tiny HTTP/1.1 endpoint.
//!
//! One GET per connection is all a scraper needs, so a hand-written responder on a tokio
//! `TcpListener` avoids an HTTP framework; anything that is not `GET /metrics` gets a 404.

use crate::state::Stats;
use std::fmt::Write as _;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;

/// Renders every metric in the Prometheus text format.
pub fn render(s: &Stats) -> String {
    let g = |c: &std::sync::atomic::AtomicU64| c.load(Ordering::Relaxed) as f64;
    let rows: [(&str, &str, &str, f64); 32] = [
        (
            "uavirs_policy_version",
            "gauge",
            "Version of the latest published actor weights",
            g(&s.policy_version),
        ),
        (
            "uavirs_replay_size",
            "gauge",
            "Transitions held by the learner",
            g(&s.replay_size),
        ),
        (
            "uavirs_transitions_ingested_total",
            "counter",
            "Transitions inserted",
            g(&s.transitions_ingested),
        ),
        (
            "uavirs_transitions_received_total",
            "counter",
            "Transitions read off the ingest streams (env steps delivered by workers)",
            g(&s.transitions_received),
        ),
        (
            "uavirs_trainer_idle_seconds_total",
            "counter",
            "Time the training thread waited for a batch (high: the workers are the limit)",
            g(&s.trainer_idle_ns) / 1e9,
        ),
        (
            "uavirs_transitions_duplicate_total",
            "counter",
            "Re-sent transitions dropped by (worker, sequence)",
            g(&s.transitions_duplicate),
        ),
        (
            "uavirs_transitions_stale_total",
            "counter",
            "On-policy transitions dropped as too old",
            g(&s.transitions_stale),
        ),
        (
            "uavirs_batches_rejected_total",
            "counter",
            "Batches refused as invalid",
            g(&s.batches_rejected),
        ),
        (
            "uavirs_sequence_gaps_total",
            "counter",
            "Batches that skipped sequence numbers",
            g(&s.sequence_gaps),
        ),
        (
            "uavirs_updates_total",
            "counter",
            "Learner updates",
            g(&s.updates),
        ),
        (
            "uavirs_episodes_total",
            "counter",
            "Episodes reported by workers",
            g(&s.episodes),
        ),
        (
            "uavirs_episode_budget",
            "gauge",
            "Episodes after which the run ends",
            g(&s.episode_budget),
        ),
        (
            "uavirs_workers_connected",
            "gauge",
            "Workers with an open ingest stream",
            f64::from(s.workers_connected.load(Ordering::Relaxed)),
        ),
        (
            "uavirs_ingest_queue_full_total",
            "counter",
            "Times a handler waited on a full ingest queue",
            g(&s.ingest_queue_full),
        ),
        (
            "uavirs_episode_secrecy_rate",
            "gauge",
            "Mean secrecy rate of the latest episode (bit/s)",
            s.last_secrecy_rate.get(),
        ),
        (
            "uavirs_episode_max_sll_db",
            "gauge",
            "Max side-lobe level of the latest episode (dB)",
            s.last_max_sll_db.get(),
        ),
        (
            "uavirs_episode_energy_j",
            "gauge",
            "Energy of the latest episode, all UAVs (J)",
            s.last_energy_j.get(),
        ),
        (
            "uavirs_episode_mean_reward",
            "gauge",
            "Mean reward of the latest episode",
            s.last_mean_reward.get(),
        ),
        (
            "uavirs_policy_lag",
            "gauge",
            "Updates between the weights the latest batch was acted with and the learner's",
            g(&s.policy_lag),
        ),
        (
            "uavirs_updates_nonfinite_total",
            "counter",
            "Updates with a non-finite loss or weight (rolled back to the last checkpoint)",
            g(&s.updates_nonfinite),
        ),
        (
            "uavirs_checkpoint_failures_total",
            "counter",
            "Periodic checkpoints that failed (retried with back-off; training goes on)",
            g(&s.checkpoint_failures),
        ),
        (
            "uavirs_log_write_failures_total",
            "counter",
            "Failed appends to metrics.jsonl (the lines wait in memory)",
            g(&s.log_write_failures),
        ),
        (
            "uavirs_log_lines_pending",
            "gauge",
            "Episode lines not yet written to metrics.jsonl",
            g(&s.log_lines_pending),
        ),
        (
            "uavirs_connections_open",
            "gauge",
            "TCP connections holding a slot on the gRPC port",
            g(&s.connections_open),
        ),
        (
            "uavirs_connections_refused_total",
            "counter",
            "Connections closed at once (over --max-connections, or silent past the greeting timeout)",
            g(&s.connections_refused),
        ),
        (
            "uavirs_accept_errors_total",
            "counter",
            "Failed accepts on either port (e.g. out of file descriptors)",
            g(&s.accept_errors),
        ),
        (
            "uavirs_weights_streams",
            "gauge",
            "Open Weights streams (bounded by --max-weights-streams)",
            g(&s.weights_streams),
        ),
        (
            "uavirs_wal_bytes",
            "gauge",
            "Write-ahead log not yet covered by a checkpoint (bytes)",
            g(&s.wal_bytes),
        ),
        (
            "uavirs_wal_failures_total",
            "counter",
            "Failed write-ahead log appends (those batches are durable only from the next checkpoint)",
            g(&s.wal_failures),
        ),
        (
            "uavirs_wal_records_replayed",
            "gauge",
            "Write-ahead log records replayed at start (batches and registrations since the checkpoint)",
            g(&s.wal_records_replayed),
        ),
        (
            "uavirs_run_done",
            "gauge",
            "1 once the episode budget is reached",
            f64::from(u8::from(s.done.load(Ordering::Relaxed))),
        ),
        ("uavirs_up", "gauge", "The learner is serving", 1.0),
    ];
    let mut out = String::with_capacity(4096);
    for (name, kind, help, value) in rows {
        let _ = writeln!(
            out,
            "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {value}"
        );
    }
    out
}

/// Connections the endpoint serves at once; more are closed on accept (a scraper needs one).
pub const MAX_CONNECTIONS: usize = 16;
/// How long a client may take to send its request.
const READ_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

/// Serves `/metrics` until the task is dropped. Bounded: at most [`MAX_CONNECTIONS`] at once,
/// one read of at most 1 KiB within [`READ_TIMEOUT`] each.
pub async fn serve(listener: TcpListener, stats: Arc<Stats>) {
    let slots = Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
    loop {
        let Some(mut sock) = crate::limits::accept(&listener, &stats).await else {
            continue;
        };
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            continue;
        };
        let stats = stats.clone();
        tokio::spawn(async move {
            let _slot = slot;
            let mut buf = [0u8; 1024];
            let n = match tokio::time::timeout(READ_TIMEOUT, sock.read(&mut buf)).await {
                Ok(Ok(n)) => n,
                _ => return,
            };
            let head = String::from_utf8_lossy(&buf[..n]);
            let response = if head.starts_with("GET /metrics") {
                let body = render(&stats);
                format!(
                    "HTTP/1.1 200 OK\r\nContent-Type: text/plain; version=0.0.4\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                    body.len()
                )
            } else {
                "HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
                    .to_string()
            };
            let _ = tokio::time::timeout(READ_TIMEOUT, sock.write_all(response.as_bytes())).await;
            let _ = sock.shutdown().await;
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_required_names() {
        let s = Stats::default();
        s.updates.store(7, Ordering::Relaxed);
        let text = render(&s);
        assert!(text.contains("\nuavirs_updates_total 7\n"));
        for name in [
            "uavirs_policy_version",
            "uavirs_workers_connected",
            "uavirs_episode_energy_j",
        ] {
            assert!(text.contains(name), "{name}");
        }
    }
}
