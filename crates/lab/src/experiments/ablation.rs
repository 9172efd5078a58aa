//! `ablation`: each switch of docs/model.md §8 against the default, and every learner at its
//! default and at the neighbouring learning rates, at one budget, on the same seeds; every
//! final policy evaluated deterministically on the same evaluation episodes, beside the
//! `random` and `heuristic` baselines.
//!
//! A variant's name is its recipe: an algorithm, then switches joined by `-`
//! (`sal-guided-geofence-secrecy5-velocity` is SAL with guided exploration, the geofence,
//! ε₁ = 5 and the velocity observation). [`SWITCHES`] and [`NUMBERED`] are the vocabulary;
//! any composition of them runs, not only the names of [`DEFAULT_VARIANTS`].
//!
//! One table (episode reward, secrecy rate, SLL, energy, % of UAV-slots in violation, each
//! mean ± std over seeds, a seed's value being the mean over its evaluation episodes) and a
//! PNG of secrecy rate against energy, one point per variant with its seed spread.

use super::context::{Context, Outputs};
use super::draw::{Corner, Figure, Mark, Panel, Series};
use super::final_eval::{Row, evaluate_runs, tables};
use anyhow::{Result, bail};
use uavirs_env::config::{
    ActionMapping, Boundary, DirectionTerm, EnergyCredit, EnergyTerms, WeightMapping,
};
use uavirs_rl::config::{Algo, AttentionInput, NextActions, Precision, RunConfig, Switch};

/// A switch of a variant's name: its token, what it means, and what it sets.
pub struct Token {
    pub token: &'static str,
    pub meaning: &'static str,
    apply: fn(&mut RunConfig),
}

const fn t(token: &'static str, meaning: &'static str, apply: fn(&mut RunConfig)) -> Token {
    Token {
        token,
        meaning,
        apply,
    }
}

/// A switch that carries a number after its token (`secrecy5`, `lr1e-4`).
pub struct Numbered {
    pub token: &'static str,
    pub meaning: &'static str,
    apply: fn(&mut RunConfig, f64),
}

const fn n(token: &'static str, meaning: &'static str, apply: fn(&mut RunConfig, f64)) -> Numbered {
    Numbered {
        token,
        meaning,
        apply,
    }
}

/// The switches without a number (model §5, §7, §8).
pub const SWITCHES: &[Token] = &[
    t(
        "velocity",
        "the state also holds each UAV's last velocity",
        |c| {
            c.scenario.observation.velocity = true;
        },
    ),
    t(
        "centre",
        "ζ₂ = 0.5 (the default until 2026-12-22)",
        |c| {
            c.scenario.reward.centre_weight = 0.5;
        },
    ),
    t(
        "guided",
        "guided exploration: the heuristic flies a slot with probability 1 − ζ/0.3 during \
         the first 30 % of training",
        |c| c.train.guide_fraction = 0.3,
    ),
    t(
        "guided-long",
        "guided exploration over all of training (1 − ζ)",
        |c| {
            c.train.guide_fraction = 1.0;
        },
    ),
    t(
        "geofence",
        "the autopilot stops UAVs at the walls instead of the boundary penalty",
        |c| c.scenario.uav.boundary = Boundary::Geofence,
    ),
    t(
        "residual",
        "the policy's actions are corrections on the heuristic's, scale β = 1 (no guidance)",
        |c| c.scenario.uav.residual_scale = 1.0,
    ),
    t("residual-half", "residual control, β = 0.5", |c| {
        c.scenario.uav.residual_scale = 0.5;
    }),
    t("residual-quarter", "residual control, β = 0.25", |c| {
        c.scenario.uav.residual_scale = 0.25;
    }),
    t("residual-tenth", "residual control, β = 0.1", |c| {
        c.scenario.uav.residual_scale = 0.1;
    }),
    t(
        "own-energy",
        "each UAV's reward pays its own energy instead of the swarm's mean",
        |c| c.scenario.reward.energy_credit = EnergyCredit::Own,
    ),
    t(
        "propulsion",
        "the reward charges P(v̄)Δt only, not the kinetic and potential terms",
        |c| c.scenario.reward.energy_terms = EnergyTerms::Propulsion,
    ),
    t(
        "progress",
        "the directional incentive pays for horizontal distance gained towards the IRS (over \
         v_max Δt) instead of the heading's cosine",
        |c| c.scenario.reward.direction_term = DirectionTerm::Progress,
    ),
    t(
        "3d-direction",
        "the heading incentive in 3-D (the paper's literal cosine)",
        |c| c.scenario.reward.direction_term = DirectionTerm::ThreeD,
    ),
    t(
        "full-weight",
        "I_m = min(1, x + 1): an untrained policy radiates fully",
        |c| c.scenario.uav.weight_mapping = WeightMapping::Saturating,
    ),
    t("polar", "the polar action mapping", |c| {
        c.scenario.uav.action_mapping = ActionMapping::Polar;
    }),
    t(
        "cartesian",
        "the Cartesian action mapping (4 outputs; the default until 2026-12-21)",
        |c| c.scenario.uav.action_mapping = ActionMapping::Cartesian,
    ),
    t("gravity", "gravity exploration on", |c| {
        c.train.gravity = Switch::On;
    }),
    t("no-gravity", "gravity exploration off", |c| {
        c.train.gravity = Switch::Off;
    }),
    t(
        "next-current",
        "soft-target next actions from the current actors",
        |c| c.train.next_actions = NextActions::Current,
    ),
    t(
        "kv-embeddings",
        "attention keys/values from the embeddings e_n (MAAC)",
        |c| c.train.attention_input = AttentionInput::Embeddings,
    ),
    t("auto-alpha", "automatic entropy tuning", |c| {
        c.train.auto_alpha = true;
    }),
    t(
        "bf16-emulated",
        "the fused engine's large GEMMs in bf16 numerics (bf16's learning-parity check on \
         any machine)",
        |c| c.train.precision = Precision::Bf16Emulated,
    ),
    t(
        "bf16",
        "on the machine's bf16 kernel (AMX or AVX-512-BF16; f32 without either)",
        |c| c.train.precision = Precision::Bf16,
    ),
];

/// The switches with a number written right after the token.
pub const NUMBERED: &[Numbered] = &[
    n("secrecy", "reward ε₁ = X", |c, x| {
        c.scenario.reward.secrecy_weight = x;
    }),
    n("energy", "reward ε₃ = X", |c, x| {
        c.scenario.reward.energy_weight = x;
    }),
    n(
        "collision",
        "collision penalty η₂ = X (default 5)",
        |c, x| {
            c.scenario.reward.collision_penalty = x;
        },
    ),
    n("lr", "learning rate X", |c, x| c.train.lr = Some(x)),
    n("hidden", "hidden width X of every network", |c, x| {
        c.train.hidden = x as usize;
    }),
    n("batch", "minibatch X of every update", |c, x| {
        c.train.batch = x as usize;
    }),
    n("gamma", "discount γ = X", |c, x| c.train.gamma = x),
    n(
        "critics",
        "X critics per agent, the minimum over all of them (default 2; MADDPG 1)",
        |c, x| c.train.critics = Some(x as usize),
    ),
    n(
        "nstep",
        "the critics' targets sum X discounted rewards, then bootstrap with γ^X",
        |c, x| c.train.n_step = x as usize,
    ),
    n("publish-", "workers get weights every X updates", |c, x| {
        c.train.publish_every = x as u64;
    }),
    n(
        "actor-delay",
        "the actors take no step in the first X updates: the critics learn the starting \
         behaviour's value first",
        |c, x| c.train.actor_delay = x as u64,
    ),
    n(
        "episodes",
        "a training budget of X episodes (for es: every member's episodes)",
        |c, x| c.train.episodes = x as u64,
    ),
    n(
        "pairs",
        "es: X antithetic pairs per generation (default 8)",
        |c, x| {
            es(c).pairs = x as usize;
        },
    ),
    n("sigma", "es: perturbation σ = X (default 0.02)", |c, x| {
        es(c).sigma = x;
    }),
    n(
        "member-episodes",
        "es: each member flies X common episodes per generation (default 2)",
        |c, x| es(c).episodes_per_member = x as usize,
    ),
    n(
        "es-lr",
        "es: Adam's step X on θ (default 0.001)",
        |c, x| {
            es(c).lr = x;
        },
    ),
    n(
        "action-reg",
        "MADDPG's pre-activation penalty X (default 1e-3; under residual control, a pull \
         towards the heuristic)",
        |c, x| c.train.maddpg_action_reg = x,
    ),
];

/// The evolution strategy's settings of `c`, created at their defaults.
fn es(c: &mut RunConfig) -> &mut uavirs_rl::es::EsConfig {
    c.train.es.get_or_insert_with(Default::default)
}

/// What `uavirs experiment ablation` trains without `--variants`, in this order (most
/// informative first); the learning-rate sweep of [`lr_sweep`] follows.
pub const DEFAULT_VARIANTS: &[&str] = &[
    "random",
    "heuristic",
    "hmca",
    "random-centre",
    "heuristic-centre",
    "hmca-velocity",
    "sal-velocity",
    "hmca-secrecy10",
    "hmca-centre",
    "hmca-secrecy5",
    "sal-secrecy5",
    "hmca-guided",
    "masac-guided",
    "hmca-guided-long",
    "masac-guided-long",
    "hmca-guided-centre",
    "random-geofence",
    "hmca-geofence",
    "hmca-guided-geofence",
    "hmca-guided-geofence-velocity",
    "hmca-guided-long-geofence",
    "hmca-guided-geofence-energy2",
    "hmca-guided-geofence-full-weight",
    "hmca-full-weight",
    "hmca-guided-geofence-secrecy5",
    "sal-guided-geofence-secrecy5",
    "masac-guided-geofence-secrecy5",
    "hmca-guided-geofence-secrecy5-velocity",
    "hmca-guided-geofence-secrecy5-energy2",
    "hmca-guided-geofence-secrecy5-velocity-no-gravity",
    "hmca-guided-geofence-secrecy5-velocity-kv-embeddings",
    "sal-guided-geofence-secrecy5-velocity",
    "sal-guided-geofence-secrecy5-velocity-gravity",
    "sal-guided-geofence-secrecy5-velocity-energy2",
    "sal-guided-geofence-secrecy5-velocity-energy4",
    "sal-guided-geofence-secrecy5-velocity-energy8",
    "sal-guided-long-geofence-secrecy5-velocity-energy4",
    "sal-guided-long-geofence-secrecy5-velocity-energy8",
    "sal-residual-geofence-secrecy5-velocity",
    "sal-residual-geofence-secrecy5-velocity-energy8",
    "sal-residual-half-geofence-secrecy5-velocity-energy8",
    "hmca-no-gravity-residual-geofence-secrecy5-velocity-energy8",
    "sal-guided-geofence-secrecy5-velocity-own-energy",
    "sal-guided-geofence-secrecy5-velocity-energy8-own-energy",
    "sal-guided-geofence-secrecy5-velocity-energy4-own-energy",
    "hmca-guided-geofence-secrecy5-velocity-energy8-own-energy",
    "sal-guided-geofence-secrecy5-velocity-propulsion",
    "sal-guided-geofence-secrecy5-velocity-energy8-propulsion",
    "sal-guided-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
    "hmca-guided-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
    "sal-residual-half-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
    "sal-residual-quarter-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
    "sal-residual-quarter-geofence-secrecy5-velocity-own-energy-propulsion",
    "sal-residual-tenth-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
    "sal-own-energy-propulsion",
    "hmca-own-energy-propulsion",
    "sal-residual-tenth-own-energy-propulsion",
    "heuristic-propulsion",
    "random-propulsion",
    "heuristic-secrecy5-propulsion",
    "random-geofence-secrecy5-propulsion",
    "heuristic-secrecy5-energy8-propulsion",
    "random-geofence-secrecy5-energy8-propulsion",
    "sal-residual-half-geofence-secrecy5-velocity-energy8-own-energy",
    "sal-residual-quarter-geofence-secrecy5-velocity-energy8",
    "sal-residual-geofence-secrecy5-velocity-energy8-collision1",
    "sal-residual-secrecy5-velocity-energy8",
    "sal-residual-half-secrecy5-velocity-energy8",
    "random-secrecy5-energy8",
    "maddpg-residual-geofence-secrecy5-velocity-energy8",
    "masac-residual-geofence-secrecy5-velocity-energy8",
    "sal-guided-geofence-secrecy5-velocity-progress",
    "sal-guided-geofence-secrecy5-velocity-energy8-progress",
    "sal-residual-geofence-secrecy5-velocity-progress",
    "sal-residual-geofence-secrecy5-velocity-energy8-progress",
    "hmca-guided-geofence-secrecy5-velocity-progress",
    "heuristic-secrecy5-progress",
    "random-geofence-secrecy5-progress",
    "heuristic-secrecy5-energy8-progress",
    "random-geofence-secrecy5-energy8-progress",
    "heuristic-secrecy5-energy8",
    "random-geofence-secrecy5-energy8",
    "heuristic-secrecy5-energy2",
    "heuristic-secrecy5-energy4",
    "random-geofence-secrecy5-energy2",
    "random-geofence-secrecy5-energy4",
    "sal-guided-long-geofence-secrecy5-velocity",
    "heuristic-secrecy5",
    "random-geofence-secrecy5",
    "masac-guided-geofence",
    "sal",
    "masac",
    "maddpg",
    "mappo",
    "hmca-no-gravity",
    "masac-gravity",
    "hmca-next-current",
    "hmca-kv-embeddings",
    "hmca-auto-alpha",
    "hmca-polar",
    "hmca-cartesian",
    "masac-cartesian",
    "hmca-3d-direction",
    "hmca-publish-1",
    "hmca-bf16-emulated",
    "sal-bf16-emulated",
    "hmca-bf16",
    "sal-bf16",
];

/// The learners of the learning-rate sweep, and the rates beside the default 3e-4.
pub const LR_LEARNERS: [Algo; 5] = [
    Algo::Hmca,
    Algo::Sal,
    Algo::Masac,
    Algo::Maddpg,
    Algo::Mappo,
];
/// The rates of the sweep; each learner runs those other than its default (`Algo::default_lr`).
pub const LR_SWEEP: [f64; 3] = [1e-3, 3e-4, 1e-4];

/// The sweep's variant names (`hmca-lr1e-3`, …).
pub fn lr_sweep() -> impl Iterator<Item = String> {
    LR_LEARNERS.into_iter().flat_map(|algo| {
        LR_SWEEP
            .into_iter()
            .filter(move |&lr| lr != algo.default_lr())
            .map(move |lr| format!("{algo}-lr{lr:e}"))
    })
}

/// What each switch means, for the printed table and the notes.
pub fn legend() -> String {
    let fixed = SWITCHES
        .iter()
        .map(|s| format!("*-{}: {}", s.token, s.meaning));
    let numbered = NUMBERED
        .iter()
        .map(|s| format!("*-{}X: {}", s.token, s.meaning));
    fixed.chain(numbered).collect::<Vec<_>>().join("; ")
}

/// The run config a variant's name spells (seed 0; the caller varies the seed): the preset's
/// config for its algorithm, then each switch in the order written. A switch may appear once.
pub fn parse(ctx: &Context, name: &str) -> Result<RunConfig> {
    let (algo, mut rest) = name.split_once('-').unwrap_or((name, ""));
    let algo: Algo = algo
        .parse()
        .map_err(|_| anyhow::anyhow!("variant '{name}': '{algo}' is not an algorithm"))?;
    let mut cfg = ctx.config(algo, 0);
    let mut seen = Vec::new();
    while !rest.is_empty() {
        let (token, after) = next_switch(&mut cfg, rest).ok_or_else(|| {
            anyhow::anyhow!(
                "variant '{name}': no switch matches '{rest}' (switches: {}; with a number: {})",
                SWITCHES
                    .iter()
                    .map(|s| s.token)
                    .collect::<Vec<_>>()
                    .join(", "),
                NUMBERED
                    .iter()
                    .map(|s| format!("{}X", s.token))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?;
        if seen.contains(&token) {
            bail!("variant '{name}': switch '{token}' given twice");
        }
        seen.push(token);
        rest = after.strip_prefix('-').unwrap_or(after);
    }
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("variant '{name}': {e}"))?;
    Ok(cfg)
}

/// Apply the longest switch that starts `rest` and ends at a `-` or the end; return its
/// token and what follows it.
fn next_switch<'a>(cfg: &mut RunConfig, rest: &'a str) -> Option<(&'static str, &'a str)> {
    let ends_word = |s: &str| s.is_empty() || s.starts_with('-');
    let fixed = SWITCHES
        .iter()
        .filter(|s| rest.strip_prefix(s.token).is_some_and(ends_word))
        .max_by_key(|s| s.token.len());
    if let Some(s) = fixed {
        (s.apply)(cfg);
        return Some((s.token, &rest[s.token.len()..]));
    }
    NUMBERED.iter().find_map(|s| {
        let tail = rest.strip_prefix(s.token)?;
        let (x, after) = split_number(tail)?;
        (s.apply)(cfg, x);
        Some((s.token, after))
    })
}

/// A non-negative number at the start of `s` (`5`, `0.25`, `1e-3`) and what follows it, when
/// a `-` or the end follows it.
fn split_number(s: &str) -> Option<(f64, &str)> {
    let bytes = s.as_bytes();
    let mut end = 0;
    while end < bytes.len() {
        let c = bytes[end];
        let exponent_sign = c == b'-' && end > 0 && bytes[end - 1] == b'e';
        if !(c.is_ascii_digit() || c == b'.' || c == b'e' || exponent_sign) {
            break;
        }
        end += 1;
    }
    let x: f64 = s[..end].parse().ok()?;
    let after = &s[end..];
    (x.is_finite() && (after.is_empty() || after.starts_with('-'))).then_some((x, after))
}

/// Every (name, config) the ablation trains, seed 0: the variants of `ctx.variants`, or
/// without any the defaults and the learning-rate sweep.
pub fn configs(ctx: &Context) -> Result<Vec<(String, RunConfig)>> {
    let names: Vec<String> = if ctx.variants.is_empty() {
        DEFAULT_VARIANTS
            .iter()
            .map(|s| s.to_string())
            .chain(lr_sweep())
            .collect()
    } else {
        ctx.variants.clone()
    };
    names
        .into_iter()
        .map(|name| parse(ctx, &name).map(|c| (name, c)))
        .collect()
}

pub fn run(ctx: &Context) -> Result<Outputs> {
    let mut rows = Vec::new();
    for (name, cfg) in configs(ctx)? {
        let row = evaluate_runs(ctx, &name, &ctx.train_seeds(&cfg)?)?;
        println!("  {name}: {}", row.cells().join(" | "));
        rows.push(row);
    }
    let (raw, summary, printed) = tables("variant", &rows)?;
    let csv = ctx.out.join("ablation.csv");
    let csv_summary = ctx.out.join("ablation_summary.csv");
    let png = ctx.out.join("ablation.png");
    raw.write_csv(&csv)?;
    summary.write_csv(&csv_summary)?;
    figure(ctx, &rows).save(&png)?;
    println!("{}", printed.to_text());
    println!("{}", legend());
    Ok(Outputs {
        csv: vec![csv, csv_summary],
        png: vec![png],
    })
}

/// Secrecy rate against energy, one point (with its seed spread in secrecy) per variant.
fn figure(ctx: &Context, rows: &[Row]) -> Figure {
    let series = rows
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let (sec, sec_sd) = r.mean_std(1);
            let (energy, _) = r.mean_std(3);
            Series {
                name: r.name.clone(),
                points: vec![(energy, sec)],
                band: vec![(energy, sec - sec_sd, sec + sec_sd)],
                style: Mark::Dots,
                color: i,
                ..Default::default()
            }
        })
        .collect();
    Figure {
        title: format!(
            "Ablation: deterministic evaluation of the final policies ({} seed(s), {:?} preset)",
            ctx.seeds, ctx.preset.name
        ),
        rows: 1,
        cols: 1,
        panel_size: (1100, 700),
        panels: vec![Panel {
            title: "secrecy rate vs energy (up and left is better)".into(),
            x_desc: "energy per episode (kJ)".into(),
            y_desc: "mean secrecy rate (Mbit/s)".into(),
            series,
            legend: Some(Corner::UpperRight),
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::preset::{Preset, PresetName};
    use crate::experiments::service::Backend;

    fn ctx(variants: &[&str]) -> Context {
        Context {
            preset: Preset::get(PresetName::Ablation),
            seeds: 1,
            out: "/nonexistent".into(),
            runs: "/nonexistent".into(),
            backend: Backend::Synthetic,
            variants: variants.iter().map(|s| s.to_string()).collect(),
            eval_sll: None,
            precision: None,
        }
    }

    #[test]
    fn every_default_variant_and_the_lr_sweep_spell_a_valid_run() {
        let all = configs(&ctx(&[])).unwrap();
        assert_eq!(all.len(), DEFAULT_VARIANTS.len() + lr_sweep().count());
        let named = |n: &str| all.iter().find(|(name, _)| name == n).unwrap().1.clone();
        assert_eq!(named("hmca").hash(), ctx(&[]).config(Algo::Hmca, 0).hash());
        assert_eq!(named("mappo-lr3e-4").train.lr, Some(3e-4));
    }

    #[test]
    fn a_name_composes_its_switches_in_any_order() {
        let c = parse(
            &ctx(&[]),
            "sal-residual-tenth-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
        )
        .unwrap();
        assert_eq!(c.train.algo, Algo::Sal);
        assert_eq!(c.scenario.uav.residual_scale, 0.1);
        assert_eq!(c.scenario.uav.boundary, Boundary::Geofence);
        assert_eq!(c.scenario.reward.secrecy_weight, 5.0);
        assert_eq!(c.scenario.reward.energy_weight, 8.0);
        assert!(c.scenario.observation.velocity);
        assert_eq!(c.scenario.reward.energy_credit, EnergyCredit::Own);
        assert_eq!(c.scenario.reward.energy_terms, EnergyTerms::Propulsion);
        let swapped = parse(
            &ctx(&[]),
            "sal-propulsion-own-energy-energy8-velocity-secrecy5-geofence-residual-tenth",
        )
        .unwrap();
        assert_eq!(c.hash(), swapped.hash());
    }

    #[test]
    fn the_longest_switch_wins_and_numbers_may_hold_an_exponent() {
        let c = |n: &str| parse(&ctx(&[]), n).unwrap();
        assert_eq!(c("hmca-guided").train.guide_fraction, 0.3);
        assert_eq!(c("hmca-guided-long").train.guide_fraction, 1.0);
        assert_eq!(
            c("sal-bf16-emulated").train.precision,
            Precision::Bf16Emulated
        );
        assert_eq!(c("maddpg-lr1e-4-action-reg0.5").train.lr, Some(1e-4));
        assert_eq!(
            c("maddpg-lr1e-4-action-reg0.5").train.maddpg_action_reg,
            0.5
        );
        assert_eq!(c("hmca-publish-1").train.publish_every, 1);
        let wide = c("sal-hidden256-batch128");
        assert_eq!((wide.train.hidden, wide.train.batch), (256, 128));
        assert_eq!(c("sal-gamma0.8").train.gamma, 0.8);
        assert_eq!(c("sal-nstep3").train.n_step, 3);
        assert_eq!(c("sal-critics4").train.critic_count(), 4);
        assert_eq!(c("hmca-no-gravity").train.gravity, Switch::Off);
    }

    #[test]
    fn a_name_that_spells_no_run_is_refused_with_the_reason() {
        let err = |n: &str| configs(&ctx(&[n])).unwrap_err().to_string();
        assert!(err("dqn").contains("'dqn' is not an algorithm"));
        assert!(err("hmca-bogus").contains("no switch matches 'bogus'"));
        assert!(err("hmca-secrecy").contains("no switch matches 'secrecy'"));
        assert!(err("hmca-secrecy5x").contains("no switch matches"));
        assert!(err("hmca-velocity-velocity").contains("'velocity' given twice"));
        // Valid words, invalid run: validation of the composed config speaks.
        assert!(err("heuristic-residual").contains("residual"));
        assert!(err("sal-hidden0").contains("hidden"));
        assert!(err("sal-gamma2").contains("gamma"));
        assert!(err("mappo-nstep3").contains("n_step"));
    }
}
