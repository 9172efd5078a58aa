//! Training configuration (docs/model.md §8 defaults) and the run config that pairs it with a
//! scenario.
//!
//! [`RunConfig`] is what the learner sends to workers on registration and what its hash
//! identifies, so every number that changes what a worker does lives here.

use serde::{Deserialize, Serialize};

/// The algorithms of docs/model.md §8, selectable by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    Hmca,
    Masac,
    Maddpg,
    Mappo,
    Sal,
    Random,
    /// The scripted controller (`uavirs_env::Heuristic`): no learning.
    Heuristic,
    /// Evolution strategies on deterministic actors (`crate::es`): beyond the paper, not in
    /// [`Algo::ALL`] (the paper's experiments), trained by `uavirs train` only.
    Es,
}

impl Algo {
    pub const ALL: [Algo; 7] = [
        Algo::Hmca,
        Algo::Masac,
        Algo::Maddpg,
        Algo::Mappo,
        Algo::Sal,
        Algo::Random,
        Algo::Heuristic,
    ];
    /// The algorithms beyond the paper's comparison (parsed, trained and evaluated like the
    /// others, but not swept by the experiments that iterate [`Algo::ALL`]).
    pub const BEYOND_PAPER: [Algo; 1] = [Algo::Es];
    pub fn name(self) -> &'static str {
        match self {
            Algo::Hmca => "hmca",
            Algo::Masac => "masac",
            Algo::Maddpg => "maddpg",
            Algo::Mappo => "mappo",
            Algo::Sal => "sal",
            Algo::Random => "random",
            Algo::Heuristic => "heuristic",
            Algo::Es => "es",
        }
    }

    /// Whether the algorithm has anything to learn (`random` and `heuristic` do not: their
    /// runs only fly and log, and evaluate without a checkpoint).
    pub fn learns(self) -> bool {
        !matches!(self, Algo::Random | Algo::Heuristic)
    }

    /// The off-policy actor-critic family (replay buffer, soft or deterministic actors).
    pub fn off_policy(self) -> bool {
        matches!(self, Algo::Hmca | Algo::Masac | Algo::Maddpg | Algo::Sal)
    }

    /// Adam's step size when the config leaves `train.lr` unset: the paper's 3e-4 for the
    /// off-policy learners (a sweep found 1e-4 and 3e-4 level for each of them), 1e-3 for
    /// MAPPO, which at 3e-4 never learns to stay off the walls in the ablation's budget
    /// (docs/notes/learning.md, round 6).
    pub fn default_lr(self) -> f64 {
        match self {
            Algo::Mappo => 1e-3,
            _ => 3e-4,
        }
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Algo {
    type Err = crate::RlError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Algo::ALL
            .into_iter()
            .chain(Algo::BEYOND_PAPER)
            .find(|a| a.name() == s.to_ascii_lowercase())
            .ok_or_else(|| {
                crate::RlError::Config(format!(
                    "unknown algorithm '{s}' (expected one of hmca, masac, maddpg, mappo, sal, random, heuristic)"
                ))
            })
    }
}

/// An ablation switch whose default follows the paper for the algorithm at hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Switch {
    /// What the paper does for this algorithm.
    #[default]
    Paper,
    On,
    Off,
}

impl Switch {
    /// On or off, given what the paper does.
    pub fn resolve(self, paper: bool) -> bool {
        match self {
            Switch::Paper => paper,
            Switch::On => true,
            Switch::Off => false,
        }
    }
}

/// Where the attention critic's keys and values come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AttentionInput {
    /// The other agents' raw actions (the paper's Eq. (28)).
    #[default]
    Actions,
    /// The other agents' embeddings e_n = g_n(s, a_n), which carry state (MAAC).
    Embeddings,
}

/// Which actors give the next actions of the soft TD target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NextActions {
    /// The target actors θ̄ (the paper's Eq. (25)).
    #[default]
    Target,
    /// The current actors θ (standard SAC).
    Current,
}

/// Hyper-parameters of docs/model.md §8 (paper §V-A), all overridable from TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub algo: Algo,
    /// N_E: training episodes (the gravity schedule's denominator too).
    pub episodes: u64,
    pub hidden: usize,
    pub batch: usize,
    /// Adam's step size; unset, the algorithm's own default (`Algo::default_lr`). Read it
    /// through `learning_rate()`.
    pub lr: Option<f64>,
    pub gamma: f64,
    pub tau: f64,
    /// Fixed SAC temperature α (used unless `auto_alpha`).
    pub alpha: f64,
    pub auto_alpha: bool,
    /// Attention key dimension d_k (one head).
    pub attention_dim: usize,
    pub replay_capacity: usize,
    /// Updates start once the replay holds this many joint transitions.
    pub learning_starts: usize,
    /// N_U: updates per inserted joint transition.
    pub replay_ratio: f64,
    /// Gravity exploration on the speed (Eq. (29)); the paper uses it for HMCA only.
    pub gravity: Switch,
    /// σ_0 of gravity exploration (m/s).
    pub gravity_sigma: f64,
    /// Guided exploration (beyond the paper; 0 = off): while the training progress ζ is below
    /// this fraction, each exploring slot of an environment copy is flown by the scripted
    /// `heuristic` controller with probability 1 − ζ / guide_fraction, by the policy
    /// otherwise. Off-policy learners only: the replay then holds transitions near the IRS
    /// that an untrained policy rarely reaches.
    pub guide_fraction: f64,
    /// HMCA: keys and values of the attention critic.
    pub attention_input: AttentionInput,
    /// SAC family: the actors that give the soft target's next actions.
    pub next_actions: NextActions,
    /// MADDPG Gaussian exploration noise std (in normalised action units).
    pub maddpg_noise: f64,
    /// MADDPG actor pre-activation penalty weight (openai/maddpg's 1e-3; keeps Q from diverging).
    pub maddpg_action_reg: f64,
    /// MAPPO: rollout length in joint transitions before an update.
    pub mappo_rollout: usize,
    pub mappo_epochs: usize,
    pub mappo_minibatch: usize,
    pub mappo_clip: f64,
    pub mappo_gae_lambda: f64,
    pub mappo_entropy: f64,
    /// MAPPO: the largest (learner version − behaviour version) accepted; older data is dropped.
    pub mappo_max_staleness: u64,
    /// Publish actor weights every this many updates.
    pub publish_every: u64,
    /// Off-policy learners: the actors (and the SAC temperature) take no step during the
    /// first this many updates, so the critics first learn the value of the behaviour the
    /// actors start with (under residual control, the heuristic's). Beyond the paper; 0 = off.
    /// Left out of the canonical TOML at 0, so configs without it keep their hash.
    #[serde(skip_serializing_if = "is_zero")]
    pub actor_delay: u64,
    /// Off-policy learners: the critics' targets sum this many discounted rewards before they
    /// bootstrap with γⁿ (`crate::nstep`). Beyond the paper; 1 = its one-step target. Left out
    /// of the canonical TOML at 1, so configs without it keep their hash.
    #[serde(skip_serializing_if = "is_one")]
    pub n_step: usize,
    /// Off-policy learners: how many critics learn side by side, every target and the actor's
    /// objective taking the minimum over all of them (Maxmin Q-learning's pessimism against
    /// an actor that seeks out its critics' errors). Unset: the algorithm's own, 2 (the
    /// paper's twins) or 1 for MADDPG. Read it through `critic_count()`. Beyond the paper.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critics: Option<usize>,
    /// `algo = "es"`: the evolution strategy's settings (`[train.es]`; unset: the defaults
    /// of `crate::es::EsConfig`). Read it through `es_settings()`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub es: Option<crate::es::EsConfig>,
    /// Checkpoint every this many episodes (0: only at the end).
    pub checkpoint_every: u64,
    /// Off-policy learners (HMCA, MASAC, SAL, MADDPG): run the update with the hand-fused
    /// forward/backward over flat buffers (`crate::fused`) instead of candle's autograd. Same
    /// maths, same random numbers; the candle path stays as the reference the fused one is
    /// tested against.
    pub fused_update: bool,
    /// Fused engine GEMMs: `fp32` (the default) or `bf16` (bf16 inputs, f32 accumulation on
    /// AMX tiles or with AVX-512-BF16; weights, gradients and Adam stay f32). With neither
    /// kernel, bf16 falls back to fp32 GEMMs;
    /// `bf16-emulated` gives bf16's numerics on f32 GEMMs anywhere (for checking learning).
    pub precision: Precision,
    pub seed: u64,
}

fn is_zero(x: &u64) -> bool {
    *x == 0
}

/// The most critics `train.critics` accepts (each one costs a critic's update).
pub const MAX_CRITICS: usize = 8;

fn is_one(x: &usize) -> bool {
    *x == 1
}

/// Arithmetic of the fused engine's large GEMMs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// The default: fp32 runs give the same numbers on every x86 CPU measured (AVX2 and
    /// AVX-512 machines), bf16 ones only on CPUs with the same bf16 kernel.
    #[default]
    Fp32,
    /// Passed the learning-parity check (emulated, and on AVX-512-BF16) and is ≈ 1.2× faster
    /// where a kernel exists; without one it runs fp32 GEMMs.
    Bf16,
    /// bf16 numerics on f32 GEMMs (operands rounded to bf16): to check what bf16 does to
    /// learning on a machine without AMX; no faster than fp32.
    #[serde(rename = "bf16-emulated")]
    Bf16Emulated,
}

impl Precision {
    /// The algorithms beyond the paper's comparison (parsed, trained and evaluated like the
    /// others, but not swept by the experiments that iterate [`Algo::ALL`]).
    pub const BEYOND_PAPER: [Algo; 1] = [Algo::Es];
    pub fn name(self) -> &'static str {
        match self {
            Precision::Fp32 => "fp32",
            Precision::Bf16 => "bf16",
            Precision::Bf16Emulated => "bf16-emulated",
        }
    }
}

impl std::str::FromStr for Precision {
    type Err = crate::RlError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "fp32" => Ok(Precision::Fp32),
            "bf16" => Ok(Precision::Bf16),
            "bf16-emulated" => Ok(Precision::Bf16Emulated),
            _ => Err(crate::RlError::Config(format!(
                "unknown precision {s:?} (fp32, bf16 or bf16-emulated)"
            ))),
        }
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            algo: Algo::Hmca,
            episodes: 2000,
            hidden: 256,
            batch: 256,
            lr: None,
            gamma: 0.95,
            tau: 0.005,
            alpha: 0.01,
            auto_alpha: false,
            attention_dim: 64,
            replay_capacity: 1_000_000,
            learning_starts: 1000,
            replay_ratio: 1.0,
            gravity: Switch::Paper,
            gravity_sigma: 2.0,
            guide_fraction: 0.0,
            attention_input: AttentionInput::Actions,
            next_actions: NextActions::Target,
            maddpg_noise: 0.1,
            maddpg_action_reg: 1e-3,
            mappo_rollout: 2000,
            mappo_epochs: 5,
            mappo_minibatch: 500,
            mappo_clip: 0.2,
            mappo_gae_lambda: 0.95,
            mappo_entropy: 0.01,
            mappo_max_staleness: 1,
            publish_every: 100,
            actor_delay: 0,
            n_step: 1,
            critics: None,
            es: None,
            checkpoint_every: 50,
            fused_update: true,
            precision: Precision::default(),
            seed: 0,
        }
    }
}

impl TrainConfig {
    /// The learning rate in force: `lr` if set, else the algorithm's default.
    pub fn learning_rate(&self) -> f64 {
        self.lr.unwrap_or(self.algo.default_lr())
    }

    /// Whether rollouts apply gravity exploration: the paper's HMCA does, and the switch can
    /// give it to (or take it from) any off-policy algorithm.
    pub fn uses_gravity(&self) -> bool {
        self.algo.off_policy() && self.gravity.resolve(self.algo == Algo::Hmca)
    }

    /// Critics per agent: `critics` if set, else 1 for MADDPG and 2 (twins) for the others.
    pub fn critic_count(&self) -> usize {
        self.critics
            .unwrap_or(if self.algo == Algo::Maddpg { 1 } else { 2 })
    }

    /// `[train.es]` only with `algo = "es"`, sane, and a budget of at least one pair.
    fn validate_es(&self) -> Result<(), crate::RlError> {
        if self.es.is_some() && self.algo != Algo::Es {
            return Err(crate::RlError::Config(
                "[train.es] applies to algo = \"es\" only".into(),
            ));
        }
        if self.algo != Algo::Es {
            return Ok(());
        }
        let es = self.es_settings();
        es.validate()?;
        let pair = 2 * es.episodes_per_member as u64;
        if self.episodes < pair {
            return Err(crate::RlError::Config(format!(
                "episodes = {} is less than one antithetic pair's {pair} episodes \
                 (2 × es.episodes_per_member)",
                self.episodes
            )));
        }
        if self.guide_fraction > 0.0 {
            return Err(crate::RlError::Config(
                "guide_fraction applies to learners that explore; es flies its members \
                 deterministically"
                    .into(),
            ));
        }
        Ok(())
    }

    /// The evolution strategy's settings: `es` if set, else the defaults.
    pub fn es_settings(&self) -> crate::es::EsConfig {
        self.es.clone().unwrap_or_default()
    }

    /// The discount of the critics' bootstrap: γⁿ for n-step targets.
    pub fn bootstrap_discount(&self) -> f64 {
        self.gamma.powi(self.n_step as i32)
    }

    pub fn validate(&self) -> Result<(), crate::RlError> {
        let bad = |m: &str| Err(crate::RlError::Config(m.to_string()));
        if self.episodes == 0 {
            return bad("episodes must be at least 1");
        }
        if self.hidden == 0 || self.batch == 0 || self.attention_dim == 0 {
            return bad("hidden, batch and attention_dim must be positive");
        }
        for (name, v) in [
            ("lr", self.learning_rate()),
            ("gamma", self.gamma),
            ("tau", self.tau),
            ("alpha", self.alpha),
            ("replay_ratio", self.replay_ratio),
            ("gravity_sigma", self.gravity_sigma),
            ("maddpg_noise", self.maddpg_noise),
            ("maddpg_action_reg", self.maddpg_action_reg),
            ("mappo_clip", self.mappo_clip),
            ("mappo_gae_lambda", self.mappo_gae_lambda),
            ("mappo_entropy", self.mappo_entropy),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(crate::RlError::Config(format!(
                    "{name} must be a finite non-negative number, got {v}"
                )));
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.tau) {
            return bad("gamma and tau must lie in [0, 1]");
        }
        if self.learning_rate() == 0.0 {
            return bad("lr must be positive");
        }
        if self.replay_capacity < self.batch || self.learning_starts > self.replay_capacity {
            return bad("replay_capacity must hold at least one batch and learning_starts");
        }
        if self.actor_delay > 0 && !self.algo.off_policy() {
            return bad(
                "actor_delay applies to the off-policy learners (hmca, masac, maddpg, sal) only",
            );
        }
        if let Some(n) = self.critics {
            if !(1..=MAX_CRITICS).contains(&n) {
                return Err(crate::RlError::Config(format!(
                    "critics must lie in 1..={MAX_CRITICS}, got {n}"
                )));
            }
            if !self.algo.off_policy() {
                return bad(
                    "critics applies to the off-policy learners (hmca, masac, maddpg, sal) only",
                );
            }
        }
        self.validate_es()?;
        if self.n_step == 0 {
            return bad("n_step must be at least 1");
        }
        if self.n_step > 1 && !self.algo.off_policy() {
            return bad(
                "n_step applies to the off-policy learners (hmca, masac, maddpg, sal) only",
            );
        }
        if self.mappo_rollout == 0 || self.mappo_minibatch == 0 || self.mappo_epochs == 0 {
            return bad("mappo_rollout, mappo_minibatch and mappo_epochs must be positive");
        }
        if self.publish_every == 0 {
            return bad("publish_every must be at least 1");
        }
        if !(0.0..=1.0).contains(&self.guide_fraction) {
            return bad("guide_fraction must lie in [0, 1]");
        }
        if self.guide_fraction > 0.0 && self.algo == Algo::Mappo {
            return bad(
                "guide_fraction needs an off-policy learner (MAPPO learns from its own actions only)",
            );
        }
        Ok(())
    }
}

/// Everything that defines a run: the scenario (physics, decision process) and the training
/// hyper-parameters. Loaded from one TOML file with `[scenario]` and `[train]` tables.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    pub scenario: uavirs_env::ScenarioConfig,
    pub train: TrainConfig,
}

impl RunConfig {
    pub fn from_toml_str(text: &str) -> Result<Self, crate::RlError> {
        let cfg: RunConfig =
            toml::from_str(text).map_err(|e| crate::RlError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }
    pub fn to_toml_string(&self) -> String {
        toml::to_string_pretty(self).expect("config serialises to TOML")
    }
    pub fn validate(&self) -> Result<(), crate::RlError> {
        self.scenario
            .validate()
            .map_err(|e| crate::RlError::Config(e.to_string()))?;
        self.train.validate()?;
        if self.train.n_step > self.scenario.episode.slots {
            return Err(crate::RlError::Config(format!(
                "n_step = {} exceeds the episode's {} slots (an n-step window never spans an \
                 episode's end)",
                self.train.n_step, self.scenario.episode.slots
            )));
        }
        self.validate_residual()
    }

    /// Under a residual prior the policy's actions are corrections to the heuristic's, so
    /// whatever writes whole actions into them would apply the heuristic twice or rescale a
    /// correction as if it were a speed.
    fn validate_residual(&self) -> Result<(), crate::RlError> {
        if self.scenario.uav.residual_scale == 0.0 {
            return Ok(());
        }
        let clash = if self.train.algo == Algo::Heuristic {
            "algo = heuristic (the prior already flies it; set residual_scale = 0)"
        } else if self.train.guide_fraction > 0.0 {
            "guide_fraction > 0 (guidance writes whole heuristic actions)"
        } else if self.train.uses_gravity() {
            "gravity exploration (it rewrites the action's speed; set train.gravity = \"off\")"
        } else {
            return Ok(());
        };
        Err(crate::RlError::Config(format!(
            "scenario.uav.residual_scale > 0 makes actions corrections to the heuristic's; \
             it cannot be combined with {clash}"
        )))
    }
    /// Stable 64-bit FNV-1a hash of the canonical TOML: the identity a worker must match.
    pub fn hash(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in self.to_toml_string().bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An unset `lr` follows the algorithm (MAPPO's own 1e-3, the paper's 3e-4 otherwise),
    /// also when the algorithm is chosen after the file is read (`--algo`); a set one wins.
    #[test]
    fn the_learning_rate_defaults_per_algorithm_and_a_set_one_wins() {
        let mut cfg = RunConfig::from_toml_str("[train]\nalgo = \"mappo\"\n").unwrap();
        assert_eq!(cfg.train.learning_rate(), 1e-3);
        cfg.train.algo = Algo::Masac;
        assert_eq!(cfg.train.learning_rate(), 3e-4);
        let set = RunConfig::from_toml_str("[train]\nalgo = \"mappo\"\nlr = 2e-4\n").unwrap();
        assert_eq!(set.train.learning_rate(), 2e-4);
        let round_trip = RunConfig::from_toml_str(&cfg.to_toml_string()).unwrap();
        assert_eq!(round_trip, cfg, "an unset lr stays unset through TOML");
        let zero = RunConfig::from_toml_str("[train]\nlr = 0.0\n");
        assert!(
            zero.unwrap_err()
                .to_string()
                .contains("lr must be positive")
        );
    }

    #[test]
    fn a_residual_prior_refuses_what_would_write_whole_actions() {
        let base = "[scenario.uav]\nresidual_scale = 0.5\n[train]\n";
        for (extra, named) in [
            ("algo = \"heuristic\"\n", "algo = heuristic"),
            ("algo = \"sal\"\nguide_fraction = 0.3\n", "guide_fraction"),
            ("algo = \"hmca\"\n", "gravity"),
        ] {
            let err = RunConfig::from_toml_str(&format!("{base}{extra}")).unwrap_err();
            assert!(err.to_string().contains(named), "{extra}: {err}");
        }
        let ok = format!("{base}algo = \"hmca\"\ngravity = \"off\"\n");
        assert!(RunConfig::from_toml_str(&ok).is_ok());
    }

    /// The actors' delay is left out of the canonical TOML when off (old configs keep their
    /// hash), round-trips when on, and is refused where no actor-critic update runs.
    #[test]
    fn n_step_keeps_old_hashes_and_is_refused_where_it_cannot_apply() {
        let off = RunConfig::default();
        assert!(!off.to_toml_string().contains("n_step"));
        assert_eq!(off.train.bootstrap_discount(), off.train.gamma);
        let mut on = off.clone();
        on.train.n_step = 3;
        let back = RunConfig::from_toml_str(&on.to_toml_string()).unwrap();
        assert_eq!(back.train.n_step, 3);
        assert!((back.train.bootstrap_discount() - 0.95f64.powi(3)).abs() < 1e-15);
        for (text, needle) in [
            ("[train]\nalgo = \"mappo\"\nn_step = 3\n", "off-policy"),
            ("[train]\nn_step = 0\n", "at least 1"),
            (
                "[scenario.episode]\nslots = 4\n[train]\nn_step = 5\n",
                "exceeds",
            ),
        ] {
            let err = RunConfig::from_toml_str(text).unwrap_err().to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
    }

    #[test]
    fn critics_default_by_algorithm_and_keep_old_hashes() {
        let mut c = RunConfig::default();
        assert!(!c.to_toml_string().contains("critics"));
        assert_eq!(c.train.critic_count(), 2);
        c.train.algo = Algo::Maddpg;
        assert_eq!(c.train.critic_count(), 1);
        c.train.critics = Some(4);
        let back = RunConfig::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(back.train.critic_count(), 4);
        for text in ["[train]\ncritics = 0\n", "[train]\ncritics = 9\n"] {
            let err = RunConfig::from_toml_str(text).unwrap_err().to_string();
            assert!(err.contains("critics must lie"), "{err}");
        }
        let err = RunConfig::from_toml_str("[train]\nalgo = \"mappo\"\ncritics = 2\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("off-policy"), "{err}");
    }

    #[test]
    fn es_settings_keep_old_hashes_and_are_checked() {
        let c = RunConfig::default();
        assert!(
            !c.to_toml_string().contains("[train.es]"),
            "none when unset"
        );
        let text = "[train]\nalgo = \"es\"\nepisodes = 64\n[train.es]\npairs = 4\nsigma = 0.05\n";
        let c = RunConfig::from_toml_str(text).unwrap();
        assert_eq!(c.train.algo, Algo::Es);
        assert_eq!(c.train.es_settings().pairs, 4);
        assert_eq!(
            c.train.es_settings().episodes_per_member,
            2,
            "the rest defaults"
        );
        let back = RunConfig::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(back, c);
        for (text, needle) in [
            (
                "[train]\nalgo = \"sal\"\n[train.es]\npairs = 4\n",
                "applies to",
            ),
            (
                "[train]\nalgo = \"es\"\n[train.es]\npairs = 0\n",
                "at least 1",
            ),
            (
                "[train]\nalgo = \"es\"\n[train.es]\nsigma = 0.0\n",
                "es.sigma",
            ),
            (
                "[train]\nalgo = \"es\"\nepisodes = 3\n",
                "one antithetic pair",
            ),
            (
                "[train]\nalgo = \"es\"\n[train.es]\npopulation = 3\n",
                "unknown field",
            ),
        ] {
            let err = RunConfig::from_toml_str(text).unwrap_err().to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
    }

    #[test]
    fn actor_delay_keeps_old_hashes_and_is_refused_for_mappo() {
        let off = RunConfig::default();
        assert!(!off.to_toml_string().contains("actor_delay"));
        let mut on = off.clone();
        on.train.actor_delay = 500;
        let back = RunConfig::from_toml_str(&on.to_toml_string()).unwrap();
        assert_eq!(back.train.actor_delay, 500);
        assert_ne!(on.hash(), off.hash());
        let err = RunConfig::from_toml_str("[train]\nalgo = \"mappo\"\nactor_delay = 5\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("actor_delay"), "{err}");
    }
}
