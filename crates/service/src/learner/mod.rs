//! `learner serve`: the gRPC server, the training thread and the metrics endpoint of a run.
//!
//! [`start`] prepares the run directory (or resumes one), binds the sockets and returns a
//! [`LearnerHandle`] at once, so a caller can read the bound addresses (port 0 in tests) and
//! start local workers before awaiting [`LearnerHandle::wait`].

pub mod checkpoint;
pub mod grpc;
pub mod publication;
pub mod run_lock;
pub mod trainer;
pub mod wal;

use crate::ServiceError;
use crate::backend::Backend;
use crate::limits::{ConnectionLimits, limited_incoming};
use crate::state::{Registry, Stats};
use crate::wire::BatchLimits;
use checkpoint::ServiceCounters;
use grpc::LearnerService;
use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, oneshot, watch};
use trainer::{Control, TrainerExit, TrainingThread};
use uavirs_proto::v1::WeightsUpdate;
use uavirs_proto::v1::learner_server::LearnerServer;
use uavirs_rl::config::RunConfig;
use uavirs_rl::training::{Training, TrainingOptions};

/// HTTP/2 flow-control windows (bytes) of the server and the workers' channels.
pub const HTTP2_STREAM_WINDOW: u32 = 8 << 20;
pub const HTTP2_CONNECTION_WINDOW: u32 = 16 << 20;
/// Largest HTTP/2 DATA frame either side accepts (the default 16 KiB cuts a 2.4 MB weight
/// publication into ~150 frames per worker).
pub const HTTP2_MAX_FRAME: u32 = 1 << 20;

/// Concurrent HTTP/2 streams one connection may open.
pub const MAX_STREAMS_PER_CONNECTION: u32 = 16;

/// Flags of `learner serve` that the service needs.
#[derive(Debug, Clone)]
pub struct LearnerOptions {
    pub listen: SocketAddr,
    pub metrics_addr: Option<SocketAddr>,
    /// The run config; ignored on resume except to check that it matches the checkpoint's.
    pub config: Option<RunConfig>,
    pub out: PathBuf,
    pub resume: Option<PathBuf>,
    /// Episode budget; default the config's `episodes` (N_E).
    pub episodes: Option<u64>,
    /// Batches the ingest queue holds before handlers stop reading their streams.
    pub ingest_queue: usize,
    pub max_message_bytes: usize,
    pub max_batch_rows: usize,
    /// Acknowledgements one ingest stream may have outstanding before the learner stops
    /// reading it (at least a worker's `--max-in-flight`, or that worker is slowed down).
    pub ack_window: usize,
    /// Put the replay buffer into checkpoints too.
    pub save_replay: bool,
    /// After the run ends, how long to keep serving so workers receive the stop signal.
    pub drain: Duration,
    /// TCP connections on the gRPC port.
    pub connections: ConnectionLimits,
    /// Open `Weights` streams at most (each shares the one encoded publication; an unread
    /// stream costs ~0.1 MB of HTTP/2 state).
    pub max_weights_streams: usize,
    /// Calls must carry this token (see [`crate::auth`]); `None` accepts anyone.
    pub auth_token: Option<String>,
    /// When the write-ahead log is fsynced.
    pub wal_fsync: wal::FsyncPolicy,
    /// Serve TLS with this certificate (`None`: plain HTTP/2).
    pub tls: Option<crate::tls::ServerTls>,
}

impl Default for LearnerOptions {
    fn default() -> Self {
        Self {
            listen: ([127, 0, 0, 1], 50051).into(),
            metrics_addr: None,
            config: None,
            out: PathBuf::from("runs/serve"),
            resume: None,
            episodes: None,
            ingest_queue: 64,
            max_message_bytes: 64 << 20,
            max_batch_rows: 1 << 16,
            ack_window: 64,
            save_replay: false,
            drain: Duration::from_secs(5),
            connections: ConnectionLimits::default(),
            max_weights_streams: 32,
            auth_token: None,
            wal_fsync: wal::FsyncPolicy::default(),
            tls: None,
        }
    }
}

/// A started learner.
pub struct LearnerHandle {
    pub addr: SocketAddr,
    pub metrics_addr: Option<SocketAddr>,
    pub stats: Arc<Stats>,
    pub config: RunConfig,
    done: oneshot::Receiver<Result<TrainerExit, ServiceError>>,
}

impl LearnerHandle {
    /// Waits until the run ends (budget reached, or stopped by the shutdown future).
    pub async fn wait(self) -> Result<TrainerExit, ServiceError> {
        self.done
            .await
            .map_err(|_| ServiceError::Other("the learner task ended without a result".into()))?
    }
}

struct Prepared {
    cfg: RunConfig,
    counters: ServiceCounters,
    learner: Box<dyn uavirs_rl::api::Learner>,
}

fn prepare(opts: &LearnerOptions, backend: &dyn Backend) -> Result<Prepared, ServiceError> {
    // `--resume DIR` with nothing in DIR starts afresh, so a supervisor can always pass it
    // (a restarted container resumes, a first start begins).
    let resume = opts.resume.as_ref().filter(|dir| {
        let found = checkpoint::exists(dir);
        if !found {
            tracing::warn!(dir = %dir.display(), "--resume: no checkpoint there yet, starting a new run");
        }
        found
    });
    let Some(resume) = resume else {
        let cfg = opts.config.clone().unwrap_or_default();
        cfg.validate()?;
        let learner = backend.learner(&cfg)?;
        return Ok(Prepared {
            cfg,
            counters: ServiceCounters::default(),
            learner,
        });
    };
    // The newest checkpoint that reads and loads; a half-written or damaged one falls back to
    // the previous (the swap in `uavirs_rl::checkpoint::atomic_dir` keeps one of them whole).
    let mut reasons = Vec::new();
    for dir in checkpoint::candidates(resume) {
        match resume_from(&dir, opts, backend) {
            Ok(prepared) => return Ok(prepared),
            Err(e) => {
                tracing::warn!(dir = %dir.display(), error = %e, "checkpoint unusable; trying the previous one");
                reasons.push(format!("{}: {e}", dir.display()));
            }
        }
    }
    Err(ServiceError::Checkpoint(format!(
        "no usable checkpoint in {}: {}",
        resume.display(),
        reasons.join("; ")
    )))
}

fn resume_from(
    dir: &std::path::Path,
    opts: &LearnerOptions,
    backend: &dyn Backend,
) -> Result<Prepared, ServiceError> {
    let found = checkpoint::read(dir)?;
    if let Some(given) = &opts.config
        && given.hash() != found.config.hash()
    {
        return Err(ServiceError::Config(format!(
            "--config differs from the checkpoint's config in {} (hash {:016x} vs {:016x})",
            found.dir.display(),
            given.hash(),
            found.config.hash()
        )));
    }
    let mut learner = backend.learner(&found.config)?;
    learner.load(&found.dir)?;
    tracing::info!(dir = %found.dir.display(), episodes = found.counters.episodes, updates = learner.updates(), "resumed");
    Ok(Prepared {
        cfg: found.config,
        counters: found.counters,
        learner,
    })
}

fn seed_stats(stats: &Stats, c: &ServiceCounters, budget: u64, replay: usize, updates: u64) {
    stats.episodes.store(c.episodes, Ordering::Relaxed);
    stats.episode_budget.store(budget, Ordering::Relaxed);
    stats
        .transitions_ingested
        .store(c.transitions_inserted, Ordering::Relaxed);
    stats
        .transitions_duplicate
        .store(c.transitions_duplicate, Ordering::Relaxed);
    stats
        .transitions_stale
        .store(c.transitions_stale, Ordering::Relaxed);
    stats.updates.store(updates, Ordering::Relaxed);
    stats.replay_size.store(replay as u64, Ordering::Relaxed);
}

/// Prepares the run, binds the sockets and starts serving. `shutdown` (e.g. SIGTERM) makes the
/// learner checkpoint and stop.
pub async fn start(
    opts: LearnerOptions,
    backend: Arc<dyn Backend>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<LearnerHandle, ServiceError> {
    // Held until serving ends: no second learner may write this directory meanwhile.
    let lock = run_lock::RunLock::acquire(&opts.out)?;
    let Prepared {
        cfg,
        mut counters,
        learner,
    } = prepare(&opts, backend.as_ref())?;
    // A new incarnation: its policy versions restart from the checkpoint's, so workers tell
    // them from the previous process's by the epoch.
    counters.epoch += 1;
    if counters.run_uid == 0 {
        counters.run_uid = rand::random::<u64>().max(1);
    }
    let layout = backend.layout(&cfg)?;
    if learner.layout() != layout {
        return Err(ServiceError::Config(format!(
            "learner layout {:?} differs from the rollout layout {layout:?}",
            learner.layout()
        )));
    }
    let budget = opts.episodes.unwrap_or(cfg.train.episodes);
    let resumed = counters.epoch > 1;
    let start = uavirs_rl::checkpoint::Counters {
        algo: cfg.train.algo.name().to_string(),
        updates: learner.updates(),
        inserted: counters.transitions_inserted,
        episodes: counters.episodes,
        wall_s: counters.wall_s,
    };
    let run_opts = TrainingOptions {
        out: Some(opts.out.clone()),
        save_replay: opts.save_replay,
        budget: Some(budget),
    };
    let run = Training::new(cfg.clone(), learner, &start, run_opts)?;
    if !resumed {
        // A new run in an old directory: the old run's log must not be replayed into it.
        let _ = std::fs::remove_dir_all(wal::dir_of(&opts.out));
    }
    let wal = Arc::new(Mutex::new(wal::Wal::open(&opts.out, opts.wal_fsync)?));

    let stats = Arc::new(Stats::default());
    seed_stats(
        &stats,
        &counters,
        budget,
        run.learner().stored(),
        run.learner().updates(),
    );
    let mut registry: Registry = counters.registry.clone();
    registry.reindex();
    let registry = Arc::new(Mutex::new(registry));
    let (weights_tx, weights_rx) =
        watch::channel(Arc::new(publication::Publication::new(WeightsUpdate {
            algo: cfg.train.algo.name().to_string(),
            epoch: counters.epoch,
            ..WeightsUpdate::default()
        })));
    let (run_uid, epoch) = (counters.run_uid, counters.epoch);
    let limits = BatchLimits {
        layout,
        max_rows: opts.max_batch_rows,
        episode_slots: backend.episode_slots(&cfg),
    };
    let (ingest_tx, ingest_rx) = mpsc::channel(opts.ingest_queue.max(1));
    let (control_tx, control_rx) = mpsc::unbounded_channel();

    let server = server_builder(&opts)?;
    let listener = tokio::net::TcpListener::bind(opts.listen)
        .await
        .map_err(|e| ServiceError::io(opts.listen.to_string(), e))?;
    let addr = listener
        .local_addr()
        .map_err(|e| ServiceError::io("listener", e))?;
    let metrics_addr = spawn_metrics(opts.metrics_addr, stats.clone()).await?;

    let mut trainer = TrainingThread {
        run,
        stats: stats.clone(),
        registry: registry.clone(),
        weights: weights_tx,
        out: opts.out.clone(),
        counters,
        scratch: Vec::new(),
        checkpoint_retry: None,
        poisoned: false,
        wal: wal.clone(),
    };
    trainer.replay_log()?;
    let service = Arc::new(LearnerService {
        cfg_toml: cfg.to_toml_string(),
        cfg_hash: cfg.hash(),
        cfg: cfg.clone(),
        layout,
        stats: stats.clone(),
        registry,
        ingest: ingest_tx,
        weights: weights_rx,
        limits,
        max_message_bytes: opts.max_message_bytes,
        run_uid,
        epoch,
        ack_window: opts.ack_window,
        max_weights_streams: opts.max_weights_streams,
        weights_streams_of: Arc::default(),
        wal,
    });
    let rt = tokio::runtime::Handle::current();
    let (exit_tx, exit_rx) = oneshot::channel();
    std::thread::Builder::new()
        .name("uavirs-trainer".into())
        .spawn(move || {
            let _ = exit_tx.send(trainer.run(rt, ingest_rx, control_rx));
        })
        .map_err(|e| ServiceError::io("trainer thread", e))?;

    let (done_tx, done_rx) = oneshot::channel();
    tokio::spawn(async move {
        let _lock = lock;
        serve(
            service, server, listener, opts, exit_rx, control_tx, shutdown, done_tx,
        )
        .await;
    });
    tracing::info!(%addr, ?metrics_addr, algo = %cfg.train.algo, budget, epoch, hash = format!("{:016x}", cfg.hash()), "learner serving");
    Ok(LearnerHandle {
        addr,
        metrics_addr,
        stats,
        config: cfg,
        done: done_rx,
    })
}

async fn spawn_metrics(
    addr: Option<SocketAddr>,
    stats: Arc<Stats>,
) -> Result<Option<SocketAddr>, ServiceError> {
    let Some(addr) = addr else { return Ok(None) };
    let l = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| ServiceError::io(addr.to_string(), e))?;
    let bound = l
        .local_addr()
        .map_err(|e| ServiceError::io("metrics listener", e))?;
    tokio::spawn(crate::metrics::serve(l, stats));
    Ok(Some(bound))
}

/// The HTTP/2 server with its limits, and TLS if asked for (a bad certificate fails here,
/// before anything is served).
fn server_builder(opts: &LearnerOptions) -> Result<tonic::transport::Server, ServiceError> {
    let builder = tonic::transport::Server::builder()
        .http2_keepalive_interval(Some(Duration::from_secs(10)))
        // A peer that stops answering pings is gone: close its connection (and free its
        // worker name) instead of holding it until TCP gives up.
        .http2_keepalive_timeout(Some(Duration::from_secs(20)))
        // A worker needs three streams (Ingest, Weights, a unary call); a few more for
        // reconnect overlap, and no client can open thousands on one connection.
        .max_concurrent_streams(Some(MAX_STREAMS_PER_CONNECTION))
        // HTTP/2's default 64 KiB windows turn a 2.4 MB weight push into dozens of
        // WINDOW_UPDATE round trips per worker; size them for whole publications.
        .initial_stream_window_size(Some(HTTP2_STREAM_WINDOW))
        .initial_connection_window_size(Some(HTTP2_CONNECTION_WINDOW))
        .max_frame_size(Some(HTTP2_MAX_FRAME));
    match &opts.tls {
        Some(tls) => builder
            .tls_config(tls.config())
            .map_err(|e| ServiceError::Config(format!("TLS certificate or key: {e}"))),
        None => Ok(builder),
    }
}

/// Serves gRPC until the trainer ends, then drains so workers learn that the run is over.
#[allow(clippy::too_many_arguments)]
async fn serve(
    service: Arc<LearnerService>,
    mut server: tonic::transport::Server,
    listener: tokio::net::TcpListener,
    opts: LearnerOptions,
    trainer_exit: oneshot::Receiver<Result<TrainerExit, ServiceError>>,
    control: mpsc::UnboundedSender<Control>,
    shutdown: impl Future<Output = ()> + Send + 'static,
    done: oneshot::Sender<Result<TrainerExit, ServiceError>>,
) {
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<LearnerServer<grpc::Rpc>>()
        .await;
    let stats = service.stats.clone();
    let grpc = publication::SharedWeights {
        inner: LearnerServer::new(grpc::Rpc(service.clone()))
            .max_decoding_message_size(opts.max_message_bytes)
            .max_encoding_message_size(opts.max_message_bytes),
        service,
    };
    // The health service stays open: it is what container probes ask, and it tells nothing.
    let grpc = tonic::service::interceptor::InterceptedService::new(
        grpc,
        crate::auth::RequireToken::new(opts.auth_token.as_deref()),
    );
    let incoming = limited_incoming(listener, opts.connections, stats.clone());
    let (stop_server_tx, stop_server_rx) = oneshot::channel::<()>();
    let server = tokio::spawn(
        server
            .add_service(health)
            .add_service(grpc)
            .serve_with_incoming_shutdown(incoming, async {
                let _ = stop_server_rx.await;
            }),
    );
    let exit = tokio::select! {
        r = trainer_exit => r.unwrap_or_else(|_| Err(ServiceError::Other("training thread panicked".into()))),
        () = shutdown => {
            tracing::info!("stop requested: checkpointing");
            let (tx, rx) = oneshot::channel();
            let _ = control.send(Control::Stop(tx));
            match rx.await {
                Ok(Ok(dir)) => tracing::info!(dir = %dir.display(), "final checkpoint written"),
                Ok(Err(e)) => tracing::error!(error = %e, "final checkpoint failed"),
                Err(_) => tracing::error!("training thread ended before checkpointing"),
            }
            Ok(TrainerExit::Stopped { episodes: Stats::get(&stats.episodes), updates: Stats::get(&stats.updates) })
        }
    };
    if matches!(exit, Ok(TrainerExit::Finished { .. })) {
        drain(&stats, opts.drain).await;
    }
    health_reporter
        .set_not_serving::<LearnerServer<grpc::Rpc>>()
        .await;
    let _ = stop_server_tx.send(());
    // Streams still open (workers that did not hang up) must not hold the exit hostage.
    let _ = tokio::time::timeout(Duration::from_secs(2), server).await;
    let _ = done.send(exit);
}

/// Waits (bounded) until every worker has hung up after seeing the stop flag.
async fn drain(stats: &Stats, limit: Duration) {
    let deadline = tokio::time::Instant::now() + limit;
    while stats.workers_connected.load(Ordering::Relaxed) > 0
        && tokio::time::Instant::now() < deadline
    {
        // Polling a gauge: no event to await, and the wait is bounded and off the hot path.
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
