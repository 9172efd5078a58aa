//! Durability of what the learner acknowledges: kill -9 of the learner at many moments of
//! one run, with the write-ahead log fsynced before every acknowledgement.

mod common;
use common::*;
use std::collections::HashMap;

/// The `key=value` fields of a log line.
fn fields(line: &str) -> HashMap<String, u64> {
    line.split_whitespace()
        .filter_map(|t| {
            let (k, v) = t.split_once('=')?;
            Some((k.to_string(), v.parse().ok()?))
        })
        .collect()
}

/// A small xorshift generator: the kill moments vary, and a failure reproduces.
fn next(state: &mut u64) -> u64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    *state
}

/// Ten kill -9s of the learner, each after a pseudo-random number of newly ingested rows
/// (so some land mid-batch, mid-episode or mid-checkpoint), each followed by `--resume` on
/// the same port while two workers keep streaming. Afterwards every batch a worker saw
/// acknowledged is in the learner's final counters exactly once (rows and episodes), no
/// sequence was skipped, and the episode log is numbered without a hole or a repeat.
#[test]
fn ten_kills_of_the_learner_lose_and_double_nothing_acknowledged() {
    let dir = scratch("wal");
    let cfg = small_config(&dir, 1_000_000, 3);
    let run = dir.join("run");
    let run_s = run.display().to_string();
    let port = free_port();
    let args = ["--wal-fsync", "always", "--resume", run_s.as_str()];
    let mut learner = start_learner(&run, &cfg, port, &args);
    let mut workers: Vec<Proc> = (0..2)
        .map(|i| start_worker(&learner.grpc, &format!("w{i}"), &[]))
        .collect();
    let mut rng = 0x2545_f491_4f6c_dd1d_u64;
    let mut replayed = 0.0;
    for round in 0..10 {
        let start = wait_metrics(&learner.metrics, "metrics", |_| true);
        let from = m(&start, "uavirs_transitions_ingested_total");
        let more = (20 + next(&mut rng) % 300) as f64;
        wait_metrics(&learner.metrics, "rows to arrive", |x| {
            m(x, "uavirs_transitions_ingested_total") >= from + more
        });
        learner.proc.child.kill().unwrap();
        learner.proc.wait_exit();
        let log = learner.proc.log();
        assert!(!log.contains("sequence gap"), "{log}");
        learner = start_learner(&run, &cfg, port, &args);
        let back = wait_metrics(&learner.metrics, "metrics", |_| true);
        replayed += m(&back, "uavirs_wal_records_replayed");
        eprintln!("round {round}: killed after {more} more rows; resumed");
    }
    assert!(replayed > 0.0, "the log was replayed at least once");
    wait_metrics(&learner.metrics, "training to go on", |x| {
        m(x, "uavirs_workers_connected") == 2.0
    });
    let mut sent = (0, 0);
    for w in &mut workers {
        w.term();
        assert!(w.wait_exit().success(), "{}", w.log());
        let totals = fields(&w.wait_line("acknowledged totals"));
        assert_eq!(totals["lost_by_learner"], 0, "{}", w.log());
        sent.0 += totals["rows"];
        sent.1 += totals["episodes"];
    }
    learner.proc.term();
    assert!(learner.proc.wait_exit().success(), "{}", learner.proc.log());
    assert!(!learner.proc.log().contains("sequence gap"));
    let c = counters(&run);
    assert_eq!(
        (
            c["transitions_inserted"].as_u64().unwrap(),
            c["episodes"].as_u64().unwrap()
        ),
        sent,
        "rows and episodes the learner holds = those acknowledged to the workers: {c}"
    );
    let n = sent.1;
    assert_eq!(
        episode_numbers(&run),
        (0..n).collect::<Vec<_>>(),
        "episode log contiguous"
    );
}
