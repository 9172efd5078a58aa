//! Multi-process tests of the training service: a real `learner` and real `worker` processes
//! on loopback (harness in `common/`).

mod common;
use common::*;
use std::io::Write;
use std::net::{SocketAddr, TcpStream};

#[test]
fn end_to_end_three_workers_train_to_the_budget() {
    let dir = scratch("e2e");
    let cfg = small_config(&dir, 60, 20);
    let run = dir.join("run");
    let mut learner = start_learner(&run, &cfg, 0, &[]);
    let mut workers: Vec<Proc> = (0..3)
        .map(|i| start_worker(&learner.grpc, &format!("w{i}"), &[]))
        .collect();
    let status = learner.proc.wait_exit();
    assert!(status.success(), "learner failed:\n{}", learner.proc.log());
    for w in &mut workers {
        let ok = w.wait_exit().success();
        let log = w.log();
        assert!(ok, "{} failed:\n{log}", w.name);
        assert!(
            log.contains("applied weights"),
            "{} never received weights:\n{log}",
            w.name
        );
        assert!(
            log.contains("RunOver"),
            "{} was not told the run is over:\n{log}",
            w.name
        );
    }
    let c = counters(&run);
    assert_eq!(c["episodes"], 60);
    assert!(
        c["updates"].as_u64().unwrap() > 0 && c["policy_version"].as_u64().unwrap() > 0,
        "{c}"
    );
    assert!(c["transitions_inserted"].as_u64().unwrap() >= 64, "{c}");
    assert_eq!(episode_numbers(&run), (0..60).collect::<Vec<_>>());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["episodes"], 60);
    assert!(run.join("config.toml").is_file());
}

/// n-step rows travel from workers as one-step rows do. Batches of 2 slots with n = 4 start
/// every episode with batches that complete no window: the workers skip them and the run still
/// reaches its budget with every episode counted once.
#[test]
fn n_step_rows_from_workers_train_to_the_budget() {
    let dir = scratch("nstep");
    let cfg = small_config(&dir, 24, 0);
    let mut text = std::fs::read_to_string(&cfg).unwrap();
    text.push_str("n_step = 4\n");
    std::fs::write(&cfg, text).unwrap();
    let run = dir.join("run");
    let mut learner = start_learner(&run, &cfg, 0, &[]);
    let mut workers: Vec<Proc> = (0..2)
        .map(|i| start_worker(&learner.grpc, &format!("w{i}"), &["--batch-slots", "2"]))
        .collect();
    assert!(learner.proc.wait_exit().success(), "{}", learner.proc.log());
    for w in &mut workers {
        let ok = w.wait_exit().success();
        let log = w.log();
        assert!(ok, "{} failed:\n{log}", w.name);
    }
    let c = counters(&run);
    assert_eq!(c["episodes"], 24);
    assert!(c["updates"].as_u64().unwrap() > 0, "{c}");
    assert_eq!(episode_numbers(&run), (0..24).collect::<Vec<_>>());
    let saved = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(saved.contains("n_step = 4"), "{saved}");
}

#[test]
fn local_workers_run_the_whole_job_from_one_command() {
    let dir = scratch("local");
    let cfg = small_config(&dir, 20, 0);
    let run = dir.join("run");
    let mut learner = start_learner(&run, &cfg, 0, &["--local-workers", "2", "--envs", "2"]);
    assert!(learner.proc.wait_exit().success(), "{}", learner.proc.log());
    assert_eq!(counters(&run)["episodes"], 20);
    assert!(learner.proc.log().contains("local-1"));
}

#[test]
fn a_killed_worker_does_not_stop_training_and_rejoins() {
    let dir = scratch("killworker");
    let cfg = small_config(&dir, 1_000_000, 0);
    let run = dir.join("run");
    let mut learner = start_learner(&run, &cfg, 0, &[]);
    let _w0 = start_worker(&learner.grpc, "w0", &[]);
    let mut w1 = start_worker(&learner.grpc, "w1", &[]);
    wait_metrics(&learner.metrics, "2 workers and some episodes", |x| {
        m(x, "uavirs_workers_connected") == 2.0 && m(x, "uavirs_episodes_total") >= 5.0
    });
    let id_of = |line: &str| {
        line.split_whitespace()
            .find(|t| t.starts_with("worker="))
            .map(str::to_string)
    };
    let first_id = id_of(&w1.wait_line("registered"));
    w1.child.kill().unwrap();
    let after_kill = wait_metrics(&learner.metrics, "the learner to notice", |x| {
        m(x, "uavirs_workers_connected") == 1.0
    });
    let e0 = m(&after_kill, "uavirs_episodes_total");
    wait_metrics(&learner.metrics, "training to go on", |x| {
        m(x, "uavirs_episodes_total") >= e0 + 10.0
    });
    let mut again = start_worker(&learner.grpc, "w1", &[]);
    let line = again.wait_line("registered");
    assert_eq!(
        id_of(&line),
        first_id,
        "a restarted w1 keeps its id: {line}"
    );
    let u = m(
        &scrape(&learner.metrics).unwrap(),
        "uavirs_transitions_ingested_total",
    );
    wait_metrics(&learner.metrics, "w1 back and ingest growing", |x| {
        m(x, "uavirs_workers_connected") == 2.0 && m(x, "uavirs_transitions_ingested_total") > u
    });
    learner.proc.term();
    assert!(learner.proc.wait_exit().success(), "{}", learner.proc.log());
}

#[test]
fn a_killed_learner_resumes_and_workers_reconnect() {
    let dir = scratch("killlearner");
    let cfg = small_config(&dir, 1_000_000, 5);
    let run = dir.join("run");
    let port = free_port();
    let mut learner = start_learner(&run, &cfg, port, &[]);
    let mut workers: Vec<Proc> = (0..2)
        .map(|i| start_worker(&learner.grpc, &format!("w{i}"), &[]))
        .collect();
    wait_metrics(&learner.metrics, "a few checkpoints", |x| {
        m(x, "uavirs_episodes_total") >= 12.0
    });
    learner.proc.child.kill().unwrap();
    learner.proc.wait_exit();
    for w in &mut workers {
        w.wait_line("connection lost");
        w.wait_line("learner unreachable");
    }
    let saved = counters(&run);
    let (saved_episodes, saved_updates) = (
        saved["episodes"].as_f64().unwrap(),
        saved["updates"].as_f64().unwrap(),
    );
    let run_s = run.display().to_string();
    let mut resumed = start_learner(&run, &cfg, port, &["--resume", &run_s]);
    resumed.proc.wait_line("resumed");
    let first = wait_metrics(&resumed.metrics, "metrics", |_| true);
    assert!(
        m(&first, "uavirs_episodes_total") >= saved_episodes,
        "episodes restored: {first:?}"
    );
    assert!(
        m(&first, "uavirs_updates_total") >= saved_updates,
        "updates restored: {first:?}"
    );
    wait_metrics(&resumed.metrics, "both workers back and training on", |x| {
        m(x, "uavirs_workers_connected") == 2.0
            && m(x, "uavirs_episodes_total") >= saved_episodes + 10.0
    });
    resumed.proc.term();
    assert!(resumed.proc.wait_exit().success(), "{}", resumed.proc.log());
    let end = counters(&run);
    assert_eq!(
        end["transitions_duplicate"], 0,
        "no duplicate transitions: {end}"
    );
    let numbers = episode_numbers(&run);
    let n = end["episodes"].as_u64().unwrap() as usize;
    assert_eq!(
        &numbers[..n],
        &(0..n as u64).collect::<Vec<_>>()[..],
        "episode numbering continues"
    );
    for w in &mut workers {
        w.term();
        assert!(w.wait_exit().success(), "{}", w.log());
    }
}

#[test]
fn mismatched_config_or_protocol_is_refused_clearly() {
    let dir = scratch("refuse");
    let cfg = small_config(&dir, 1_000_000, 0);
    let run = dir.join("run");
    let mut learner = start_learner(&run, &cfg, 0, &[]);
    let other = dir.join("other.toml");
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("hidden = 16", "hidden = 32");
    std::fs::write(&other, text).unwrap();
    let mut w = start_worker(
        &learner.grpc,
        "bad-config",
        &["--config", other.to_str().unwrap()],
    );
    assert!(!w.wait_exit().success());
    assert!(w.log().contains("config hash mismatch"), "{}", w.log());
    let mut w = start_worker(&learner.grpc, "bad-proto", &["--protocol-version", "99"]);
    assert!(!w.wait_exit().success());
    assert!(w.log().contains("protocol version mismatch"), "{}", w.log());
    let mut good = start_worker(&learner.grpc, "good", &["--config", cfg.to_str().unwrap()]);
    good.wait_line("registered");
    learner.proc.term();
    assert!(learner.proc.wait_exit().success());
}

mod bad_input {
    //! Hostile clients against a running learner.
    use super::*;
    use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
    use tonic::{Code, Status};
    use uavirs_proto::bytes::{Buf, BufMut};
    use uavirs_proto::v1::learner_client::LearnerClient;
    use uavirs_proto::v1::{Ack, RegisterRequest, StatusRequest, TransitionBatch};
    use uavirs_rl::api::TransitionLayout;

    /// Sends raw bytes as a gRPC message (to deliver malformed protobuf).
    #[derive(Default)]
    struct Raw;
    impl Codec for Raw {
        type Encode = Vec<u8>;
        type Decode = Vec<u8>;
        type Encoder = Raw;
        type Decoder = Raw;
        fn encoder(&mut self) -> Raw {
            Raw
        }
        fn decoder(&mut self) -> Raw {
            Raw
        }
    }
    impl Encoder for Raw {
        type Item = Vec<u8>;
        type Error = Status;
        fn encode(&mut self, item: Vec<u8>, dst: &mut EncodeBuf<'_>) -> Result<(), Status> {
            dst.put_slice(&item);
            Ok(())
        }
    }
    impl Decoder for Raw {
        type Item = Vec<u8>;
        type Error = Status;
        fn decode(&mut self, src: &mut DecodeBuf<'_>) -> Result<Option<Vec<u8>>, Status> {
            let mut v = vec![0; src.remaining()];
            src.copy_to_slice(&mut v);
            Ok(Some(v))
        }
    }

    fn batch(
        worker_id: u32,
        run_id: u64,
        sequence: u64,
        rows: u32,
        layout: TransitionLayout,
        bytes_extra: usize,
    ) -> TransitionBatch {
        let mut payload = uavirs_service::wire::filler_payload(layout, rows as usize, 0.25);
        payload.extend(std::iter::repeat_n(0u8, bytes_extra));
        TransitionBatch {
            worker_id,
            run_id,
            sequence,
            policy_version: 0,
            rows,
            payload: payload.into(),
            episodes: vec![],
        }
    }

    /// One batch on a fresh stream: its ack (inserted rows, or `refused`) or the stream's error.
    async fn send_one(
        client: &mut LearnerClient<tonic::transport::Channel>,
        b: TransitionBatch,
    ) -> Result<Ack, Status> {
        let mut acks = client.ingest(tokio_stream_once(b)).await?.into_inner();
        match acks.message().await? {
            Some(a) => Ok(a),
            None => Err(Status::unknown("no ack")),
        }
    }

    fn tokio_stream_once(
        b: TransitionBatch,
    ) -> impl tonic::codegen::tokio_stream::Stream<Item = TransitionBatch> {
        tonic::codegen::tokio_stream::iter(vec![b])
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn malformed_oversized_wrong_length_and_garbage_are_refused() {
        let dir = scratch("badinput");
        let cfg = small_config(&dir, 1_000_000, 0);
        let run = dir.join("run");
        let learner = start_learner(&run, &cfg, 0, &["--max-message-mb", "1"]);
        let url = format!("http://{}", learner.grpc);
        let mut client = LearnerClient::connect(url.clone())
            .await
            .unwrap()
            .max_encoding_message_size(8 << 20);
        let reply = client
            .register(RegisterRequest {
                protocol_version: uavirs_proto::PROTOCOL_VERSION,
                name: "probe".into(),
                envs: 1,
                config_hash: None,
                run_id: 42,
            })
            .await
            .unwrap()
            .into_inner();
        let layout = uavirs_service::wire::reply_layout(&reply);
        let id = reply.worker_id;
        let ack = send_one(&mut client, batch(id, 42, 0, 4, layout, 0))
            .await
            .unwrap();
        assert_eq!(ack.inserted, 4);

        // Malformed protobuf on the ingest stream.
        let channel = tonic::transport::Endpoint::from_shared(url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let mut raw = tonic::client::Grpc::new(channel);
        raw.ready().await.unwrap();
        let path =
            tonic::codegen::http::uri::PathAndQuery::from_static("/uavirs.v1.Learner/Ingest");
        let garbage = vec![0xff, 0xff, 0xff, 0xff, 0x0f, 0x12, 0x34];
        let result = raw
            .streaming(tonic::Request::new(tonic_stream_raw(garbage)), path, Raw)
            .await;
        let code = match result {
            Err(s) => s.code(),
            Ok(resp) => resp.into_inner().message().await.unwrap_err().code(),
        };
        assert_ne!(code, Code::Ok, "malformed protobuf refused");

        // Oversized (above --max-message-mb 1) and unknown worker: the stream fails.
        let big = send_one(&mut client, batch(id, 42, 1, 4, layout, 2 << 20))
            .await
            .unwrap_err();
        assert!(
            matches!(
                big.code(),
                Code::OutOfRange | Code::ResourceExhausted | Code::Internal
            ),
            "{big:?}"
        );
        let stranger = send_one(&mut client, batch(99, 42, 0, 1, layout, 0))
            .await
            .unwrap_err();
        assert_eq!(stranger.code(), Code::InvalidArgument, "{stranger:?}");
        // Wrong payload length and NaN: refused by their acks (the sequence is consumed).
        let short = send_one(&mut client, batch(id, 42, 1, 4, layout, 3))
            .await
            .unwrap();
        assert!(short.refused && short.inserted == 0, "{short:?}");
        let mut nan = batch(id, 42, 2, 1, layout, 0);
        let mut p = nan.payload.to_vec();
        p[..4].copy_from_slice(&f32::NAN.to_le_bytes());
        nan.payload = p.into();
        let nan = send_one(&mut client, nan).await.unwrap();
        assert!(nan.refused && nan.reason.contains("non-finite"), "{nan:?}");

        // Random bytes on the port.
        let addr: SocketAddr = learner.grpc.parse().unwrap();
        let mut sock = TcpStream::connect(addr).unwrap();
        let noise: Vec<u8> = (0..4096u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        let _ = sock.write_all(&noise);
        drop(sock);

        // Still up, nothing accepted was lost, and a good batch still goes in.
        let mut client = LearnerClient::connect(url).await.unwrap();
        let status = client.status(StatusRequest {}).await.unwrap().into_inner();
        assert_eq!(status.transitions_ingested, 4);
        let ack = send_one(&mut client, batch(id, 42, 3, 2, layout, 0))
            .await
            .unwrap();
        assert_eq!(ack.inserted, 2);
        let status = client.status(StatusRequest {}).await.unwrap().into_inner();
        assert_eq!(status.transitions_ingested, 6);
        let metrics = scrape(&learner.metrics).unwrap();
        assert!(
            m(&metrics, "uavirs_batches_rejected_total") >= 4.0,
            "{metrics:?}"
        );
        // Re-sending an applied sequence is acknowledged as a duplicate, not inserted again.
        let again = send_one(&mut client, batch(id, 42, 3, 2, layout, 0))
            .await
            .unwrap();
        assert!(again.duplicate && again.inserted == 0, "{again:?}");
        let status = client.status(StatusRequest {}).await.unwrap().into_inner();
        assert_eq!(
            (status.transitions_ingested, status.transitions_duplicate),
            (6, 2)
        );
    }

    fn tonic_stream_raw(b: Vec<u8>) -> impl tonic::codegen::tokio_stream::Stream<Item = Vec<u8>> {
        tonic::codegen::tokio_stream::iter(vec![b])
    }
}
