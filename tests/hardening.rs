//! Faults and hostile input against the real programs: forged reports, a stopping or
//! restarted learner, names used twice, a failing disk, flags that used to panic.

mod common;
use common::*;
use std::path::Path;
use std::process::Command;
use tonic::transport::Channel;
use uavirs_proto::v1::learner_client::LearnerClient;
use uavirs_proto::v1::{Ack, EpisodeReport, RegisterReply, RegisterRequest, TransitionBatch};
use uavirs_rl::api::TransitionLayout;

async fn register(url: &str, name: &str, run_id: u64) -> (LearnerClient<Channel>, RegisterReply) {
    let mut client = LearnerClient::connect(url.to_string()).await.unwrap();
    let reply = client
        .register(RegisterRequest {
            protocol_version: uavirs_proto::PROTOCOL_VERSION,
            name: name.into(),
            envs: 1,
            config_hash: None,
            run_id,
        })
        .await
        .unwrap()
        .into_inner();
    (client, reply)
}

/// `rows` valid rows; `edit` may change each row's values before encoding.
fn rows(layout: TransitionLayout, n: usize, edit: impl Fn(&mut [f32])) -> Vec<u8> {
    let mut out = Vec::new();
    for _ in 0..n {
        let mut row = vec![0.25f32; layout.width()];
        row[layout.episode_end()] = 0.0;
        edit(&mut row);
        uavirs_service::wire::encode_f32(&row, &mut out);
    }
    out
}

fn report(slots: u64) -> EpisodeReport {
    EpisodeReport {
        slots,
        mean_reward: -2.0,
        total_reward: -2.0 * slots as f64,
        secrecy_rate: 3e6,
        max_sll: 0.3,
        max_sll_db: -5.0,
        energy_j: 1e4,
        ..EpisodeReport::default()
    }
}

/// Sends `batches` on one stream and returns their acks (the stream must stay open).
async fn send_all(client: &mut LearnerClient<Channel>, batches: Vec<TransitionBatch>) -> Vec<Ack> {
    let n = batches.len();
    let mut acks = client
        .ingest(tonic::codegen::tokio_stream::iter(batches))
        .await
        .unwrap()
        .into_inner();
    let mut out = Vec::new();
    for _ in 0..n {
        out.push(acks.message().await.unwrap().expect("an ack per batch"));
    }
    out
}

/// One row with 200 forged episode reports used to spend a 200-episode budget, write the
/// forged values into summary.json and stop every worker; a reward of 1e30 used to make the
/// critics non-finite. Now each batch is refused by its ack, the stream goes on, and a good
/// batch after them is inserted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forged_reports_and_huge_rewards_are_refused_not_the_run() {
    let dir = scratch("forged");
    let cfg = small_config(&dir, 200, 0);
    let run = dir.join("run");
    let learner = start_learner(&run, &cfg, 0, &[]);
    let url = format!("http://{}", learner.grpc);
    let (mut client, reply) = register(&url, "forger", 7).await;
    let layout = uavirs_service::wire::reply_layout(&reply);
    let batch = |sequence, payload: Vec<u8>, rows, episodes| TransitionBatch {
        worker_id: reply.worker_id,
        run_id: 7,
        sequence,
        policy_version: 0,
        rows,
        payload: payload.into(),
        episodes,
    };
    let ended = rows(layout, 1, |r| r[layout.episode_end()] = 1.0);
    let forged = batch(0, ended.clone(), 1, vec![report(10); 200]);
    let mut huge_report = report(10);
    huge_report.mean_reward = 1e300;
    let huge_value = batch(1, ended.clone(), 1, vec![huge_report]);
    let huge_reward = batch(
        2,
        rows(layout, 1, |r| r[layout.rewards().start] = 1e30),
        1,
        vec![],
    );
    let good = batch(3, ended, 1, vec![report(10)]);
    let acks = send_all(&mut client, vec![forged, huge_value, huge_reward, good]).await;
    for (ack, what) in acks
        .iter()
        .zip(["forged count", "1e300 report", "1e30 reward"])
    {
        assert!(ack.refused && ack.inserted == 0, "{what}: {ack:?}");
        assert!(
            !ack.shutdown,
            "{what}: a refused batch must not end the run"
        );
    }
    assert!(
        acks[0].reason.contains("episode reports"),
        "{:?}",
        acks[0].reason
    );
    assert_eq!(
        (acks[3].inserted, acks[3].refused, acks[3].episodes_done),
        (1, false, 1)
    );
    let metrics = scrape(&learner.metrics).unwrap();
    assert_eq!(m(&metrics, "uavirs_episodes_total"), 1.0);
    assert_eq!(m(&metrics, "uavirs_batches_rejected_total"), 3.0);
    assert_eq!(m(&metrics, "uavirs_run_done"), 0.0);
    assert!(!run.join("summary.json").exists());
}

/// SIGTERM used to make workers streaming into a full ingest queue exit 0 ("RunOver") and
/// drop their unacknowledged batches. A stopping learner is not a finished run: the workers
/// reconnect, and the resumed learner gets their batches.
#[test]
fn a_stopping_learner_makes_workers_reconnect_not_exit() {
    let dir = scratch("sigterm");
    let cfg = small_config(&dir, 1_000_000, 0);
    let run = dir.join("run");
    let port = free_port();
    let mut learner = start_learner(&run, &cfg, port, &["--ingest-queue", "1"]);
    let mut workers: Vec<Proc> = (0..6)
        .map(|i| start_worker(&learner.grpc, &format!("w{i}"), &["--batch-slots", "1"]))
        .collect();
    wait_metrics(&learner.metrics, "6 workers streaming", |x| {
        m(x, "uavirs_workers_connected") == 6.0 && m(x, "uavirs_episodes_total") >= 10.0
    });
    learner.proc.term();
    assert!(learner.proc.wait_exit().success(), "{}", learner.proc.log());
    let stopped = counters(&run);
    for w in &mut workers {
        w.wait_line("connection lost");
    }
    let run_s = run.display().to_string();
    let resumed = start_learner(&run, &cfg, port, &["--resume", &run_s]);
    let before = stopped["transitions_inserted"].as_f64().unwrap();
    wait_metrics(&resumed.metrics, "all 6 back and ingesting", |x| {
        m(x, "uavirs_workers_connected") == 6.0
            && m(x, "uavirs_transitions_ingested_total") > before
    });
    for w in &mut workers {
        let alive = w.child.try_wait().unwrap().is_none();
        let log = w.log();
        assert!(alive, "{} exited:\n{log}", w.name);
        assert!(!log.contains("RunOver"), "{}:\n{log}", w.name);
    }
}

/// MAPPO acts only on data of its newest policy. After kill -9 and `--resume` the learner's
/// policy version fell back to the checkpoint's while workers held a newer one: workers
/// ignored the "older" weights, every row was dropped as stale, and updates stopped for good.
/// Weights now carry the learner's epoch.
#[test]
fn mappo_keeps_updating_after_kill_and_resume() {
    let dir = scratch("mappo");
    let path = dir.join("mappo.toml");
    std::fs::write(
        &path,
        "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 10\n\
         [train]\nalgo = \"mappo\"\nepisodes = 1000000\nhidden = 16\nmappo_rollout = 40\n\
         mappo_minibatch = 20\nmappo_epochs = 1\ncheckpoint_every = 3\n",
    )
    .unwrap();
    let run = dir.join("run");
    let port = free_port();
    let mut learner = start_learner(&run, &path, port, &[]);
    let _workers: Vec<Proc> = (0..2)
        .map(|i| start_worker(&learner.grpc, &format!("w{i}"), &[]))
        .collect();
    // Well past a checkpoint, so the workers hold a version newer than the checkpoint's.
    wait_metrics(&learner.metrics, "updates past a checkpoint", |x| {
        m(x, "uavirs_updates_total") >= 8.0 && m(x, "uavirs_episodes_total") >= 8.0
    });
    learner.proc.child.kill().unwrap();
    learner.proc.wait_exit();
    let saved = counters(&run)["updates"].as_f64().unwrap();
    let run_s = run.display().to_string();
    let resumed = start_learner(&run, &path, port, &["--resume", &run_s]);
    wait_metrics(&resumed.metrics, "updates after the resume", |x| {
        m(x, "uavirs_updates_total") >= saved + 5.0
    });
}

/// Two processes under one `--id` used to supersede each other thousands of times a minute,
/// each losing the other's batches. The second is now refused while the first is live.
#[test]
fn a_live_worker_name_cannot_be_taken_over() {
    let dir = scratch("sameid");
    let cfg = small_config(&dir, 1_000_000, 0);
    let run = dir.join("run");
    let mut learner = start_learner(&run, &cfg, 0, &[]);
    let mut first = start_worker(&learner.grpc, "twin", &[]);
    first.wait_line("registered");
    wait_metrics(&learner.metrics, "the first twin streaming", |x| {
        m(x, "uavirs_workers_connected") == 1.0
    });
    let mut second = start_worker(&learner.grpc, "twin", &["--name-wait-s", "1"]);
    assert!(!second.wait_exit().success(), "{}", second.log());
    assert!(second.log().contains("in use"), "{}", second.log());
    let before = m(
        &scrape(&learner.metrics).unwrap(),
        "uavirs_transitions_ingested_total",
    );
    wait_metrics(&learner.metrics, "the first twin going on", |x| {
        m(x, "uavirs_transitions_ingested_total") > before
    });
    let log = learner.proc.log();
    assert_eq!(
        log.matches("worker registered").count(),
        1,
        "only the first twin registered:\n{log}"
    );
    let alive = first.child.try_wait().unwrap().is_none();
    assert!(alive, "{}", first.log());
}

/// A second learner on a run directory in use must refuse to start (it would interleave the
/// first one's write-ahead log and checkpoints), and leave the first one serving.
#[test]
fn a_second_learner_cannot_take_a_run_directory_in_use() {
    let dir = scratch("samedir");
    let cfg = small_config(&dir, 1_000_000, 0);
    let run = dir.join("run");
    let mut first = start_learner(&run, &cfg, 0, &[]);
    let out = run.display().to_string();
    let cfg_s = cfg.display().to_string();
    let args = [
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--out",
        &out,
        "--config",
        &cfg_s,
    ];
    let mut second = Proc::spawn("learner-2", learner_bin(), &args);
    assert!(!second.wait_exit().success(), "{}", second.log());
    assert!(
        second.log().contains("in use by another learner"),
        "{}",
        second.log()
    );
    let alive = first.proc.child.try_wait().unwrap().is_none();
    assert!(alive, "{}", first.proc.log());
    assert!(
        scrape(&first.metrics).is_some(),
        "the first learner still serves"
    );
}

/// A worker that reconnects to a learner serving another run (restarted on the same address
/// without `--resume`) must not feed it rows of the old one.
#[test]
fn a_worker_refuses_a_learner_serving_another_run() {
    let dir = scratch("otherrun");
    let cfg = small_config(&dir, 1_000_000, 0);
    let port = free_port();
    let mut first = start_learner(&dir.join("run-a"), &cfg, port, &[]);
    let mut worker = start_worker(&first.grpc, "w", &[]);
    worker.wait_line("registered");
    first.proc.child.kill().unwrap();
    first.proc.wait_exit();
    worker.wait_line("connection lost");
    let _second = start_learner(&dir.join("run-b"), &cfg, port, &[]);
    assert!(!worker.wait_exit().success(), "{}", worker.log());
    assert!(worker.log().contains("another run"), "{}", worker.log());
}

/// A checkpoint that cannot be written (here: `checkpoint.tmp` is a file, so the directory
/// cannot be made; on a real disk, ENOSPC) used to end the run. Training now goes on, the
/// failure is counted on /metrics, and the checkpoint is retried with back-off.
#[test]
fn a_failing_checkpoint_is_retried_while_training_goes_on() {
    let dir = scratch("diskfull");
    let cfg = small_config(&dir, 1_000_000, 2);
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    let blocker = run.join("checkpoint.tmp");
    std::fs::write(&blocker, "not a directory").unwrap();
    // Removing a file with remove_dir_all fails, so the first attempts fail.
    let mut learner = start_learner(&run, &cfg, 0, &[]);
    let _w = start_worker(&learner.grpc, "w", &[]);
    let failing = wait_metrics(&learner.metrics, "checkpoint failures", |x| {
        m(x, "uavirs_checkpoint_failures_total") >= 1.0
    });
    let episodes = m(&failing, "uavirs_episodes_total");
    wait_metrics(&learner.metrics, "training to go on", |x| {
        m(x, "uavirs_episodes_total") >= episodes + 6.0
    });
    assert!(!run.join("checkpoint").exists());
    std::fs::remove_file(&blocker).unwrap();
    learner
        .proc
        .wait_line("checkpoint written after earlier failures");
    assert!(run.join("checkpoint/counters.json").is_file());
    assert!(
        learner
            .proc
            .log()
            .contains("checkpoint failed; training goes on")
    );
    learner.proc.term();
    assert!(learner.proc.wait_exit().success(), "{}", learner.proc.log());
}

/// Every f32 in the `*.safetensors` files of `dir` is finite (and there is at least one file).
fn checkpoint_is_finite(dir: &Path) -> bool {
    let mut files = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "safetensors") {
            files += 1;
            let bytes = std::fs::read(&path).unwrap();
            let tensors = safetensors::SafeTensors::deserialize(&bytes).unwrap();
            for (name, t) in tensors.iter() {
                let finite = t.dtype() != safetensors::Dtype::F32
                    || t.data()
                        .chunks_exact(4)
                        .all(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite());
                if !finite {
                    eprintln!("{}: tensor {name} is not finite", path.display());
                    return false;
                }
            }
        }
    }
    files > 0
}

/// A learning rate of 1e30 makes the networks overflow within a few updates: a real
/// non-finite state, not a forged one (validation keeps non-finite data out). The learner
/// counts it, goes back to its last good checkpoint, never checkpoints a non-finite network,
/// and finishes the run.
#[test]
fn a_non_finite_update_rolls_back_and_the_run_goes_on() {
    let dir = scratch("nonfinite");
    let cfg = small_config(&dir, 16, 2);
    let mut text = std::fs::read_to_string(&cfg).unwrap();
    text.push_str("lr = 1e30\n");
    std::fs::write(&cfg, text).unwrap();
    let run = dir.join("run");
    let mut learner = start_learner(&run, &cfg, 0, &[]);
    let mut worker = start_worker(&learner.grpc, "w", &[]);
    // The whole run can take tens of milliseconds, over before a first scrape of /metrics:
    // judge it by its log and its files once it has ended.
    assert!(learner.proc.wait_exit().success(), "{}", learner.proc.log());
    let log = learner.proc.log();
    assert!(
        log.contains("non-finite update: rolled back to the last checkpoint"),
        "{log}"
    );
    assert!(run.join("summary.json").is_file(), "the run must finish");
    assert!(
        checkpoint_is_finite(&run.join("checkpoint")),
        "the final checkpoint holds a non-finite network"
    );
    assert!(worker.wait_exit().success(), "{}", worker.log());
}

fn run_program(program: &Path, args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(program).args(args).output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Flags that used to panic (`Duration::from_secs_f64` of a negative number, a channel of
/// 2^40 slots) are usage errors: a message and exit status 2.
#[test]
fn bad_flags_are_usage_errors_not_panics() {
    let worker = worker_bin();
    let learner = learner_bin();
    let cases: [(&Path, Vec<&str>); 7] = [
        (
            worker,
            vec!["--learner-addr", "x:1", "--backoff-max-s", "-1"],
        ),
        (
            worker,
            vec!["--learner-addr", "x:1", "--backoff-max-s", "NaN"],
        ),
        (
            worker,
            vec!["--learner-addr", "x:1", "--flush-timeout-s", "1e300"],
        ),
        (
            worker,
            vec!["--learner-addr", "x:1", "--max-in-flight", "0"],
        ),
        (learner, vec!["serve", "--ack-window", "1099511627776"]),
        (learner, vec!["serve", "--ingest-queue", "0"]),
        (learner, vec!["serve", "--max-message-mb", "0"]),
    ];
    for (program, args) in cases {
        let (code, stderr) = run_program(program, &args);
        assert_eq!(code, Some(2), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

/// `uavirs physics` with a 10^10-element IRS used to try to allocate it.
#[test]
fn physics_refuses_an_enormous_irs() {
    let mut child = Command::new(uavirs_bin())
        .arg("physics")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(
            br#"{"uavs": [[1, 2, 80]], "user": [150, 50, 0], "irs": {"rows": 100000, "cols": 100000}}"#,
        )
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("exceeds"), "{stderr}");
    assert!(out.stdout.is_empty());
}

fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .expect("VmRSS")
}

/// Raises this process's soft limit on open files to `want` if the hard limit allows.
fn allow_open_files(want: u64) -> bool {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: plain syscalls on a struct we own.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) != 0 || lim.rlim_max < want {
            return false;
        }
        lim.rlim_cur = lim.rlim_cur.max(want);
        libc::setrlimit(libc::RLIMIT_NOFILE, &lim) == 0
    }
}

/// 1 100 idle TCP connections on each port of a learner limited to 1 024 open files used to
/// make its next checkpoint fail with EMFILE and end the run; 300 Weights streams that never
/// read cost 2.35 MB each. Now the connection caps and the greeting timeout hold the line:
/// the learner trains, checkpoints and answers /metrics, and its memory stays bounded.
/// (During such a flood a *new* client may find every slot taken for up to the greeting
/// timeout; connected workers go on.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_connections_and_unread_streams_do_not_exhaust_the_learner() {
    if !allow_open_files(8192) {
        eprintln!("skipped: this test needs 8192 open files for its own connections");
        return;
    }
    let dir = scratch("flood");
    // Paper-sized actors (8 UAVs, hidden 256): each publication is ~2.4 MB.
    let path = dir.join("flood.toml");
    std::fs::write(
        &path,
        "[scenario.episode]\nslots = 10\n[train]\nalgo = \"hmca\"\nepisodes = 1000000\n\
         batch = 16\nlearning_starts = 32\nreplay_capacity = 2000\npublish_every = 1\ncheckpoint_every = 2\n",
    )
    .unwrap();
    let run = dir.join("run");
    // The default cap of 32 weights streams, 2 per worker id. Publications are encoded once and shared, so an
    // unread stream holds a reference, not a copy (with the cap lifted, 2 000 unread streams
    // and the sockets measured +178 MiB; with a copy each, 300 streams were +690 MiB).
    let mut learner = start_learner_with(&run, &path, 0, &[], Some(1024));
    let _w = start_worker(&learner.grpc, "w", &["--batch-slots", "1"]);
    wait_metrics(&learner.metrics, "published weights", |x| {
        m(x, "uavirs_policy_version") >= 1.0
    });
    let pid = learner.proc.child.id();
    let rss_before = rss_kib(pid);

    // 2 000 Weights streams that are never read, over 125 connections of 16 streams.
    let url = format!("http://{}", learner.grpc);
    let (_c, reply) = register(&url, "reader-that-never-reads", 9).await;
    let mut held = Vec::new();
    let mut refused = 0;
    for _ in 0..125 {
        let Ok(channel) = tonic::transport::Endpoint::from_shared(url.clone())
            .unwrap()
            .connect()
            .await
        else {
            refused += 16;
            continue;
        };
        for _ in 0..16 {
            let mut client = LearnerClient::new(channel.clone());
            let req = uavirs_proto::v1::WeightsRequest {
                worker_id: reply.worker_id,
                have_version: 0,
            };
            match client.weights(req).await {
                Ok(stream) => held.push(stream),
                Err(_) => refused += 1,
            }
        }
    }
    let mut idle = Vec::new();
    for addr in [&learner.grpc, &learner.metrics] {
        for _ in 0..1100 {
            if let Ok(s) = std::net::TcpStream::connect(addr.as_str()) {
                idle.push(s);
            }
        }
    }
    assert!(
        refused > 0,
        "every one of 2000 weights streams was accepted"
    );
    // One worker id holds at most MAX_WEIGHTS_STREAMS_PER_WORKER of them.
    assert_eq!(held.len(), 2, "one worker id's weights streams");
    // Training, checkpoints and /metrics go on.
    let now = m(&scrape_retry(&learner.metrics), "uavirs_episodes_total");
    wait_metrics(&learner.metrics, "training to go on", |x| {
        m(x, "uavirs_episodes_total") >= now + 4.0
    });
    let rss_growth_mib = rss_kib(pid).saturating_sub(rss_before) / 1024;
    eprintln!(
        "RSS growth {rss_growth_mib} MiB with {} idle sockets and {} unread weights streams",
        idle.len(),
        held.len()
    );
    assert!(rss_growth_mib < 200, "RSS grew by {rss_growth_mib} MiB");
    let log = learner.proc.log();
    assert!(!log.contains("checkpoint failed"), "{log}");
    assert!(!log.contains("Too many open files"), "{log}");
    drop(held);
    drop(idle);
    learner.proc.term();
    assert!(learner.proc.wait_exit().success(), "{}", learner.proc.log());
}

/// /metrics while idle connections still hold its slots (they time out after 5 s).
fn scrape_retry(addr: &str) -> std::collections::HashMap<String, f64> {
    wait_metrics(addr, "a /metrics answer", |_| true)
}

/// With `--auth-token-file`, a worker without the token (or with another) is refused and
/// exits non-zero; one with it trains. Without a token the learner refuses to listen beyond
/// loopback unless told `--insecure`.
#[test]
fn the_token_keeps_strangers_out() {
    let dir = scratch("token");
    let cfg = small_config(&dir, 1_000_000, 0);
    let token = dir.join("token");
    std::fs::write(&token, "0123456789abcdef0123456789abcdef\n").unwrap();
    let wrong = dir.join("wrong");
    std::fs::write(&wrong, "fedcba9876543210fedcba9876543210\n").unwrap();
    let token_s = token.display().to_string();
    let learner = start_learner(&dir.join("run"), &cfg, 0, &["--auth-token-file", &token_s]);
    for (name, extra) in [
        ("no-token", vec![]),
        (
            "wrong-token",
            vec!["--auth-token-file", wrong.to_str().unwrap()],
        ),
    ] {
        let mut w = start_worker(&learner.grpc, name, &extra);
        assert!(!w.wait_exit().success(), "{}", w.log());
        assert!(w.log().contains("token"), "{}", w.log());
    }
    let _good = start_worker(&learner.grpc, "good", &["--auth-token-file", &token_s]);
    wait_metrics(
        &learner.metrics,
        "the worker with the token training",
        |x| m(x, "uavirs_episodes_total") >= 2.0,
    );

    let (code, stderr) = run_program(
        learner_bin(),
        &[
            "serve",
            "--listen",
            "0.0.0.0:0",
            "--out",
            dir.join("open").to_str().unwrap(),
        ],
    );
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("--auth-token-file"), "{stderr}");
}

/// A self-signed certificate for `localhost` and 127.0.0.1, made with the openssl program
/// (the command docs/notes/deploy.md gives users).
fn self_signed(dir: &Path) -> (String, String) {
    let (cert, key) = (dir.join("cert.pem"), dir.join("key.pem"));
    let status = Command::new("openssl")
        .args([
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
        ])
        .args(["-nodes", "-days", "2", "-subj", "/CN=uavirs-learner"])
        .args(["-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1"])
        // An end-entity certificate: rustls refuses a CA certificate as the server's own.
        .args(["-addext", "basicConstraints=critical,CA:FALSE"])
        .arg("-keyout")
        .arg(&key)
        .arg("-out")
        .arg(&cert)
        .stderr(std::process::Stdio::null())
        .status()
        .expect("the openssl program makes the test certificate");
    assert!(status.success());
    (cert.display().to_string(), key.display().to_string())
}

/// With `--tls-cert/--tls-key` the learner speaks only TLS: a worker trusting its certificate
/// trains (token and all), a worker speaking plain HTTP/2 never registers, and `learner
/// health` answers over TLS. A file that is not a certificate is refused at start, exit 1.
#[test]
fn tls_serves_workers_that_trust_the_certificate_and_no_one_else() {
    let dir = scratch("tls");
    let cfg = small_config(&dir, 1_000_000, 0);
    let (cert, key) = self_signed(&dir);
    let token = dir.join("token");
    std::fs::write(&token, "0123456789abcdef0123456789abcdef\n").unwrap();
    let token_s = token.display().to_string();
    let tls = [
        "--tls-cert",
        &cert,
        "--tls-key",
        &key,
        "--auth-token-file",
        &token_s,
    ];
    let learner = start_learner(&dir.join("run"), &cfg, 0, &tls);
    let mut plain = start_worker(&learner.grpc, "plain", &["--auth-token-file", &token_s]);
    plain.wait_line("learner unreachable");
    let _good = start_worker(
        &learner.grpc,
        "trusting",
        &["--auth-token-file", &token_s, "--tls-ca", &cert],
    );
    wait_metrics(&learner.metrics, "the TLS worker training", |x| {
        m(x, "uavirs_episodes_total") >= 2.0 && m(x, "uavirs_workers_connected") == 1.0
    });
    assert!(!plain.log().contains("registered"), "{}", plain.log());
    let (code, out) = run_program(
        learner_bin(),
        &["health", "--addr", &learner.grpc, "--tls-ca", &cert],
    );
    assert_eq!(code, Some(0), "{out}");
    let (code, out) = run_program(
        learner_bin(),
        &[
            "health",
            "--addr",
            &format!("localhost:{}", learner.grpc.rsplit(':').next().unwrap()),
            "--tls-ca",
            &cert,
        ],
    );
    assert_eq!(code, Some(0), "by name: {out}");

    let (code, stderr) = run_program(
        learner_bin(),
        &[
            "serve",
            "--out",
            dir.join("bad").to_str().unwrap(),
            "--tls-cert",
            &token_s,
            "--tls-key",
            &key,
        ],
    );
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("not a PEM file"), "{stderr}");
}
