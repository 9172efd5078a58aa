//! `ablation`: each switch of docs/model.md §8 against the default, and every learner at its
//! default and at the neighbouring learning rates, at one budget, on the same seeds; every
//! final policy evaluated deterministically on the same evaluation episodes, beside the
//! `random` and `heuristic` baselines.
//!
//! One table (episode reward, secrecy rate, SLL, energy, % of UAV-slots in violation, each
//! mean ± std over seeds, a seed's value being the mean over its evaluation episodes) and a
//! PNG of secrecy rate against energy, one point per variant with its seed spread.

use super::context::{Context, Outputs};
use super::draw::{Corner, Figure, Mark, Panel, Series};
use super::final_eval::{Row, evaluate_runs, tables};
use anyhow::Result;
use uavirs_env::config::{
    ActionMapping, Boundary, DirectionTerm, EnergyCredit, EnergyTerms, WeightMapping,
};
use uavirs_rl::config::{Algo, AttentionInput, NextActions, Precision, RunConfig, Switch};

/// One configuration of the ablation: a name, an algorithm, and what it changes.
pub struct Variant {
    pub name: &'static str,
    pub algo: Algo,
    pub tweak: fn(&mut RunConfig),
}

const fn v(name: &'static str, algo: Algo, tweak: fn(&mut RunConfig)) -> Variant {
    Variant { name, algo, tweak }
}

/// The switches, each against the default (`hmca` as the paper defines it), and the other
/// learners at their defaults; in the order they are trained (most informative first).
pub const SWITCHES: &[Variant] = &[
    v("random", Algo::Random, |_| {}),
    v("heuristic", Algo::Heuristic, |_| {}),
    v("hmca", Algo::Hmca, |_| {}),
    v("random-centre", Algo::Random, |c| {
        c.scenario.reward.centre_weight = 0.5;
    }),
    v("heuristic-centre", Algo::Heuristic, |c| {
        c.scenario.reward.centre_weight = 0.5;
    }),
    v("hmca-velocity", Algo::Hmca, |c| {
        c.scenario.observation.velocity = true;
    }),
    v("sal-velocity", Algo::Sal, |c| {
        c.scenario.observation.velocity = true;
    }),
    v("hmca-secrecy10", Algo::Hmca, |c| {
        c.scenario.reward.secrecy_weight = 10.0;
    }),
    v("hmca-centre", Algo::Hmca, |c| {
        c.scenario.reward.centre_weight = 0.5;
    }),
    v("hmca-secrecy5", Algo::Hmca, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
    }),
    v("sal-secrecy5", Algo::Sal, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
    }),
    v("hmca-guided", Algo::Hmca, |c| c.train.guide_fraction = 0.3),
    v("masac-guided", Algo::Masac, |c| {
        c.train.guide_fraction = 0.3;
    }),
    v("hmca-guided-long", Algo::Hmca, |c| {
        c.train.guide_fraction = 1.0;
    }),
    v("masac-guided-long", Algo::Masac, |c| {
        c.train.guide_fraction = 1.0;
    }),
    v("hmca-guided-centre", Algo::Hmca, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.reward.centre_weight = 0.5;
    }),
    v("random-geofence", Algo::Random, |c| {
        c.scenario.uav.boundary = Boundary::Geofence;
    }),
    v("hmca-geofence", Algo::Hmca, |c| {
        c.scenario.uav.boundary = Boundary::Geofence;
    }),
    v("hmca-guided-geofence", Algo::Hmca, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.uav.boundary = Boundary::Geofence;
    }),
    v("hmca-guided-geofence-velocity", Algo::Hmca, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.observation.velocity = true;
    }),
    v("hmca-guided-long-geofence", Algo::Hmca, |c| {
        c.train.guide_fraction = 1.0;
        c.scenario.uav.boundary = Boundary::Geofence;
    }),
    v("hmca-guided-geofence-energy2", Algo::Hmca, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.reward.energy_weight = 2.0;
    }),
    v("hmca-guided-geofence-full-weight", Algo::Hmca, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.uav.weight_mapping = WeightMapping::Saturating;
    }),
    v("hmca-full-weight", Algo::Hmca, |c| {
        c.scenario.uav.weight_mapping = WeightMapping::Saturating;
    }),
    v(
        "hmca-guided-geofence-secrecy5",
        Algo::Hmca,
        guided_geofence_secrecy5,
    ),
    v(
        "sal-guided-geofence-secrecy5",
        Algo::Sal,
        guided_geofence_secrecy5,
    ),
    v(
        "masac-guided-geofence-secrecy5",
        Algo::Masac,
        guided_geofence_secrecy5,
    ),
    v(
        "hmca-guided-geofence-secrecy5-velocity",
        Algo::Hmca,
        guided_geofence_secrecy5_velocity,
    ),
    v("hmca-guided-geofence-secrecy5-energy2", Algo::Hmca, |c| {
        guided_geofence_secrecy5(c);
        c.scenario.reward.energy_weight = 2.0;
    }),
    v(
        "hmca-guided-geofence-secrecy5-velocity-no-gravity",
        Algo::Hmca,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.train.gravity = Switch::Off;
        },
    ),
    v(
        "hmca-guided-geofence-secrecy5-velocity-kv-embeddings",
        Algo::Hmca,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.train.attention_input = AttentionInput::Embeddings;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity",
        Algo::Sal,
        guided_geofence_secrecy5_velocity,
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-gravity",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.train.gravity = Switch::On;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-energy2",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.energy_weight = 2.0;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-energy4",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.energy_weight = 4.0;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-energy8",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.energy_weight = 8.0;
        },
    ),
    v(
        "sal-guided-long-geofence-secrecy5-velocity-energy4",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.train.guide_fraction = 1.0;
            c.scenario.reward.energy_weight = 4.0;
        },
    ),
    v(
        "sal-guided-long-geofence-secrecy5-velocity-energy8",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.train.guide_fraction = 1.0;
            c.scenario.reward.energy_weight = 8.0;
        },
    ),
    v("sal-residual-geofence-secrecy5-velocity", Algo::Sal, |c| {
        residual_geofence_secrecy5_velocity(c, 1.0);
    }),
    v(
        "sal-residual-geofence-secrecy5-velocity-energy8",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 1.0);
            c.scenario.reward.energy_weight = 8.0;
        },
    ),
    v(
        "sal-residual-half-geofence-secrecy5-velocity-energy8",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 0.5);
            c.scenario.reward.energy_weight = 8.0;
        },
    ),
    v(
        "hmca-no-gravity-residual-geofence-secrecy5-velocity-energy8",
        Algo::Hmca,
        |c| {
            residual_geofence_secrecy5_velocity(c, 1.0);
            c.train.gravity = Switch::Off;
            c.scenario.reward.energy_weight = 8.0;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-own-energy",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-energy8-own-energy",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.energy_weight = 8.0;
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-energy4-own-energy",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.energy_weight = 4.0;
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "hmca-guided-geofence-secrecy5-velocity-energy8-own-energy",
        Algo::Hmca,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.energy_weight = 8.0;
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-propulsion",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.energy_terms = EnergyTerms::Propulsion;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-energy8-propulsion",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            energy8_propulsion(c);
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            energy8_propulsion(c);
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "hmca-guided-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
        Algo::Hmca,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            energy8_propulsion(c);
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "sal-residual-half-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 0.5);
            energy8_propulsion(c);
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "sal-residual-quarter-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 0.25);
            energy8_propulsion(c);
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "sal-residual-quarter-geofence-secrecy5-velocity-own-energy-propulsion",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 0.25);
            c.scenario.reward.energy_terms = EnergyTerms::Propulsion;
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "sal-residual-tenth-geofence-secrecy5-velocity-energy8-own-energy-propulsion",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 0.1);
            energy8_propulsion(c);
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "sal-own-energy-propulsion",
        Algo::Sal,
        own_energy_propulsion,
    ),
    v(
        "hmca-own-energy-propulsion",
        Algo::Hmca,
        own_energy_propulsion,
    ),
    v("sal-residual-tenth-own-energy-propulsion", Algo::Sal, |c| {
        own_energy_propulsion(c);
        c.scenario.uav.residual_scale = 0.1;
    }),
    v("heuristic-propulsion", Algo::Heuristic, |c| {
        c.scenario.reward.energy_terms = EnergyTerms::Propulsion;
    }),
    v("random-propulsion", Algo::Random, |c| {
        c.scenario.reward.energy_terms = EnergyTerms::Propulsion;
    }),
    v("heuristic-secrecy5-propulsion", Algo::Heuristic, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.energy_terms = EnergyTerms::Propulsion;
    }),
    v("random-geofence-secrecy5-propulsion", Algo::Random, |c| {
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.energy_terms = EnergyTerms::Propulsion;
    }),
    v(
        "heuristic-secrecy5-energy8-propulsion",
        Algo::Heuristic,
        |c| {
            c.scenario.reward.secrecy_weight = 5.0;
            energy8_propulsion(c);
        },
    ),
    v(
        "random-geofence-secrecy5-energy8-propulsion",
        Algo::Random,
        |c| {
            c.scenario.uav.boundary = Boundary::Geofence;
            c.scenario.reward.secrecy_weight = 5.0;
            energy8_propulsion(c);
        },
    ),
    v(
        "sal-residual-half-geofence-secrecy5-velocity-energy8-own-energy",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 0.5);
            c.scenario.reward.energy_weight = 8.0;
            c.scenario.reward.energy_credit = EnergyCredit::Own;
        },
    ),
    v(
        "sal-residual-quarter-geofence-secrecy5-velocity-energy8",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 0.25);
            c.scenario.reward.energy_weight = 8.0;
        },
    ),
    v(
        "sal-residual-geofence-secrecy5-velocity-energy8-collision1",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 1.0);
            c.scenario.reward.energy_weight = 8.0;
            c.scenario.reward.collision_penalty = 1.0;
        },
    ),
    v("sal-residual-secrecy5-velocity-energy8", Algo::Sal, |c| {
        residual_secrecy5_velocity(c, 1.0);
        c.scenario.reward.energy_weight = 8.0;
    }),
    v(
        "sal-residual-half-secrecy5-velocity-energy8",
        Algo::Sal,
        |c| {
            residual_secrecy5_velocity(c, 0.5);
            c.scenario.reward.energy_weight = 8.0;
        },
    ),
    v("random-secrecy5-energy8", Algo::Random, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.energy_weight = 8.0;
    }),
    v(
        "maddpg-residual-geofence-secrecy5-velocity-energy8",
        Algo::Maddpg,
        |c| {
            residual_geofence_secrecy5_velocity(c, 1.0);
            c.scenario.reward.energy_weight = 8.0;
        },
    ),
    v(
        "masac-residual-geofence-secrecy5-velocity-energy8",
        Algo::Masac,
        |c| {
            residual_geofence_secrecy5_velocity(c, 1.0);
            c.scenario.reward.energy_weight = 8.0;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-progress",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.direction_term = DirectionTerm::Progress;
        },
    ),
    v(
        "sal-guided-geofence-secrecy5-velocity-energy8-progress",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.energy_weight = 8.0;
            c.scenario.reward.direction_term = DirectionTerm::Progress;
        },
    ),
    v(
        "sal-residual-geofence-secrecy5-velocity-progress",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 1.0);
            c.scenario.reward.direction_term = DirectionTerm::Progress;
        },
    ),
    v(
        "sal-residual-geofence-secrecy5-velocity-energy8-progress",
        Algo::Sal,
        |c| {
            residual_geofence_secrecy5_velocity(c, 1.0);
            c.scenario.reward.energy_weight = 8.0;
            c.scenario.reward.direction_term = DirectionTerm::Progress;
        },
    ),
    v(
        "hmca-guided-geofence-secrecy5-velocity-progress",
        Algo::Hmca,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.scenario.reward.direction_term = DirectionTerm::Progress;
        },
    ),
    v("heuristic-secrecy5-progress", Algo::Heuristic, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.direction_term = DirectionTerm::Progress;
    }),
    v("random-geofence-secrecy5-progress", Algo::Random, |c| {
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.direction_term = DirectionTerm::Progress;
    }),
    v(
        "heuristic-secrecy5-energy8-progress",
        Algo::Heuristic,
        |c| {
            c.scenario.reward.secrecy_weight = 5.0;
            c.scenario.reward.energy_weight = 8.0;
            c.scenario.reward.direction_term = DirectionTerm::Progress;
        },
    ),
    v(
        "random-geofence-secrecy5-energy8-progress",
        Algo::Random,
        |c| {
            c.scenario.uav.boundary = Boundary::Geofence;
            c.scenario.reward.secrecy_weight = 5.0;
            c.scenario.reward.energy_weight = 8.0;
            c.scenario.reward.direction_term = DirectionTerm::Progress;
        },
    ),
    v("heuristic-secrecy5-energy8", Algo::Heuristic, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.energy_weight = 8.0;
    }),
    v("random-geofence-secrecy5-energy8", Algo::Random, |c| {
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.energy_weight = 8.0;
    }),
    v("heuristic-secrecy5-energy2", Algo::Heuristic, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.energy_weight = 2.0;
    }),
    v("heuristic-secrecy5-energy4", Algo::Heuristic, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.energy_weight = 4.0;
    }),
    v("random-geofence-secrecy5-energy2", Algo::Random, |c| {
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.energy_weight = 2.0;
    }),
    v("random-geofence-secrecy5-energy4", Algo::Random, |c| {
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.reward.secrecy_weight = 5.0;
        c.scenario.reward.energy_weight = 4.0;
    }),
    v(
        "sal-guided-long-geofence-secrecy5-velocity",
        Algo::Sal,
        |c| {
            guided_geofence_secrecy5_velocity(c);
            c.train.guide_fraction = 1.0;
        },
    ),
    v("heuristic-secrecy5", Algo::Heuristic, |c| {
        c.scenario.reward.secrecy_weight = 5.0;
    }),
    v("random-geofence-secrecy5", Algo::Random, |c| {
        c.scenario.uav.boundary = Boundary::Geofence;
        c.scenario.reward.secrecy_weight = 5.0;
    }),
    v("masac-guided-geofence", Algo::Masac, |c| {
        c.train.guide_fraction = 0.3;
        c.scenario.uav.boundary = Boundary::Geofence;
    }),
    v("sal", Algo::Sal, |_| {}),
    v("masac", Algo::Masac, |_| {}),
    v("maddpg", Algo::Maddpg, |_| {}),
    v("mappo", Algo::Mappo, |_| {}),
    v("hmca-no-gravity", Algo::Hmca, |c| {
        c.train.gravity = Switch::Off;
    }),
    v("masac-gravity", Algo::Masac, |c| {
        c.train.gravity = Switch::On;
    }),
    v("hmca-next-current", Algo::Hmca, |c| {
        c.train.next_actions = NextActions::Current;
    }),
    v("hmca-kv-embeddings", Algo::Hmca, |c| {
        c.train.attention_input = AttentionInput::Embeddings;
    }),
    v("hmca-auto-alpha", Algo::Hmca, |c| c.train.auto_alpha = true),
    v("hmca-polar", Algo::Hmca, |c| {
        c.scenario.uav.action_mapping = ActionMapping::Polar;
    }),
    v("hmca-cartesian", Algo::Hmca, |c| {
        c.scenario.uav.action_mapping = ActionMapping::Cartesian;
    }),
    v("masac-cartesian", Algo::Masac, |c| {
        c.scenario.uav.action_mapping = ActionMapping::Cartesian;
    }),
    v("hmca-3d-direction", Algo::Hmca, |c| {
        c.scenario.reward.direction_term = DirectionTerm::ThreeD;
    }),
    v("hmca-publish-1", Algo::Hmca, |c| c.train.publish_every = 1),
    v("hmca-bf16-emulated", Algo::Hmca, |c| {
        c.train.precision = Precision::Bf16Emulated;
    }),
    v("sal-bf16-emulated", Algo::Sal, |c| {
        c.train.precision = Precision::Bf16Emulated;
    }),
    v("hmca-bf16", Algo::Hmca, |c| {
        c.train.precision = Precision::Bf16;
    }),
    v("sal-bf16", Algo::Sal, |c| {
        c.train.precision = Precision::Bf16;
    }),
];

/// Guided exploration, the geofence and secrecy weighted 5×: round 7's best setting.
fn guided_geofence_secrecy5(c: &mut RunConfig) {
    c.train.guide_fraction = 0.3;
    c.scenario.uav.boundary = Boundary::Geofence;
    c.scenario.reward.secrecy_weight = 5.0;
}

/// Round 7's best setting with the velocity observation: the best learner's configuration.
fn guided_geofence_secrecy5_velocity(c: &mut RunConfig) {
    guided_geofence_secrecy5(c);
    c.scenario.observation.velocity = true;
}

/// Round 7's best setting with the velocity observation, but residual control on the
/// heuristic (scale β) in place of guided exploration.
fn residual_geofence_secrecy5_velocity(c: &mut RunConfig, beta: f64) {
    residual_secrecy5_velocity(c, beta);
    c.scenario.uav.boundary = Boundary::Geofence;
}

/// Each UAV charged its own propulsion energy (model §7), nothing else changed.
fn own_energy_propulsion(c: &mut RunConfig) {
    c.scenario.reward.energy_terms = EnergyTerms::Propulsion;
    c.scenario.reward.energy_credit = EnergyCredit::Own;
}

/// Energy weighted 8×, the reward charging propulsion power only (model §7).
fn energy8_propulsion(c: &mut RunConfig) {
    c.scenario.reward.energy_weight = 8.0;
    c.scenario.reward.energy_terms = EnergyTerms::Propulsion;
}

/// The same under the paper's boundary penalty.
fn residual_secrecy5_velocity(c: &mut RunConfig, beta: f64) {
    c.scenario.reward.secrecy_weight = 5.0;
    c.scenario.observation.velocity = true;
    c.scenario.uav.residual_scale = beta;
}

/// What each variant id changes, for `--help` and the notes.
pub const LEGEND: &str = "*-velocity: the state also holds each UAV's last velocity; \
hmca-secrecy10 / *-secrecy5: reward ε₁ = 10 / 5; *-residual / *-residual-half / \
*-residual-quarter / *-residual-tenth: the policy's actions are corrections on the \
heuristic's, scale β = 1 / 0.5 / 0.25 / 0.1 (no guidance); \
*-propulsion: the reward charges P(v̄)Δt only, not the kinetic and potential terms; *-own-energy: each UAV's reward pays its own energy instead of the swarm's mean; *-collision1: collision penalty η₂ = 1 instead of 5; *-progress: the directional incentive pays for horizontal distance gained towards the IRS \
(over v_max Δt) instead of the heading's cosine; *-centre: ζ₂ = 0.5 (the default until \
2026-12-22); *-guided: guided exploration (the heuristic flies a slot with \
probability 1 − ζ/0.3 during the first 30 % of training; *-guided-long: over all of it, 1 − ζ); *-geofence: the autopilot stops UAVs at the walls \
instead of the boundary penalty; *-energy2 / *-energy4 / *-energy8: reward ε₃ = 2 / 4 / 8; *-full-weight: I_m = min(1, x + 1) (an untrained policy radiates fully); *-no-gravity / *-gravity: \
gravity exploration off / on; hmca-next-current: soft-target next actions from the current \
actors; *-kv-embeddings: attention keys/values from the embeddings e_n (MAAC); \
hmca-auto-alpha: automatic entropy tuning; hmca-polar: polar action mapping; \
*-cartesian: the Cartesian action mapping (4 outputs; the default until 2026-12-21); \
hmca-3d-direction: 3-D heading incentive; hmca-publish-1: workers get weights after every \
update; *-bf16-emulated: the fused engine's large GEMMs in bf16 numerics (the learning-parity \
check of bf16 on a machine without AMX); *-bf16: on the machine's bf16 kernel (AMX or \
AVX-512-BF16; f32 without either); ALGO-lrX: learning rate X";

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

/// Every (name, config) the ablation trains, seed 0 (the caller varies the seed), keeping
/// only the variants named in `ctx.variants` when it is not empty.
pub fn configs(ctx: &Context) -> Vec<(String, RunConfig)> {
    all_configs(ctx)
        .into_iter()
        .filter(|(name, _)| ctx.variants.is_empty() || ctx.variants.iter().any(|v| v == name))
        .collect()
}

/// The names of every variant (for error messages).
pub fn names(ctx: &Context) -> Vec<String> {
    all_configs(ctx).into_iter().map(|(n, _)| n).collect()
}

fn all_configs(ctx: &Context) -> Vec<(String, RunConfig)> {
    let mut out: Vec<(String, RunConfig)> = SWITCHES
        .iter()
        .map(|var| {
            let mut c = ctx.config(var.algo, 0);
            (var.tweak)(&mut c);
            (var.name.to_string(), c)
        })
        .collect();
    for algo in LR_LEARNERS {
        for lr in LR_SWEEP.into_iter().filter(|&lr| lr != algo.default_lr()) {
            let mut c = ctx.config(algo, 0);
            c.train.lr = Some(lr);
            out.push((format!("{algo}-lr{lr:e}"), c));
        }
    }
    out
}

pub fn run(ctx: &Context) -> Result<Outputs> {
    let mut rows = Vec::new();
    for (name, cfg) in configs(ctx) {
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
    println!("{LEGEND}");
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
