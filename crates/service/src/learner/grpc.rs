//! The `uavirs.v1.Learner` gRPC handlers: thin, non-blocking, and validating.
//!
//! Handlers never touch the `Learner`; they validate what they can, then hand batches to the
//! training thread through the bounded ingest queue and relay its acknowledgements.

use super::publication::Publications;
use super::trainer::IngestItem;
use super::wal::Wal;
use crate::state::{RegisterRefusal, SharedRegistry, Stats};
use crate::wire::{self, BatchLimits};
use std::collections::HashMap;
use std::pin::Pin;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::{Stream, StreamExt};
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
    pub weights: Publications,
    pub limits: BatchLimits,
    pub max_message_bytes: usize,
    /// Identity of the run (kept across resumes) and of this learner process within it.
    pub run_uid: u64,
    pub epoch: u64,
    /// Acknowledgements a stream may have outstanding (queued for the training thread or not
    /// yet read by the client) before the learner stops reading that stream.
    pub ack_window: usize,
    pub max_weights_streams: usize,
    /// Open `Weights` streams per worker id (entries only while a stream is open).
    pub weights_streams_of: StreamsPerWorker,
    /// Registrations are logged, under this lock, before they are answered.
    pub wal: Arc<Mutex<Wal>>,
}

/// Open `Weights` streams per worker id.
pub type StreamsPerWorker = Arc<Mutex<HashMap<u32, usize>>>;

/// `Weights` streams one worker id may hold open: it needs one, and a second covers a
/// reconnect that overtakes the drop of its old stream.
pub const MAX_WEIGHTS_STREAMS_PER_WORKER: usize = 2;

/// Counts an open `Weights` stream, in total and for its worker, for as long as it lives.
pub(crate) struct WeightsStreamSlot {
    stats: Arc<Stats>,
    of_worker: Option<(StreamsPerWorker, u32)>,
}

impl Drop for WeightsStreamSlot {
    fn drop(&mut self) {
        self.stats.weights_streams.fetch_sub(1, Ordering::Relaxed);
        if let Some((streams, worker)) = &self.of_worker
            && let Ok(mut streams) = streams.lock()
            && let Some(n) = streams.get_mut(worker)
        {
            *n -= 1;
            if *n == 0 {
                streams.remove(worker);
            }
        }
    }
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

/// Marks a worker's name live (see [`crate::state::Registry::stream`]) while its stream is open.
struct LiveStream {
    registry: Arc<SharedRegistry>,
    worker_id: u32,
}

impl LiveStream {
    fn open(registry: Arc<SharedRegistry>, worker_id: u32) -> Self {
        if let Ok(mut r) = registry.lock() {
            r.stream(worker_id, true);
        }
        Self {
            registry,
            worker_id,
        }
    }
}

impl Drop for LiveStream {
    fn drop(&mut self) {
        if let Ok(mut r) = self.registry.lock() {
            r.stream(self.worker_id, false);
        }
    }
}

/// Refusals of one stream logged in full; after that, one line per this many.
const REFUSALS_LOGGED: u64 = 1;
const REFUSAL_LOG_EVERY: u64 = 1000;

type AckStream = ReceiverStream<Result<Ack, Status>>;
type WeightsStream = Pin<Box<dyn Stream<Item = Result<WeightsUpdate, Status>> + Send>>;

impl LearnerService {
    /// Admits a `Weights` stream: a registered worker id, and a free slot under
    /// `max_weights_streams`.
    pub(crate) fn open_weights_stream(
        &self,
        req: &WeightsRequest,
    ) -> Result<(WeightsStreamSlot, Publications), Status> {
        let known = self
            .registry
            .lock()
            .map_err(|_| Status::internal("registry lock poisoned"))?
            .get(req.worker_id)
            .is_some();
        if !known {
            return Err(Status::invalid_argument(format!(
                "unknown worker id {}: register first",
                req.worker_id
            )));
        }
        let open = self.stats.weights_streams.fetch_add(1, Ordering::Relaxed);
        let mut slot = WeightsStreamSlot {
            stats: self.stats.clone(),
            of_worker: None,
        };
        if open >= self.max_weights_streams as u64 {
            return Err(Status::resource_exhausted(format!(
                "{open} weights streams are open, the learner's --max-weights-streams"
            )));
        }
        let mut streams = self
            .weights_streams_of
            .lock()
            .map_err(|_| Status::internal("weights stream table lock poisoned"))?;
        let of_worker = streams.entry(req.worker_id).or_insert(0);
        if *of_worker >= MAX_WEIGHTS_STREAMS_PER_WORKER {
            return Err(Status::resource_exhausted(format!(
                "worker {} already has {MAX_WEIGHTS_STREAMS_PER_WORKER} weights streams open",
                req.worker_id
            )));
        }
        *of_worker += 1;
        drop(streams);
        slot.of_worker = Some((self.weights_streams_of.clone(), req.worker_id));
        Ok((slot, self.weights.clone()))
    }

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

    /// Whether the batch comes from the process registered under its worker id; an error ends
    /// the stream (the worker must register again), nothing else.
    fn check_sender(&self, b: &TransitionBatch) -> Result<(), Status> {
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
        Ok(())
    }

    /// The end of a stream whose batches can no longer reach the training thread because the
    /// learner is stopping (not because the run is over): the worker reconnects and re-sends.
    fn stopping(&self) -> Status {
        Status::unavailable("the learner is stopping: reconnect and re-send unacknowledged batches")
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

/// One stream's acknowledgements on their way out.
pub type AckSender = mpsc::Sender<Result<Ack, Status>>;

/// Reads one worker's batches into the ingest queue until the stream ends or fails.
///
/// Every batch first takes a slot of this stream's bounded ack channel (an
/// [`mpsc::OwnedPermit`] that travels with it to the training thread), so the training thread
/// acknowledges without ever blocking, and a client that stops reading its acks stalls only
/// its own stream: once its `ack_window` slots are taken, this task stops reading, and HTTP/2
/// flow control holds the client back. Other streams and the training thread go on.
pub(crate) async fn pump<S>(svc: Arc<LearnerService>, mut inbound: S, acks: AckSender)
where
    S: Stream<Item = Result<TransitionBatch, Status>> + Unpin,
{
    let _connected = Connected::new(svc.stats.clone());
    let mut live: Option<LiveStream> = None;
    let mut refusals = 0u64;
    loop {
        let permit = match acks.clone().reserve_owned().await {
            Ok(p) => p,
            // The client hung up.
            Err(_) => return,
        };
        let batch = tokio::select! {
            m = inbound.next() => m,
            () = acks.closed() => return,
        };
        let batch = match batch {
            Some(Ok(b)) => b,
            None => return,
            Some(Err(status)) => {
                // Malformed protobuf, oversized message, broken connection: this stream only.
                tracing::warn!(%status, "ingest stream failed");
                svc.stats.batches_rejected.fetch_add(1, Ordering::Relaxed);
                permit.send(Err(status));
                return;
            }
        };
        let sender = match &live {
            Some(l) if l.worker_id != batch.worker_id => Err(Status::invalid_argument(
                "one ingest stream carries the batches of one worker",
            )),
            _ => svc.check_sender(&batch),
        };
        if let Err(status) = sender {
            tracing::warn!(worker = batch.worker_id, %status, "stream refused");
            svc.stats.batches_rejected.fetch_add(1, Ordering::Relaxed);
            permit.send(Err(status));
            return;
        }
        if live.is_none() {
            live = Some(LiveStream::open(svc.registry.clone(), batch.worker_id));
        }
        svc.stats
            .transitions_received
            .fetch_add(u64::from(batch.rows), Ordering::Relaxed);
        if svc.stats.done.load(Ordering::Relaxed) {
            permit.send(Ok(svc.shutdown_ack(batch.sequence)));
            continue;
        }
        // A bad batch is refused by an ack in its place in the order, not by ending the stream:
        // the worker drops it and goes on, instead of reconnecting and re-sending it forever.
        let refused = wire::validate_batch(&batch, &svc.limits).err();
        if let Some(why) = &refused {
            svc.stats.batches_rejected.fetch_add(1, Ordering::Relaxed);
            refusals += 1;
            if refusals <= REFUSALS_LOGGED || refusals.is_multiple_of(REFUSAL_LOG_EVERY) {
                tracing::warn!(worker = batch.worker_id, refusals, reason = %why, "batch refused");
            }
        }
        let item = IngestItem {
            batch,
            refused,
            ack: permit,
        };
        let item = match svc.ingest.try_send(item) {
            Ok(()) => continue,
            Err(mpsc::error::TrySendError::Full(item)) => item,
            Err(mpsc::error::TrySendError::Closed(item)) => {
                item.ack.send(Err(svc.stopping()));
                return;
            }
        };
        // The training thread is behind (rate limiter or slow updates): wait, and stop reading
        // this stream meanwhile, which is the backpressure the workers feel.
        svc.stats.ingest_queue_full.fetch_add(1, Ordering::Relaxed);
        if let Err(mpsc::error::SendError(item)) = svc.ingest.send(item).await {
            item.ack.send(Err(svc.stopping()));
            return;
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
            tracing::warn!(%status, "registration refused");
            return Err(status);
        }
        // The log's lock first (the checkpoint takes both in this order): a registration is
        // in the registry a checkpoint copies or in the segment after it.
        let mut wal = self
            .wal
            .lock()
            .map_err(|_| Status::internal("write-ahead log lock poisoned"))?;
        let entry = self
            .registry
            .lock()
            .map_err(|_| Status::internal("registry lock poisoned"))?
            .register(&r.name, r.envs, r.run_id)
            .map_err(|refusal| {
                // `refusal` escapes the name: logs hold nothing a client chose verbatim.
                tracing::warn!(%refusal, "registration refused");
                match refusal {
                    RegisterRefusal::BadName(_) => Status::invalid_argument(refusal.to_string()),
                    RegisterRefusal::NameInUse(_) => Status::already_exists(refusal.to_string()),
                    RegisterRefusal::Full => Status::resource_exhausted(refusal.to_string()),
                }
            })?;
        if let Err(e) = wal.append_register(&r) {
            self.stats.wal_failures.fetch_add(1, Ordering::Relaxed);
            tracing::error!(error = %e, "write-ahead log append failed (registration)");
        }
        drop(wal);
        tracing::info!(name = %r.name, id = entry.id, first_copy = entry.first_copy, next_sequence = entry.next_sequence, "worker registered");
        Ok(Response::new(RegisterReply {
            protocol_version: PROTOCOL_VERSION,
            worker_id: entry.id,
            config_toml: self.cfg_toml.clone(),
            config_hash: self.cfg_hash,
            first_copy: entry.first_copy,
            seed: derive_seed(self.cfg.train.seed, entry.incarnation),
            next_sequence: entry.next_sequence,
            policy_version: Stats::get(&self.stats.policy_version),
            algo: self.cfg.train.algo.name().to_string(),
            episodes_done: Stats::get(&self.stats.episodes),
            episode_budget: Stats::get(&self.stats.episode_budget),
            state_dim: self.layout.state_dim as u32,
            agents: self.layout.agents as u32,
            action_dim: self.layout.action_dim as u32,
            run_uid: self.run_uid,
            epoch: self.epoch,
            max_batch_rows: self.limits.max_rows as u32,
            max_message_bytes: self.max_message_bytes as u64,
        }))
    }

    type IngestStream = AckStream;

    async fn ingest(
        &self,
        req: Request<Streaming<TransitionBatch>>,
    ) -> Result<Response<AckStream>, Status> {
        // Bounded by the in-flight window: a client that does not read its acks stalls itself.
        let (tx, rx) = mpsc::channel(self.ack_window.max(1));
        tokio::spawn(pump(self.0.clone(), req.into_inner(), tx));
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    type WeightsStream = WeightsStream;

    /// Served by [`super::publication::SharedWeights`] in front of this service, which hands
    /// every stream the same encoded bytes; a server built without it refuses the call.
    async fn weights(
        &self,
        _req: Request<WeightsRequest>,
    ) -> Result<Response<WeightsStream>, Status> {
        Err(Status::unimplemented(
            "Weights is served by the shared-publication layer",
        ))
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

/// A seed derived from `seed` and a stream index: `seed` itself for index 0, else a SplitMix64
/// mix of both. The env seed of a worker's `index`-th process (a restarted worker must not
/// replay the same episodes), and a worker's exploration seed.
pub fn derive_seed(seed: u64, index: u64) -> u64 {
    if index == 0 {
        return seed;
    }
    let mut z = seed ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stand_in::StandIn;
    use crate::state::Registry;
    use std::sync::atomic::AtomicU64;
    use tokio::sync::watch;

    const WINDOW: usize = 4;

    fn service(ingest: mpsc::Sender<IngestItem>) -> (Arc<LearnerService>, [(u32, u64); 2]) {
        let cfg = RunConfig::default();
        let layout = StandIn::default().layout();
        let mut registry = Registry::default();
        let a = registry.register("never-reads-acks", 1, 11).unwrap().id;
        let b = registry.register("reads-acks", 1, 22).unwrap().id;
        let svc = LearnerService {
            cfg_toml: cfg.to_toml_string(),
            cfg_hash: cfg.hash(),
            cfg,
            layout,
            stats: Arc::new(Stats::default()),
            registry: Arc::new(Mutex::new(registry)),
            ingest,
            weights: watch::channel(Arc::new(super::super::publication::Publication::new(
                WeightsUpdate::default(),
            )))
            .1,
            limits: BatchLimits {
                layout,
                max_rows: 1 << 16,
                episode_slots: 20,
            },
            max_message_bytes: 64 << 20,
            run_uid: 1,
            epoch: 1,
            ack_window: WINDOW,
            max_weights_streams: 4,
            weights_streams_of: Arc::default(),
            wal: Arc::new(Mutex::new(
                Wal::open(
                    &std::env::temp_dir().join(format!("uavirs-grpc-wal-{}", std::process::id())),
                    crate::learner::wal::FsyncPolicy::Off,
                )
                .unwrap(),
            )),
        };
        (Arc::new(svc), [(a, 11), (b, 22)])
    }

    fn batch(
        layout: TransitionLayout,
        (worker_id, run_id): (u32, u64),
        sequence: u64,
    ) -> TransitionBatch {
        let payload = wire::filler_payload(layout, 1, 0.5);
        TransitionBatch {
            worker_id,
            run_id,
            sequence,
            policy_version: 0,
            rows: 1,
            payload: payload.into(),
            episodes: vec![],
        }
    }

    /// A client that sends without end and never reads its acks takes at most its ack window
    /// off its stream; the training thread keeps acknowledging (without blocking) and another
    /// client's stream goes on; once the first client reads, its stream moves again.
    #[tokio::test]
    async fn a_client_not_reading_acks_stalls_only_its_own_stream() {
        let (ingest_tx, mut ingest_rx) = mpsc::channel::<IngestItem>(64);
        let (svc, [a, b]) = service(ingest_tx);
        let layout = svc.layout;
        // The training thread's part: acknowledge whatever arrives, never waiting on a client.
        let trainer = tokio::spawn(async move {
            let mut applied = 0u64;
            while let Some(item) = ingest_rx.recv().await {
                applied += 1;
                item.ack.send(Ok(Ack {
                    sequence: item.batch.sequence,
                    inserted: item.batch.rows,
                    ..Ack::default()
                }));
            }
            applied
        });

        let pulled = Arc::new(AtomicU64::new(0));
        let counter = pulled.clone();
        let endless = tokio_stream::iter((0u64..).map(move |s| {
            counter.fetch_add(1, Ordering::Relaxed);
            Ok(batch(layout, a, s))
        }));
        let (a_tx, mut a_rx) = mpsc::channel(WINDOW);
        let stalled = tokio::spawn(pump(svc.clone(), endless, a_tx));

        let finite = tokio_stream::iter((0..100).map(move |s| Ok(batch(layout, b, s))));
        let (b_tx, mut b_rx) = mpsc::channel(WINDOW);
        tokio::spawn(pump(svc.clone(), finite, b_tx));
        let mut b_acked = 0;
        while let Some(ack) = b_rx.recv().await {
            assert_eq!(ack.expect("ack").sequence, b_acked);
            b_acked += 1;
        }
        assert_eq!(b_acked, 100, "the other client's stream went on to the end");

        // Bounded whatever the scheduling: a slot is taken before a batch is read.
        let taken = pulled.load(Ordering::Relaxed);
        assert!(
            taken <= WINDOW as u64,
            "the stalled stream read {taken} batches with a window of {WINDOW}"
        );
        assert!(a_rx.len() <= WINDOW);
        // Reading its acks lets the stalled client move on, in order.
        for want in 0..3 * WINDOW as u64 {
            let ack = a_rx.recv().await.expect("stream open").expect("ack");
            assert_eq!(ack.sequence, want);
        }
        assert!(pulled.load(Ordering::Relaxed) <= 4 * WINDOW as u64);

        // Hanging up ends the stalled stream's task.
        drop(a_rx);
        stalled.await.expect("pump task");
        drop(svc);
        assert!(trainer.await.expect("trainer") >= 100 + 3 * WINDOW as u64);
    }

    #[test]
    fn weights_streams_are_bounded_per_worker_and_in_total() {
        let (ingest_tx, _ingest_rx) = mpsc::channel::<IngestItem>(1);
        let (svc, [(a, _), (b, _)]) = service(ingest_tx);
        let ask = |worker_id| {
            svc.open_weights_stream(&WeightsRequest {
                worker_id,
                ..WeightsRequest::default()
            })
        };
        let a1 = ask(a).expect("a's first stream");
        let _a2 = ask(a).expect("a's second stream");
        let refused = ask(a).err().expect("a's third stream is refused");
        assert_eq!(refused.code(), tonic::Code::ResourceExhausted);
        assert!(refused.message().contains("already has"), "{refused}");
        let _b1 = ask(b).expect("another worker is not starved");
        drop(a1);
        let _a3 = ask(a).expect("a closed one: it may open one again");
        let _b2 = ask(b).expect("b's second stream");
        // 4 open, the total cap of this service.
        let full = ask(b).err().expect("over the total cap");
        assert!(full.message().contains("--max-weights-streams"), "{full}");
        assert_eq!(svc.stats.weights_streams.load(Ordering::Relaxed), 4);
    }
}
