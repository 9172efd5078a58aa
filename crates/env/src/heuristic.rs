//! The scripted controller (`heuristic`, docs/model.md §8): no learning, the yardstick a learner
//! must beat to be worth its compute.
//!
//! Every UAV radiates at full weight, flies at the power-minimising speed v_me towards the
//! IRS's horizontal bearing, and holds an altitude lane of its own near the bottom of the band
//! (lanes `lane_spacing` apart, so no two UAVs ever share a height once settled). Once within
//! one slot's flight of its target point — the IRS's bearing clamped to the box shrunk by
//! `margin` — it loiters at v_me back and forth along the wall instead of hovering: hovering
//! draws the most power of all (P(0) = 168.5 W against 126 W at v_me). A planned move that
//! would bring it within `separation` of another UAV's planned position is replaced by the
//! first safe one of: no climb, the reversed horizontal move, no horizontal move.
//!
//! It works from the positions alone, so it runs on the environment's state or on the
//! normalised observation a policy sees (`act_from_observation`).

use crate::config::{ActionMapping, ScenarioConfig};
use crate::math::{V3, norm, sub};
use crate::mobility::UavAction;
use crate::power::PowerModel;

/// The scripted controller's settings and the scenario numbers it needs.
#[derive(Debug, Clone)]
pub struct Heuristic {
    cfg: ScenarioConfig,
    /// Cruise speed: v_me (m/s).
    cruise: f64,
    /// Distance kept from the box's walls (m).
    pub margin: f64,
    /// Vertical distance between altitude lanes (m).
    pub lane_spacing: f64,
    /// Height of the lowest lane above H_min (m).
    pub lane_floor: f64,
    /// Smallest distance allowed between two planned positions (m).
    pub separation: f64,
    /// Scratch: positions decoded from an observation, and the slot's planned landings.
    positions: Vec<V3>,
    planned: Vec<V3>,
}

impl Heuristic {
    pub fn new(cfg: &ScenarioConfig) -> Self {
        let u = &cfg.uav;
        let band = (u.h_max - u.h_min).max(0.0);
        let floor = 2.0f64.min(0.25 * band);
        let lanes = cfg.num_uavs().saturating_sub(1).max(1) as f64;
        Self {
            cruise: PowerModel::new(&cfg.propulsion)
                .min_power_speed()
                .min(u.v_max),
            margin: 3.0f64.min(0.25 * (u.area_max - u.area_min)),
            lane_spacing: (2.0 * u.d_min).max(1.0).min((band - 2.0 * floor) / lanes),
            lane_floor: floor,
            separation: 2.0 * u.d_min,
            positions: Vec::with_capacity(cfg.num_uavs()),
            planned: Vec::with_capacity(cfg.num_uavs()),
            cfg: cfg.clone(),
        }
    }

    /// Actions (agents × `cfg.action_dim()` normalised values) for UAVs at `uavs`.
    pub fn act(&mut self, uavs: &[V3], out: &mut [f32]) {
        let mut planned = std::mem::take(&mut self.planned);
        planned.clear();
        for (m, &p) in uavs.iter().enumerate() {
            let wanted = self.plan(m, p);
            let safe = self
                .alternatives(wanted)
                .into_iter()
                .find(|a| self.clear_of(self.landing(p, a), &planned))
                .unwrap_or(UavAction {
                    speed: 0.0,
                    climb: 0.0,
                    ..wanted
                });
            planned.push(self.landing(p, &safe));
            let d = self.cfg.action_dim();
            write_normalised(&safe, &self.cfg, &mut out[m * d..(m + 1) * d]);
        }
        self.planned = planned;
    }

    /// The same from a normalised state (the layout of `Env::observe`).
    pub fn act_from_observation(&mut self, obs: &[f32], out: &mut [f32]) {
        let u = &self.cfg.uav;
        let denorm = |o: f32, lo: f64, hi: f64| lo + 0.5 * (f64::from(o) + 1.0) * (hi - lo);
        let mut uavs = std::mem::take(&mut self.positions);
        uavs.clear();
        uavs.extend(obs[..3 * self.cfg.num_uavs()].chunks_exact(3).map(|o| {
            [
                denorm(o[0], u.area_min, u.area_max),
                denorm(o[1], u.area_min, u.area_max),
                denorm(o[2], u.h_min, u.h_max),
            ]
        }));
        self.act(&uavs, out);
        self.positions = uavs;
    }

    /// The move UAV `m` at `p` wants: towards its target point, or along the wall once there.
    fn plan(&self, m: usize, p: V3) -> UavAction {
        let u = &self.cfg.uav;
        let dt = self.cfg.episode.dt;
        let lane = u.h_min + self.lane_floor + m as f64 * self.lane_spacing;
        let climb = ((lane.min(u.h_max) - p[2]) / dt).clamp(-u.l_max, u.l_max);
        let (target, tangent) = self.target_and_tangent();
        let to_target = [target[0] - p[0], target[1] - p[1]];
        let dist = to_target[0].hypot(to_target[1]);
        let reach = self.cruise * dt;
        let heading = if dist > reach {
            to_target[1].atan2(to_target[0])
        } else {
            // Loiter: along the wall, back towards the target point.
            let side = tangent[0] * to_target[0] + tangent[1] * to_target[1];
            let sign = if side < 0.0 { -1.0 } else { 1.0 };
            (sign * tangent[1]).atan2(sign * tangent[0])
        };
        let mut action = UavAction {
            weight: 1.0,
            speed: self.cruise,
            heading,
            climb,
        };
        // Never leave the margin box (near a corner the loiter line may run out).
        if !self.inside_margin(self.landing(p, &action)) {
            action.heading += std::f64::consts::PI;
            if !self.inside_margin(self.landing(p, &action)) {
                action.speed = 0.0;
            }
        }
        action
    }

    /// The target point (the IRS's bearing clamped into the margin box) and the loiter
    /// direction: perpendicular to the outward bearing from the target to the IRS.
    fn target_and_tangent(&self) -> ([f64; 2], [f64; 2]) {
        let u = &self.cfg.uav;
        let (lo, hi) = (u.area_min + self.margin, u.area_max - self.margin);
        let irs = self.cfg.irs.position;
        let target = [irs[0].clamp(lo, hi), irs[1].clamp(lo, hi)];
        let out = [irs[0] - target[0], irs[1] - target[1]];
        let r = out[0].hypot(out[1]);
        let normal = if r > 1e-9 {
            [out[0] / r, out[1] / r]
        } else {
            [1.0, 0.0]
        };
        (target, [-normal[1], normal[0]])
    }

    fn alternatives(&self, wanted: UavAction) -> [UavAction; 4] {
        let level = UavAction {
            climb: 0.0,
            ..wanted
        };
        let reversed = UavAction {
            heading: wanted.heading + std::f64::consts::PI,
            ..level
        };
        let still = UavAction {
            speed: 0.0,
            ..level
        };
        [wanted, level, reversed, still]
    }

    /// Where `a` takes a UAV at `p` after one slot (before any clipping).
    fn landing(&self, p: V3, a: &UavAction) -> V3 {
        let dt = self.cfg.episode.dt;
        [
            p[0] + a.speed * a.heading.cos() * dt,
            p[1] + a.speed * a.heading.sin() * dt,
            p[2] + a.climb * dt,
        ]
    }

    fn inside_margin(&self, q: V3) -> bool {
        let u = &self.cfg.uav;
        // Half a metre of slack: UAVs that started between the wall and the margin may still
        // move along it; only the box itself is a constraint.
        let (lo, hi) = (u.area_min + 0.5, u.area_max - 0.5);
        (lo..=hi).contains(&q[0]) && (lo..=hi).contains(&q[1])
    }

    fn clear_of(&self, q: V3, planned: &[V3]) -> bool {
        self.inside_box(q) && planned.iter().all(|&o| norm(sub(q, o)) >= self.separation)
    }

    fn inside_box(&self, q: V3) -> bool {
        let u = &self.cfg.uav;
        let inside = |v: f64, lo: f64, hi: f64| (lo..=hi).contains(&v);
        inside(q[0], u.area_min, u.area_max)
            && inside(q[1], u.area_min, u.area_max)
            && inside(q[2], u.h_min, u.h_max)
    }
}

/// The inverse of `UavAction::from_normalised` under the configured mapping.
pub fn write_normalised(a: &UavAction, cfg: &ScenarioConfig, out: &mut [f32]) {
    let u = &cfg.uav;
    let frac = if u.v_max > 0.0 {
        (a.speed / u.v_max).clamp(0.0, 1.0)
    } else {
        0.0
    };
    out[0] = u.weight_mapping.output(a.weight) as f32;
    match u.action_mapping {
        ActionMapping::Cartesian => {
            out[1] = (frac * a.heading.cos()) as f32;
            out[2] = (frac * a.heading.sin()) as f32;
        }
        ActionMapping::Polar => {
            let tau = std::f64::consts::TAU;
            out[1] = (2.0 * frac - 1.0) as f32;
            out[2] = (a.heading.rem_euclid(tau) / std::f64::consts::PI - 1.0) as f32;
        }
        ActionMapping::SpeedHeading => {
            out[1] = a.heading.cos() as f32;
            out[2] = a.heading.sin() as f32;
            out[4] = (2.0 * frac - 1.0) as f32;
        }
    }
    out[3] = if u.l_max > 0.0 {
        (a.climb / u.l_max).clamp(-1.0, 1.0) as f32
    } else {
        0.0
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::WeightMapping;
    use crate::mdp::Env;

    fn run(cfg: &ScenarioConfig, episodes: usize, seed: u64) -> (f64, u32, f64) {
        let mut h = Heuristic::new(cfg);
        let mut env = Env::new(cfg, seed, 0);
        let n = cfg.num_uavs();
        let mut obs = vec![0.0; cfg.state_dim()];
        let mut actions = vec![0.0; cfg.action_dim() * n];
        let mut rewards = vec![0.0; n];
        let (mut secrecy, mut violations, mut energy) = (0.0, 0, 0.0);
        for _ in 0..episodes {
            env.observe(&mut obs);
            loop {
                h.act_from_observation(&obs, &mut actions);
                let (_, done) = env.step(&actions, &mut rewards, &mut obs);
                if let Some(e) = done {
                    secrecy += e.secrecy_rate;
                    violations += e.violations;
                    energy += e.energy_j;
                    break;
                }
            }
        }
        let k = episodes as f64;
        (secrecy / k, violations, energy / k)
    }

    #[test]
    fn breaks_no_constraint_in_100_episodes_under_every_mapping() {
        for mapping in ActionMapping::ALL {
            let mut cfg = ScenarioConfig::default();
            cfg.uav.action_mapping = mapping;
            cfg.sll.fast.samples = 16;
            cfg.sll.fast.ascents = 1;
            let (_, violations, _) = run(&cfg, 100, 7);
            assert_eq!(violations, 0, "{mapping:?}");
        }
    }

    #[test]
    fn sixteen_uavs_break_no_constraint() {
        let mut cfg = ScenarioConfig::default();
        cfg.uav.count = 16;
        cfg.sll.fast.samples = 16;
        cfg.sll.fast.ascents = 1;
        assert_eq!(run(&cfg, 30, 3).1, 0);
    }

    #[test]
    fn cruises_rather_than_hovers() {
        let mut cfg = ScenarioConfig::default();
        cfg.sll.fast.samples = 16;
        cfg.sll.fast.ascents = 1;
        let (_, _, energy) = run(&cfg, 5, 11);
        let hover_all_episode = 8.0 * 100.0 * PowerModel::new(&cfg.propulsion).power(0.0);
        assert!(
            energy < 0.85 * hover_all_episode,
            "{energy} vs {hover_all_episode}"
        );
    }

    #[test]
    fn write_normalised_inverts_the_mapping() {
        let weights = [WeightMapping::Affine, WeightMapping::Saturating];
        for (mapping, weight) in ActionMapping::ALL
            .into_iter()
            .zip(weights.into_iter().cycle())
        {
            let mut cfg = ScenarioConfig::default();
            cfg.uav.action_mapping = mapping;
            cfg.uav.weight_mapping = weight;
            let a = UavAction {
                weight: 0.75,
                speed: 10.21,
                heading: 2.0,
                climb: -2.5,
            };
            let mut out = vec![0.0; cfg.action_dim()];
            write_normalised(&a, &cfg, &mut out);
            let back = UavAction::from_normalised(&out, &cfg.uav);
            assert!((back.weight - 0.75).abs() < 1e-6);
            assert!((back.speed - 10.21).abs() < 1e-5);
            assert!((back.heading - 2.0).abs() < 1e-6);
            assert!((back.climb + 2.5).abs() < 1e-6);
        }
    }
}
