//! UAV motion with box clipping and collision flags (docs/model.md §5), and Gauss-Markov ground
//! mobility with reflection at the region boundary (docs/model.md §6).

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::{ActionMapping, GroundConfig, UavConfig};
use crate::math::{V3, norm, sub};

/// One UAV's physical action for a slot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UavAction {
    /// Excitation weight I ∈ [0, 1].
    pub weight: f64,
    /// Horizontal speed v ∈ [0, v_max].
    pub speed: f64,
    /// Heading φ ∈ [0, 2π).
    pub heading: f64,
    /// Vertical speed l ∈ [−l_max, l_max].
    pub climb: f64,
}

impl UavAction {
    /// Map a normalised action (I, h_1, h_2, l) ∈ [−1, 1]⁴, or (I, h_1, h_2, l, a_v) ∈ [−1, 1]⁵
    /// under the speed-heading mapping (clamped), onto the physical ranges. I and l map
    /// affinely; (h_1, h_2) (and a_v) map onto the horizontal velocity by `uav.action_mapping`
    /// (docs/model.md §5).
    pub(crate) fn from_normalised(a: &[f32], uav: &UavConfig) -> Self {
        let c = |x: f32| f64::from(x).clamp(-1.0, 1.0);
        let (speed, heading) = match uav.action_mapping {
            ActionMapping::Cartesian => {
                let (ux, uy) = (c(a[1]), c(a[2]));
                let r = ux.hypot(uy);
                let heading = if r > 0.0 { uy.atan2(ux) } else { 0.0 };
                (r.min(1.0) * uav.v_max, heading)
            }
            ActionMapping::Polar => (
                0.5 * (c(a[1]) + 1.0) * uav.v_max,
                (c(a[2]) + 1.0) * std::f64::consts::PI,
            ),
            ActionMapping::SpeedHeading => {
                let (hx, hy) = (c(a[1]), c(a[2]));
                let heading = if hx != 0.0 || hy != 0.0 {
                    hy.atan2(hx)
                } else {
                    0.0
                };
                (0.5 * (c(a[4]) + 1.0) * uav.v_max, heading)
            }
        };
        Self {
            weight: uav.weight_mapping.weight(f64::from(a[0])),
            speed,
            heading,
            climb: c(a[3]) * uav.l_max,
        }
    }
}

/// Rewrite the horizontal coordinates of one normalised action so that it asks for speed `v`
/// (clamped to [0, v_max]) with the heading it already had. Under the Cartesian mapping an
/// action with u = 0 has no heading and takes `fallback_heading`; the result lies in [−1, 1].
pub(crate) fn set_speed(a: &mut [f32], v: f64, fallback_heading: f64, uav: &UavConfig) {
    let frac = if uav.v_max > 0.0 {
        (v / uav.v_max).clamp(0.0, 1.0)
    } else {
        0.0
    };
    match uav.action_mapping {
        ActionMapping::Cartesian => {
            let current = UavAction::from_normalised(a, uav);
            let heading = if a[1] == 0.0 && a[2] == 0.0 {
                fallback_heading
            } else {
                current.heading
            };
            a[1] = (frac * heading.cos()) as f32;
            a[2] = (frac * heading.sin()) as f32;
        }
        ActionMapping::Polar => a[1] = (2.0 * frac - 1.0) as f32,
        ActionMapping::SpeedHeading => a[4] = (2.0 * frac - 1.0) as f32,
    }
}

/// Move one UAV for Δt (Eq. (15)) and clip it to the flyable box. Returns the new position
/// and whether clipping happened (Z¹_m).
pub(crate) fn move_uav(p: V3, a: &UavAction, uav: &UavConfig, dt: f64) -> (V3, bool) {
    let target = [
        p[0] + a.speed * a.heading.cos() * dt,
        p[1] + a.speed * a.heading.sin() * dt,
        p[2] + a.climb * dt,
    ];
    let clipped = [
        target[0].clamp(uav.area_min, uav.area_max),
        target[1].clamp(uav.area_min, uav.area_max),
        target[2].clamp(uav.h_min, uav.h_max),
    ];
    (clipped, clipped != target)
}

/// Z²: count pairs closer than D_min, and set `flags[m]` to the number of close neighbours.
pub(crate) fn collision_pairs(positions: &[V3], d_min: f64, flags: &mut [u32]) -> u32 {
    flags.iter_mut().for_each(|f| *f = 0);
    let mut pairs = 0;
    for a in 0..positions.len() {
        for b in a + 1..positions.len() {
            if norm(sub(positions[a], positions[b])) < d_min {
                flags[a] += 1;
                flags[b] += 1;
                pairs += 1;
            }
        }
    }
    pairs
}

/// Uniform positions in the flyable box, redrawn until all pairs are ≥ D_min apart.
pub(crate) fn sample_start<R: Rng + ?Sized>(uav: &UavConfig, rng: &mut R, out: &mut Vec<V3>) {
    out.clear();
    let mut attempts = 0;
    while out.len() < uav.count {
        let p = [
            rng.random_range(uav.area_min..=uav.area_max),
            rng.random_range(uav.area_min..=uav.area_max),
            rng.random_range(uav.h_min..=uav.h_max),
        ];
        attempts += 1;
        // Validation guarantees the box has room; the attempt cap only avoids an endless loop.
        if attempts > uav.start_attempts || out.iter().all(|q| norm(sub(p, *q)) >= uav.d_min) {
            out.push(p);
        }
    }
}

/// A ground node (user or eavesdropper) under Gauss-Markov mobility.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GroundNode {
    pub x: f64,
    pub y: f64,
    pub speed: f64,
    pub heading: f64,
    pub mean_heading: f64,
}

impl GroundNode {
    /// Start at `xy` with the mean speed and a uniform initial (and mean) heading.
    pub fn start<R: Rng + ?Sized>(xy: [f64; 2], g: &GroundConfig, rng: &mut R) -> Self {
        let h = rng.random_range(0.0..2.0 * std::f64::consts::PI);
        Self {
            x: xy[0],
            y: xy[1],
            speed: g.mean_speed,
            heading: h,
            mean_heading: h,
        }
    }

    pub fn position(&self) -> V3 {
        [self.x, self.y, 0.0]
    }

    /// One slot: update speed and heading, move, reflect at the boundary.
    pub fn step<R: Rng + ?Sized>(&mut self, g: &GroundConfig, dt: f64, rng: &mut R) {
        let k = g.kappa;
        let memory = (1.0 - k * k).max(0.0).sqrt();
        let xi: f64 = StandardNormal.sample(rng);
        let xi2: f64 = StandardNormal.sample(rng);
        self.speed = k * self.speed + (1.0 - k) * g.mean_speed + memory * g.sigma_speed * xi;
        self.heading =
            k * self.heading + (1.0 - k) * self.mean_heading + memory * g.sigma_heading * xi2;
        // The Gauss-Markov speed can dip below zero; a node does not walk backwards, so the
        // displacement uses max(speed, 0) while the process keeps its own state.
        let s = self.speed.max(0.0);
        self.x += s * dt * self.heading.cos();
        self.y += s * dt * self.heading.sin();
        self.reflect(g);
    }

    /// Mirror a node that left the region back inside, mirroring its headings too.
    fn reflect(&mut self, g: &GroundConfig) {
        use std::f64::consts::PI;
        for _ in 0..4 {
            if self.x < g.x_min || self.x > g.x_max {
                self.x = if self.x < g.x_min {
                    2.0 * g.x_min - self.x
                } else {
                    2.0 * g.x_max - self.x
                };
                self.heading = PI - self.heading;
                self.mean_heading = PI - self.mean_heading;
            } else if self.y < g.y_min || self.y > g.y_max {
                self.y = if self.y < g.y_min {
                    2.0 * g.y_min - self.y
                } else {
                    2.0 * g.y_max - self.y
                };
                self.heading = -self.heading;
                self.mean_heading = -self.mean_heading;
            } else {
                return;
            }
        }
        // A step longer than the region itself: clamp as a last resort.
        self.x = self.x.clamp(g.x_min, g.x_max);
        self.y = self.y.clamp(g.y_min, g.y_max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn clipping_flags_and_keeps_in_box() {
        let uav = UavConfig::default();
        let a = UavAction {
            weight: 1.0,
            speed: 20.0,
            heading: 0.0,
            climb: 5.0,
        };
        let (p, clipped) = move_uav([95.0, 50.0, 80.0], &a, &uav, 1.0);
        assert!(clipped);
        assert_eq!(p, [100.0, 50.0, 85.0]);
        let (p, clipped) = move_uav([50.0, 50.0, 80.0], &a, &uav, 1.0);
        assert!(!clipped);
        assert_eq!(p, [70.0, 50.0, 85.0]);
        let down = UavAction { climb: -5.0, ..a };
        let (p, clipped) = move_uav([50.0, 50.0, 77.0], &down, &uav, 1.0);
        assert!(clipped && p[2] == 75.0);
    }

    #[test]
    fn collisions_count_pairs() {
        let p = vec![
            [0.0, 0.0, 80.0],
            [0.3, 0.0, 80.0],
            [0.0, 0.3, 80.0],
            [10.0, 0.0, 80.0],
        ];
        let mut flags = vec![0; 4];
        assert_eq!(collision_pairs(&p, 0.5, &mut flags), 3);
        assert_eq!(flags, vec![2, 2, 2, 0]);
    }

    #[test]
    fn cartesian_mapping_hovers_at_zero_and_saturates_at_v_max() {
        let uav = UavConfig {
            action_mapping: ActionMapping::Cartesian,
            ..UavConfig::default()
        };
        let hover = UavAction::from_normalised(&[1.0, 0.0, 0.0, 0.0], &uav);
        assert_eq!((hover.weight, hover.speed, hover.climb), (1.0, 0.0, 0.0));
        let east = UavAction::from_normalised(&[0.0, 0.5, 0.0, 0.0], &uav);
        assert_eq!((east.speed, east.heading), (10.0, 0.0));
        let corner = UavAction::from_normalised(&[0.0, -1.0, -1.0, 0.0], &uav);
        assert_eq!(corner.speed, 20.0);
        assert!((corner.heading + 0.75 * std::f64::consts::PI).abs() < 1e-12);
        // Both mappings reach every heading at every speed: the same action set.
        let north = UavAction::from_normalised(&[0.0, 0.0, 0.25, 0.0], &uav);
        assert!((north.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(north.speed, 5.0);
    }

    #[test]
    fn set_speed_keeps_heading_and_uses_fallback_at_rest() {
        let uav = UavConfig {
            action_mapping: ActionMapping::Cartesian,
            ..UavConfig::default()
        };
        let mut a = [1.0, 0.3, 0.4, 0.0];
        set_speed(&mut a, 10.0, 0.0, &uav);
        let m = UavAction::from_normalised(&a, &uav);
        assert!((m.speed - 10.0).abs() < 1e-5 && (m.heading - 0.4f64.atan2(0.3)).abs() < 1e-6);
        let mut rest = [1.0, 0.0, 0.0, 0.0];
        set_speed(&mut rest, 4.0, std::f64::consts::PI, &uav);
        let m = UavAction::from_normalised(&rest, &uav);
        assert!(
            (m.speed - 4.0).abs() < 1e-5 && (m.heading.abs() - std::f64::consts::PI).abs() < 1e-6
        );
    }

    #[test]
    fn speed_heading_mapping_takes_speed_from_the_fifth_output_and_heading_as_a_direction() {
        let uav = UavConfig {
            action_mapping: ActionMapping::SpeedHeading,
            ..UavConfig::default()
        };
        // The untrained mean (all outputs 0) flies at v_max / 2 towards φ = 0, not a hover.
        let rest = UavAction::from_normalised(&[0.0; 5], &uav);
        assert_eq!(
            (rest.weight, rest.speed, rest.heading, rest.climb),
            (0.5, 10.0, 0.0, 0.0)
        );
        // The heading is the direction of (h_1, h_2), whatever its length.
        let a = UavAction::from_normalised(&[1.0, -0.02, 0.02, 1.0, 1.0], &uav);
        assert!((a.heading - 0.75 * std::f64::consts::PI).abs() < 1e-9);
        assert_eq!((a.weight, a.speed, a.climb), (1.0, 20.0, 5.0));
        let mut b = [0.0, 0.3, 0.4, 0.0, -1.0];
        set_speed(&mut b, 10.21, 2.0, &uav);
        let m = UavAction::from_normalised(&b, &uav);
        assert!((m.speed - 10.21).abs() < 1e-5 && (m.heading - 0.4f64.atan2(0.3)).abs() < 1e-6);
    }

    #[test]
    fn polar_mapping_maps_onto_ranges() {
        let uav = UavConfig {
            action_mapping: ActionMapping::Polar,
            ..UavConfig::default()
        };
        let a = UavAction::from_normalised(&[-1.0, 1.0, 0.0, -1.0], &uav);
        assert_eq!((a.weight, a.speed, a.climb), (0.0, 20.0, -5.0));
        assert!((a.heading - std::f64::consts::PI).abs() < 1e-12);
        let clamped = UavAction::from_normalised(&[3.0, -7.0, 1.0, 2.0], &uav);
        assert_eq!(
            (clamped.weight, clamped.speed, clamped.climb),
            (1.0, 0.0, 5.0)
        );
    }

    #[test]
    fn start_respects_separation() {
        let uav = UavConfig {
            count: 16,
            ..UavConfig::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut out = Vec::new();
        sample_start(&uav, &mut rng, &mut out);
        assert_eq!(out.len(), 16);
        for a in 0..16 {
            for b in a + 1..16 {
                assert!(norm(sub(out[a], out[b])) >= uav.d_min);
            }
        }
    }

    #[test]
    fn ground_nodes_stay_in_region() {
        let g = GroundConfig {
            mean_speed: 4.0,
            sigma_speed: 3.0,
            ..GroundConfig::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut n = GroundNode::start([112.0, 22.0], &g, &mut rng);
        for _ in 0..20_000 {
            n.step(&g, 1.0, &mut rng);
            assert!((g.x_min..=g.x_max).contains(&n.x) && (g.y_min..=g.y_max).contains(&n.y));
        }
    }
}
