//! Training through the training service: write the run config, spawn
//! `learner serve --local-workers N --config FILE --out DIR`, wait for it to exit, read the
//! run directory. Or, for comparisons that must be reproducible run to run, through
//! `uavirs train` in one process (the service's runs are not bit-reproducible: which
//! weights a worker acts with depends on timing). The experiments have no training code
//! path of their own.
//!
//! Runs are cached: a run directory is named after the algorithm, seed and config hash, and
//! one that already holds a `summary.json` for the same config is reused. So the HMCA run at
//! the default setting is trained once and shared by `convergence`, `scaling`, `irs`,
//! `trajectory` and `hyper`, and an interrupted experiment resumes where it stopped.

use super::records::{self, EpisodeRecord};
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use uavirs_rl::config::RunConfig;
use uavirs_service::learner::run_lock::RunLock;

/// A finished training run.
#[derive(Debug, Clone)]
pub struct TrainedRun {
    pub dir: PathBuf,
    pub config: RunConfig,
    pub records: Vec<EpisodeRecord>,
}

impl TrainedRun {
    pub fn checkpoint(&self) -> PathBuf {
        self.dir.join(records::CHECKPOINT_DIR)
    }
}

/// How runs are trained.
#[derive(Debug, Clone)]
pub enum Backend {
    /// `learner serve` as a subprocess (the real thing).
    Service {
        learner: PathBuf,
        local_workers: usize,
        /// A run that takes longer than this is killed and reported as an error.
        timeout: Duration,
    },
    /// `uavirs train` as a subprocess: one process acting and learning in turn, so the same
    /// config and seed give the same numbers every run; slower than the service.
    Single { uavirs: PathBuf, timeout: Duration },
    /// Write plausible metrics without training (tests of the plumbing only; hidden flag).
    Synthetic,
}

impl Backend {
    /// The `learner` binary next to the running executable.
    pub fn service(local_workers: usize, timeout: Duration) -> Result<Backend> {
        let exe = std::env::current_exe().context("locating the running executable")?;
        let dir = exe.parent().context("the executable has no directory")?;
        let learner = dir.join(format!("learner{}", std::env::consts::EXE_SUFFIX));
        if !learner.is_file() {
            bail!(
                "no `learner` binary next to {} (build the workspace: cargo build --release)",
                exe.display()
            );
        }
        Ok(Backend::Service {
            learner,
            local_workers,
            timeout,
        })
    }

    /// The running `uavirs` executable's own `train` command.
    pub fn single(timeout: Duration) -> Result<Backend> {
        let uavirs = std::env::current_exe().context("locating the running executable")?;
        Ok(Backend::Single { uavirs, timeout })
    }

    /// Suffix of this backend's run directories: the two trainers' runs of one config
    /// differ, so they are cached apart.
    fn dir_suffix(&self) -> &'static str {
        match self {
            Backend::Single { .. } => "-single",
            Backend::Service { .. } | Backend::Synthetic => "",
        }
    }
}

/// Name of the cached run directory of `cfg` under `runs_root`.
pub fn run_dir(runs_root: &Path, cfg: &RunConfig) -> PathBuf {
    runs_root.join(format!(
        "{}-n{}-s{}-{:016x}",
        cfg.train.algo,
        cfg.scenario.uav.count,
        cfg.train.seed,
        cfg.hash()
    ))
}

/// Train `cfg` (or reuse its cached run) and read the result.
pub fn train(backend: &Backend, runs_root: &Path, cfg: &RunConfig) -> Result<TrainedRun> {
    cfg.validate()?;
    let dir = run_dir(runs_root, cfg);
    let dir = dir.with_file_name(format!(
        "{}{}",
        dir.file_name().unwrap_or_default().to_string_lossy(),
        backend.dir_suffix()
    ));
    if is_complete(&dir, cfg) {
        tracing::info!(dir = %dir.display(), "reusing finished run");
    } else {
        if dir.exists() {
            if RunLock::is_held(&dir)? {
                bail!(
                    "a learner is still training {} (an earlier experiment's?): stop it first",
                    dir.display()
                );
            }
            // A partial run of this config (interrupted): start it again from scratch rather
            // than mix two trainings' metrics in one file.
            std::fs::remove_dir_all(&dir)
                .with_context(|| format!("clearing the partial run {}", dir.display()))?;
        }
        std::fs::create_dir_all(&dir)?;
        let started = Instant::now();
        match backend {
            Backend::Service {
                learner,
                local_workers,
                timeout,
            } => run_learner(learner, *local_workers, *timeout, &dir, cfg)?,
            Backend::Single { uavirs, timeout } => run_single(uavirs, *timeout, &dir, cfg)?,
            Backend::Synthetic => super::synthetic::write_run(&dir, cfg)?,
        }
        eprintln!(
            "  trained {} in {:.0} s",
            dir.file_name().unwrap_or_default().to_string_lossy(),
            started.elapsed().as_secs_f64()
        );
    }
    let records = records::read_metrics(&dir)?;
    if records.is_empty() {
        bail!("{} finished without any episode", dir.display());
    }
    Ok(TrainedRun {
        dir,
        config: cfg.clone(),
        records,
    })
}

/// A run is complete when its summary exists and its recorded config is `cfg`.
fn is_complete(dir: &Path, cfg: &RunConfig) -> bool {
    let same_config = std::fs::read_to_string(dir.join(uavirs_rl::run_dir::CONFIG_FILE))
        .ok()
        .and_then(|t| RunConfig::from_toml_str(&t).ok())
        .is_some_and(|c| &c == cfg);
    same_config && dir.join(records::SUMMARY_FILE).is_file()
}

fn run_learner(
    learner: &Path,
    local_workers: usize,
    timeout: Duration,
    dir: &Path,
    cfg: &RunConfig,
) -> Result<()> {
    let mut cmd = Command::new(learner);
    cmd.arg("serve")
        .arg("--local-workers")
        .arg(local_workers.to_string())
        // Loopback on an OS-chosen port: several experiments may run side by side.
        .arg("--listen")
        .arg("127.0.0.1:0");
    run_trainer("learner serve", cmd, "learner.log", timeout, dir, cfg)
}

fn run_single(uavirs: &Path, timeout: Duration, dir: &Path, cfg: &RunConfig) -> Result<()> {
    let mut cmd = Command::new(uavirs);
    cmd.arg("train").arg("--quiet");
    run_trainer("uavirs train", cmd, "train.log", timeout, dir, cfg)
}

/// Run trainer `cmd` (`what`) on `cfg` into `dir`, its output logged to `dir/log_name`.
fn run_trainer(
    what: &str,
    mut cmd: Command,
    log_name: &str,
    timeout: Duration,
    dir: &Path,
    cfg: &RunConfig,
) -> Result<()> {
    // The generated config lives beside (not inside) the run directory: the trainer writes
    // its own `config.toml` into the run directory.
    let config_path = dir.with_extension("toml");
    std::fs::write(&config_path, cfg.to_toml_string())?;
    let log_path = dir.join(log_name);
    let log = std::fs::File::create(&log_path)?;
    let child = cmd
        .arg("--config")
        .arg(&config_path)
        .arg("--out")
        .arg(dir)
        .arg("--episodes")
        .arg(cfg.train.episodes.to_string())
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting {what}"))?;
    finish(what, child, timeout, dir, &log_path)
}

/// Wait for a trainer (`what`) and check that it finished its run in `dir`.
fn finish(
    what: &str,
    child: std::process::Child,
    timeout: Duration,
    dir: &Path,
    log_path: &Path,
) -> Result<()> {
    let status = wait_with_timeout(what, child, timeout)?;
    if !status.success() {
        bail!(
            "{what} failed ({status}) for {}; its log: {}",
            dir.display(),
            log_path.display()
        );
    }
    if !dir.join(records::SUMMARY_FILE).is_file() {
        bail!(
            "{what} exited without writing {}",
            dir.join(records::SUMMARY_FILE).display()
        );
    }
    Ok(())
}

/// Wait for `child`, stopping it after `timeout`. The exit is awaited on a thread and
/// signalled through a channel, so there is no polling loop.
fn wait_with_timeout(
    what: &str,
    mut child: std::process::Child,
    timeout: Duration,
) -> Result<std::process::ExitStatus> {
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait());
    });
    match rx.recv_timeout(timeout) {
        Ok(status) => Ok(status?),
        Err(_) => {
            // Only the process we started, by its id (SIGTERM: it may checkpoint and exit).
            let _ = Command::new("kill").arg(pid.to_string()).status();
            let _ = rx.recv_timeout(Duration::from_secs(30));
            bail!("{what} (pid {pid}) exceeded {timeout:?} and was stopped")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_partial_run_a_learner_still_holds_is_not_cleared() {
        let root = std::env::temp_dir().join(format!("uavirs-lab-held-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let cfg = RunConfig::default();
        let dir = run_dir(&root, &cfg);
        let lock = RunLock::acquire(&dir).unwrap();
        let err = train(&Backend::Synthetic, &root, &cfg)
            .unwrap_err()
            .to_string();
        assert!(err.contains("still training"), "{err}");
        assert!(
            dir.join("learner.lock").is_file(),
            "the held run was left alone"
        );
        drop(lock);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
