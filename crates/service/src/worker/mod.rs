//! `worker --learner-addr`: K environment copies stepping on the latest weights, streaming
//! acknowledged batches to the learner.
//!
//! Three parts, so stepping never waits on the network:
//! * the stepping thread (CPU-bound env + actor inference) fills a bounded outbox and swaps in
//!   new weights between batches;
//! * the weights task receives publications on a latest-wins `watch`;
//! * the network loop moves batches from the outbox to the ingest stream, keeps those not yet
//!   acknowledged, and on a broken connection re-registers with capped exponential backoff and
//!   jitter and re-sends them (the learner drops the ones it already applied).

use crate::ServiceError;
use crate::auth::AttachToken;
use crate::backend::Backend;
use crate::wire;
use rand::Rng;
use std::collections::VecDeque;
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::Code;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;
use uavirs_proto::PROTOCOL_VERSION;
use uavirs_proto::bytes::Bytes;
use uavirs_proto::v1::learner_client::LearnerClient;
use uavirs_proto::v1::{
    Ack, EpisodeReport, RegisterReply, RegisterRequest, TransitionBatch, WeightsRequest,
    WeightsUpdate,
};
use uavirs_rl::api::TransitionLayout;
use uavirs_rl::config::RunConfig;
use uavirs_rl::nstep::NStep;

mod stepper;
use stepper::{Buffers, SharedProgress, Stepper};

/// The worker's gRPC client: every call carries the run's token, if any.
type Client = LearnerClient<InterceptedService<Channel, AttachToken>>;

/// Flags of `worker`.
#[derive(Debug, Clone)]
pub struct WorkerOptions {
    pub learner_addr: String,
    /// K: environment copies.
    pub envs: usize,
    /// Stable name; a restarted worker with the same name keeps its id and sequence numbers.
    pub name: Option<String>,
    /// If given, the learner refuses this worker unless its run config hashes the same.
    pub config: Option<RunConfig>,
    /// Slots per batch (each slot is K rows).
    pub batch_slots: usize,
    /// Batches sent but not yet acknowledged, at most.
    pub max_in_flight: usize,
    /// Batches waiting in the outbox before the stepping thread blocks.
    pub outbox: usize,
    pub backoff_initial: Duration,
    pub backoff_max: Duration,
    /// On SIGTERM, how long to keep trying to deliver what is queued.
    pub flush_timeout: Duration,
    pub max_message_bytes: usize,
    /// The protocol version announced (only tests change it).
    pub protocol_version: u32,
    /// How long to keep asking while the learner says another live process holds our name
    /// (a restarted worker's old connection may take the learner a keepalive timeout to see).
    pub name_wait: Duration,
    /// The learner's token (see [`crate::auth`]).
    pub auth_token: Option<String>,
    /// Connect with TLS, trusting this CA (`None`: plain HTTP/2).
    pub tls: Option<crate::tls::ClientTls>,
}

impl Default for WorkerOptions {
    fn default() -> Self {
        Self {
            learner_addr: "http://127.0.0.1:50051".into(),
            envs: 4,
            name: None,
            config: None,
            batch_slots: 4,
            max_in_flight: 16,
            outbox: 16,
            backoff_initial: Duration::from_millis(100),
            backoff_max: Duration::from_secs(2),
            flush_timeout: Duration::from_secs(5),
            max_message_bytes: 64 << 20,
            protocol_version: PROTOCOL_VERSION,
            name_wait: Duration::from_secs(60),
            auth_token: None,
            tls: None,
        }
    }
}

/// Why a worker stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WorkerExit {
    /// The learner said the run is over.
    RunOver,
    /// Stopped by the shutdown future; `unflushed` batches could not be delivered in time.
    Stopped { unflushed: usize },
}

/// A batch made by the stepping thread, not yet numbered.
struct Outgoing {
    policy_version: u64,
    rows: u32,
    payload: Bytes,
    episodes: Vec<EpisodeReport>,
}

/// Runs a worker until the learner ends the run or `shutdown` resolves.
pub async fn run(
    opts: WorkerOptions,
    backend: Arc<dyn Backend>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<WorkerExit, ServiceError> {
    let (stop_tx, mut stop_rx) = watch::channel(false);
    tokio::spawn(async move {
        shutdown.await;
        let _ = stop_tx.send(true);
    });
    let run_id: u64 = rand::rng().random();
    let name = opts
        .name
        .clone()
        .unwrap_or_else(|| format!("worker-{}-{:08x}", std::process::id(), run_id as u32));
    let mut net = Network::new(&opts, name, run_id);
    let Some((client, reply)) = net.register(&mut stop_rx).await? else {
        return Ok(WorkerExit::Stopped { unflushed: 0 });
    };
    let cfg = RunConfig::from_toml_str(&reply.config_toml)?;
    // Every later registration states this config: a learner restarted with another one
    // refuses this worker instead of taking rows of the old run.
    net.config_hash = Some(reply.config_hash);
    let layout = backend.layout(&cfg)?;
    check_layout(&reply, layout)?;
    check_batch_size(&opts, &reply, layout)?;
    let env = backend.env(&cfg, reply.seed, reply.first_copy, opts.envs)?;
    let mut policy = backend.policy(&cfg)?;
    // A distinct exploration stream per worker process (run seed, copy range, incarnation).
    policy.set_seed(crate::learner::grpc::derive_seed(
        reply.seed,
        reply.first_copy + 1,
    ));
    tracing::info!(worker = reply.worker_id, first_copy = reply.first_copy, seed = reply.seed, envs = opts.envs, algo = %reply.algo, "registered");

    let (outbox_tx, outbox_rx) = mpsc::channel(opts.outbox.max(1));
    let (weights_tx, weights_rx) = watch::channel(None);
    let shared = Arc::new(SharedProgress {
        episodes: AtomicU64::new(reply.episodes_done),
        budget: reply.episode_budget.max(1),
        stop: AtomicBool::new(false),
    });
    let nstep = NStep::new(layout, env.copies(), cfg.train.n_step, cfg.train.gamma)?;
    let stepper = Stepper {
        nstep,
        buf: Buffers::new(layout, env.copies()),
        env,
        policy,
        layout,
        batch_slots: opts.batch_slots.max(1),
        weights: weights_rx,
        shared: shared.clone(),
        outbox: outbox_tx,
        epoch: 0,
    };
    let stepping = std::thread::Builder::new()
        .name("uavirs-stepper".into())
        .spawn(move || stepper.run())
        .map_err(|e| ServiceError::io("stepping thread", e))?;
    let exit = net
        .stream(
            client,
            reply,
            outbox_rx,
            weights_tx,
            shared.clone(),
            stop_rx,
        )
        .await;
    let acked = net.acked;
    tracing::info!(
        batches = acked.batches,
        rows = acked.rows,
        episodes = acked.episodes,
        lost_by_learner = acked.lost_by_learner,
        "acknowledged totals"
    );
    shared.stop.store(true, Ordering::Relaxed);
    let stepped = tokio::task::spawn_blocking(move || stepping.join())
        .await
        .map_err(|e| ServiceError::Other(e.to_string()))?
        .map_err(|_| ServiceError::Other("stepping thread panicked".into()))?;
    let exit = exit?;
    // A stepping failure matters only if the run was not over anyway.
    if exit != WorkerExit::RunOver {
        stepped?;
    }
    Ok(exit)
}

fn check_layout(reply: &RegisterReply, layout: TransitionLayout) -> Result<(), ServiceError> {
    let theirs = wire::reply_layout(reply);
    if theirs != layout {
        return Err(ServiceError::Refused(format!(
            "learner's transition layout {theirs:?} differs from this worker's {layout:?}"
        )));
    }
    Ok(())
}

/// Refuses to start when this worker's batches would exceed what the learner accepts: each
/// one would be refused (or cut off as an oversized message) forever.
fn check_batch_size(
    opts: &WorkerOptions,
    reply: &RegisterReply,
    layout: TransitionLayout,
) -> Result<(), ServiceError> {
    let rows = opts.batch_slots.max(1) * opts.envs;
    if rows > reply.max_batch_rows as usize {
        return Err(ServiceError::Config(format!(
            "a batch of {rows} rows (--batch-slots {} x --envs {}) exceeds the learner's limit \
             of {} rows",
            opts.batch_slots, opts.envs, reply.max_batch_rows
        )));
    }
    // The payload plus room for one episode report per row.
    let bytes = rows * (layout.width() * 4 + 96) + 256;
    let limit = (reply.max_message_bytes as usize).min(opts.max_message_bytes);
    if bytes > limit {
        return Err(ServiceError::Config(format!(
            "a batch of {rows} rows is about {bytes} bytes, above the {limit}-byte message limit \
             (the smaller of the learner's and --max-message-mb): lower --batch-slots or --envs"
        )));
    }
    Ok(())
}

/// How one ingest session ended.
enum SessionEnd {
    RunOver,
    Stopped { unflushed: usize },
    Broken(String),
}

/// The network side: registration, the outbox of unacknowledged batches, reconnects.
struct Network {
    opts: WorkerOptions,
    name: String,
    run_id: u64,
    unacked: VecDeque<TransitionBatch>,
    next_seq: u64,
    worker_id: u32,
    have_version: u64,
    /// The run's config hash, stated at every registration after the first.
    config_hash: Option<u64>,
    /// The run and learner incarnation of the last registration.
    run_uid: Option<u64>,
    epoch: u64,
    /// Batches the learner refused in a row (sets the back-off before the next one).
    refused_in_a_row: u32,
    refused_total: u64,
    /// What the learner has acknowledged as applied (inserted or already held), over the
    /// whole life of this process: the worker's side of the "nothing acked is lost" count.
    acked: AckedTotals,
    /// Sequence number of the last batch acknowledged in the current numbering.
    last_acked: Option<u64>,
}

/// Batches, rows and episode reports the learner acknowledged as applied.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct AckedTotals {
    pub batches: u64,
    pub rows: u64,
    pub episodes: u64,
    /// Acknowledged batches a restarted learner no longer had (restored from a checkpoint
    /// older than them, without its write-ahead log).
    pub lost_by_learner: u64,
}

impl AckedTotals {
    fn add(&mut self, b: &TransitionBatch) {
        self.batches += 1;
        self.rows += u64::from(b.rows);
        self.episodes += b.episodes.len() as u64;
    }
}

impl Network {
    fn new(opts: &WorkerOptions, name: String, run_id: u64) -> Self {
        Self {
            opts: opts.clone(),
            name,
            run_id,
            unacked: VecDeque::new(),
            next_seq: 0,
            worker_id: 0,
            have_version: 0,
            config_hash: opts.config.as_ref().map(RunConfig::hash),
            run_uid: None,
            epoch: 0,
            refused_in_a_row: 0,
            refused_total: 0,
            acked: AckedTotals::default(),
            last_acked: None,
        }
    }

    async fn connect(&self) -> Result<Client, ServiceError> {
        let channel = crate::tls::endpoint(
            &self.opts.learner_addr,
            self.opts.tls.as_ref(),
            Duration::from_secs(2),
        )?
        .tcp_nodelay(true)
        .initial_stream_window_size(crate::learner::HTTP2_STREAM_WINDOW)
        .initial_connection_window_size(crate::learner::HTTP2_CONNECTION_WINDOW)
        .max_frame_size(crate::learner::HTTP2_MAX_FRAME)
        .max_frame_size(crate::learner::HTTP2_MAX_FRAME)
        .http2_keep_alive_interval(Duration::from_secs(10))
        .keep_alive_timeout(Duration::from_secs(20))
        .connect()
        .await?;
        let token = AttachToken::new(self.opts.auth_token.as_deref())?;
        Ok(LearnerClient::with_interceptor(channel, token)
            .max_decoding_message_size(self.opts.max_message_bytes)
            .max_encoding_message_size(self.opts.max_message_bytes))
    }

    async fn try_register(&self) -> Result<(Client, RegisterReply), ServiceError> {
        let mut client = self.connect().await?;
        let reply = client
            .register(RegisterRequest {
                protocol_version: self.opts.protocol_version,
                name: self.name.clone(),
                envs: self.opts.envs as u32,
                config_hash: self.config_hash,
                run_id: self.run_id,
            })
            .await
            .map_err(|s| match s.code() {
                Code::FailedPrecondition
                | Code::InvalidArgument
                | Code::ResourceExhausted
                | Code::Unauthenticated => ServiceError::Refused(s.message().to_string()),
                Code::AlreadyExists => ServiceError::NameInUse(s.message().to_string()),
                _ => ServiceError::Rpc(s),
            })?
            .into_inner();
        Ok((client, reply))
    }

    /// Registers, retrying with capped exponential backoff and jitter until it succeeds, is
    /// refused, or `stop` fires (`None`). A name held by a live process is retried for
    /// `name_wait`, then refused.
    async fn register(
        &mut self,
        stop: &mut watch::Receiver<bool>,
    ) -> Result<Option<(Client, RegisterReply)>, ServiceError> {
        let mut delay = self.opts.backoff_initial;
        let name_deadline = tokio::time::Instant::now() + self.opts.name_wait;
        loop {
            match self.try_register().await {
                Ok((client, reply)) => {
                    self.adopt(&reply)?;
                    return Ok(Some((client, reply)));
                }
                Err(e @ (ServiceError::Refused(_) | ServiceError::Config(_))) => return Err(e),
                Err(ServiceError::NameInUse(why)) => {
                    if tokio::time::Instant::now() >= name_deadline {
                        return Err(ServiceError::Refused(why));
                    }
                    tracing::warn!(reason = %why, retry_in_ms = delay.as_millis() as u64, "name in use");
                }
                Err(e) => {
                    // The whole chain: "transport error" alone hides a refused TLS certificate.
                    tracing::warn!(error = %e.chain(), retry_in_ms = delay.as_millis() as u64, "learner unreachable");
                }
            }
            let jittered = delay.mul_f64(rand::rng().random_range(0.5..=1.0));
            tokio::select! {
                () = tokio::time::sleep(jittered) => {}
                _ = stop.wait_for(|s| *s) => return Ok(None),
            }
            delay = (delay * 2).min(self.opts.backoff_max);
        }
    }

    /// Takes the learner's view of this worker: drops batches it already applied and numbers
    /// the rest from the sequence it expects (which, after the learner restarted from an
    /// older checkpoint, may be lower than ours). Refuses a learner serving another run.
    fn adopt(&mut self, reply: &RegisterReply) -> Result<(), ServiceError> {
        if let Some(uid) = self.run_uid
            && uid != reply.run_uid
        {
            return Err(ServiceError::Refused(format!(
                "the learner now serves another run (run {:016x}, this worker joined {uid:016x}); \
                 start the worker again to join it",
                reply.run_uid
            )));
        }
        self.run_uid = Some(reply.run_uid);
        if reply.epoch != self.epoch {
            // A restarted learner: ask for its current weights whatever their version.
            self.epoch = reply.epoch;
            self.have_version = 0;
        }
        self.worker_id = reply.worker_id;
        if let Some(last) = self.last_acked
            && reply.next_sequence <= last
        {
            let lost = last + 1 - reply.next_sequence;
            self.acked.lost_by_learner += lost;
            tracing::error!(
                lost,
                "the learner no longer has batches it acknowledged (it restarted from an older \
                 checkpoint without its write-ahead log)"
            );
        }
        // Batches the learner applied although their acks were lost with the connection.
        let acked = &mut self.acked;
        self.unacked.retain(|b| {
            let applied = b.sequence < reply.next_sequence;
            if applied {
                acked.add(b);
            }
            !applied
        });
        self.last_acked = reply.next_sequence.checked_sub(1);
        let mut seq = reply.next_sequence;
        for b in &mut self.unacked {
            b.sequence = seq;
            b.worker_id = reply.worker_id;
            seq += 1;
        }
        self.next_seq = seq;
        self.have_version = self.have_version.min(reply.policy_version);
        Ok(())
    }

    /// Streams until the run is over or `stop` fires, reconnecting as needed.
    async fn stream(
        &mut self,
        mut client: Client,
        mut reply: RegisterReply,
        mut outbox: mpsc::Receiver<Outgoing>,
        weights: watch::Sender<Option<Arc<WeightsUpdate>>>,
        shared: Arc<SharedProgress>,
        mut stop: watch::Receiver<bool>,
    ) -> Result<WorkerExit, ServiceError> {
        let (run_over_tx, run_over_rx) = watch::channel(false);
        loop {
            shared
                .episodes
                .store(reply.episodes_done, Ordering::Relaxed);
            let weights_task = tokio::spawn(follow_weights(
                client.clone(),
                WeightsRequest {
                    worker_id: self.worker_id,
                    have_version: self.have_version,
                },
                weights.clone(),
                run_over_tx.clone(),
            ));
            let end = self
                .session(
                    &mut client,
                    &mut outbox,
                    &shared,
                    &mut stop,
                    run_over_rx.clone(),
                )
                .await;
            weights_task.abort();
            self.have_version = weights.borrow().as_ref().map_or(0, |w| w.version);
            match end {
                SessionEnd::RunOver => return Ok(WorkerExit::RunOver),
                SessionEnd::Stopped { unflushed } => return Ok(WorkerExit::Stopped { unflushed }),
                SessionEnd::Broken(why) => {
                    tracing::warn!(reason = %why, unacked = self.unacked.len(), "connection lost; reconnecting");
                }
            }
            if *stop.borrow() {
                // Stopping and the learner is gone: the flush cannot complete.
                shared.stop.store(true, Ordering::Relaxed);
                return Ok(WorkerExit::Stopped {
                    unflushed: self.unacked.len() + outbox.len(),
                });
            }
            match self.register(&mut stop).await? {
                Some((c, r)) => (client, reply) = (c, r),
                None => {
                    return Ok(WorkerExit::Stopped {
                        unflushed: self.unacked.len() + outbox.len(),
                    });
                }
            }
        }
    }

    /// Counts a refused batch (already dropped from `unacked` by its ack) and returns how long
    /// to wait before sending more: a refusal means this worker produces bad batches, and
    /// sending the next at full speed would only flood the learner's log and the network.
    fn refusal_backoff(&mut self, ack: &Ack) -> Option<Duration> {
        if !ack.refused {
            self.refused_in_a_row = 0;
            return None;
        }
        self.refused_total += 1;
        self.refused_in_a_row = self.refused_in_a_row.saturating_add(1);
        if self.refused_total == 1 || self.refused_total.is_multiple_of(1000) {
            tracing::error!(sequence = ack.sequence, refused = self.refused_total, reason = %ack.reason, "the learner refused a batch; dropped it");
        }
        let doublings = self.refused_in_a_row.saturating_sub(1).min(16);
        Some(
            self.opts
                .backoff_initial
                .saturating_mul(1 << doublings)
                .min(self.opts.backoff_max),
        )
    }

    fn number(&mut self, o: Outgoing) -> TransitionBatch {
        let b = TransitionBatch {
            worker_id: self.worker_id,
            run_id: self.run_id,
            sequence: self.next_seq,
            policy_version: o.policy_version,
            rows: o.rows,
            payload: o.payload,
            episodes: o.episodes,
        };
        self.next_seq += 1;
        b
    }

    /// One ingest stream: re-send the unacknowledged batches, then new ones, within the
    /// in-flight window.
    async fn session(
        &mut self,
        client: &mut Client,
        outbox: &mut mpsc::Receiver<Outgoing>,
        shared: &SharedProgress,
        stop: &mut watch::Receiver<bool>,
        mut run_over: watch::Receiver<bool>,
    ) -> SessionEnd {
        let window = self.opts.max_in_flight.max(1);
        let (tx, rx) = mpsc::channel(window + self.unacked.len());
        for b in &self.unacked {
            let _ = tx.try_send(b.clone());
        }
        let mut acks = match client.ingest(ReceiverStream::new(rx)).await {
            Ok(r) => r.into_inner(),
            Err(s) => return SessionEnd::Broken(s.to_string()),
        };
        let mut stopping = *stop.borrow();
        let mut outbox_closed = false;
        let flush_deadline = tokio::time::sleep(self.opts.flush_timeout);
        tokio::pin!(flush_deadline);
        if stopping {
            shared.stop.store(true, Ordering::Relaxed);
        }
        loop {
            if stopping && outbox_closed && self.unacked.is_empty() {
                return SessionEnd::Stopped { unflushed: 0 };
            }
            let room = self.unacked.len() < window;
            tokio::select! {
                ack = acks.message() => match ack {
                    Ok(Some(a)) => {
                        while let Some(b) = self.unacked.pop_front_if(|b| b.sequence <= a.sequence) {
                            if !(a.refused && b.sequence == a.sequence) {
                                self.acked.add(&b);
                            }
                            self.last_acked = Some(b.sequence);
                        }
                        shared.episodes.store(a.episodes_done, Ordering::Relaxed);
                        if a.shutdown {
                            return SessionEnd::RunOver;
                        }
                        if let Some(pause) = self.refusal_backoff(&a) {
                            tokio::time::sleep(pause).await;
                        }
                    }
                    Ok(None) => return SessionEnd::Broken("ingest stream closed".into()),
                    Err(s) => return SessionEnd::Broken(s.to_string()),
                },
                o = outbox.recv(), if room && !outbox_closed => match o {
                    Some(o) => {
                        let b = self.number(o);
                        self.unacked.push_back(b.clone());
                        if tx.send(b).await.is_err() {
                            return SessionEnd::Broken("request stream closed".into());
                        }
                    }
                    None => outbox_closed = true,
                },
                _ = stop.wait_for(|s| *s), if !stopping => {
                    tracing::info!(queued = self.unacked.len() + outbox.len(), "stopping: flushing");
                    stopping = true;
                    shared.stop.store(true, Ordering::Relaxed);
                    flush_deadline.as_mut().reset(tokio::time::Instant::now() + self.opts.flush_timeout);
                },
                () = &mut flush_deadline, if stopping => {
                    return SessionEnd::Stopped { unflushed: self.unacked.len() + outbox.len() };
                },
                _ = run_over.wait_for(|s| *s) => return SessionEnd::RunOver,
            }
        }
    }
}

/// Relays weight publications into the stepping thread's `watch`; flags the end of the run.
async fn follow_weights(
    mut client: Client,
    req: WeightsRequest,
    weights: watch::Sender<Option<Arc<WeightsUpdate>>>,
    run_over: watch::Sender<bool>,
) {
    let resp = match client.weights(req).await {
        Ok(resp) => resp,
        Err(status) => {
            // This session acts on the weights it has; the next session asks again.
            tracing::warn!(%status, "weights stream refused");
            return;
        }
    };
    let mut stream = resp.into_inner();
    while let Ok(Some(w)) = stream.message().await {
        if w.shutdown {
            let _ = run_over.send(true);
            return;
        }
        weights.send_replace(Some(Arc::new(w)));
    }
}
