use super::*;
use crate::sim::plant::Plant;

/// The physics steps the pendulum, drop and slope tests check: 1 kHz and 500 Hz, s (the
/// stance test settles at 1 kHz only; see it for 500 Hz).
const VALIDATED_STEPS_S: [f64; 2] = [1e-3, 2e-3];

/// Every validation test runs on both leg models (`both_leg_models!`).
macro_rules! both_leg_models {
    ($name:ident) => {
        mod $name {
            #[test]
            fn massless() {
                super::$name(super::LegModel::Massless)
            }
            #[test]
            fn multibody() {
                super::$name(super::LegModel::Multibody)
            }
        }
    };
}

fn cfg_for(terrain: &str, model: LegModel) -> Config {
    let mut cfg = Config::default();
    cfg.sim.terrain = terrain.into();
    cfg.sim.leg_model = model;
    cfg
}

fn terrain(cfg: &Config) -> Terrain {
    Terrain::new(&TerrainSpec::parse(&cfg.sim.terrain).unwrap(), &cfg.sim)
}

fn mg(cfg: &Config) -> f64 {
    cfg.robot.mass_kg * cfg.robot.gravity_m_s2
}

/// Per-leg agreement of the dynamic stance's hip torques with the quasi-static plant's, as a
/// fraction of the largest quasi-static |τ|, and the relative error of their sum.
fn stance_vs_quasi_static(
    terrain_spec: &str,
    angle: f64,
    model: LegModel,
) -> (f64, f64, [f64; 6], [f64; 6]) {
    let cfg = cfg_for(terrain_spec, model);
    let p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[angle; LEG_COUNT]);
    let q = Plant::new_standing(&cfg, terrain(&cfg), &[angle; LEG_COUNT]);
    let (d, e) = (p.state().hip_load_torque_nm, q.state().hip_load_torque_nm);
    let scale = e.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    let worst = (0..LEG_COUNT).fold(0.0f64, |m, k| m.max((d[k] - e[k]).abs() / scale));
    let (sd, se): (f64, f64) = (d.iter().sum(), e.iter().sum());
    assert!(p.state().contact.iter().all(|&c| c), "{:?}", p.state());
    let fz: f64 = p.state().toe_force_world_n.iter().map(|f| f.z).sum();
    assert!((fz - mg(&cfg)).abs() < 0.01 * mg(&cfg), "Σ Fz {fz}");
    (worst, (sd - se).abs() / se.abs(), d, e)
}

/// Dropped onto its legs (hips locked: a stiff position servo), the body settles where the
/// quasi-static plant's equilibrium is: the sum of the hip torques within 5 %, and each leg's
/// within 5 % of the stance's largest torque on the slope. On flat ground with tilted legs
/// the split between front and rear legs is statically indeterminate (internal fore–aft toe
/// forces, set by the touchdown history and rapier's velocity-level friction, which creeps),
/// and agrees to 8 % at one solver substep (4.4 % at two): bounded at 10 % there. Settled at
/// 1 kHz only: one more second at a 2 ms step moves the flat split to 12 % (sum 2.7 %), so
/// the 500 Hz plant fails this bound (docs/results.md, simulator speed).
fn settled_stance_hip_torques_match_the_quasi_static_plant(model: LegModel) {
    for (t, a, per_leg) in [("flat", 0.2, 0.10), ("slope:10:0", 0.0, 0.05)] {
        let (worst, sum, d, e) = stance_vs_quasi_static(t, a, model);
        println!("{t} θ={a}: worst per-leg {worst:.4}, sum {sum:.4}\n dyn {d:.4?}\n qs  {e:.4?}");
        assert!(worst < per_leg, "{t}: per leg {worst}: {d:?} vs {e:?}");
        assert!(sum < 0.05, "{t}: Σ τ {sum}: {d:?} vs {e:?}");
    }
    // Straight legs on flat ground: both carry the weight with (near) zero torque.
    let cfg = cfg_for("flat", model);
    let p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[0.0; LEG_COUNT]);
    let s = p.state();
    assert!(s.body_up && s.contact.iter().all(|&c| c));
    assert!(s.hip_load_torque_nm.iter().all(|t| t.abs() < 1e-3), "{s:?}");
    // Hip height = L − m g/(6 k_r), as the quasi-static plant's (less the contact's 0.1 mm).
    let r = &cfg.robot;
    let h = r.leg_length_m - mg(&cfg) / 6.0 / r.leg_stiffness_n_per_m;
    assert!(
        (s.body_position_m.z - h).abs() < 3e-4,
        "{} vs {h}",
        s.body_position_m.z
    );
}

/// One leg as a pendulum: body fixed in the air, no damping, no motor torque. The small-
/// amplitude period is 2π·sqrt(J/(m g l)) with J = J_rotor·N² + the leg's inertia about the
/// hip and m g l the leg's gravity moment (rod + toe).
fn free_leg_swings_with_the_pendulum_period(model: LegModel) {
    for dt in VALIDATED_STEPS_S {
        pendulum_period_at(dt, model);
    }
}

fn pendulum_period_at(dt: f64, model: LegModel) {
    let mut cfg = cfg_for("flat", model);
    cfg.motor.viscous_damping_nm_s_per_rad = 0.0;
    let mut p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[0.0; LEG_COUNT]);
    let (pos, rot) = p.body_pose();
    let a0 = [0.05, 0.0, 0.0, 0.0, 0.0, 0.0];
    p.place(&(pos + Vector3::new(0.0, 0.0, 1.0)), &rot, &a0);
    if let Some(b) = p.world.bodies.get_mut(p.body) {
        b.set_body_type(rapier3d_f64::dynamics::RigidBodyType::Fixed, true);
    }
    p.lock_hips(None);
    let dp = *p.params();
    let j = dp.armature_kg_m2 + cfg.robot.leg_inertia_kg_m2;
    let l = cfg.robot.leg_length_m;
    let mgl = dp.gravity_m_s2 * (dp.leg_link_mass_kg * l / 2.0 + dp.toe_mass_kg * dp.toe_centre_m);
    let expect = std::f64::consts::TAU * (j / mgl).sqrt();
    let mut prev = p.hip_angles_rad()[0];
    let mut crossings = Vec::new();
    for i in 1..=(12.0 / dt).round() as usize {
        p.step(&[0.0; LEG_COUNT], dt);
        let a = p.hip_angles_rad()[0];
        if prev < 0.0 && a >= 0.0 {
            crossings.push((i as f64 - a / (a - prev)) * dt);
        }
        prev = a;
    }
    assert!(crossings.len() >= 3, "{crossings:?}");
    let periods: Vec<f64> = crossings.windows(2).map(|w| w[1] - w[0]).collect();
    let mean = periods.iter().sum::<f64>() / periods.len() as f64;
    println!("dt {dt}: pendulum: period {mean:.4} s, expected {expect:.4} s ({periods:?})");
    assert!((mean - expect).abs() < 0.02 * expect, "{mean} vs {expect}");
    // The other legs hang still.
    assert!(p.hip_angles_rad()[1..].iter().all(|a| a.abs() < 1e-3));
}

/// Dropped from 3 cm with the hips free (only their viscous friction), the total mechanical
/// energy (kinetic + gravity + leg springs) never rises above where it started.
fn a_free_drop_creates_no_energy(model: LegModel) {
    for dt in VALIDATED_STEPS_S {
        free_drop_at(dt, model);
    }
}

/// A 3 cm free drop with the hips locked, for 1.5 s: the mechanical energy at the start, its
/// largest rise above that, and at the end, J.
fn drop_energy_j(cfg: &Config, dt: f64) -> (f64, f64, f64) {
    let mut p = DynamicPlant::new_standing(cfg, terrain(cfg), &[0.3; LEG_COUNT]);
    let (pos, rot) = p.body_pose();
    p.place(
        &(pos + Vector3::new(0.0, 0.0, 0.03)),
        &rot,
        &[0.3; LEG_COUNT],
    );
    p.lock_hips(None);
    let e0 = p.mechanical_energy_j();
    let mut worst = f64::MIN;
    let mut last = e0;
    for _ in 0..(1.5 / dt).round() as usize {
        p.step(&[0.0; LEG_COUNT], dt);
        last = p.mechanical_energy_j();
        worst = worst.max(last - e0);
    }
    (e0, worst, last)
}

fn free_drop_at(dt: f64, model: LegModel) {
    let cfg = cfg_for("flat", model);
    let (e0, worst, last) = drop_energy_j(&cfg, dt);
    println!("dt {dt}: drop: E0 {e0:.4} J, max rise {worst:.6} J, end {last:.4} J");
    // Tolerance: 1 % of the drop's potential energy m·g·3 cm (≈ 0.03 J).
    assert!(worst < 0.01 * mg(&cfg) * 0.03, "energy rose by {worst} J");
    assert!(last < e0, "the drop dissipates");
}

/// With the legs locked, the robot stands on a slope shallower than atan μ and slides down
/// one steeper than it (μ = 0.3: atan μ = 16.7°).
fn slides_on_a_slope_steeper_than_atan_mu_only(model: LegModel) {
    for (dt, (deg, slides)) in VALIDATED_STEPS_S
        .into_iter()
        .flat_map(|dt| [(dt, (12.0, false)), (dt, (22.0, true))])
    {
        let mut cfg = cfg_for(&format!("slope:{deg}:0"), model);
        cfg.sim.friction_mu = 0.3;
        let mut p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[0.0; LEG_COUNT]);
        let x0 = p.state().body_position_m.x;
        let mut slipped = false;
        for _ in 0..(1.0 / dt).round() as usize {
            slipped |= p.step(&[0.0; LEG_COUNT], dt).slipping.iter().any(|&s| s);
        }
        let dx = p.state().body_position_m.x - x0;
        println!("dt {dt}: slope {deg}°, μ 0.3: dx {dx:.5} m in 1 s, slipped {slipped}");
        if slides {
            assert!(dx < -0.05 && slipped, "{deg}°: dx {dx}");
        } else {
            assert!(dx.abs() < 2e-3 && !slipped, "{deg}°: dx {dx}");
        }
    }
}

fn sitting_belly_carries_the_weight(model: LegModel) {
    let cfg = cfg_for("flat", model);
    let p = DynamicPlant::new(&cfg, terrain(&cfg));
    let s = p.state();
    assert!(!s.body_up && s.contact.iter().all(|&c| !c), "{s:?}");
    assert!(
        (s.belly_force_n - mg(&cfg)).abs() < 0.01 * mg(&cfg),
        "{}",
        s.belly_force_n
    );
    let a = p.hip_angles_rad();
    assert!(
        a.iter().all(|x| (x - cfg.sit.angle_rad).abs() < 1e-3),
        "{a:?}"
    );
}

fn push_moves_the_body_and_friction_changes_take_effect(model: LegModel) {
    let cfg = cfg_for("flat", model);
    let mut p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[0.0; LEG_COUNT]);
    let y0 = p.state().body_position_m.y;
    // Below μ m g: it holds.
    p.push_body(Vector3::new(0.0, 0.5 * 0.8 * mg(&cfg), 0.0), 0.2);
    for _ in 0..300 {
        p.step(&[0.0; LEG_COUNT], 1e-3);
    }
    assert!((p.state().body_position_m.y - y0).abs() < 2e-3);
    // On nearly frictionless ground the same push slides it.
    p.set_friction(0.05);
    p.push_body(Vector3::new(0.0, 0.5 * 0.8 * mg(&cfg), 0.0), 0.2);
    for _ in 0..300 {
        p.step(&[0.0; LEG_COUNT], 1e-3);
    }
    assert!(
        p.state().body_position_m.y - y0 > 0.02,
        "{}",
        p.state().body_position_m.y
    );
}

fn identical_inputs_give_bit_identical_states(model: LegModel) {
    let run = || {
        let cfg = cfg_for("rubble:5", model);
        let mut p = DynamicPlant::new(&cfg, terrain(&cfg));
        let mut trace = Vec::new();
        for i in 0..500 {
            let tau = [0.5 * (i as f64 * 0.01).sin(); LEG_COUNT];
            trace.push(format!("{:?}", p.step(&tau, 1e-3)));
        }
        trace
    };
    assert_eq!(run(), run());
}

fn every_terrain_builds_and_holds_the_sitting_robot(model: LegModel) {
    let boulders = (1..=3).flat_map(|s| {
        [
            (format!("boulders:{s}"), 0.04),
            (format!("boulders:{s}"), 0.09),
        ]
    });
    for (t, rock_h) in ["flat", "slope:10:5", "rocks:1", "step:0.05", "rubble:2"]
        .into_iter()
        .map(|t| (t.to_string(), 0.04))
        .chain(boulders)
    {
        let t = t.as_str();
        let mut cfg = cfg_for(t, model);
        cfg.sim.rock_height_m = rock_h;
        let mut p = DynamicPlant::new(&cfg, terrain(&cfg));
        for _ in 0..200 {
            p.step(&[0.0; LEG_COUNT], 1e-3);
        }
        let s = p.state();
        let z = p
            .terrain()
            .height_m(s.body_position_m.x, s.body_position_m.y);
        assert!(
            s.body_position_m.z > z,
            "{t} ({rock_h} m): fell through: {s:?}"
        );
        assert!(s.belly_force_n > 0.5 * mg(&cfg), "{t} ({rock_h} m): {s:?}");
    }
}

/// Σ of the belly's contact forces whose normal is more than 45° off the ground's: the
/// belly box is flat, so on a height field these are the triangles' internal edges hitting
/// its side faces (no terrain here has a wall), N.
fn belly_side_force_n(p: &DynamicPlant) -> f64 {
    let dt = p.world.integration_parameters.dt;
    let Some(rigid) = p
        .world
        .narrow_phase
        .contact_pair(p.belly, p.ground)
        .and_then(|pair| pair.rigid())
    else {
        return 0.0;
    };
    let (pos, _) = p.body_pose();
    let up = v(&p.terrain.normal(pos.x, pos.y));
    rigid
        .solver_manifolds()
        .iter()
        .filter(|m| m.data.normal.dot(up).abs() < std::f64::consts::FRAC_1_SQRT_2)
        .flat_map(|m| m.points.iter().map(|pt| pt.data.impulse.max(0.0)))
        .sum::<f64>()
        / dt
}

/// A robot standing up from sitting, its hips on a stiff PD servo along the stand's
/// minimum-jerk ramp (sit → 0 in 1.5 s, 13.3 N·m limit). Returns the largest side force on
/// the belly (`belly_side_force_n`), N, and whether the body ended up off the ground.
fn stand_up(cfg: &Config) -> (f64, bool) {
    let mut p = DynamicPlant::new(cfg, terrain(cfg));
    let th0 = p.hip_angles_rad();
    let (kp, kd) = (80.0, 4.0);
    let mut side: f64 = belly_side_force_n(&p);
    for i in 0..2500 {
        let u = (i as f64 * 1e-3 / 1.5).min(1.0);
        let s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
        let (th, w) = (p.hip_angles_rad(), p.hip_velocities_rad_s());
        let tau: [f64; LEG_COUNT] = std::array::from_fn(|k| {
            (-kp * (th[k] - th0[k] * (1.0 - s)) - kd * w[k]).clamp(-13.3, 13.3)
        });
        p.step(&tau, 1e-3);
        side = side.max(belly_side_force_n(&p));
    }
    (side, p.state().body_up)
}

fn the_belly_does_not_catch_on_the_height_fields_internal_edges(model: LegModel) {
    // Plant 36 of `hexd bench robust` (seed 1): with a sharp belly box (no rounding) its
    // belly rested against the height field's internal edges with 40–65 N of side force
    // and, in the bench, wedged between side contacts of 1.9–3.8 kN from three directions
    // when the toes landed; the drives then pushed 13.3 N·m per leg for 0.7 s and the body
    // never moved.
    let mut plant36 = Config::default();
    plant36.sim.leg_model = model;
    plant36.sim.terrain = "step:0.088".into();
    let v = &mut plant36.sim.plant_variation;
    (v.mass_factor, v.com_offset_m) = (0.74, [-0.014, 0.015]);
    (v.stiffness_factor, v.rotor_inertia_factor) = (0.60, 1.87);
    plant36.sim.friction_mu = 0.63;
    let plant36 = plant36.sim.plant_variation.plant_config(&plant36);
    for (name, cfg) in [
        ("plant 36", plant36),
        ("rocks:1663", cfg_for("rocks:1663", model)),
        ("rubble:2", cfg_for("rubble:2", model)),
        ("step:0.05", cfg_for("step:0.05", model)),
    ] {
        let (side, up) = stand_up(&cfg);
        println!("{name}: largest belly side force {side:.1} N, body up {up}");
        assert!(
            side < 0.01 * mg(&cfg),
            "{name}: {side:.1} N on the belly's sides"
        );
        assert!(up, "{name}: did not stand up");
    }
}

both_leg_models!(settled_stance_hip_torques_match_the_quasi_static_plant);
both_leg_models!(free_leg_swings_with_the_pendulum_period);
both_leg_models!(a_free_drop_creates_no_energy);
both_leg_models!(slides_on_a_slope_steeper_than_atan_mu_only);
both_leg_models!(sitting_belly_carries_the_weight);

/// On its back, the operator sets it down belly first where it lies, facing the same way,
/// and it rests there; after that it stands up as from sitting.
fn a_robot_on_its_back_is_righted_where_it_lies(model: LegModel) {
    for spec in ["flat", "rocks:1"] {
        let cfg = cfg_for(spec, model);
        let mut p = DynamicPlant::new(&cfg, terrain(&cfg));
        let sit = [cfg.sit.angle_rad; LEG_COUNT];
        // Roll it onto its back, yawed 30°, 20 cm up, half a metre away; let it land.
        let on_back = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        p.place(&Vector3::new(0.5, 0.2, 0.2), &on_back, &sit);
        for _ in 0..1000 {
            p.step(&[0.0; LEG_COUNT], 1e-3);
        }
        let [roll, pitch, _] = p.state().body_rpy_rad;
        assert!(roll.cos() * pitch.cos() < 0.0, "{spec}: not on its back");
        let (before, rot_before) = p.body_pose();
        p.right_on_belly();
        for _ in 0..1000 {
            p.step(&[0.0; LEG_COUNT], 1e-3);
        }
        let (after, rot_after) = p.body_pose();
        let up = rot_after * Vector3::z();
        assert!(up.z > 0.95, "{spec}: belly not down: up {up:?}");
        let moved = (after - before).xy().norm();
        assert!(moved < 0.05, "{spec}: moved {moved} m");
        let fwd = |r: &UnitQuaternion<f64>| {
            let f = r * Vector3::x();
            f.y.atan2(f.x)
        };
        let turn = (fwd(&rot_after) - fwd(&rot_before)).sin().abs();
        assert!(turn < 0.05, "{spec}: heading changed by {turn}");
        // At rest on its belly (on the rocks the reported belly force also counts the
        // rocks' opposing side pushes, so only on flat ground is it exactly the weight).
        let s = p.state();
        let belly_ok = if spec == "flat" {
            (s.belly_force_n - mg(&cfg)).abs() < 0.05 * mg(&cfg)
        } else {
            s.belly_force_n > 0.5 * mg(&cfg)
        };
        assert!(belly_ok, "{spec}: belly carries {} N", s.belly_force_n);
        let (later, _) = {
            for _ in 0..100 {
                p.step(&[0.0; LEG_COUNT], 1e-3);
            }
            p.body_pose()
        };
        assert!((later - after).norm() < 1e-3, "{spec}: still moving");
    }
}
both_leg_models!(a_robot_on_its_back_is_righted_where_it_lies);
both_leg_models!(push_moves_the_body_and_friction_changes_take_effect);
both_leg_models!(identical_inputs_give_bit_identical_states);
both_leg_models!(every_terrain_builds_and_holds_the_sitting_robot);
both_leg_models!(the_belly_does_not_catch_on_the_height_fields_internal_edges);

// ---- boulders ------------------------------------------------------------------------------

/// A plant on `terrain` with its body held fixed at `pos` (no rotation), hips free at 0.
fn held_in_the_air(model: LegModel, terrain: Terrain, pos: Vector3<f64>) -> DynamicPlant {
    let cfg = cfg_for("flat", model);
    let mut p = DynamicPlant::bare(&cfg, terrain, &[0.0; LEG_COUNT]);
    p.place(&pos, &UnitQuaternion::identity(), &[0.0; LEG_COUNT]);
    if let Some(b) = p.world.bodies.get_mut(p.body) {
        b.set_body_type(rapier3d_f64::dynamics::RigidBodyType::Fixed, true);
    }
    p
}

/// The body held 21 cm up, leg 0 driven forward by a constant 1.5 N·m (free, it would spin
/// round and round), into (a) the near face of a 12 cm box on the ground, which its toe
/// meets, and (b) the bottom edge of a bar hanging above the ground, which its shaft meets
/// while the toe passes under it. Either way the leg stops there, the load torque
/// opposing the motor, and the other legs hang still.
fn a_leg_swung_into_a_box_face_stops_at_it(model: LegModel) {
    let cfg = cfg_for("flat", model);
    let hip = Vector3::new(cfg.legs[0].hip_x_m, cfg.legs[0].hip_y_m, 0.21);
    let l = cfg.robot.leg_length_m;
    let tau = 1.5;
    // (face's x from the hip, box's z range, the leg angle at which the leg meets it)
    let toe_case = (0.08, (0.0, 0.12), (0.08 / l).asin());
    let edge = Vector3::new(0.06f64, 0.0, -0.10);
    let shaft_case = (
        edge.x,
        (hip.z - 0.10, hip.z - 0.05),
        edge.x.atan2(-edge.z) - (LEG_RADIUS_M / edge.norm()).asin(),
    );
    for (name, (face_x, (z0, z1), meet_rad)) in [("toe", toe_case), ("shaft", shaft_case)] {
        let centre = Vector3::new(hip.x + face_x + 0.05, hip.y, 0.5 * (z0 + z1));
        let terrain = Terrain::with_boulders(vec![super::super::boulders::Boulder::cuboid(
            centre,
            Vector3::new(0.05, 0.03, 0.5 * (z1 - z0)),
            UnitQuaternion::identity(),
        )]);
        let mut p = held_in_the_air(model, terrain, Vector3::new(0.0, 0.0, hip.z));
        let mut torque = [0.0; LEG_COUNT];
        torque[0] = tau;
        // The leg's angle: the hip's plus the bending spring's give, φ = θ + τ_load/κ (the
        // rotor itself overshoots the leg on the bending spring when the leg stops).
        let kappa = p.params().kappa_nm_per_rad;
        let mut worst = f64::MIN;
        for _ in 0..1500 {
            p.step(&torque, 1e-3);
            worst = worst.max(p.hip_angles_rad()[0] + p.state().hip_load_torque_nm[0] / kappa);
        }
        let s = p.state().clone();
        let a = p.hip_angles_rad();
        println!(
            "{name}: meets at {meet_rad:.4} rad, largest angle {worst:.4}, now {:.4}, load {:.3} N·m, shaft {:?}",
            a[0],
            s.hip_load_torque_nm[0],
            p.shaft_forces_n()[0]
        );
        // The leg behind the face (but for the contact's give and the shaft's share of the
        // bend, τ/κ), the hip at most the bend further.
        assert!(
            worst < meet_rad + tau / kappa + 0.02,
            "{name}: swung through to {worst} (meets at {meet_rad})"
        );
        assert!(
            a[0] < meet_rad + 2.0 * tau / kappa + 0.02,
            "{name}: the hip at {}",
            a[0]
        );
        assert!(a[0] > meet_rad - 0.05, "{name}: stopped short at {}", a[0]);
        assert!(
            (s.hip_load_torque_nm[0] + tau).abs() < 0.2 * tau,
            "{name}: load {} against the motor's {tau}",
            s.hip_load_torque_nm[0]
        );
        assert!(s.contact[0], "{name}: {s:?}");
        assert!(a[1..].iter().all(|x| x.abs() < 1e-3), "{name}: {a:?}");
        if name == "shaft" {
            let f = p.shaft_forces_n()[0];
            assert!(f.x < -0.5 * tau / l, "{name}: shaft force {f}");
        }
    }
}

/// Hips locked at 1 rad (toes forward and 3 cm above the ground), each leg's shaft resting
/// on the front top edge of a 6 cm box under it: the shafts carry the whole robot, each a
/// share, the toes and the belly nothing.
fn a_shaft_on_an_edge_carries_the_body(model: LegModel) {
    let cfg = cfg_for("flat", model);
    let th = 1.0f64;
    let (s_edge, z_edge) = (0.10, 0.06);
    let hip_z = z_edge + s_edge * th.cos() + LEG_RADIUS_M / th.sin() + 2e-4;
    let boxes = cfg
        .legs
        .iter()
        .map(|lc| {
            let x_edge = lc.hip_x_m + s_edge * th.sin();
            super::super::boulders::Boulder::cuboid(
                Vector3::new(x_edge - 0.03, lc.hip_y_m, z_edge / 2.0),
                Vector3::new(0.03, 0.02, z_edge / 2.0),
                UnitQuaternion::identity(),
            )
        })
        .collect();
    let mut p = DynamicPlant::bare(&cfg, Terrain::with_boulders(boxes), &[th; LEG_COUNT]);
    p.place(
        &Vector3::new(0.0, 0.0, hip_z),
        &UnitQuaternion::identity(),
        &[th; LEG_COUNT],
    );
    p.lock_hips(Some(&[th; LEG_COUNT]));
    for _ in 0..1500 {
        p.step(&[0.0; LEG_COUNT], 1e-3);
    }
    let s = p.state().clone();
    let shafts = p.shaft_forces_n();
    let fz: f64 = shafts.iter().map(|f| f.z).sum();
    let w = mg(&cfg);
    println!(
        "shafts Fz {:?}, Σ {fz:.2} N of {w:.2}; body z {:.4} (placed {hip_z:.4}); load {:?}",
        shafts.map(|f| (f.z * 100.0).round() / 100.0),
        s.body_position_m.z,
        s.hip_load_torque_nm
    );
    assert!(s.body_up, "the belly touches: {s:?}");
    assert!((fz - w).abs() < 0.03 * w, "Σ shaft Fz {fz} vs weight {w}");
    for k in 0..LEG_COUNT {
        assert!(shafts[k].z > 0.05 * w, "leg {k}: shaft {}", shafts[k]);
        // What the leg reports is the shaft's (the toe is in the air).
        assert!(
            (s.toe_force_world_n[k] - shafts[k]).norm() < 0.01 * w,
            "leg {k}: {} vs {}",
            s.toe_force_world_n[k],
            shafts[k]
        );
        // The shaft's load on the forward-leaning leg turns it up, +θ, against the lock.
        assert!(s.hip_load_torque_nm[k] > 0.1, "leg {k}: {s:?}");
    }
    assert!((s.body_position_m.z - hip_z).abs() < 0.01, "{s:?}");
}

/// Dropped from 3 cm onto boulders with the hips free, the mechanical energy (including
/// the shafts' contact springs) never rises above where it started.
fn a_free_drop_onto_boulders_creates_no_energy(model: LegModel) {
    for dt in VALIDATED_STEPS_S {
        for (t, h) in [("boulders:1", 0.04), ("boulders:2", 0.09)] {
            let mut cfg = cfg_for(t, model);
            cfg.sim.rock_height_m = h;
            let (e0, worst, last) = drop_energy_j(&cfg, dt);
            println!("dt {dt} {t} ({h} m): E0 {e0:.4} J, max rise {worst:.6} J, end {last:.4} J");
            assert!(
                worst < 0.01 * mg(&cfg) * 0.03,
                "{t}: energy rose by {worst} J"
            );
            assert!(last < e0, "{t}: the drop dissipates");
        }
    }
}

/// `boulders:1`, sitting, the legs driven round by a swinging torque through the boulders:
/// two runs give bit-identical states.
fn boulders_give_bit_identical_states(model: LegModel) {
    let run = || {
        let cfg = cfg_for("boulders:1", model);
        let mut p = DynamicPlant::new(&cfg, terrain(&cfg));
        let mut trace = Vec::new();
        for i in 0..1500 {
            let tau = [3.0 * (i as f64 * 0.004).sin(); LEG_COUNT];
            let st = format!("{:?}", p.step(&tau, 1e-3));
            trace.push(format!("{st} {:?}", p.shaft_forces_n()));
        }
        trace
    };
    assert_eq!(run(), run());
}

both_leg_models!(a_leg_swung_into_a_box_face_stops_at_it);
both_leg_models!(a_shaft_on_an_edge_carries_the_body);
both_leg_models!(a_free_drop_onto_boulders_creates_no_energy);
both_leg_models!(boulders_give_bit_identical_states);
