//! Evolution strategies (`algo = "es"`): the actors improved from whole episodes' rewards,
//! without a critic.
//!
//! Every learner that climbs ∂Q/∂a depends on a critic that ranks actions, and the critic
//! checks of rounds 11–12 (docs/notes/learning.md) found ours right about the sign of an
//! action's one-slot advantage only half the time. ES (Salimans et al. 2017, "Evolution
//! Strategies as a Scalable Alternative to Reinforcement Learning") needs no critic: each
//! generation flies `2 × pairs` perturbed copies θ ± σ εᵢ of the deterministic actors on the
//! same episodes (common random numbers: every member meets the same users and
//! eavesdroppers, so the differences between members are the policy's), ranks their mean
//! rewards, and steps θ along Σᵢ (uᵢ⁺ − uᵢ⁻) εᵢ / (2 · pairs · σ) with Adam, where u is the
//! centred rank in [−½, ½] (robust to the reward's scale and outliers).
//!
//! Under residual control (`scenario.uav.residual_scale` > 0) the actors start at a = 0,
//! the scripted controller itself, so ES searches for corrections of it.
//!
//! The learner holds θ, its Adam moments and the generation counter behind the ordinary
//! [`Learner`] interface (checkpoints, export, evaluation work as for every other learner);
//! its [`Evolution`] side is what [`crate::trainer::Trainer`] drives. It eats no
//! transitions, so the training service (which streams them) refuses it.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use uavirs_env::EpisodeMetrics;

use crate::RlError;
use crate::api::{Learner, Policy, PolicyWeights, TransitionLayout, UpdateStats};
use crate::config::{Algo, RunConfig};
use crate::fused::simd;
use crate::nets::ParamSet;
use crate::optim::Adam;

/// `[train.es]`: the search's settings (read only when `algo = "es"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EsConfig {
    /// Antithetic pairs per generation (each pair flies θ + σε and θ − σε).
    pub pairs: usize,
    /// σ: the perturbation's standard deviation, in parameter units.
    pub sigma: f64,
    /// Episodes each member flies per generation (the same ones for every member).
    pub episodes_per_member: usize,
    /// Adam's step size on θ.
    pub lr: f64,
    /// L2 pull of θ towards 0 added to the ascent direction (keeps the weights small).
    pub weight_decay: f64,
}

impl Default for EsConfig {
    fn default() -> Self {
        Self {
            pairs: 8,
            sigma: 0.02,
            episodes_per_member: 2,
            // 0.01 random-walks away from the heuristic: Adam moves every coordinate by ~lr
            // per generation whatever the signal (round 13: 4 seeds at −0.010 to −0.020
            // against +0.003 at 0.001, docs/notes/learning.md).
            lr: 0.001,
            weight_decay: 0.0,
        }
    }
}

impl EsConfig {
    pub fn validate(&self) -> Result<(), RlError> {
        let bad = |m: String| Err(RlError::Config(m));
        if self.pairs == 0 || self.episodes_per_member == 0 {
            return bad("es.pairs and es.episodes_per_member must be at least 1".into());
        }
        for (name, v) in [("es.sigma", self.sigma), ("es.lr", self.lr)] {
            if !v.is_finite() || v <= 0.0 {
                return bad(format!("{name} must be a finite positive number, got {v}"));
            }
        }
        if !self.weight_decay.is_finite() || self.weight_decay < 0.0 {
            return bad(format!(
                "es.weight_decay must be a finite non-negative number, got {}",
                self.weight_decay
            ));
        }
        Ok(())
    }

    /// Episodes one full generation flies.
    pub fn episodes_per_generation(&self) -> u64 {
        (2 * self.pairs * self.episodes_per_member) as u64
    }
}

/// What one generation came to (logged by the trainer).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GenerationStats {
    pub generation: u64,
    /// Mean, best and worst of the members' fitness (mean reward per agent per slot).
    pub mean: f64,
    pub best: f64,
    pub worst: f64,
    /// ‖Δθ‖ of the step taken.
    pub step_norm: f64,
}

/// The ask/tell side of a population-based learner.
pub trait Evolution: Send {
    /// The members to fly this generation, at most `max_pairs` antithetic pairs, ordered
    /// `[θ + σε₀, θ − σε₀, θ + σε₁, …]`.
    fn ask(&mut self, max_pairs: usize) -> Result<Vec<PolicyWeights>, RlError>;
    /// The members' fitness, in `ask`'s order; steps θ.
    fn tell(&mut self, fitness: &[f64]) -> Result<GenerationStats, RlError>;
    /// Settings of the search.
    fn settings(&self) -> &EsConfig;
    /// The seed of generation `g`'s environments (every member flies the same episodes).
    fn episode_seed(&self) -> u64;
}

/// θ, its Adam state and the generation counter.
pub struct EsLearner {
    layout: TransitionLayout,
    es: EsConfig,
    /// Names and shapes of θ's tensors (the actor's `shapes()`), with a scratch set that
    /// encodes members as safetensors.
    params: ParamSet,
    theta: Vec<f32>,
    adam: Adam,
    seed: u64,
    generation: u64,
    /// The noise of the generation asked for (regenerated from its seed is just as good, but
    /// keeping it costs 2 · pairs · |θ| floats, which is small).
    noise: Vec<Vec<f32>>,
}

impl EsLearner {
    pub fn new(cfg: &RunConfig, layout: TransitionLayout) -> Result<Self, RlError> {
        let es = cfg.train.es_settings();
        es.validate()?;
        // `actor_arch` gives es MADDPG's deterministic shape (one output per action dimension).
        let params = crate::policy::init_actor(cfg, crate::policy::actor_arch(cfg, layout))?;
        let theta = flatten(&params)?;
        let adam = Adam::new(&params, es.lr);
        Ok(Self {
            layout,
            es,
            params,
            theta,
            adam,
            seed: cfg.train.seed,
            generation: 0,
            noise: Vec::new(),
        })
    }

    /// Parameters in θ.
    pub fn dim(&self) -> usize {
        self.theta.len()
    }

    fn weights(&self, flat: &[f32], version: u64) -> Result<PolicyWeights, RlError> {
        unflatten(&self.params, flat)?;
        let meta = [
            ("algo".to_string(), Algo::Es.name().to_string()),
            ("version".to_string(), version.to_string()),
        ]
        .into_iter()
        .collect();
        Ok(PolicyWeights {
            version,
            algo: Algo::Es.name().to_string(),
            bytes: self.params.to_safetensors(Some(meta))?,
        })
    }

    fn pair_rng(&self, pair: usize) -> ChaCha8Rng {
        let mixed = self
            .seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(self.generation.wrapping_mul(0xD1B5_4A32_D192_ED03))
            .wrapping_add(pair as u64);
        ChaCha8Rng::seed_from_u64(mixed ^ 0xe5_0001)
    }

    /// Adam ascent on θ along `direction` (turned in place into Adam's gradient, −direction
    /// + decay · θ, and stepped by the fused engine's Adam kernel); returns ‖Δθ‖.
    fn step(&mut self, mut direction: Vec<f32>) -> f64 {
        let decay = self.es.weight_decay as f32;
        for (g, &p) in direction.iter_mut().zip(&self.theta) {
            *g = -*g + decay * p;
        }
        let grad = direction;
        let before = self.theta.clone();
        let a = &mut self.adam;
        a.step += 1;
        let t = a.step as i32;
        let step_size = a.lr / (1.0 - a.beta1.powi(t));
        let inv_sqrt_bc2 = 1.0 / (1.0 - a.beta2.powi(t)).sqrt();
        let c = [a.beta1, a.beta2, a.eps, step_size, inv_sqrt_bc2];
        let mut offset = 0;
        for (m, v) in a.m.iter_mut().zip(a.v.iter_mut()) {
            let range = offset..offset + m.len();
            offset = range.end;
            simd::adam(&mut self.theta[range.clone()], &grad[range], m, v, c);
        }
        before
            .iter()
            .zip(&self.theta)
            .map(|(a, b)| f64::from(a - b).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

impl Evolution for EsLearner {
    fn ask(&mut self, max_pairs: usize) -> Result<Vec<PolicyWeights>, RlError> {
        let pairs = self.es.pairs.min(max_pairs).max(1);
        let sigma = self.es.sigma as f32;
        self.noise = (0..pairs)
            .map(|i| {
                let mut rng = self.pair_rng(i);
                (0..self.theta.len())
                    .map(|_| rand::Rng::sample(&mut rng, rand_distr::StandardNormal))
                    .collect()
            })
            .collect();
        let mut members = Vec::with_capacity(2 * pairs);
        let mut member = vec![0.0; self.theta.len()];
        for eps in &self.noise {
            for sign in [1.0f32, -1.0] {
                for ((m, &t), &e) in member.iter_mut().zip(&self.theta).zip(eps) {
                    *m = t + sign * sigma * e;
                }
                members.push(self.weights(&member, self.generation + 1)?);
            }
        }
        Ok(members)
    }

    fn tell(&mut self, fitness: &[f64]) -> Result<GenerationStats, RlError> {
        let pairs = self.noise.len();
        if fitness.len() != 2 * pairs {
            return Err(RlError::Shape(format!(
                "es: {} fitness values for {} members",
                fitness.len(),
                2 * pairs
            )));
        }
        if let Some(bad) = fitness.iter().find(|f| !f.is_finite()) {
            return Err(RlError::NonFinite(format!(
                "es: a member's fitness is {bad}"
            )));
        }
        let ranks = centred_ranks(fitness);
        let scale = 1.0 / (2.0 * pairs as f64 * self.es.sigma);
        let mut direction = vec![0.0f32; self.theta.len()];
        for (i, eps) in self.noise.iter().enumerate() {
            let w = ((ranks[2 * i] - ranks[2 * i + 1]) * scale) as f32;
            simd::axpy(&mut direction, w, eps);
        }
        let step_norm = self.step(direction);
        self.generation += 1;
        let n = fitness.len() as f64;
        Ok(GenerationStats {
            generation: self.generation,
            mean: fitness.iter().sum::<f64>() / n,
            best: fitness.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            worst: fitness.iter().copied().fold(f64::INFINITY, f64::min),
            step_norm,
        })
    }

    fn settings(&self) -> &EsConfig {
        &self.es
    }

    fn episode_seed(&self) -> u64 {
        self.seed
            .wrapping_add(0xe5e5_0000_0000)
            .wrapping_add(self.generation.wrapping_mul(0x9E37_79B9))
    }
}

/// Centred ranks in [−½, ½] (ties keep their order; with one member, 0).
pub fn centred_ranks(x: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut ranks = vec![0.0; x.len()];
    let top = (x.len().max(2) - 1) as f64;
    for (r, &i) in order.iter().enumerate() {
        ranks[i] = r as f64 / top - 0.5;
    }
    if x.len() == 1 {
        ranks[0] = 0.0;
    }
    ranks
}

fn flatten(p: &ParamSet) -> Result<Vec<f32>, RlError> {
    let mut out = Vec::new();
    for v in &p.vars {
        out.extend(v.as_tensor().flatten_all()?.to_vec1::<f32>()?);
    }
    Ok(out)
}

fn unflatten(p: &ParamSet, flat: &[f32]) -> Result<(), RlError> {
    let mut offset = 0;
    for v in &p.vars {
        let n = v.elem_count();
        let t = candle_core::Tensor::from_slice(
            &flat[offset..offset + n],
            v.dims(),
            &candle_core::Device::Cpu,
        )?;
        v.set(&t)?;
        offset += n;
    }
    Ok(())
}

/// Fly every member on the same `episodes` episodes of `scenario` (seed `seed`), `threads`
/// members at a time; each member's episodes, in the members' order. The numbers do not
/// depend on `threads`: each member is flown alone, by its own policy, from the same seed.
pub fn fly_members(
    cfg: &RunConfig,
    members: &[PolicyWeights],
    episodes: usize,
    seed: u64,
    threads: usize,
) -> Result<Vec<Vec<EpisodeMetrics>>, RlError> {
    let threads = threads.clamp(1, members.len().max(1));
    let chunk = members.len().div_ceil(threads);
    std::thread::scope(|s| {
        let handles: Vec<_> = members
            .chunks(chunk.max(1))
            .map(|part| s.spawn(move || fly_part(cfg, part, episodes, seed)))
            .collect();
        let mut out = Vec::with_capacity(members.len());
        for h in handles {
            let part = h
                .join()
                .map_err(|_| RlError::Config("es: a member's flight panicked".into()))??;
            out.extend(part);
        }
        Ok(out)
    })
}

fn fly_part(
    cfg: &RunConfig,
    members: &[PolicyWeights],
    episodes: usize,
    seed: u64,
) -> Result<Vec<Vec<EpisodeMetrics>>, RlError> {
    let layout = crate::layout_of(&cfg.scenario);
    let mut policy = crate::policy::ActorPolicy::new(cfg, layout)?;
    members
        .iter()
        .map(|w| {
            policy.load(w)?;
            crate::evaluation::evaluate(cfg, &mut policy, episodes as u64, seed, 1)
        })
        .collect()
}

/// A member's fitness: its episodes' mean reward per agent per slot.
pub fn fitness(episodes: &[EpisodeMetrics]) -> f64 {
    episodes.iter().map(|m| m.mean_reward).sum::<f64>() / episodes.len().max(1) as f64
}

impl Learner for EsLearner {
    fn layout(&self) -> TransitionLayout {
        self.layout
    }
    fn on_policy(&self) -> bool {
        false
    }
    fn insert(&mut self, _rows: &[f32], _policy_version: u64) -> Result<usize, RlError> {
        Err(RlError::Config(
            "es learns from whole episodes, not transitions: train it with `uavirs train`".into(),
        ))
    }
    fn stored(&self) -> usize {
        0
    }
    fn ready(&self) -> bool {
        false
    }
    fn update(&mut self) -> Result<Option<UpdateStats>, RlError> {
        Ok(None)
    }
    /// Generations done.
    fn updates(&self) -> u64 {
        self.generation
    }
    fn export_policy(&self) -> Result<PolicyWeights, RlError> {
        self.weights(&self.theta, self.generation)
    }
    fn save(&self, dir: &Path, _with_replay: bool) -> Result<(), RlError> {
        std::fs::create_dir_all(dir)?;
        std::fs::write(dir.join("actor.safetensors"), self.export_policy()?.bytes)?;
        let flat = [("adam", self.adam.to_flat())];
        std::fs::write(
            dir.join("optim.safetensors"),
            crate::checkpoint::flat_to_safetensors(&flat)?,
        )?;
        crate::checkpoint::write_counters(dir, Algo::Es, self.generation, 0)
    }
    fn load(&mut self, dir: &Path) -> Result<(), RlError> {
        let ck = |e: RlError| RlError::Checkpoint {
            path: dir.display().to_string(),
            reason: e.to_string(),
        };
        let c = crate::checkpoint::read_counters(dir)?;
        if c.algo != Algo::Es.name() {
            return Err(ck(RlError::Weights(format!(
                "checkpoint is for '{}', not 'es'",
                c.algo
            ))));
        }
        let bytes = std::fs::read(dir.join("actor.safetensors"))?;
        self.params.load_safetensors(&bytes).map_err(ck)?;
        self.theta = flatten(&self.params)?;
        let bytes = std::fs::read(dir.join("optim.safetensors"))?;
        let flat = crate::checkpoint::flat_from_safetensors(&bytes).map_err(ck)?;
        let adam = flat
            .iter()
            .find(|(n, _)| n == "adam")
            .ok_or_else(|| ck(RlError::Shape("optim state lacks 'adam'".into())))?;
        self.adam.load_flat(&adam.1).map_err(ck)?;
        self.generation = c.updates;
        Ok(())
    }
    fn evolution(&mut self) -> Option<&mut dyn Evolution> {
        Some(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centred_ranks_span_minus_to_plus_a_half() {
        assert_eq!(centred_ranks(&[3.0, -1.0, 2.0]), vec![0.5, -0.5, 0.0]);
        assert_eq!(centred_ranks(&[7.0]), vec![0.0]);
    }

    fn small(residual: bool) -> RunConfig {
        let text = format!(
            "[scenario.uav]\ncount = 2\nresidual_scale = {}\n[scenario.episode]\nslots = 10\n\
             [train]\nalgo = \"es\"\nepisodes = 16\nhidden = 8\ngravity = \"off\"\n\
             [train.es]\npairs = 2\nepisodes_per_member = 2\n",
            if residual { 0.5 } else { 0.0 }
        );
        RunConfig::from_toml_str(&text).unwrap()
    }

    /// On a fitness that is a linear function of θ (its first coordinate), the rank-based
    /// step moves θ up that coordinate more than along any other.
    #[test]
    fn a_step_climbs_a_linear_fitness() {
        let cfg = small(false);
        let layout = crate::layout_of(&cfg.scenario);
        let mut es = EsLearner::new(&cfg, layout).unwrap();
        let mut last = es.theta[0];
        for _ in 0..5 {
            let members = es.ask(usize::MAX).unwrap();
            let fit: Vec<f64> = members
                .iter()
                .map(|w| {
                    let p =
                        crate::policy::init_actor(&cfg, crate::policy::actor_arch(&cfg, layout))
                            .unwrap();
                    p.load_safetensors(&w.bytes).unwrap();
                    f64::from(flatten(&p).unwrap()[0])
                })
                .collect();
            es.tell(&fit).unwrap();
            // Adam's steps are ~lr per coordinate whatever the direction's size, so the climb
            // shows in the sign of θ₀'s move: up on every generation.
            assert!(es.theta[0] > last, "θ₀ {} → {}", last, es.theta[0]);
            last = es.theta[0];
        }
    }

    /// Members of a generation fly the same episodes: two identical members score the same,
    /// and one or two threads give the same numbers.
    #[test]
    fn members_fly_common_episodes_on_any_thread_count() {
        let cfg = small(true);
        let layout = crate::layout_of(&cfg.scenario);
        let mut es = EsLearner::new(&cfg, layout).unwrap();
        let centre = es.export_policy().unwrap();
        let mut members = es.ask(usize::MAX).unwrap();
        members.push(centre.clone());
        members.push(centre);
        let seed = es.episode_seed();
        let one = fly_members(&cfg, &members, 2, seed, 1).unwrap();
        let two = fly_members(&cfg, &members, 2, seed, 2).unwrap();
        assert_eq!(one, two);
        let n = one.len();
        assert_eq!(one[n - 1], one[n - 2]);
        assert_ne!(fitness(&one[0]), fitness(&one[1]), "±σε fly differently");
    }

    /// A checkpoint restores θ, Adam and the generation: the next generation asks the same.
    #[test]
    fn a_checkpoint_round_trips() {
        let cfg = small(true);
        let layout = crate::layout_of(&cfg.scenario);
        let mut es = EsLearner::new(&cfg, layout).unwrap();
        let n = es.ask(usize::MAX).unwrap().len();
        es.tell(&(0..n).map(|i| i as f64).collect::<Vec<_>>())
            .unwrap();
        let dir = std::env::temp_dir().join(format!("uavirs-es-ckpt-{}", std::process::id()));
        es.save(&dir, false).unwrap();
        let mut back = EsLearner::new(&cfg, layout).unwrap();
        back.load(&dir).unwrap();
        assert_eq!(back.updates(), 1);
        assert_eq!(back.theta, es.theta);
        assert_eq!(back.ask(usize::MAX).unwrap(), es.ask(usize::MAX).unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
