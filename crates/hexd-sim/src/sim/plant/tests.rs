use super::*;
use hexd_core::config::TerrainSpec;

/// Sit → stand (1.5 s) → hold (0.5 s) → ease into the tripod start (0.5 s) → walk (1 s
/// period).
fn stand_then_walk_angles(t: f64, sit: f64) -> [f64; LEG_COUNT] {
    if t < 1.5 {
        [sit * (1.0 - t / 1.5); LEG_COUNT]
    } else if t < 2.0 {
        [0.0; LEG_COUNT]
    } else if t < 2.5 {
        let a = tripod_clock_angles(0.0, 1.0, 0.7);
        let f = (t - 2.0) / 0.5;
        a.map(|x| x * f)
    } else {
        tripod_clock_angles(t - 2.5, 1.0, 0.7)
    }
}

fn cfg_for(terrain: &str) -> Config {
    let mut cfg = Config::default();
    cfg.sim.terrain = terrain.into();
    cfg
}

fn plant(terrain: &str) -> Plant {
    let cfg = cfg_for(terrain);
    let t = Terrain::new(&TerrainSpec::parse(terrain).unwrap(), &cfg.sim);
    Plant::new(&cfg, t)
}

fn mg() -> f64 {
    let c = Config::default();
    c.robot.mass_kg * c.robot.gravity_m_s2
}

/// Ramp all legs from sitting to `target` over 1.5 s at 1 kHz, then hold 0.5 s.
fn stand_up(p: &mut Plant, target: f64) {
    let sit = Config::default().sit.angle_rad;
    for i in 0..1500 {
        let a = sit + (target - sit) * (i as f64 + 1.0) / 1500.0;
        p.step(&[a; LEG_COUNT], 1e-3);
    }
    for _ in 0..500 {
        p.step(&[target; LEG_COUNT], 1e-3);
    }
}

#[test]
fn sitting_belly_carries_the_weight() {
    let p = plant("flat");
    let s = p.state();
    assert!(s.converged, "{s:?}");
    assert!(s.contact.iter().all(|c| !c), "no toe contact when sitting");
    assert!(
        (s.belly_force_n - mg()).abs() < 1e-3 * mg(),
        "{}",
        s.belly_force_n
    );
    assert!(!s.body_up);
    assert_eq!(s.failures, 0);
}

/// A robot on its back (found by the fault campaign: the quasi-static plant can tip a
/// pitched-up walking robot over) is set down on its belly where it lay, facing the way it
/// faced, and stands up from there.
#[test]
fn a_robot_on_its_back_is_righted_where_it_lies_and_stands() {
    let mut p = plant("flat");
    let yaw = 0.7;
    p.pos = Vector3::new(1.5, -2.0, 0.05);
    p.rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let theta = p.theta;
    p.step(&theta, 0.005);
    let [roll, pitch, _] = p.state().body_rpy_rad;
    assert!(
        roll.cos() * pitch.cos() < 0.0,
        "on its back: {roll} {pitch}"
    );
    let fwd = p.rot * Vector3::x();
    let yaw = fwd.y.atan2(fwd.x);
    let (x, y) = (p.pos.x, p.pos.y);
    p.right_on_belly();
    let s = p.state().clone();
    let [roll, pitch, yaw2] = s.body_rpy_rad;
    assert!(roll.abs() < 1e-6 && pitch.abs() < 1e-6, "{roll} {pitch}");
    assert!((yaw2 - yaw).abs() < 1e-6, "heading kept: {yaw2}");
    assert!((s.body_position_m.x - x).abs() < 1e-3 && (s.body_position_m.y - y).abs() < 1e-3);
    assert!(
        (s.belly_force_n - mg()).abs() < 1e-2 * mg(),
        "on its belly: {s:?}"
    );
    // Stand up from there: legs from sit to straight down.
    let sit = theta[0];
    for i in 1..=400 {
        let a = sit * (1.0 - (i as f64 / 300.0).min(1.0));
        p.step(&[a; LEG_COUNT], 0.005);
    }
    let s = p.state();
    assert!(
        s.converged && s.body_up && s.contact.iter().all(|&c| c),
        "{s:?}"
    );
}

#[test]
fn standing_on_flat_toes_carry_the_weight_with_near_zero_torques() {
    let cfg = cfg_for("flat");
    let t = Terrain::new(&TerrainSpec::Flat, &cfg.sim);
    let p = Plant::new_standing(&cfg, t, &[0.0; LEG_COUNT]);
    let s = p.state();
    assert!(
        s.converged && s.body_up && s.contact.iter().all(|&c| c),
        "{s:?}"
    );
    let fz: f64 = s.toe_force_world_n.iter().map(|f| f.z).sum();
    assert!(
        (fz - mg()).abs() < 0.01 * mg(),
        "Σ Fz = {fz}, m g = {}",
        mg()
    );
    for (k, t) in s.hip_load_torque_nm.iter().enumerate() {
        assert!(t.abs() < 1e-3, "leg {k}: τ = {t} N·m");
    }
    // Hip height = L − compression under m g / 6 per leg (linear radial spring).
    let r = &cfg.robot;
    let h = r.leg_length_m - mg() / 6.0 / r.leg_stiffness_n_per_m;
    assert!(
        (s.body_position_m.z - h).abs() < 1e-5,
        "{} vs {h}",
        s.body_position_m.z
    );
    assert_eq!(s.failures, 0);
}

/// Standing up from sitting: the weight moves from the belly to the toes. The toes touch
/// down one leg length ahead and the body rolls forward over them; the front legs first lift
/// off again as the nose pitches up about the rear belly edge, so they re-land elsewhere and
/// the final stance keeps internal forces, bounded by friction (|F_t| ≤ μ·F_n at every toe).
#[test]
fn standing_up_from_sitting_moves_the_weight_to_the_toes() {
    let mut p = plant("flat");
    stand_up(&mut p, 0.0);
    let s = p.state().clone();
    assert!(s.converged && s.body_up, "{s:?}");
    assert!(s.contact.iter().all(|&c| c));
    assert_eq!(s.belly_force_n, 0.0);
    let fz: f64 = s.toe_force_world_n.iter().map(|f| f.z).sum();
    assert!(
        (fz - mg()).abs() < 0.01 * mg(),
        "Σ Fz = {fz}, m g = {}",
        mg()
    );
    let mu = Config::default().sim.friction_mu;
    for k in 0..LEG_COUNT {
        let f = s.toe_force_world_n[k];
        let ft = (f.x * f.x + f.y * f.y).sqrt();
        assert!(ft <= mu * f.z * (1.0 + 1e-6), "leg {k}: |Ft| {ft} > μ Fn");
        // Left/right mirror symmetry of the whole history.
        let d = s.hip_load_torque_nm[k] - s.hip_load_torque_nm[(k + 3) % 6];
        assert!(d.abs() < 1e-6, "leg {k}: {:?}", s.hip_load_torque_nm);
    }
    assert!(
        s.distance_travelled_m > 0.1,
        "standing up rolls the body forward"
    );
    assert_eq!(s.failures, 0);
}

/// Standing up from sitting on a slope that friction holds (tan 19° = 0.34 < μ = 0.8): the
/// robot stays where it sat — it rolls forward over its toes as on flat ground, but does not
/// slide down-slope or yaw.
#[test]
fn standing_up_on_a_steep_slope_stays_where_it_sat() {
    for terrain in ["slope:15:0", "slope:19:0"] {
        let mut p = plant(terrain);
        let p0 = p.state().body_position_m;
        let yaw0 = p.state().body_rpy_rad[2];
        stand_up(&mut p, 0.0);
        let s = p.state();
        let d = s.body_position_m - p0;
        let yaw = (s.body_rpy_rad[2] - yaw0).to_degrees();
        assert!(s.converged && s.body_up, "{terrain}: {s:?}");
        assert!(yaw.abs() < 2.0, "{terrain}: yaw {yaw}°");
        assert!(d.y.abs() < 0.02, "{terrain}: Δy {}", d.y);
        assert!(d.x.abs() < 0.25, "{terrain}: Δx {}", d.x);
        assert_eq!(s.failures, 0, "{terrain}");
    }
}

#[test]
fn hip_load_stiffness_matches_a_finite_difference() {
    let cfg = cfg_for("flat");
    let t = Terrain::new(&TerrainSpec::Flat, &cfg.sim);
    let p = Plant::new_standing(&cfg, t, &[0.1; LEG_COUNT]);
    let r = p.rot.to_rotation_matrix().into_inner();
    let k = 2;
    let hip = p.pos + r * p.hips_b[k];
    let r_b = r.tr_mul(&(p.toes[k].anchor - hip));
    let e = 1e-6;
    let d = (p.leg_terms(&r_b, 0.1 + e).tau_nm - p.leg_terms(&r_b, 0.1 - e).tau_nm) / (2.0 * e);
    assert!((d - p.state().hip_load_stiffness_nm_per_rad[k]).abs() < 1e-6 * d.abs());
    // And the force is the gradient of the energy.
    let g = p.leg_terms(&r_b, 0.1).grad_b;
    for i in 0..3 {
        let mut a = r_b;
        let mut b = r_b;
        a[i] += e;
        b[i] -= e;
        let fd = (p.leg_terms(&a, 0.1).energy - p.leg_terms(&b, 0.1).energy) / (2.0 * e);
        assert!((fd - g[i]).abs() < 1e-4, "component {i}: {fd} vs {}", g[i]);
    }
}

/// Slope α = 19°, all θ = 0, stance constructed with the body parallel to the slope and every
/// toe pinned straight below its hip (along the slope normal).
///
/// Hand derivation (slope frame: s up-slope, n along the normal, small angles). Let u be the
/// body's slide along s and β its extra nose-up pitch relative to the slope. The toe of leg k
/// sits r_s = −u ahead of its hip (same for all legs to first order), hip height
/// h_k = h̄ + x_k·β. The massless leg's load torque is the moment of its toe force about the
/// hip: τ_k = r_s·F_n,k + h_k·F_s,k (exact for a force at the toe; the y axis is shared by
/// body and slope). Summing and using Σ F_s = m g sin α, Σ F_n = m g cos α, Σ x_k = 0:
///   M ≡ Σ τ_k = m g (h̄ sin α + r_s cos α)                                  (1)
/// Bending: τ_k = κ (ψ_k − β) with the toe angle from the normal ψ_k = r_s/h̄, so on average
///   r_s = h̄ (M/(6κ) + β).                                                    (2)
/// Pitch (moment about the centre): the toe forces at depth h̄ below the centre and the toe
/// offsets r_s give −h̄ m g sin α − r_s m g cos α − Σ x_k F_n,k = 0 with
/// F_n,k = k_r (L − h_k) ⇒ Σ x_k F_n,k = −k_r β Σ x_k², so
///   β = M / (k_r Σ x_k²).                                                     (3)
/// (1)–(3): M = m g h̄ sin α / (1 − m g cos α · h̄ · (1/(6κ) + 1/(k_r Σx²))), with
/// h̄ = L − m g cos α /(6 k_r) (mean radial compression). The naive h̄·m g sin α is ~8 % low
/// for X-RHex: the load shifting to the downhill legs pitches the body nose-up, tilting the
/// legs and adding the r_s·m g cos α lever.
#[test]
fn slope_19_hip_torques_match_the_hand_derived_moment_balance() {
    let cfg = cfg_for("slope:19:0");
    let t = Terrain::new(&TerrainSpec::parse("slope:19:0").unwrap(), &cfg.sim);
    let p = Plant::new_standing(&cfg, t, &[0.0; LEG_COUNT]);
    let s = p.state();
    assert!(s.converged && s.contact.iter().all(|&c| c), "{s:?}");
    assert!(s.slipping.iter().all(|&x| !x));
    let r = &cfg.robot;
    let a = 19f64.to_radians();
    let w = mg();
    let kappa = r.leg_bending_stiffness_n_per_m * r.leg_length_m.powi(2);
    let sx2: f64 = cfg.legs.iter().map(|l| l.hip_x_m * l.hip_x_m).sum();
    let hbar = r.leg_length_m - w * a.cos() / (6.0 * r.leg_stiffness_n_per_m);
    let c = 1.0 / (6.0 * kappa) + 1.0 / (r.leg_stiffness_n_per_m * sx2);
    let m_pred = w * hbar * a.sin() / (1.0 - w * a.cos() * hbar * c);
    let m_sim: f64 = s.hip_load_torque_nm.iter().sum();
    println!(
        "slope 19: Σ τ sim {m_sim:.4} hand {m_pred:.4} N·m, rpy {:?}",
        s.body_rpy_rad
    );
    assert!(
        (m_sim - m_pred).abs() < 0.05 * m_pred,
        "Σ τ sim {m_sim:.4} vs hand {m_pred:.4} N·m (naive {:.4})",
        w * hbar * a.sin()
    );
    // Every leg pushes the same way (ground holds the toes up-slope): τ_k > 0, and the motors
    // must supply −τ_k.
    assert!(s.hip_load_torque_nm.iter().all(|&t| t > 0.0));
    // Body pitched nose-up (pitch < 0 in our convention) by about the slope plus β.
    let beta = m_pred / (r.leg_stiffness_n_per_m * sx2);
    assert!(
        (s.body_rpy_rad[1] + a + beta).abs() < 0.2 * beta,
        "{:?}",
        s.body_rpy_rad
    );
}

#[test]
fn rocks_stand_shows_internal_forces() {
    for seed in [1u64, 2, 3] {
        let name = format!("rocks:{seed}");
        let mut p = plant(&name);
        stand_up(&mut p, 0.0);
        let s = p.state();
        assert!(s.converged, "{name}: {s:?}");
        let n_contact = s.contact.iter().filter(|&&c| c).count();
        assert!(n_contact >= 3, "{name}: {:?}", s.contact);
        let max = s
            .hip_load_torque_nm
            .iter()
            .cloned()
            .fold(f64::MIN, f64::max);
        let min = s
            .hip_load_torque_nm
            .iter()
            .cloned()
            .fold(f64::MAX, f64::min);
        assert!(
            max > 0.05 && min < -0.05,
            "{name}: legs fight: τ = {:?}",
            s.hip_load_torque_nm
        );
        let fz: f64 = s.toe_force_world_n.iter().map(|f| f.z).sum::<f64>() + s.belly_force_n;
        assert!((fz - mg()).abs() < 0.01 * mg(), "{name}: {fz}");
    }
}

#[test]
fn slip_with_low_friction_not_with_high() {
    let mut slipped = [false; 2];
    for (i, mu) in [0.2, 1.0].into_iter().enumerate() {
        let mut cfg = cfg_for("slope:19:0");
        cfg.sim.friction_mu = mu;
        let t = Terrain::new(&TerrainSpec::parse("slope:19:0").unwrap(), &cfg.sim);
        let mut p = Plant::new_standing(&cfg, t, &[0.0; LEG_COUNT]);
        let x0 = p.state().body_position_m.x;
        for _ in 0..200 {
            slipped[i] |= p.step(&[0.0; LEG_COUNT], 1e-3).slipping.iter().any(|&s| s);
        }
        let dx = p.state().body_position_m.x - x0;
        if mu < 0.3 {
            assert!(slipped[i], "μ = {mu} must slip");
            assert!(dx < -0.01, "μ = {mu}: body slides downhill, dx = {dx}");
        } else {
            assert!(!slipped[i], "μ = {mu} must hold");
            assert!(dx.abs() < 1e-6, "dx = {dx}");
        }
    }
}

#[test]
fn push_makes_toes_slip() {
    let mut p = plant("flat");
    stand_up(&mut p, 0.0);
    let y0 = p.state().body_position_m.y;
    p.push_body(Vector3::new(0.0, 1.2 * 0.8 * mg(), 0.0), 0.05);
    let mut slipped = false;
    for _ in 0..50 {
        slipped |= p.step(&[0.0; LEG_COUNT], 1e-3).slipping.iter().any(|&s| s);
    }
    assert!(slipped);
    assert!(p.state().body_position_m.y - y0 > 0.005);
    // Push over: the robot stays where it slid.
    let y1 = p.step(&[0.0; LEG_COUNT], 1e-3).body_position_m.y;
    assert!(p.step(&[0.0; LEG_COUNT], 1e-3).slipping.iter().all(|&s| !s));
    assert!(y1 - y0 > 0.005);
}

#[test]
fn raised_leg_lifts_off_and_the_others_carry_the_weight() {
    let mut p = plant("flat");
    stand_up(&mut p, 0.0);
    let mut a = [0.0; LEG_COUNT];
    for i in 0..300 {
        a[0] = 1.5 * (i as f64 + 1.0) / 300.0;
        p.step(&a, 1e-3);
    }
    let s = p.state();
    assert!(s.converged && s.body_up, "{s:?}");
    assert!(!s.contact[0]);
    assert!(s.contact[1..].iter().all(|&c| c));
    assert_eq!(s.hip_load_torque_nm[0], 0.0);
    let fz: f64 = s.toe_force_world_n.iter().map(|f| f.z).sum();
    assert!((fz - mg()).abs() < 0.01 * mg());
}

#[test]
fn identical_inputs_give_bit_identical_states() {
    let run = || {
        let mut p = plant("rubble:5");
        let mut trace = Vec::new();
        for i in 0..3000 {
            let a = stand_then_walk_angles(i as f64 * 1e-3, Config::default().sit.angle_rad);
            let s = p.step(&a, 1e-3);
            trace.push(format!("{s:?}"));
        }
        trace
    };
    assert_eq!(run(), run());
}

#[test]
fn walking_tripods_move_the_body_forward() {
    let mut p = plant("flat");
    let sit = Config::default().sit.angle_rad;
    for i in 0..6500 {
        p.step(&stand_then_walk_angles(i as f64 * 1e-3, sit), 1e-3);
    }
    let s = p.state();
    // 4 s of walking at 1 s per stride: each stance sweeps 0.7 rad, ≈ 2·L·sin(0.35) ≈ 0.12 m
    // of hip travel per half stride.
    let d_walk = s.distance_travelled_m;
    assert!(d_walk > 0.5, "distance {d_walk}");
    assert!(s.body_up, "{s:?}");
    assert_eq!(s.failures, 0, "{s:?}");
}
