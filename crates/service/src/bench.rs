//! Loopback measurements of the service itself (`uavirs bench ingest` / `bench broadcast`).
//!
//! Both start an in-process learner on 127.0.0.1 with the stand-in backend, so what is timed
//! is the protocol path (protobuf, HTTP/2, queueing, replay copy, weight fan-out), not candle.

use crate::ServiceError;
use crate::backend::{Backend, RolloutEnv};
use crate::learner::{self, LearnerOptions};
use crate::stand_in::{StandIn, StandInLearner};
use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::Channel;
use uavirs_proto::PROTOCOL_VERSION;
use uavirs_proto::v1::learner_client::LearnerClient;
use uavirs_proto::v1::{RegisterRequest, TransitionBatch, WeightsRequest};
use uavirs_rl::RlError;
use uavirs_rl::api::{Learner, Policy, PolicyWeights, TransitionLayout, UpdateStats};
use uavirs_rl::config::RunConfig;

/// One ingest measurement.
#[derive(Debug, Clone, Serialize)]
pub struct IngestPoint {
    pub senders: usize,
    pub rows_per_batch: usize,
    pub row_bytes: usize,
    pub transitions: u64,
    pub seconds: f64,
    pub transitions_per_s: f64,
    pub megabytes_per_s: f64,
}

/// One broadcast measurement.
#[derive(Debug, Clone, Serialize)]
pub struct BroadcastPoint {
    pub workers: usize,
    pub weight_bytes: usize,
    pub publications: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

fn bench_config(replay_ratio: f64, publish_every: u64) -> RunConfig {
    let mut cfg = RunConfig::default();
    cfg.train.episodes = u64::MAX / 2;
    cfg.train.replay_capacity = 100_000;
    cfg.train.learning_starts = if replay_ratio == 0.0 { 100_000 } else { 1 };
    cfg.train.replay_ratio = replay_ratio;
    cfg.train.publish_every = publish_every;
    cfg.train.batch = 1;
    cfg
}

fn scratch_dir(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("uavirs-bench-{name}-{}", std::process::id()))
}

/// An in-process learner on 127.0.0.1 (port 0) with `backend`, and what stops it.
struct BenchLearner {
    handle: learner::LearnerHandle,
    stop: tokio::sync::oneshot::Sender<()>,
    out: std::path::PathBuf,
}

impl BenchLearner {
    async fn start(
        name: &str,
        cfg: RunConfig,
        backend: Arc<dyn Backend>,
    ) -> Result<Self, ServiceError> {
        let out = scratch_dir(name);
        let opts = LearnerOptions {
            listen: ([127, 0, 0, 1], 0).into(),
            config: Some(cfg),
            out: out.clone(),
            // Benchmarks open many streams from one process on purpose.
            connections: crate::limits::ConnectionLimits {
                max_connections: 4096,
                ..crate::limits::ConnectionLimits::default()
            },
            max_weights_streams: 4096,
            ..LearnerOptions::default()
        };
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let handle = learner::start(opts, backend, async {
            let _ = stop_rx.await;
        })
        .await?;
        Ok(Self { handle, stop, out })
    }

    async fn stop(self) {
        let _ = self.stop.send(());
        let _ = self.handle.wait().await;
        let _ = std::fs::remove_dir_all(&self.out);
    }
}

async fn client(addr: std::net::SocketAddr) -> Result<LearnerClient<Channel>, ServiceError> {
    let channel = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
        .map_err(|e| ServiceError::Config(e.to_string()))?
        .tcp_nodelay(true)
        .initial_stream_window_size(learner::HTTP2_STREAM_WINDOW)
        .initial_connection_window_size(learner::HTTP2_CONNECTION_WINDOW)
        .max_frame_size(learner::HTTP2_MAX_FRAME)
        .connect()
        .await?;
    Ok(LearnerClient::new(channel)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20))
}

async fn register(
    c: &mut LearnerClient<Channel>,
    name: &str,
    run_id: u64,
) -> Result<u32, ServiceError> {
    let r = c
        .register(RegisterRequest {
            protocol_version: PROTOCOL_VERSION,
            name: name.into(),
            envs: 1,
            config_hash: None,
            run_id,
        })
        .await?
        .into_inner();
    Ok(r.worker_id)
}

/// Streams the same batch for `duration` with `window` batches in flight; returns rows acked.
async fn sender(
    addr: std::net::SocketAddr,
    idx: usize,
    payload: bytes::Bytes,
    rows: u32,
    duration: Duration,
    window: usize,
) -> Result<u64, ServiceError> {
    let mut c = client(addr).await?;
    let run_id = 1000 + idx as u64;
    let id = register(&mut c, &format!("bench-{idx}"), run_id).await?;
    let (tx, rx) = mpsc::channel(window);
    let mut acks = c.ingest(ReceiverStream::new(rx)).await?.into_inner();
    let make = |sequence| TransitionBatch {
        worker_id: id,
        run_id,
        sequence,
        policy_version: 0,
        rows,
        payload: payload.clone(),
        episodes: vec![],
    };
    let mut next = 0u64;
    for _ in 0..window {
        let _ = tx.send(make(next)).await;
        next += 1;
    }
    let end = Instant::now() + duration;
    let mut acked = 0u64;
    while let Some(a) = acks.message().await? {
        acked += u64::from(a.inserted);
        if Instant::now() >= end {
            break;
        }
        let _ = tx.send(make(next)).await;
        next += 1;
    }
    Ok(acked)
}

/// Transitions per second ingested with `senders` concurrent streams.
pub async fn ingest(
    senders: usize,
    rows_per_batch: usize,
    agents: usize,
    duration: Duration,
) -> Result<IngestPoint, ServiceError> {
    let shape = StandIn {
        agents,
        ..StandIn::default()
    };
    let layout = shape.layout();
    let bench = BenchLearner::start("ingest", bench_config(0.0, 1), Arc::new(shape)).await?;
    let addr = bench.handle.addr;
    let payload: bytes::Bytes = crate::wire::filler_payload(layout, rows_per_batch, 0.5).into();
    let started = Instant::now();
    let tasks: Vec<_> = (0..senders)
        .map(|i| {
            tokio::spawn(sender(
                addr,
                i,
                payload.clone(),
                rows_per_batch as u32,
                duration,
                8,
            ))
        })
        .collect();
    let mut transitions = 0;
    for t in tasks {
        transitions += t.await.map_err(|e| ServiceError::Other(e.to_string()))??;
    }
    let seconds = started.elapsed().as_secs_f64();
    bench.stop().await;
    let row_bytes = layout.width() * 4;
    Ok(IngestPoint {
        senders,
        rows_per_batch,
        row_bytes,
        transitions,
        seconds,
        transitions_per_s: transitions as f64 / seconds,
        megabytes_per_s: (transitions as f64 * row_bytes as f64) / seconds / 1e6,
    })
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// A learner that is always ready, whose exported weights carry their export time.
struct StampingLearner(StandInLearner, usize);

impl Learner for StampingLearner {
    fn layout(&self) -> TransitionLayout {
        self.0.layout()
    }
    fn on_policy(&self) -> bool {
        false
    }
    fn insert(&mut self, rows: &[f32], v: u64) -> Result<usize, RlError> {
        self.0.insert(rows, v)
    }
    fn stored(&self) -> usize {
        self.0.stored()
    }
    fn ready(&self) -> bool {
        self.0.ready()
    }
    fn update(&mut self) -> Result<Option<UpdateStats>, RlError> {
        self.0.update()
    }
    fn updates(&self) -> u64 {
        self.0.updates()
    }
    fn export_policy(&self) -> Result<PolicyWeights, RlError> {
        let mut bytes = vec![0u8; self.1.max(8)];
        bytes[..8].copy_from_slice(&now_ns().to_le_bytes());
        Ok(PolicyWeights {
            version: self.0.updates(),
            algo: "hmca".into(),
            bytes,
        })
    }
    fn save(&self, dir: &std::path::Path, r: bool) -> Result<(), RlError> {
        self.0.save(dir, r)
    }
    fn load(&mut self, dir: &std::path::Path) -> Result<(), RlError> {
        self.0.load(dir)
    }
}

struct StampingBackend(StandIn);

impl Backend for StampingBackend {
    fn layout(&self, _: &RunConfig) -> Result<TransitionLayout, ServiceError> {
        Ok(self.0.layout())
    }
    fn learner(&self, cfg: &RunConfig) -> Result<Box<dyn Learner>, ServiceError> {
        Ok(Box::new(StampingLearner(
            StandInLearner::new(cfg, self.0.layout(), 8),
            self.0.weight_bytes,
        )))
    }
    fn policy(&self, cfg: &RunConfig) -> Result<Box<dyn Policy>, ServiceError> {
        self.0.policy(cfg)
    }
    fn episode_slots(&self, cfg: &RunConfig) -> u64 {
        self.0.episode_slots(cfg)
    }
    fn env(
        &self,
        cfg: &RunConfig,
        s: u64,
        f: u64,
        k: usize,
    ) -> Result<Box<dyn RolloutEnv>, ServiceError> {
        self.0.env(cfg, s, f, k)
    }
}

/// Publish → received-and-copied latency in each of `workers` weight streams.
pub async fn broadcast(
    workers: usize,
    weight_bytes: usize,
    publications: usize,
) -> Result<BroadcastPoint, ServiceError> {
    let shape = StandIn {
        agents: 8,
        weight_bytes,
        ..StandIn::default()
    };
    let bench = BenchLearner::start(
        "broadcast",
        bench_config(1.0, 1),
        Arc::new(StampingBackend(shape)),
    )
    .await?;
    let addr = bench.handle.addr;
    let (lat_tx, mut lat_rx) = mpsc::unbounded_channel::<(u64, f64)>();
    for i in 0..workers {
        let mut c = client(addr).await?;
        let worker_id = register(&mut c, &format!("bench-watcher-{i}"), 100 + i as u64).await?;
        let mut stream = c
            .weights(WeightsRequest {
                worker_id,
                have_version: 0,
            })
            .await?
            .into_inner();
        let lat_tx = lat_tx.clone();
        tokio::spawn(async move {
            while let Ok(Some(w)) = stream.message().await {
                // What a worker does before `Policy::load`: copy the bytes out of the message.
                let bytes = w.weights.to_vec();
                let stamp = u64::from_le_bytes(bytes[..8].try_into().unwrap_or([0; 8]));
                let ms = now_ns().saturating_sub(stamp) as f64 / 1e6;
                let _ = lat_tx.send((w.version, ms));
            }
        });
    }
    // One row per publication: the rate limiter allows one update, publish_every = 1.
    let mut c = client(addr).await?;
    let id = register(&mut c, "bench-driver", 7).await?;
    let layout = shape.layout();
    let payload: bytes::Bytes = crate::wire::filler_payload(layout, 1, 0.5).into();
    let (tx, rx) = mpsc::channel(4);
    let mut acks = c.ingest(ReceiverStream::new(rx)).await?.into_inner();
    let mut samples = Vec::with_capacity(workers * publications);
    for seq in 0..publications as u64 {
        let b = TransitionBatch {
            worker_id: id,
            run_id: 7,
            sequence: seq,
            policy_version: 0,
            rows: 1,
            payload: payload.clone(),
            episodes: vec![],
        };
        tx.send(b)
            .await
            .map_err(|e| ServiceError::Other(e.to_string()))?;
        acks.message().await?;
        // Wait until every stream has this publication before the next one (no overlap).
        let mut got = 0;
        while got < workers {
            let Some((version, ms)) = tokio::time::timeout(Duration::from_secs(10), lat_rx.recv())
                .await
                .map_err(|_| ServiceError::Other("a weight stream stalled".into()))?
            else {
                break;
            };
            if version == seq + 1 {
                samples.push(ms);
                got += 1;
            }
        }
    }
    bench.stop().await;
    samples.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        samples
            .get(((samples.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    Ok(BroadcastPoint {
        workers,
        weight_bytes,
        publications,
        p50_ms: pct(0.5),
        p99_ms: pct(0.99),
        max_ms: samples.last().copied().unwrap_or(f64::NAN),
    })
}
