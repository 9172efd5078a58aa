use super::*;
use crate::config::{ActionMapping, FadingMode};

/// A scenario whose actions are (I, u_x, u_y, l): the tests below write actions in the
/// Cartesian mapping's coordinates (zeros hover).
fn cartesian() -> ScenarioConfig {
    let mut cfg = ScenarioConfig::default();
    cfg.uav.action_mapping = ActionMapping::Cartesian;
    cfg
}

fn env_with(positions: &[V3]) -> Env {
    let mut cfg = cartesian();
    cfg.uav.count = positions.len();
    let mut env = Env::new(&cfg, 3, 0);
    env.uavs.copy_from_slice(positions);
    env
}

/// Action (I, u_x, u_y, l) in normalised Cartesian coordinates that hovers with full weight.
const HOVER: [f32; 4] = [1.0, 0.0, 0.0, 0.0];

#[test]
fn penalties_replace_the_reward_of_offenders() {
    // UAV 0 flies east out of the box, UAVs 1 and 2 hover 0.3 m apart, UAV 3 is fine.
    let mut env = env_with(&[
        [99.0, 50.0, 85.0],
        [20.0, 20.0, 80.0],
        [20.3, 20.0, 80.0],
        [60.0, 70.0, 90.0],
    ]);
    let mut actions = HOVER.repeat(4);
    actions[1] = 1.0; // full speed, heading φ = 0 (east)
    let mut rewards = vec![0.0; 4];
    let mut obs = vec![0.0; env.cfg.state_dim()];
    let (m, _) = env.step(&actions, &mut rewards, &mut obs);
    assert_eq!((m.boundary_violations, m.collisions), (1, 1));
    assert_eq!(env.uavs[0][0], 100.0);
    assert_eq!(rewards[0], -5.0);
    assert_eq!(rewards[1], -5.0);
    assert_eq!(rewards[2], -5.0);
    assert!(rewards[3] > -5.0 && rewards[3] != 0.0);
    let mean = rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / 4.0;
    assert!((m.mean_reward - mean).abs() < 1e-5);
}

#[test]
fn a_geofence_stops_a_uav_at_the_wall_without_a_violation() {
    // UAV 0 flies diagonally north-east into the east wall; UAV 1 hovers far away.
    let start = [[99.0, 50.0, 85.0], [20.0, 20.0, 80.0]];
    let mut penalised = env_with(&start);
    let mut fenced = env_with(&start);
    fenced.cfg.uav.boundary = Boundary::Geofence;
    let mut actions = HOVER.repeat(2);
    actions[1] = std::f32::consts::FRAC_1_SQRT_2; // u = (1, 1)/√2: 20 m/s at φ = 45°
    actions[2] = std::f32::consts::FRAC_1_SQRT_2;
    let mut rewards = [vec![0.0; 2], vec![0.0; 2]];
    let mut obs = vec![0.0; fenced.cfg.state_dim()];
    let (p, _) = penalised.step(&actions, &mut rewards[0], &mut obs);
    let (f, _) = fenced.step(&actions, &mut rewards[1], &mut obs);
    // Both end at the wall, having slid north by the same amount.
    assert_eq!(penalised.uavs[0], fenced.uavs[0]);
    assert_eq!(fenced.uavs[0][0], 100.0);
    let slid = 50.0 + 20.0 * std::f64::consts::FRAC_1_SQRT_2; // f32 actions: ‖u‖ ≈ 1
    assert!((fenced.uavs[0][1] - slid).abs() < 1e-4);
    // Only the penalty form flags it; the geofenced UAV gets the shared reward like UAV 1.
    assert_eq!((p.boundary_violations, f.boundary_violations), (1, 0));
    assert_eq!(rewards[0][0], -5.0);
    assert!(rewards[1][0] > -5.0 && rewards[1][0] != 0.0);
    // The energy is that of the move flown, the same under both.
    assert_eq!(p.energy_j, f.energy_j);
}

#[test]
fn heading_cosine_is_horizontal_by_default() {
    let irs = [110.0, 50.0, 20.0];
    let from = [50.0, 50.0, 80.0];
    // Level flight straight at the IRS's bearing: 1 horizontally, cos(atan(60/60)) in 3-D.
    let level = [60.0, 50.0, 80.0];
    let h = heading_cosine(irs, from, level, DirectionTerm::Horizontal);
    let d3 = heading_cosine(irs, from, level, DirectionTerm::ThreeD);
    assert!((h - 1.0).abs() < 1e-12);
    assert!((d3 - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
    // Pure descent earns nothing horizontally; in 3-D it pays.
    let down = [50.0, 50.0, 75.0];
    assert_eq!(
        heading_cosine(irs, from, down, DirectionTerm::Horizontal),
        0.0
    );
    assert!(heading_cosine(irs, from, down, DirectionTerm::ThreeD) > 0.7);
    assert_eq!(heading_cosine(irs, from, from, DirectionTerm::ThreeD), 0.0);
}

#[test]
fn the_progress_term_pays_for_distance_gained_not_for_heading() {
    let irs = [110.0, 50.0, 20.0];
    let from = [50.0, 50.0, 80.0];
    let progress = |to: V3| direction_incentive(irs, from, to, DirectionTerm::Progress, 20.0);
    // A full slot's flight straight at the IRS earns 1, half of it 0.5, away from it −1.
    assert!((progress([70.0, 50.0, 80.0]) - 1.0).abs() < 1e-12);
    assert!((progress([60.0, 50.0, 80.0]) - 0.5).abs() < 1e-12);
    assert!((progress([30.0, 50.0, 80.0]) + 1.0).abs() < 1e-12);
    // Creeping towards it earns almost nothing where the cosine pays in full; climbing nothing.
    let creep = [50.01, 50.0, 80.0];
    assert!(progress(creep) < 1e-3);
    assert_eq!(
        direction_incentive(irs, from, creep, DirectionTerm::Horizontal, 20.0),
        1.0
    );
    assert_eq!(progress([50.0, 50.0, 90.0]), 0.0);
    // Along a circle round the IRS's foot point: no progress.
    let r = 60.0f64;
    let on_circle = [110.0 - r * 0.1f64.cos(), 50.0 + r * 0.1f64.sin(), 80.0];
    assert!(progress(on_circle).abs() < 1e-12);
}

#[test]
fn velocity_observation_appends_the_last_displacement() {
    let mut cfg = cartesian();
    cfg.uav.count = 2;
    cfg.observation.velocity = true;
    let mut env = Env::new(&cfg, 3, 0);
    env.uavs
        .copy_from_slice(&[[20.0, 20.0, 80.0], [60.0, 70.0, 90.0]]);
    assert_eq!(cfg.state_dim(), 3 * 2 + 2 + 2 + 3 * 2);
    let mut obs = vec![9.0; cfg.state_dim()];
    env.observe(&mut obs);
    assert!(obs[10..].iter().all(|&v| v == 0.0), "at rest after reset");
    // UAV 0 flies east at 10 m/s and climbs at 2.5 m/s; UAV 1 hovers.
    let actions = [1.0, 0.5, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0];
    let mut rewards = vec![0.0; 2];
    env.step(&actions, &mut rewards, &mut obs);
    assert_eq!(&obs[10..], &[0.5, 0.0, 0.5, 0.0, 0.0, 0.0]);
}

#[test]
fn hovering_costs_hover_energy() {
    let mut env = env_with(&[[20.0, 20.0, 80.0], [60.0, 70.0, 90.0]]);
    let mut rewards = vec![0.0; 2];
    let mut obs = vec![0.0; env.cfg.state_dim()];
    let (m, _) = env.step(&HOVER.repeat(2), &mut rewards, &mut obs);
    assert!((m.energy_j - 2.0 * env.hover_power).abs() < 1e-9);
    assert_eq!((m.boundary_violations, m.collisions), (0, 0));
}

/// An Env over `positions` with `edit` applied to its scenario, fading draws included.
fn env_for(positions: &[V3], edit: impl FnOnce(&mut ScenarioConfig)) -> Env {
    let mut cfg = ScenarioConfig::default();
    cfg.uav.count = positions.len();
    edit(&mut cfg);
    let mut env = Env::new(&cfg, 3, 0);
    env.uavs.copy_from_slice(positions);
    env
}

/// One slot's rates for the current positions (no motion, so no action mapping involved).
fn rates_now(env: &mut Env) -> SecrecyRates {
    let (uavs, weights, target, k) = (&env.uavs, &env.weights, env.irs.position, env.params.k);
    env.scratch.vaa.update(uavs, weights, target, k).unwrap();
    env.link_rates()
}

const SWARM: [V3; 4] = [
    [20.0, 20.0, 80.0],
    [60.0, 70.0, 90.0],
    [40.0, 55.0, 85.0],
    [75.0, 30.0, 78.0],
];

#[test]
fn blocked_direct_link_leaves_the_cascade_only() {
    // One UAV, a 1 x 2 IRS, mean fading, geometric phases: every cascaded path arrives in
    // phase, so G_U = (N_S sqrt(ρ d_AR^−α_AR) sqrt(ρ d_RU^−α_r) sqrt(β/(1+β)))² / 1 (D_int
    // = 4π for one radiator cancels the 4π of Eq. (9)).
    let p = [[30.0, 40.0, 85.0]];
    let tiny = |c: &mut ScenarioConfig| {
        c.irs.rows = 1;
        c.irs.cols = 2;
        c.radio.fading = FadingMode::Mean;
    };
    let mut env = env_for(&p, |c| {
        tiny(c);
        c.radio.direct_link = DirectLink::Blocked;
    });
    let r = rates_now(&mut env);
    let pr = &env.params;
    let (d_ar, d_ru) = (
        norm(sub(p[0], env.irs.position)),
        norm(sub(env.user.position(), env.irs.position)),
    );
    let amp = 2.0
        * (pr.rho * d_ar.powf(-pr.alpha_ar)).sqrt()
        * (pr.rho * d_ru.powf(-pr.alpha_r)).sqrt()
        * (pr.beta / (1.0 + pr.beta)).sqrt();
    let expected = pr.rate(amp * amp);
    assert!(
        (r.rate_user - expected).abs() < 1e-9 * expected,
        "{} vs {expected}",
        r.rate_user
    );
    // With the direct path the rate differs; csi on the blocked link matches geometric
    // (no direct path to align to, no scatter in the mean mode).
    let mut open = env_for(&p, tiny);
    assert!((rates_now(&mut open).rate_user - expected).abs() > 1e-6 * expected);
    let mut csi = env_for(&p, |c| {
        tiny(c);
        c.radio.direct_link = DirectLink::Blocked;
        c.irs.policy = IrsPolicyKind::Csi;
    });
    let rc = rates_now(&mut csi).rate_user;
    assert!(
        (rc - expected).abs() < 1e-9 * expected,
        "{rc} vs {expected}"
    );
}

#[test]
fn perfect_csi_estimate_reproduces_full_csi_bit_for_bit() {
    for bits in [0, 2] {
        let mut env = env_for(&SWARM, |c| {
            c.irs.policy = IrsPolicyKind::Csi;
            c.irs.phase_bits = bits;
        });
        for slot in 0..5 {
            env.slot = slot;
            let r = rates_now(&mut env);
            let s = &env.scratch;
            let mut phases = vec![0.0; s.phases.len()];
            irs::csi_discrete(&s.channels, 0, bits, &mut phases);
            assert_eq!(phases, s.phases);
            let p = &env.params;
            let d_int = s.vaa.directivity_integral();
            let user = p.rate(s.channels.gain(0, &phases, p.eta, d_int));
            assert_eq!(user.to_bits(), r.rate_user.to_bits());
        }
    }
}

#[test]
fn csi_estimation_error_lowers_the_rate() {
    let mut perfect = env_for(&SWARM, |c| c.irs.policy = IrsPolicyKind::Csi);
    let mut noisy = env_for(&SWARM, |c| {
        c.irs.policy = IrsPolicyKind::Csi;
        c.irs.csi_error_variance = 1.0;
    });
    let (mut sum_p, mut sum_n) = (0.0, 0.0);
    for slot in 0..100 {
        perfect.slot = slot;
        noisy.slot = slot;
        let (rp, rn) = (rates_now(&mut perfect), rates_now(&mut noisy));
        // Same fading draws (the errors have their own stream); co-phasing with the true
        // channel is optimal, so the noisy estimate can only lose.
        assert_eq!(
            perfect.scratch.channels.direct(0),
            noisy.scratch.channels.direct(0)
        );
        assert!(rn.rate_user <= rp.rate_user * (1.0 + 1e-12));
        sum_p += rp.rate_user;
        sum_n += rn.rate_user;
    }
    assert!(sum_n < 0.95 * sum_p, "noisy {sum_n} vs perfect {sum_p}");
}

#[test]
fn delayed_csi_uses_the_channel_of_d_slots_ago() {
    let mut env = env_for(&SWARM, |c| {
        c.irs.policy = IrsPolicyKind::Csi;
        c.irs.csi_delay_slots = 2;
    });
    let mut seen: Vec<Channels> = Vec::new();
    for episode in 0..2u64 {
        env.episode = episode;
        seen.clear();
        for slot in 0..6 {
            env.slot = slot;
            rates_now(&mut env);
            seen.push(env.scratch.channels.clone());
            // Slots 0 and 1 have no channel two slots back: the episode's first stands in.
            let source = &seen[slot.saturating_sub(2)];
            let mut phases = vec![0.0; env.scratch.phases.len()];
            irs::csi_continuous(source, 0, &mut phases);
            assert_eq!(phases, env.scratch.phases, "episode {episode} slot {slot}");
        }
    }
}

#[test]
fn silent_swarm_gets_no_rate() {
    let mut env = env_with(&[[20.0, 20.0, 80.0], [60.0, 70.0, 90.0]]);
    let mut rewards = vec![0.0; 2];
    let mut obs = vec![0.0; env.cfg.state_dim()];
    let silent = [-1.0, 0.0, 0.0, 0.0].repeat(2);
    let (m, _) = env.step(&silent, &mut rewards, &mut obs);
    assert_eq!((m.rate_user, m.max_sll), (0.0, 1.0));
}

#[test]
fn a_zero_residual_flies_the_heuristic_and_others_shift_it() {
    let mut plain_cfg = ScenarioConfig::default();
    plain_cfg.uav.boundary = Boundary::Geofence;
    let mut residual_cfg = plain_cfg.clone();
    residual_cfg.uav.residual_scale = 1.0;
    let (mut plain, mut residual) = (Env::new(&plain_cfg, 5, 0), Env::new(&residual_cfg, 5, 0));
    let mut heuristic = Heuristic::new(&plain_cfg);
    let n = plain_cfg.num_uavs() * plain_cfg.action_dim();
    let (mut scripted, zeros) = (vec![0.0; n], vec![0.0; n]);
    let mut rewards = [
        vec![0.0; plain_cfg.num_uavs()],
        vec![0.0; plain_cfg.num_uavs()],
    ];
    let mut obs = [
        vec![0.0; plain_cfg.state_dim()],
        vec![0.0; plain_cfg.state_dim()],
    ];
    for _ in 0..10 {
        heuristic.act(plain.uav_positions(), &mut scripted);
        let (p, _) = plain.step(&scripted, &mut rewards[0], &mut obs[0]);
        let (r, _) = residual.step(&zeros, &mut rewards[1], &mut obs[1]);
        assert_eq!(plain.uav_positions(), residual.uav_positions());
        assert_eq!(
            (p.energy_j, &rewards[0], &obs[0]),
            (r.energy_j, &rewards[1], &obs[1])
        );
    }
    // a = −1 on the weight output with β = 1 moves the heuristic's output 1 (I = 1) to 0:
    // I = 0.5 under the affine weight mapping.
    let mut silence = zeros.clone();
    for chunk in silence.chunks_exact_mut(residual_cfg.action_dim()) {
        chunk[0] = -1.0;
    }
    residual.step(&silence, &mut rewards[1], &mut obs[1]);
    assert!(residual.uav_weights().iter().all(|&w| w == 0.5));
}

#[test]
fn own_energy_credit_keeps_the_mean_reward_and_charges_each_uav_its_own() {
    let start = [[20.0, 20.0, 80.0], [60.0, 70.0, 90.0], [40.0, 40.0, 85.0]];
    let mut shared = env_with(&start);
    let mut own = env_with(&start);
    own.cfg.reward.energy_credit = EnergyCredit::Own;
    // UAV 0 cruises east at v_max/2, the others hover (the most expensive way to stay up).
    let mut actions = HOVER.repeat(3);
    actions[1] = 0.5;
    let mut rewards = [vec![0.0; 3], vec![0.0; 3]];
    let mut obs = vec![0.0; shared.cfg.state_dim()];
    // Slot 1 includes the cruiser's acceleration (½ m v²); slot 2 is steady flight.
    for _ in 0..2 {
        let (s, _) = shared.step(&actions, &mut rewards[0], &mut obs);
        let (o, _) = own.step(&actions, &mut rewards[1], &mut obs);
        assert_eq!((s.boundary_violations + s.collisions, o.collisions), (0, 0));
        assert!((s.mean_reward - o.mean_reward).abs() < 1e-6);
        // Each UAV's difference is ε₃ (mean E − E_m) / (P(0) Δt).
        let unit = shared.hover_power * shared.cfg.episode.dt;
        let energies = own.scratch.energy.clone();
        let mean = energies.iter().sum::<f64>() / 3.0;
        for m in 0..3 {
            let expected = (mean - energies[m]) / unit;
            let got = f64::from(rewards[1][m] - rewards[0][m]);
            assert!(
                (got - expected).abs() < 1e-5,
                "UAV {m}: {got} vs {expected}"
            );
        }
    }
    // Cruising at 10 m/s draws less than hovering: under its own credit the cruiser gains.
    assert!(rewards[1][0] > rewards[0][0]);
}

#[test]
fn propulsion_only_energy_terms_leave_the_kinetic_term_out_of_the_reward_only() {
    let start = [[20.0, 20.0, 80.0], [60.0, 70.0, 90.0]];
    let mut full = env_with(&start);
    let mut propulsion = env_with(&start);
    propulsion.cfg.reward.energy_terms = EnergyTerms::Propulsion;
    // UAV 0 accelerates from rest to 10 m/s east and climbs 2 m; UAV 1 hovers.
    let mut actions = HOVER.repeat(2);
    actions[1] = 0.5;
    actions[3] = 0.4;
    let mut rewards = [vec![0.0; 2], vec![0.0; 2]];
    let mut obs = vec![0.0; full.cfg.state_dim()];
    let (f, _) = full.step(&actions, &mut rewards[0], &mut obs);
    let (p, _) = propulsion.step(&actions, &mut rewards[1], &mut obs);
    assert_eq!(f.energy_j, p.energy_j, "the metric is Eq. (19) either way");
    let c = &full.cfg.propulsion;
    let moved = norm(sub(full.uavs[0], start[0]));
    let kinetic_and_potential = 0.5 * c.mass_kg * moved * moved + c.mass_kg * c.gravity * 2.0;
    let unit = 2.0 * full.hover_power * full.cfg.episode.dt;
    let expected = full.cfg.reward.energy_weight * kinetic_and_potential / unit;
    for m in 0..2 {
        let got = f64::from(rewards[1][m] - rewards[0][m]);
        assert!(
            (got - expected).abs() < 1e-5,
            "UAV {m}: {got} vs {expected}"
        );
    }
}
