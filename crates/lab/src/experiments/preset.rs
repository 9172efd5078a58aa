//! Experiment sizes. `paper` is the paper's setting (docs/model.md §8 defaults: N_E = 2000 episodes
//! of 100 slots, one update per inserted transition, hidden 256, batch 256); `quick` scales it
//! down so that all five experiments finish in minutes on a 2-core machine, `medium` in ~40; `tiny`
//! (hidden from `--help`) only checks that every experiment produces well-formed output.

use uavirs_rl::config::RunConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum PresetName {
    Quick,
    /// 300 episodes at replay ratio 0.5: ~14 500 updates per run (7 % of the paper's), about
    /// 40 min for all five experiments on 2 cores with the fused HMCA update.
    Medium,
    Paper,
    /// The ablation's budget: 200 episodes at replay ratio 0.5 (~9 500 updates per run),
    /// hidden/batch 64, 3 seeds, 10 evaluation episodes.
    Ablation,
    #[cfg_attr(feature = "clap", value(hide = true))]
    Tiny,
}

/// Everything a preset changes; the rest of the run config stays at the defaults of docs/model.md.
#[derive(Debug, Clone, PartialEq)]
pub struct Preset {
    pub name: PresetName,
    pub episodes: u64,
    pub hidden: usize,
    pub batch: usize,
    pub replay_ratio: f64,
    pub learning_starts: usize,
    /// Slots per episode (the paper's T = 100 in every preset but `tiny`).
    pub slots: usize,
    /// MAPPO rollout (joint transitions per update) and minibatch, scaled with the run.
    pub mappo_rollout: usize,
    pub mappo_minibatch: usize,
    /// Seeds per configuration unless `--seeds` says otherwise.
    pub seeds: u64,
    /// Deterministic evaluation episodes per trained policy.
    pub eval_episodes: usize,
    /// Rollout workers the learner starts in-process (`--local-workers`).
    pub local_workers: usize,
    /// Train once per N_S in the `irs` experiment (true) or once at the default N_S = 60 and
    /// evaluate the same flight policy with every IRS size (false: the state does not contain
    /// N_S, so one policy can be evaluated with any IRS).
    pub irs_train_per_size: bool,
    /// The N_M values of the `scaling` sweep.
    pub scaling_uavs: &'static [usize],
    /// Seeds of the `scaling` sweep at most (it trains 4× as many configurations).
    pub scaling_seeds: u64,
}

/// The paper's sweeps (docs/model.md §9, issue #6).
pub const PAPER_UAVS: [usize; 4] = [4, 8, 12, 16];

impl Preset {
    pub fn get(name: PresetName) -> Preset {
        let paper = Preset {
            name,
            episodes: 2000,
            hidden: 256,
            batch: 256,
            replay_ratio: 1.0,
            learning_starts: 1000,
            slots: 100,
            mappo_rollout: 2000,
            mappo_minibatch: 500,
            seeds: 3,
            eval_episodes: 10,
            local_workers: 1,
            irs_train_per_size: true,
            scaling_uavs: &PAPER_UAVS,
            scaling_seeds: u64::MAX,
        };
        // 100 episodes instead of 2000 (5 %), hidden 64 and batch 64 instead of 256,
        // replay ratio 0.1 instead of 1: 900 updates per run instead of 199 000 (0.45 %).
        // Sized when an update took ~0.1 s on candle; with the fused HMCA update (~4 ms here)
        // all five experiments now take ~3 min.
        let quick = Preset {
            episodes: 100,
            hidden: 64,
            batch: 64,
            replay_ratio: 0.1,
            learning_starts: 1000,
            mappo_rollout: 1000,
            mappo_minibatch: 250,
            seeds: 2,
            eval_episodes: 4,
            irs_train_per_size: false,
            scaling_seeds: 1,
            ..paper.clone()
        };
        match name {
            PresetName::Paper => paper,
            PresetName::Quick => quick,
            // 16× the quick preset's updates (7.3 % of the paper's), still at hidden/batch 64:
            // sized from the fused HMCA update's ~4 ms at these sizes.
            PresetName::Medium => Preset {
                episodes: 300,
                replay_ratio: 0.5,
                ..quick
            },
            PresetName::Ablation => Preset {
                episodes: 200,
                replay_ratio: 0.5,
                seeds: 3,
                eval_episodes: 10,
                ..quick
            },
            PresetName::Tiny => Preset {
                episodes: 3,
                hidden: 16,
                batch: 16,
                replay_ratio: 0.1,
                learning_starts: 20,
                slots: 10,
                mappo_rollout: 20,
                mappo_minibatch: 10,
                seeds: 1,
                eval_episodes: 1,
                irs_train_per_size: false,
                scaling_uavs: &[4, 8],
                ..paper
            },
        }
    }

    /// The run config of one training at this preset: the defaults of docs/model.md, then the
    /// preset's sizes.
    pub fn run_config(&self) -> RunConfig {
        let mut cfg = RunConfig::default();
        cfg.scenario.episode.slots = self.slots;
        let t = &mut cfg.train;
        t.episodes = self.episodes;
        t.hidden = self.hidden;
        t.batch = self.batch;
        t.replay_ratio = self.replay_ratio;
        t.learning_starts = self.learning_starts;
        t.mappo_rollout = self.mappo_rollout;
        t.mappo_minibatch = self.mappo_minibatch;
        // The experiments only read the final checkpoint.
        t.checkpoint_every = 0;
        cfg
    }

    /// Learner updates of one off-policy run: one per inserted transition after warm-up.
    pub fn updates_per_run(&self) -> f64 {
        let transitions = (self.episodes as usize * self.slots) as f64;
        ((transitions - self.learning_starts as f64).max(0.0)) * self.replay_ratio
    }

    /// One line saying exactly how this preset departs from the paper.
    pub fn describe(&self) -> String {
        format!(
            "preset {:?}: {} episodes × {} slots, hidden {}, batch {}, replay ratio {}, \
             learning starts at {} transitions, {} seed(s), {} evaluation episode(s); \
             ≈{:.0} updates per off-policy run",
            self.name,
            self.episodes,
            self.slots,
            self.hidden,
            self.batch,
            self.replay_ratio,
            self.learning_starts,
            self.seeds,
            self.eval_episodes,
            self.updates_per_run()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_preset_is_the_spec_default() {
        let p = Preset::get(PresetName::Paper);
        let cfg = p.run_config();
        let d = RunConfig::default();
        assert_eq!(cfg.train.episodes, d.train.episodes);
        assert_eq!(cfg.train.hidden, 256);
        assert_eq!(cfg.train.batch, 256);
        assert_eq!(cfg.train.replay_ratio, 1.0);
        assert_eq!(cfg.scenario.episode.slots, 100);
        assert_eq!(p.updates_per_run(), 199_000.0);
    }

    #[test]
    fn every_preset_gives_a_valid_config() {
        for name in [
            PresetName::Paper,
            PresetName::Medium,
            PresetName::Ablation,
            PresetName::Quick,
            PresetName::Tiny,
        ] {
            Preset::get(name).run_config().validate().unwrap();
        }
    }
}
