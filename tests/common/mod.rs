//! The harness of the multi-process tests: real `learner` and `worker` processes on loopback,
//! their stderr collected line by line. Every wait is on a signal (a log line, a `/metrics`
//! value, process exit) with a deadline, never a fixed sleep.
//!
//! These tests belong to the `uavirs-cli` package (see its `[[test]]` entries), so Cargo
//! builds the programs first and names them in `CARGO_BIN_EXE_*`.
#![allow(dead_code)] // each test file uses its own part of the harness

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

pub const DEADLINE: Duration = Duration::from_secs(60);

/// The programs under test, built by Cargo for this test run.
pub fn learner_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_learner"))
}
pub fn worker_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_worker"))
}
pub fn uavirs_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_uavirs"))
}

pub fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// A child process whose stderr lines are collected (ANSI colours removed).
pub struct Proc {
    pub name: String,
    pub child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Proc {
    pub fn spawn(name: &str, program: &Path, args: &[&str]) -> Proc {
        Proc::spawn_command(name, Command::new(program).args(args))
    }

    /// Starts `program` with a limit of `nofile` open files (soft and hard).
    pub fn spawn_with_fd_limit(name: &str, program: &Path, args: &[&str], nofile: u64) -> Proc {
        use std::os::unix::process::CommandExt;
        let mut cmd = Command::new(program);
        cmd.args(args);
        // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                let lim = libc::rlimit {
                    rlim_cur: nofile,
                    rlim_max: nofile,
                };
                if libc::setrlimit(libc::RLIMIT_NOFILE, &lim) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        Proc::spawn_command(name, &mut cmd)
    }

    fn spawn_command(name: &str, cmd: &mut Command) -> Proc {
        let program = cmd.get_program().to_owned();
        let mut child = cmd
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", Path::new(&program).display()));
        let stderr = child.stderr.take().expect("piped stderr");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if tx.send(strip_ansi(&line)).is_err() {
                    return;
                }
            }
        });
        Proc {
            name: name.to_string(),
            child,
            lines,
            seen: Vec::new(),
        }
    }

    /// Waits for a line containing `needle` (already seen lines count too).
    pub fn wait_line(&mut self, needle: &str) -> String {
        if let Some(l) = self.seen.iter().find(|l| l.contains(needle)) {
            return l.clone();
        }
        let deadline = Instant::now() + DEADLINE;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if l.contains(needle) {
                        return l;
                    }
                }
                Err(_) => break,
            }
        }
        panic!(
            "{}: no line containing {needle:?}; saw:\n{}",
            self.name,
            self.seen.join("\n")
        );
    }

    pub fn drain(&mut self) {
        while let Ok(l) = self.lines.try_recv() {
            self.seen.push(l);
        }
    }

    pub fn wait_exit(&mut self) -> ExitStatus {
        let deadline = Instant::now() + DEADLINE;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                // The reader thread ends with the pipe; collect what is left.
                while let Ok(l) = self.lines.recv_timeout(Duration::from_secs(2)) {
                    self.seen.push(l);
                }
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "{} did not exit; saw:\n{}",
                self.name,
                self.seen.join("\n")
            );
            if let Ok(l) = self.lines.recv_timeout(Duration::from_millis(50)) {
                self.seen.push(l);
            }
        }
    }

    pub fn term(&self) {
        let status = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .expect("kill -TERM");
        assert!(status.success());
    }

    pub fn log(&mut self) -> String {
        self.drain();
        self.seen.join("\n")
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A started learner with its addresses.
pub struct Learner {
    pub proc: Proc,
    pub grpc: String,
    pub metrics: String,
}

pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub fn start_learner(out: &Path, config: &Path, port: u16, extra: &[&str]) -> Learner {
    start_learner_with(out, config, port, extra, None)
}

/// [`start_learner`], optionally with a limit on open files.
pub fn start_learner_with(
    out: &Path,
    config: &Path,
    port: u16,
    extra: &[&str],
    nofile: Option<u64>,
) -> Learner {
    let listen = format!("127.0.0.1:{port}");
    let out_s = out.display().to_string();
    let cfg_s = config.display().to_string();
    let mut args = vec![
        "serve",
        "--listen",
        &listen,
        "--metrics-addr",
        "127.0.0.1:0",
        "--out",
        &out_s,
        "--config",
        &cfg_s,
    ];
    args.extend_from_slice(extra);
    let mut proc = match nofile {
        Some(n) => Proc::spawn_with_fd_limit("learner", learner_bin(), &args, n),
        None => Proc::spawn("learner", learner_bin(), &args),
    };
    let line = proc.wait_line("learner listening on ");
    let grpc = line.rsplit(' ').next().unwrap().to_string();
    let line = proc.wait_line("metrics on http://");
    let metrics = line
        .trim_start_matches("metrics on http://")
        .trim_end_matches("/metrics")
        .to_string();
    Learner {
        proc,
        grpc,
        metrics,
    }
}

pub fn start_worker(learner: &str, id: &str, extra: &[&str]) -> Proc {
    let mut args = vec![
        "--learner-addr",
        learner,
        "--envs",
        "2",
        "--id",
        id,
        "--backoff-max-s",
        "0.5",
    ];
    args.extend_from_slice(extra);
    Proc::spawn(id, worker_bin(), &args)
}

/// One scrape of `/metrics`.
pub fn scrape(addr: &str) -> Option<HashMap<String, f64>> {
    let mut s = TcpStream::connect(addr).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n")
        .ok()?;
    let mut text = String::new();
    s.read_to_string(&mut text).ok()?;
    let body = text.split("\r\n\r\n").nth(1)?;
    Some(
        body.lines()
            .filter(|l| !l.starts_with('#'))
            .filter_map(|l| {
                let (k, v) = l.split_once(' ')?;
                Some((k.to_string(), v.parse().ok()?))
            })
            .collect(),
    )
}

/// Polls `/metrics` until `pred` holds; returns that scrape.
pub fn wait_metrics(
    addr: &str,
    what: &str,
    pred: impl Fn(&HashMap<String, f64>) -> bool,
) -> HashMap<String, f64> {
    let deadline = Instant::now() + DEADLINE;
    let mut last = None;
    while Instant::now() < deadline {
        if let Some(m) = scrape(addr) {
            if pred(&m) {
                return m;
            }
            last = Some(m);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("timed out waiting for {what}; last metrics: {last:?}");
}

pub fn m(map: &HashMap<String, f64>, key: &str) -> f64 {
    *map.get(key)
        .unwrap_or_else(|| panic!("metric {key} missing"))
}

pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("uavirs-svc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small HMCA run: 2 UAVs, 10-slot episodes, tiny networks, quick warm-up, frequent
/// publication and checkpoints.
pub fn small_config(dir: &Path, episodes: u64, checkpoint_every: u64) -> PathBuf {
    let path = dir.join("small.toml");
    let text = format!(
        "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 10\n\
         [train]\nalgo = \"hmca\"\nepisodes = {episodes}\nhidden = 16\nbatch = 16\nattention_dim = 8\nreplay_capacity = 4000\n\
         learning_starts = 64\npublish_every = 10\ncheckpoint_every = {checkpoint_every}\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

pub fn counters(run: &Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(run.join("checkpoint/counters.json")).expect("counters.json");
    serde_json::from_str(&text).unwrap()
}

pub fn episode_numbers(run: &Path) -> Vec<u64> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["episode"]
                .as_u64()
                .unwrap()
        })
        .collect()
}
