//! The single-process trainer: VecEnv + Policy + [`Training`], the loop `learner serve`
//! drives too.
//!
//! act → step → pack rows ([`TransitionLayout`]; n-step ones with [`NStep`]) → [`Training::insert`] → the updates the
//! replay ratio asks for → refresh the policy when [`Training::publish_due`]. Writes the run
//! directory: `config.toml`, `metrics.jsonl` (one line per finished episode), `checkpoint/`
//! (at the start, every `checkpoint_every` episodes and at the end) and `summary.json`.

use std::path::PathBuf;

use uavirs_env::{StepOut, VecEnv};

use crate::RlError;
use crate::api::{ActMode, Learner, Policy, TransitionLayout};
use crate::checkpoint::{self, Counters};
use crate::config::RunConfig;
use crate::nstep::NStep;
use crate::run_dir::{EpisodeRecord, Summary};
use crate::training::{Export, Training, TrainingOptions, Update};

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
    /// Threads that fly an evolution strategy's members (`es`; 0 or 1: one). The numbers do
    /// not depend on it.
    pub threads: usize,
}

pub struct Trainer {
    run: Training,
    layout: TransitionLayout,
    env: VecEnv,
    policy: Box<dyn Policy>,
    /// Non-finite updates, weights or states so far (each rolled back).
    nonfinite: u64,
    // Preallocated step buffers.
    obs: Vec<f32>,
    actions: Vec<f32>,
    logp: Vec<f32>,
    rows: Vec<f32>,
    step: StepOut,
    /// Turns the step's one-step rows into `train.n_step`-step rows.
    nstep: NStep,
    /// Threads of an evolution strategy's flights.
    threads: usize,
}

impl Trainer {
    pub fn new(cfg: RunConfig, opts: TrainerOptions) -> Result<Self, RlError> {
        cfg.validate()?;
        let copies = opts.copies.max(1);
        let layout = crate::layout_of(&cfg.scenario);
        let mut learner = crate::make_learner(&cfg, layout)?;
        let mut policy = crate::make_policy(&cfg, layout)?;
        let mut counters = Counters::default();
        if opts.resume {
            let out = opts
                .out
                .as_ref()
                .ok_or_else(|| RlError::Config("--resume needs a run directory".into()))?;
            let dir = checkpoint::locate(out);
            learner.load(&dir)?;
            counters = checkpoint::read_counters(&dir)?;
            if counters.wall_s == 0.0 {
                // Checkpoints of earlier versions kept it in a file of its own.
                counters.wall_s = read_legacy_wall(&dir);
            }
            if learner.updates() > 0 {
                policy.load(&learner.export_policy()?)?;
            }
        }
        // A resumed run must not replay the episodes it already saw: shift the seeds.
        let salt = counters.episodes.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let seed = cfg.train.seed.wrapping_add(salt);
        policy.set_seed(seed ^ 0x5eed_0001);
        let env = VecEnv::new(&cfg.scenario, seed, copies)?;
        let step = StepOut::new(&env);
        let nstep = NStep::new(layout, copies, cfg.train.n_step, cfg.train.gamma)?;
        let threads = opts.threads.max(1);
        let training = TrainingOptions {
            out: opts.out,
            save_replay: opts.checkpoint_replay,
            budget: None,
        };
        let mut run = Training::new(cfg, learner, &counters, training)?;
        if run.run_dir().is_some() {
            // The state as started: what a non-finite update rolls back to.
            run.checkpoint(|_, _| Ok(()))?;
        }
        Ok(Self {
            obs: vec![0.0; copies * layout.state_dim],
            actions: vec![0.0; copies * layout.agents * layout.action_dim],
            logp: vec![0.0; copies * layout.agents],
            rows: vec![0.0; copies * layout.width()],
            step,
            nstep,
            env,
            layout,
            policy,
            run,
            nonfinite: 0,
            threads,
        })
    }

    pub fn learner(&self) -> &dyn Learner {
        self.run.learner()
    }

    pub fn episodes_done(&self) -> u64 {
        self.run.episodes()
    }

    /// Train until `cfg.train.episodes` episodes are done; `on_episode` sees each one.
    pub fn run(
        &mut self,
        on_episode: &mut dyn FnMut(&EpisodeRecord, &Progress),
    ) -> Result<Summary, RlError> {
        if self.run.learner_mut().evolution().is_some() {
            return self.run_evolution(on_episode);
        }
        self.env.reset();
        while !self.run.finished() {
            self.step_once()?;
            self.train_step()?;
            self.finish_episodes(on_episode)?;
            if self.run.take_checkpoint_due() {
                self.checkpoint()?;
            }
        }
        self.checkpoint()?;
        self.run.write_summary()
    }

    /// A population-based learner's loop: ask for members, fly each on the generation's
    /// common episodes, log every episode flown, tell the fitness. The last generation flies
    /// only the pairs the budget has room for.
    fn run_evolution(
        &mut self,
        on_episode: &mut dyn FnMut(&EpisodeRecord, &Progress),
    ) -> Result<Summary, RlError> {
        let cfg = self.run.config().clone();
        while !self.run.finished() {
            let left = (self.run.budget() - self.run.episodes()) as usize;
            let evo = self.evolution()?;
            let per_member = evo.settings().episodes_per_member;
            let members = evo.ask(left.div_ceil(2 * per_member))?;
            let seed = evo.episode_seed();
            let flown = crate::es::fly_members(&cfg, &members, per_member, seed, self.threads)?;
            for m in flown.iter().flatten() {
                self.log_episode(m, on_episode)?;
            }
            let fitness: Vec<f64> = flown.iter().map(|e| crate::es::fitness(e)).collect();
            let stats = self.evolution()?.tell(&fitness)?;
            tracing::debug!(
                generation = stats.generation,
                mean = stats.mean,
                best = stats.best,
                worst = stats.worst,
                step = stats.step_norm,
                "es generation"
            );
            if self.run.take_checkpoint_due() {
                self.checkpoint()?;
            }
        }
        self.checkpoint()?;
        self.run.write_summary()
    }

    fn evolution(&mut self) -> Result<&mut dyn crate::es::Evolution, RlError> {
        self.run
            .learner_mut()
            .evolution()
            .ok_or_else(|| RlError::Config("the learner is not population-based".into()))
    }

    /// act → step → pack → insert.
    fn step_once(&mut self) -> Result<(), RlError> {
        self.env.observe(&mut self.obs);
        let progress = self.run.episodes() as f32 / self.run.budget() as f32;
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
        let rows = self.nstep.push(&self.rows);
        if !rows.is_empty() {
            self.run.insert(rows, self.policy.version())?;
        }
        Ok(())
    }

    /// Runs the updates that are due, publishing when due; a non-finite update rolls the
    /// learner back to the last checkpoint (the policy keeps its last good weights).
    fn train_step(&mut self) -> Result<(), RlError> {
        while self.run.update_due() {
            match self.run.update()? {
                Update::Nothing => break,
                Update::NonFinite => self.roll_back("update")?,
                Update::Done(_) if self.run.publish_due() => self.publish()?,
                Update::Done(_) => {}
            }
        }
        Ok(())
    }

    fn publish(&mut self) -> Result<(), RlError> {
        match self.run.export()? {
            Export::Weights(w) => self.policy.load(&w),
            Export::NonFinite => self.roll_back("weights"),
        }
    }

    fn roll_back(&mut self, what: &str) -> Result<(), RlError> {
        let dir = self.run.roll_back()?;
        self.nonfinite += 1;
        // A run that keeps diverging would otherwise log every update: the 1st, 2nd, 4th, ...
        if self.nonfinite.is_power_of_two() {
            tracing::warn!(what, count = self.nonfinite, dir = %dir.display(),
                "non-finite {what}: rolled back to the last checkpoint");
        }
        Ok(())
    }

    fn finish_episodes(
        &mut self,
        on_episode: &mut dyn FnMut(&EpisodeRecord, &Progress),
    ) -> Result<(), RlError> {
        for i in 0..self.step.finished.len() {
            if let Some(m) = self.step.finished[i] {
                self.log_episode(&m, on_episode)?;
            }
        }
        Ok(())
    }

    /// Count and log one finished episode (a late one, past the budget, is not counted).
    fn log_episode(
        &mut self,
        m: &uavirs_env::EpisodeMetrics,
        on_episode: &mut dyn FnMut(&EpisodeRecord, &Progress),
    ) -> Result<(), RlError> {
        let Some(logged) = self.run.episode(m) else {
            return Ok(());
        };
        logged.written?;
        let progress = Progress {
            episodes_done: self.run.episodes(),
            episodes_total: self.run.budget(),
            updates: self.run.learner().updates(),
            updates_per_s: self.run.updates_per_s(),
        };
        on_episode(&logged.record, &progress);
        Ok(())
    }

    /// Write `out/checkpoint/` atomically (no-op without a run directory).
    pub fn checkpoint(&mut self) -> Result<(), RlError> {
        if self.run.run_dir().is_none() {
            return Ok(());
        }
        self.run.flush_log()?;
        match self.run.checkpoint(|_, _| Ok(())) {
            Ok(_) => Ok(()),
            // The checkpoint in place is the last good state: go back to it and go on.
            Err(RlError::NonFinite(_)) => self.roll_back("state"),
            Err(e) => Err(e),
        }
    }

    /// The run's summary: over every logged episode of the run when it has a directory (a
    /// resumed run too), else over this process's episodes.
    pub fn summary(&self) -> Summary {
        self.run.summary()
    }
}

fn read_legacy_wall(dir: &std::path::Path) -> f64 {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// With n = 3 each copy stores slots − 2 rows per 10-slot episode; with n = 1, all 10.
    #[test]
    fn n_step_runs_store_one_row_per_complete_window() {
        for (n, per_episode) in [(1, 10), (3, 8)] {
            let text = format!(
                "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 10\n\
                 [train]\nalgo = \"sal\"\nepisodes = 4\nhidden = 16\nbatch = 8\n\
                 learning_starts = 16\nn_step = {n}\n"
            );
            let cfg = RunConfig::from_toml_str(&text).unwrap();
            let opts = TrainerOptions {
                copies: 2,
                ..TrainerOptions::default()
            };
            let mut trainer = Trainer::new(cfg, opts).unwrap();
            let summary = trainer.run(&mut |_, _| {}).unwrap();
            assert_eq!(summary.episodes, 4);
            assert_eq!(trainer.learner().stored(), 4 * per_episode, "n = {n}");
            assert!(trainer.learner().updates() > 0);
        }
    }

    /// `algo = "es"` through the trainer: the budget is every member's episodes (the last
    /// generation cut to the pairs that fit), each logged once; the generations are the
    /// run's updates; the checkpoint is a policy `evaluation` can fly; and one or two threads
    /// give the same run.
    #[test]
    fn an_evolution_strategy_trains_to_its_budget_on_any_thread_count() {
        let text = "[scenario.uav]\ncount = 2\nresidual_scale = 0.5\n[scenario.episode]\n\
             slots = 10\n[train]\nalgo = \"es\"\nepisodes = 28\nhidden = 8\n\
             gravity = \"off\"\n[train.es]\npairs = 3\nepisodes_per_member = 2\n";
        let cfg = RunConfig::from_toml_str(text).unwrap();
        let mut runs = Vec::new();
        for threads in [1, 2] {
            let dir = std::env::temp_dir().join(format!(
                "uavirs-trainer-es-{threads}-{}",
                std::process::id()
            ));
            let _ = std::fs::remove_dir_all(&dir);
            let opts = TrainerOptions {
                out: Some(dir.clone()),
                threads,
                ..TrainerOptions::default()
            };
            let mut trainer = Trainer::new(cfg.clone(), opts).unwrap();
            let summary = trainer.run(&mut |_, _| {}).unwrap();
            // 12 episodes per generation: 12 + 12, then the 4 left take one pair of 2 × 2.
            assert_eq!(summary.episodes, 28);
            assert_eq!(summary.updates, 3);
            let ckpt = dir.join(crate::run_dir::CHECKPOINT_DIR);
            let mut policy = crate::evaluation::trained_policy(&cfg, &ckpt).unwrap();
            let flown = crate::evaluation::evaluate(&cfg, policy.as_mut(), 2, 7, 1).unwrap();
            runs.push((crate::run_dir::read_episodes(&dir), flown));
            std::fs::remove_dir_all(&dir).unwrap();
        }
        assert_eq!(runs[0], runs[1]);
    }

    /// A learning rate of 1e30 makes the first update overflow: the trainer rolls back to the
    /// checkpoint it wrote at the start, every time, and the run still ends with a finite
    /// checkpoint and every episode logged.
    #[test]
    fn a_non_finite_update_rolls_back_and_the_run_goes_on() {
        let text = "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 20\n\
             [train]\nalgo = \"hmca\"\nepisodes = 6\nhidden = 16\nbatch = 32\n\
             attention_dim = 8\nlearning_starts = 40\npublish_every = 5\nlr = 1e30\n\
             checkpoint_every = 2\n";
        let cfg = RunConfig::from_toml_str(text).unwrap();
        let dir = std::env::temp_dir().join(format!("uavirs-trainer-nan-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let opts = TrainerOptions {
            out: Some(dir.clone()),
            copies: 1,
            ..TrainerOptions::default()
        };
        let mut trainer = Trainer::new(cfg, opts).unwrap();
        let summary = trainer.run(&mut |_, _| {}).unwrap();
        assert_eq!(summary.episodes, 6);
        assert!(trainer.nonfinite > 0, "lr 1e30 must overflow");
        assert_eq!(summary.updates, 0, "every update was rolled back");
        assert_eq!(crate::run_dir::read_episodes(&dir).len(), 6);
        let ckpt = dir.join(crate::run_dir::CHECKPOINT_DIR);
        for f in std::fs::read_dir(&ckpt).unwrap() {
            let path = f.unwrap().path();
            if path.extension().is_some_and(|e| e == "safetensors") {
                let bytes = std::fs::read(&path).unwrap();
                assert!(checkpoint::finite_safetensors(&bytes), "{}", path.display());
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
