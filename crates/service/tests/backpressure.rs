//! Over real gRPC: a client that streams batches without end and never reads its acks does
//! not stop the learner or another worker (its stream is held back by the bounded ack
//! channel and HTTP/2 flow control; see the unit test in `learner::grpc` for the bound).

use std::sync::Arc;
use tokio::sync::mpsc;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::{Channel, Endpoint};
use uavirs_proto::PROTOCOL_VERSION;
use uavirs_proto::v1::learner_client::LearnerClient;
use uavirs_proto::v1::{RegisterRequest, TransitionBatch};
use uavirs_rl::config::RunConfig;
use uavirs_service::learner::{self, LearnerOptions};
use uavirs_service::stand_in::StandIn;

/// HTTP/2's default 64 KiB windows, so the stalled client buffers little.
async fn connect(addr: std::net::SocketAddr) -> LearnerClient<Channel> {
    let channel = Endpoint::from_shared(format!("http://{addr}"))
        .unwrap()
        .initial_stream_window_size(65_535)
        .initial_connection_window_size(65_535)
        .connect()
        .await
        .unwrap();
    LearnerClient::new(channel)
}

async fn register(c: &mut LearnerClient<Channel>, name: &str, run_id: u64) -> u32 {
    c.register(RegisterRequest {
        protocol_version: PROTOCOL_VERSION,
        name: name.into(),
        envs: 1,
        config_hash: None,
        run_id,
    })
    .await
    .unwrap()
    .into_inner()
    .worker_id
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_ignoring_acks_does_not_block_another() {
    let shape = StandIn::default();
    let layout = shape.layout();
    let out = std::env::temp_dir().join(format!("uavirs-backpressure-{}", std::process::id()));
    let mut cfg = RunConfig::default();
    cfg.train.episodes = u64::MAX / 4;
    cfg.train.checkpoint_every = 0;
    let opts = LearnerOptions {
        listen: ([127, 0, 0, 1], 0).into(),
        config: Some(cfg),
        out: out.clone(),
        ack_window: 4,
        ..LearnerOptions::default()
    };
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let handle = learner::start(opts, Arc::new(shape), async {
        let _ = stop_rx.await;
    })
    .await
    .unwrap();
    let payload: bytes::Bytes = uavirs_service::wire::filler_payload(layout, 1, 0.5).into();
    let batch = move |worker_id, run_id, sequence| TransitionBatch {
        worker_id,
        run_id,
        sequence,
        policy_version: 0,
        rows: 1,
        payload: payload.clone(),
        episodes: vec![],
    };

    // A: sends without end, holds its ack stream and never reads it.
    let mut a = connect(handle.addr).await;
    let a_id = register(&mut a, "ignores-acks", 1).await;
    let make = batch.clone();
    let endless = tokio_stream::iter(0u64..).map(move |s| make(a_id, 1, s));
    let a_acks = a.ingest(endless).await.unwrap().into_inner();

    // B: a well-behaved worker with 4 batches in flight gets every batch acknowledged.
    let mut b = connect(handle.addr).await;
    let b_id = register(&mut b, "reads-acks", 2).await;
    let (tx, rx) = mpsc::channel(8);
    let mut b_acks = b
        .ingest(ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    let total = 200u64;
    let mut sent = 0;
    while sent < 4 {
        tx.send(batch(b_id, 2, sent)).await.unwrap();
        sent += 1;
    }
    let mut acked = 0;
    while acked < total {
        let ack = b_acks.message().await.unwrap().expect("ack");
        assert_eq!(ack.sequence, acked);
        assert_eq!(ack.inserted, 1);
        acked += 1;
        if sent < total {
            tx.send(batch(b_id, 2, sent)).await.unwrap();
            sent += 1;
        }
    }
    drop(a_acks);
    drop(tx);
    let _ = stop_tx.send(());
    handle.wait().await.unwrap();
    let _ = std::fs::remove_dir_all(&out);
}
