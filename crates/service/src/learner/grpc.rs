//! The `uavirs.v1.Learner` gRPC handlers: thin, non-blocking, and validating.
//!
//! Handlers never touch the `Learner`; they validate what they can, then hand batches to the
//! training thread through the bounded ingest queue and relay its acknowledgements.

use super::trainer::IngestItem;
use crate::state::{SharedRegistry, Stats};
use crate::wire;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use tokio::sync::{mpsc, watch};
use tokio_stream::Stream;
use tokio_stream::wrappers::{ReceiverStream, UnboundedReceiverStream};
use tonic::{Request, Response, Status, Streaming};
use uavirs_proto::PROTOCOL_VERSION;
use uavirs_proto::v1::learner_server::Learner as LearnerRpc;
use uavirs_proto::v1::{
    Ack, RegisterReply, RegisterRequest, StatusReply, StatusRequest, TransitionBatch,
    WeightsRequest, WeightsUpdate,
};
use uavirs_rl::api::TransitionLayout;
use uavirs_rl::config::RunConfig;

/// Shared by all handlers.
pub struct LearnerService {
    pub cfg: RunConfig,
    pub cfg_toml: String,
    pub cfg_hash: u64,
    pub layout: TransitionLayout,
    pub stats: Arc<Stats>,
    pub registry: Arc<SharedRegistry>,
    pub ingest: mpsc::Sender<IngestItem>,
    pub weights: watch::Receiver<Arc<WeightsUpdate>>,
    pub max_batch_rows: usize,
}

/// Counts an open ingest stream for as long as it lives.
struct Connected(Arc<Stats>);

impl Connected {
    fn new(stats: Arc<Stats>) -> Self {
        stats.workers_connected.fetch_add(1, Ordering::Relaxed);
        Self(stats)
    }
}

impl Drop for Connected {
    fn drop(&mut self) {
        self.0.workers_connected.fetch_sub(1, Ordering::Relaxed);
    }
}

type AckStream = UnboundedReceiverStream<Result<Ack, Status>>;
type WeightsStream = Pin<Box<dyn Stream<Item = Result<WeightsUpdate, Status>> + Send>>;

impl LearnerService {
    fn check_register(&self, r: &RegisterRequest) -> Result<(), Status> {
        if r.protocol_version != PROTOCOL_VERSION {
            return Err(Status::failed_precondition(format!(
                "protocol version mismatch: worker speaks v{}, learner speaks v{PROTOCOL_VERSION}; \
                 run the same uavirs release on both sides",
                r.protocol_version
            )));
        }
        if let Some(h) = r.config_hash
            && h != self.cfg_hash
        {
            return Err(Status::failed_precondition(format!(
                "config hash mismatch: worker's --config hashes to {h:016x}, the learner's run \
                 config to {:016x}; drop --config to use the learner's, or pass the same file",
                self.cfg_hash
            )));
        }
        if r.envs == 0 {
            return Err(Status::invalid_argument(
                "a worker needs at least one environment copy",
            ));
        }
        Ok(())
    }

    /// The learner-side checks of one batch; an error ends the stream, nothing else.
    fn check_batch(&self, b: &TransitionBatch) -> Result<(), Status> {
        let registry = self
            .registry
            .lock()
            .map_err(|_| Status::internal("registry lock poisoned"))?;
        let Some(w) = registry.get(b.worker_id) else {
            return Err(Status::invalid_argument(format!(
                "unknown worker id {}: register first",
                b.worker_id
            )));
        };
        if w.run_id != b.run_id {
            return Err(Status::failed_precondition(format!(
                "worker id {} now belongs to another process: re-register",
                b.worker_id
            )));
        }
        drop(registry);
        wire::validate_batch(b, self.layout.width(), self.max_batch_rows)
    }

    fn shutdown_ack(&self, sequence: u64) -> Ack {
        Ack {
            sequence,
            shutdown: true,
            episodes_done: Stats::get(&self.stats.episodes),
            policy_version: Stats::get(&self.stats.policy_version),
            ..Ack::default()
        }
    }
}

/// Reads one worker's batches into the ingest queue until the stream ends or fails.
async fn pump(
    svc: Arc<LearnerService>,
    mut inbound: Streaming<TransitionBatch>,
    acks: mpsc::UnboundedSender<Result<Ack, Status>>,
) {
    let _connected = Connected::new(svc.stats.clone());
    loop {
        let batch = tokio::select! {
            m = inbound.message() => m,
            _ = acks.closed() => return,
        };
        let batch = match batch {
            Ok(Some(b)) => b,
            Ok(None) => return,
            Err(status) => {
                // Malformed protobuf, oversized message, broken connection: this stream only.
                tracing::warn!(%status, "ingest stream failed");
                svc.stats.batches_rejected.fetch_add(1, Ordering::Relaxed);
                let _ = acks.send(Err(status));
                return;
            }
        };
        if let Err(status) = svc.check_batch(&batch) {
            tracing::warn!(worker = batch.worker_id, %status, "batch refused");
            svc.stats.batches_rejected.fetch_add(1, Ordering::Relaxed);
            let _ = acks.send(Err(status));
            return;
        }
        if svc.stats.done.load(Ordering::Relaxed) {
            let _ = acks.send(Ok(svc.shutdown_ack(batch.sequence)));
            continue;
        }
        let sequence = batch.sequence;
        let item = IngestItem {
            batch,
            ack: acks.clone(),
        };
        let item = match svc.ingest.try_send(item) {
            Ok(()) => continue,
            Err(mpsc::error::TrySendError::Full(item)) => item,
            Err(mpsc::error::TrySendError::Closed(_)) => {
                let _ = acks.send(Ok(svc.shutdown_ack(sequence)));
                continue;
            }
        };
        // The training thread is behind (rate limiter or slow updates): wait, and stop reading
        // this stream meanwhile, which is the backpressure the workers feel.
        svc.stats.ingest_queue_full.fetch_add(1, Ordering::Relaxed);
        if svc.ingest.send(item).await.is_err() {
            let _ = acks.send(Ok(svc.shutdown_ack(sequence)));
        }
    }
}

/// The tonic service: a handle on the shared [`LearnerService`].
#[derive(Clone)]
pub struct Rpc(pub Arc<LearnerService>);

impl std::ops::Deref for Rpc {
    type Target = LearnerService;
    fn deref(&self) -> &LearnerService {
        &self.0
    }
}

#[tonic::async_trait]
impl LearnerRpc for Rpc {
    async fn register(
        &self,
        req: Request<RegisterRequest>,
    ) -> Result<Response<RegisterReply>, Status> {
        let r = req.into_inner();
        if let Err(status) = self.check_register(&r) {
            tracing::warn!(name = %r.name, %status, "registration refused");
            return Err(status);
        }
        let entry = self
            .registry
            .lock()
            .map_err(|_| Status::internal("registry lock poisoned"))?
            .register(&r.name, r.envs, r.run_id);
        tracing::info!(name = %r.name, id = entry.id, first_copy = entry.first_copy, next_sequence = entry.next_sequence, "worker registered");
        Ok(Response::new(RegisterReply {
            protocol_version: PROTOCOL_VERSION,
            worker_id: entry.id,
            config_toml: self.cfg_toml.clone(),
            config_hash: self.cfg_hash,
            first_copy: entry.first_copy,
            seed: env_seed(self.cfg.train.seed, entry.incarnation),
            next_sequence: entry.next_sequence,
            policy_version: Stats::get(&self.stats.policy_version),
            algo: self.cfg.train.algo.name().to_string(),
            episodes_done: Stats::get(&self.stats.episodes),
            episode_budget: Stats::get(&self.stats.episode_budget),
            state_dim: self.layout.state_dim as u32,
            agents: self.layout.agents as u32,
            action_dim: self.layout.action_dim as u32,
        }))
    }

    type IngestStream = AckStream;

    async fn ingest(
        &self,
        req: Request<Streaming<TransitionBatch>>,
    ) -> Result<Response<AckStream>, Status> {
        let (tx, rx) = mpsc::unbounded_channel();
        // Acks are bounded by the worker's in-flight window, so the channel stays small.
        tokio::spawn(pump(self.0.clone(), req.into_inner(), tx));
        Ok(Response::new(UnboundedReceiverStream::new(rx)))
    }

    type WeightsStream = WeightsStream;

    async fn weights(
        &self,
        req: Request<WeightsRequest>,
    ) -> Result<Response<WeightsStream>, Status> {
        let mut have = req.into_inner().have_version;
        let mut rx = self.weights.clone();
        let (tx, out) = mpsc::channel(1);
        tokio::spawn(async move {
            loop {
                let latest = rx.borrow_and_update().clone();
                if latest.version > have || latest.shutdown {
                    have = latest.version;
                    if tx.send(Ok((*latest).clone())).await.is_err() || latest.shutdown {
                        return;
                    }
                }
                // Latest-wins: versions published while this worker was slow are skipped.
                if rx.changed().await.is_err() {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(out))))
    }

    async fn status(&self, _req: Request<StatusRequest>) -> Result<Response<StatusReply>, Status> {
        let s = &self.stats;
        Ok(Response::new(StatusReply {
            policy_version: Stats::get(&s.policy_version),
            replay_size: Stats::get(&s.replay_size),
            transitions_ingested: Stats::get(&s.transitions_ingested),
            transitions_duplicate: Stats::get(&s.transitions_duplicate),
            transitions_stale: Stats::get(&s.transitions_stale),
            updates: Stats::get(&s.updates),
            episodes: Stats::get(&s.episodes),
            episode_budget: Stats::get(&s.episode_budget),
            workers_connected: s.workers_connected.load(Ordering::Relaxed),
            done: s.done.load(Ordering::Relaxed),
            algo: self.cfg.train.algo.name().to_string(),
            config_hash: self.cfg_hash,
        }))
    }
}

/// The env seed of a worker's `incarnation`-th process: the run seed for the first, then a
/// fresh stream each restart so a restarted worker does not replay the same episodes.
pub fn env_seed(run_seed: u64, incarnation: u64) -> u64 {
    if incarnation == 0 {
        return run_seed;
    }
    // SplitMix64 finaliser of (seed, incarnation).
    let mut z = run_seed ^ incarnation.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}
