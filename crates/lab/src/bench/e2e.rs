//! The whole training service on loopback: env steps/s against workers.
//!
//! For each worker count N: an in-process learner (the real HMCA stack unless `--backend`)
//! and N `worker` processes on 127.0.0.1; after a warm-up (the learner ready and updating,
//! every worker connected), the learner's `/metrics` counters are read twice, `--seconds`
//! apart, and turned into rates. Progress goes to stderr.

use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::collections::HashMap;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use uavirs_rl::config::{Algo, RunConfig};
use uavirs_service::learner::{self, LearnerOptions};

/// What to run and measure.
#[derive(Debug, Clone)]
pub struct E2eOptions {
    /// Worker process counts to measure.
    pub workers: Vec<usize>,
    /// Environment copies per worker (K).
    pub envs: usize,
    /// Seconds measured per worker count, after the warm-up.
    pub seconds: f64,
    /// Seconds to keep running after the learner is ready and every worker is connected,
    /// before measuring.
    pub warmup: f64,
    /// Give up if the warm-up has not completed after this many seconds.
    pub warmup_timeout: f64,
    /// Algorithm (overrides the config's).
    pub algo: Option<Algo>,
    /// Run config TOML; default: the built-in defaults.
    pub config: Option<PathBuf>,
    /// What trains and what is simulated (a name of `uavirs_service::backend::NAMES`).
    pub backend: String,
}

/// One worker count's rates.
#[derive(Debug, Clone, Serialize)]
pub struct Point {
    pub workers: usize,
    pub envs_per_worker: usize,
    pub seconds: f64,
    /// Transitions (one env copy's slot each) the workers delivered, summed over workers.
    pub env_steps_per_s: f64,
    /// Transitions the training thread inserted into the replay.
    pub transitions_ingested_per_s: f64,
    pub updates_per_s: f64,
    pub updates_per_transition: f64,
    /// Fraction of the wall time the training thread waited for a batch.
    pub learner_idle_fraction: f64,
    /// Times per second a gRPC handler found the ingest queue full (workers held back).
    pub ingest_queue_full_per_s: f64,
    /// `workers` (the learner waits for data) or `learner` (workers are backpressured).
    pub limit: &'static str,
}

/// The `/metrics` counters this bench reads.
const COUNTERS: [&str; 5] = [
    "uavirs_transitions_received_total",
    "uavirs_transitions_ingested_total",
    "uavirs_updates_total",
    "uavirs_trainer_idle_seconds_total",
    "uavirs_ingest_queue_full_total",
];

fn scrape(addr: SocketAddr) -> Result<HashMap<String, f64>> {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(2))
        .with_context(|| format!("connecting to the metrics endpoint {addr}"))?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")?;
    let mut text = String::new();
    s.read_to_string(&mut text)?;
    Ok(text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| {
            let (name, value) = l.split_once(' ')?;
            Some((name.to_string(), value.trim().parse().ok()?))
        })
        .collect())
}

fn counter(m: &HashMap<String, f64>, name: &str) -> Result<f64> {
    m.get(name)
        .copied()
        .with_context(|| format!("/metrics has no {name}"))
}

/// The run config of the bench: the file or the defaults, `algo` applied, and a run that
/// outlasts the measurement.
pub fn load_config(a: &E2eOptions) -> Result<RunConfig> {
    let mut cfg = match &a.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            RunConfig::from_toml_str(&text)
                .with_context(|| format!("parsing {}", path.display()))?
        }
        None => RunConfig::default(),
    };
    if let Some(algo) = a.algo {
        cfg.train.algo = algo;
    }
    // The run must outlast the measurement; no checkpoints in between.
    cfg.train.episodes = u64::MAX / 4;
    cfg.train.checkpoint_every = 0;
    Ok(cfg)
}

/// Kills the worker processes this bench started (by their handles) when dropped.
struct Workers(Vec<Child>);

impl Drop for Workers {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spawn_workers(n: usize, envs: usize, addr: SocketAddr, backend: &str) -> Result<Workers> {
    let exe = std::env::current_exe()?.with_file_name("worker");
    if !exe.is_file() {
        bail!(
            "bench e2e needs the `worker` program next to this one ({} is missing)",
            exe.display()
        );
    }
    let target = format!("127.0.0.1:{}", addr.port());
    let mut workers = Workers(Vec::with_capacity(n));
    for i in 0..n {
        let child = Command::new(&exe)
            .args(["--learner-addr", &target, "--envs", &envs.to_string()])
            .args(["--id", &format!("e2e-{i}"), "--backend", backend])
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .with_context(|| format!("starting {}", exe.display()))?;
        workers.0.push(child);
    }
    Ok(workers)
}

async fn measure(a: &E2eOptions, cfg: &RunConfig, n: usize) -> Result<Point> {
    let out = std::env::temp_dir().join(format!("uavirs-bench-e2e-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let opts = LearnerOptions {
        listen: ([127, 0, 0, 1], 0).into(),
        metrics_addr: Some(([127, 0, 0, 1], 0).into()),
        config: Some(cfg.clone()),
        out: out.clone(),
        drain: Duration::ZERO,
        ..LearnerOptions::default()
    };
    let backend = uavirs_service::backend::by_name(&a.backend)?;
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let handle = learner::start(opts, backend, async {
        let _ = stop_rx.await;
    })
    .await?;
    let metrics = handle
        .metrics_addr
        .context("the learner has no metrics endpoint")?;
    let workers = spawn_workers(n, a.envs.max(1), handle.addr, &a.backend)?;

    let started = Instant::now();
    let limit = Duration::from_secs_f64(a.warmup_timeout);
    loop {
        let m = tokio::task::spawn_blocking(move || scrape(metrics)).await??;
        let connected = counter(&m, "uavirs_workers_connected")? as usize;
        let updates = counter(&m, "uavirs_updates_total")?;
        let received = counter(&m, "uavirs_transitions_received_total")?;
        // The random policy's learner never updates: data flowing is its warm-up.
        let learning = updates > 0.0 || (!cfg.train.algo.learns() && received > 0.0);
        if connected >= n && learning {
            break;
        }
        if started.elapsed() > limit {
            bail!(
                "warm-up not done after {:.0} s ({connected}/{n} workers connected, {updates} updates)",
                a.warmup_timeout
            );
        }
        // Polling the learner's counters: the bench's own pacing, not synchronisation.
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    eprintln!(
        "  {n} worker(s): ready after {:.1} s; warming up {:.1} s, measuring {:.1} s",
        started.elapsed().as_secs_f64(),
        a.warmup,
        a.seconds
    );
    tokio::time::sleep(Duration::from_secs_f64(a.warmup)).await;
    let t0 = Instant::now();
    let m0 = tokio::task::spawn_blocking(move || scrape(metrics)).await??;
    tokio::time::sleep(Duration::from_secs_f64(a.seconds)).await;
    let m1 = tokio::task::spawn_blocking(move || scrape(metrics)).await??;
    let dt = t0.elapsed().as_secs_f64();

    drop(workers);
    let _ = stop_tx.send(());
    let _ = handle.wait().await;
    let _ = std::fs::remove_dir_all(&out);

    let mut rate = HashMap::new();
    for name in COUNTERS {
        rate.insert(name, (counter(&m1, name)? - counter(&m0, name)?) / dt);
    }
    let ingested = rate["uavirs_transitions_ingested_total"];
    let updates = rate["uavirs_updates_total"];
    let idle = rate["uavirs_trainer_idle_seconds_total"];
    let full = rate["uavirs_ingest_queue_full_total"];
    Ok(Point {
        workers: n,
        envs_per_worker: a.envs.max(1),
        seconds: dt,
        env_steps_per_s: rate["uavirs_transitions_received_total"],
        transitions_ingested_per_s: ingested,
        updates_per_s: updates,
        updates_per_transition: if ingested > 0.0 {
            updates / ingested
        } else {
            0.0
        },
        learner_idle_fraction: idle,
        ingest_queue_full_per_s: full,
        // The training thread idle a fifth of the time or more: it waits for data;
        // otherwise it is the bottleneck (and `ingest_queue_full_per_s` shows workers held back).
        limit: if idle >= 0.2 { "workers" } else { "learner" },
    })
}

/// Measure every worker count of `a.workers` under `cfg` (see [`load_config`]); the setup
/// and progress go to stderr.
pub fn measure_all(a: &E2eOptions, cfg: &RunConfig) -> Result<Vec<Point>> {
    cfg.validate()?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let t = &cfg.train;
    eprintln!(
        "bench e2e: {} ({} backend), {} UAVs, hidden {}, batch {}, replay ratio {}, {} envs per worker",
        t.algo.name(),
        a.backend,
        cfg.scenario.uav.count,
        t.hidden,
        t.batch,
        t.replay_ratio,
        a.envs
    );
    let mut points = Vec::new();
    for &n in &a.workers {
        let p = rt.block_on(measure(a, cfg, n.max(1)))?;
        points.push(p);
    }
    Ok(points)
}
