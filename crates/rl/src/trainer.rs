//! The single-process trainer: VecEnv + Policy + Learner, driven exactly as the service does.
//!
//! act → step → pack rows ([`TransitionLayout`]) → `insert` → updates to keep
//! updates ≈ replay_ratio × inserted once `ready()` → refresh the policy from
//! `export_policy()` every `publish_every` updates. Writes the run directory:
//! `config.toml`, `metrics.jsonl` (one line per finished episode, flushed), `checkpoint/`
//! (atomic) and `summary.json`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use uavirs_env::{EpisodeMetrics, StepOut, VecEnv};

use crate::RlError;
use crate::api::{ActMode, Learner, Policy, TransitionLayout};
use crate::checkpoint::{self, Counters};
use crate::config::RunConfig;
use crate::run_dir::{self, EpisodeLog, EpisodeRecord, RunTotals, Summary};
use crate::schedule::{PublishSchedule, RateLimiter};

/// What the episode callback sees besides the record.
#[derive(Debug, Clone, Copy, Default)]
pub struct Progress {
    pub episodes_done: u64,
    pub episodes_total: u64,
    pub updates: u64,
    /// Updates per second over the run so far (this process).
    pub updates_per_s: f64,
}

/// Options of a run that are not part of the [`RunConfig`] (they do not change the result).
#[derive(Debug, Clone, Default)]
pub struct TrainerOptions {
    /// Run directory; `None` trains without writing anything (tests).
    pub out: Option<PathBuf>,
    /// Environment copies stepped together.
    pub copies: usize,
    /// Include the replay buffer in checkpoints (large: width × 4 bytes per transition).
    pub checkpoint_replay: bool,
    /// Continue from `out/checkpoint`.
    pub resume: bool,
}

pub struct Trainer {
    cfg: RunConfig,
    layout: TransitionLayout,
    env: VecEnv,
    policy: Box<dyn Policy>,
    learner: Box<dyn Learner>,
    opts: TrainerOptions,
    log: Option<EpisodeLog>,
    episodes_done: u64,
    inserted: u64,
    limiter: RateLimiter,
    publish: PublishSchedule,
    wall_offset: f64,
    start: Instant,
    updates_at_start: u64,
    /// The episodes of a run without a directory (with one, the summary reads the log).
    history: Vec<EpisodeMetrics>,
    // Preallocated step buffers.
    obs: Vec<f32>,
    actions: Vec<f32>,
    logp: Vec<f32>,
    rows: Vec<f32>,
    step: StepOut,
}

impl Trainer {
    pub fn new(cfg: RunConfig, opts: TrainerOptions) -> Result<Self, RlError> {
        cfg.validate()?;
        let copies = opts.copies.max(1);
        let layout = crate::layout_of(&cfg.scenario);
        let mut learner = crate::make_learner(&cfg, layout)?;
        let mut policy = crate::make_policy(&cfg, layout)?;
        let mut counters = Counters::default();
        let mut wall_offset = 0.0;
        if opts.resume {
            let out = opts
                .out
                .as_ref()
                .ok_or_else(|| RlError::Config("--resume needs a run directory".into()))?;
            let dir = checkpoint::locate(out);
            learner.load(&dir)?;
            counters = checkpoint::read_counters(&dir)?;
            wall_offset = read_wall(&dir);
            if learner.updates() > 0 {
                policy.load(&learner.export_policy()?)?;
            }
        }
        // A resumed run must not replay the episodes it already saw: shift the seeds.
        let salt = counters.episodes.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let seed = cfg.train.seed.wrapping_add(salt);
        policy.set_seed(seed ^ 0x5eed_0001);
        let env = VecEnv::new(&cfg.scenario, seed, copies)?;
        let log = match &opts.out {
            Some(dir) => {
                run_dir::create(dir, &cfg)?;
                // A fresh run starts an empty log; a resumed one keeps the episodes its
                // checkpoint counted.
                Some(EpisodeLog::open(dir, counters.episodes)?)
            }
            None => None,
        };
        let step = StepOut::new(&env);
        Ok(Self {
            obs: vec![0.0; copies * layout.state_dim],
            actions: vec![0.0; copies * layout.agents * layout.action_dim],
            logp: vec![0.0; copies * layout.agents],
            rows: vec![0.0; copies * layout.width()],
            step,
            env,
            layout,
            updates_at_start: learner.updates(),
            limiter: RateLimiter::new(cfg.train.replay_ratio),
            publish: PublishSchedule::new(cfg.train.publish_every, learner.updates()),
            policy,
            learner,
            log,
            episodes_done: counters.episodes,
            inserted: counters.inserted,
            wall_offset,
            start: Instant::now(),
            history: Vec::new(),
            opts,
            cfg,
        })
    }

    pub fn learner(&self) -> &dyn Learner {
        self.learner.as_ref()
    }

    pub fn episodes_done(&self) -> u64 {
        self.episodes_done
    }

    fn wall_s(&self) -> f64 {
        self.wall_offset + self.start.elapsed().as_secs_f64()
    }

    /// Train until `cfg.train.episodes` episodes are done; `on_episode` sees each one.
    pub fn run(
        &mut self,
        on_episode: &mut dyn FnMut(&EpisodeRecord, &Progress),
    ) -> Result<Summary, RlError> {
        self.env.reset();
        let total = self.cfg.train.episodes;
        while self.episodes_done < total {
            self.step_once()?;
            self.train_step()?;
            self.finish_episodes(on_episode)?;
        }
        self.checkpoint()?;
        if let Some(log) = &mut self.log {
            log.write_pending()?;
        }
        let summary = self.summary();
        if let Some(dir) = &self.opts.out {
            run_dir::write_summary(dir, &summary)?;
        }
        Ok(summary)
    }

    /// act → step → pack → insert.
    fn step_once(&mut self) -> Result<(), RlError> {
        self.env.observe(&mut self.obs);
        let progress = self.episodes_done as f32 / self.cfg.train.episodes as f32;
        let copies = self.env.copies();
        self.policy.act(
            &self.obs,
            copies,
            ActMode::Explore { progress },
            &mut self.actions,
            &mut self.logp,
        )?;
        self.env.step(&self.actions, &mut self.step)?;
        pack_rows(
            self.layout,
            &self.obs,
            &self.actions,
            &self.step,
            &self.logp,
            progress,
            &mut self.rows,
        );
        self.learner.insert(&self.rows, self.policy.version())?;
        self.inserted += copies as u64;
        self.limiter.inserted(copies, self.learner.ready());
        Ok(())
    }

    /// Run the updates the replay ratio asks for, then publish if due.
    fn train_step(&mut self) -> Result<(), RlError> {
        if self.learner.on_policy() {
            while self.learner.ready() {
                self.learner.update()?;
                self.publish()?;
            }
            return Ok(());
        }
        while self.limiter.due() && self.learner.ready() {
            self.learner.update()?;
            self.limiter.spend();
            if self.publish.due(self.learner.updates()) {
                self.publish()?;
            }
        }
        Ok(())
    }

    fn publish(&mut self) -> Result<(), RlError> {
        self.policy.load(&self.learner.export_policy()?)?;
        self.publish.published(self.learner.updates());
        Ok(())
    }

    fn finish_episodes(
        &mut self,
        on_episode: &mut dyn FnMut(&EpisodeRecord, &Progress),
    ) -> Result<(), RlError> {
        for i in 0..self.step.finished.len() {
            let Some(m) = self.step.finished[i] else {
                continue;
            };
            let record = self.record(&m);
            if let Some(log) = &mut self.log {
                log.append(&record)?;
            }
            if self.log.is_none() {
                // Without a run directory the summary has only these to go on.
                self.history.push(m);
            }
            self.episodes_done += 1;
            let elapsed = self.start.elapsed().as_secs_f64().max(1e-9);
            let progress = Progress {
                episodes_done: self.episodes_done,
                episodes_total: self.cfg.train.episodes,
                updates: self.learner.updates(),
                updates_per_s: (self.learner.updates() - self.updates_at_start) as f64 / elapsed,
            };
            on_episode(&record, &progress);
            let every = self.cfg.train.checkpoint_every;
            if every > 0
                && self.episodes_done.is_multiple_of(every)
                && self.episodes_done < self.cfg.train.episodes
            {
                self.checkpoint()?;
            }
        }
        Ok(())
    }

    fn record(&self, m: &EpisodeMetrics) -> EpisodeRecord {
        EpisodeRecord {
            metrics: EpisodeMetrics {
                episode: self.episodes_done,
                ..*m
            },
            algo: self.cfg.train.algo.name().to_string(),
            updates: self.learner.updates(),
            wall_s: self.wall_s(),
            policy_lag: self.learner.updates().saturating_sub(self.policy.version()),
        }
    }

    /// Write `out/checkpoint/` atomically (no-op without a run directory).
    pub fn checkpoint(&mut self) -> Result<(), RlError> {
        let Some(dir) = &self.opts.out else {
            return Ok(());
        };
        let (episodes, inserted, wall) = (self.episodes_done, self.inserted, self.wall_s());
        if let Some(log) = &mut self.log {
            // The lines of the episodes the checkpoint counts are on disk with it.
            log.write_pending()?;
        }
        checkpoint::atomic_dir(&dir.join(run_dir::CHECKPOINT_DIR), |tmp| {
            self.learner.save(tmp, self.opts.checkpoint_replay)?;
            let mut c = checkpoint::read_counters(tmp)?;
            c.episodes = episodes;
            c.inserted = inserted;
            checkpoint::write_json(&tmp.join(checkpoint::COUNTERS_FILE), &c)?;
            std::fs::write(tmp.join("wall_s"), format!("{wall}"))?;
            std::fs::write(tmp.join(run_dir::CONFIG_FILE), self.cfg.to_toml_string())?;
            Ok(())
        })
    }

    /// The run's summary: over every logged episode of the run when it has a directory (a
    /// resumed run too), else over this process's episodes.
    pub fn summary(&self) -> Summary {
        let totals = RunTotals {
            episodes: self.episodes_done,
            updates: self.learner.updates(),
            transitions: self.inserted,
            wall_s: self.wall_s(),
        };
        let logged;
        let episodes = match &self.opts.out {
            Some(dir) => {
                logged = run_dir::read_episodes(dir);
                &logged
            }
            None => &self.history,
        };
        Summary::of(self.cfg.train.algo.name(), totals, episodes)
    }
}

fn read_wall(dir: &Path) -> f64 {
    std::fs::read_to_string(dir.join("wall_s"))
        .ok()
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(0.0)
}

/// Pack one joint transition per copy into `rows` (see [`TransitionLayout`]).
pub fn pack_rows(
    l: TransitionLayout,
    obs: &[f32],
    actions: &[f32],
    step: &StepOut,
    logp: &[f32],
    progress: f32,
    rows: &mut [f32],
) {
    let parts = RowParts {
        obs,
        actions,
        rewards: &step.rewards,
        next_obs: &step.next_obs,
        episode_end: &step.episode_end,
        logp,
        progress,
    };
    pack_row_parts(l, &parts, rows);
}

/// The per-copy arrays of one vectorised step, each copy-major (`[copies * n]`).
#[derive(Debug, Clone, Copy)]
pub struct RowParts<'a> {
    pub obs: &'a [f32],
    pub actions: &'a [f32],
    pub rewards: &'a [f32],
    pub next_obs: &'a [f32],
    pub episode_end: &'a [bool],
    pub logp: &'a [f32],
    pub progress: f32,
}

/// [`pack_rows`] from the step's arrays, wherever they come from (the service's workers).
pub fn pack_row_parts(l: TransitionLayout, p: &RowParts<'_>, rows: &mut [f32]) {
    let (s, na, a) = (l.state_dim, l.agents * l.action_dim, l.agents);
    for (c, row) in rows.chunks_exact_mut(l.width()).enumerate() {
        row[l.state()].copy_from_slice(&p.obs[c * s..(c + 1) * s]);
        row[l.actions()].copy_from_slice(&p.actions[c * na..(c + 1) * na]);
        row[l.rewards()].copy_from_slice(&p.rewards[c * a..(c + 1) * a]);
        row[l.next_state()].copy_from_slice(&p.next_obs[c * s..(c + 1) * s]);
        row[l.behaviour_logp()].copy_from_slice(&p.logp[c * a..(c + 1) * a]);
        row[l.episode_end()] = if p.episode_end[c] { 1.0 } else { 0.0 };
        row[l.progress()] = p.progress;
    }
}
