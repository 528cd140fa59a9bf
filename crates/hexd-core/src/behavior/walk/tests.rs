use super::*;
use crate::behavior::stand::tests::obs_at;
use std::f64::consts::PI;

const DT: f64 = 0.005;

fn run(w: &mut Walk, obs: &Observation, secs: f64) -> Vec<LegTargets> {
    (0..(secs / DT).round() as usize)
        .map(|_| w.step(obs, DT))
        .collect()
}

#[test]
fn clock_duty_centre_and_continuity() {
    let (d, s, o) = (0.55, 0.7, 0.1);
    let n = 10_000;
    let mut stance = 0;
    let mut prev = clock_angle(0.0, d, s, o).0;
    for i in 1..=n {
        let p = i as f64 / n as f64;
        if in_stance(p - 0.5 / n as f64, d) {
            stance += 1;
        }
        let (a, _, _) = clock_angle(p, d, s, o);
        // Monotone decreasing, continuous (no jump bigger than the flight slope allows).
        assert!(a < prev, "{p}");
        assert!(prev - a < 2.0 * TAU / ((1.0 - d) * n as f64), "{p}");
        prev = a;
    }
    assert!((stance as f64 / n as f64 - d).abs() < 1e-3);
    // Stance centred on φ_0, spans φ_0 ± φ_s/2; one cycle is one turn.
    assert!((clock_angle(d / 2.0, d, s, o).0 - o).abs() < 1e-12);
    assert!((clock_angle(0.0, d, s, o).0 - (o + s / 2.0)).abs() < 1e-12);
    assert!((clock_angle(d - 1e-12, d, s, o).0 - (o - s / 2.0)).abs() < 1e-9);
    assert!((clock_angle(1.0, d, s, o).0 - (o + s / 2.0 - TAU)).abs() < 1e-12);
    // Analytic slope matches a finite difference.
    for p in [0.1, 0.3, 0.7, 0.9, 2.45] {
        let h = 1e-7;
        let fd = (clock_angle(p + h, d, s, o).0 - clock_angle(p - h, d, s, o).0) / (2.0 * h);
        assert!((fd - clock_angle(p, d, s, o).1).abs() < 1e-5);
    }
}

#[test]
fn smoothed_corners_keep_the_clock_and_remove_the_speed_steps() {
    let (d, s, o, w) = (0.55, 0.7, 0.0, 0.1);
    let n = 20_000;
    let mut prev_rate = clock_angle_smooth(0.0, d, s, o, w).1;
    let mut max_rate_step: f64 = 0.0;
    for i in 0..=2 * n {
        let p = i as f64 / n as f64;
        let (a, r, _) = clock_angle_smooth(p, d, s, o, w);
        let (a0, _, _) = clock_angle(p, d, s, o);
        let f = p - p.floor();
        let near = f.min(1.0 - f) <= w / 2.0 || (f - d).abs() <= w / 2.0;
        if !near {
            assert!((a - a0).abs() < 1e-12, "{p}");
        } else {
            // Within a blend zone: close to the original, never beyond |Δslope|·w/8.
            assert!((a - a0).abs() <= (TAU / (1.0 - d) - s / d + s / d) * w / 8.0 + 1e-9);
        }
        assert!(r < 0.0, "still one rotational direction");
        max_rate_step = max_rate_step.max((r - prev_rate).abs());
        prev_rate = r;
    }
    // The slope changes by at most Δslope/(w·n) per sample: no step.
    let dv = TAU / (1.0 - d);
    assert!(max_rate_step < 1.1 * dv / (w * n as f64), "{max_rate_step}");
    // Finite-difference slope agrees inside the zones too.
    for p in [0.01, 0.54, 0.57, 0.98] {
        let h = 1e-7;
        let fd = (clock_angle_smooth(p + h, d, s, o, w).0
            - clock_angle_smooth(p - h, d, s, o, w).0)
            / (2.0 * h);
        assert!(
            (fd - clock_angle_smooth(p, d, s, o, w).1).abs() < 1e-4,
            "{p}"
        );
    }
    assert!((clock_angle_smooth(d / 2.0, d, s, o, w).0 - o).abs() < 1e-12);
}

#[test]
fn speed_zero_stands_in_the_clock_pose() {
    let cfg = Config::default();
    let obs = obs_at([0.1, -0.05, 0.0, 0.02, 0.3, -0.2]);
    let mut w = Walk::new(&cfg, &obs, None);
    let out = run(&mut w, &obs, 3.0);
    assert!(w.is_standing() && w.is_settled());
    let last = out.last().copied().unwrap_or(LegTargets::hold([9.0; 6]));
    for a in last.angle_rad {
        assert!((a - cfg.walk.offset_rad).abs() < 1e-9, "{last:?}");
    }
    assert_eq!(w.clock().1, 0.0);
}

/// Walk forward at full speed; returns the targets after the start.
fn walk_forward(cfg: &Config, speed: f64, secs: f64) -> (Walk, Vec<LegTargets>) {
    let obs = obs_at([cfg.walk.offset_rad; 6]);
    let mut w = Walk::new(cfg, &obs, None);
    run(&mut w, &obs, cfg.walk.ramp_s + 0.1);
    assert!(w.is_standing());
    w.set_walk_command(speed, 0.0);
    let out = run(&mut w, &obs, secs);
    (w, out)
}

#[test]
fn forward_walk_recirculates_one_way_with_tripods_half_a_period_apart() {
    let cfg = Config::default();
    let (w, out) = walk_forward(&cfg, 1.0, 8.0);
    // Constant recirculation direction: θ never increases.
    for pair in out.windows(2) {
        for k in 0..LEG_COUNT {
            assert!(
                pair[1].angle_rad[k] <= pair[0].angle_rad[k] + 1e-9,
                "leg {k}"
            );
            assert!(pair[1].velocity_rad_s[k] <= 1e-9);
        }
    }
    // Full speed reached: period_s.
    let (_, nu) = w.clock();
    assert!((nu - 1.0 / cfg.walk.period_s).abs() < 1e-9, "{nu}");
    // Tripods: legs in one tripod move together, the tripods are half a turn apart in phase
    // (with φ_s < π and d > ½, one is in stance whenever the other is in flight's middle).
    let last = out[out.len() - 1];
    for k in [2, 4] {
        assert!((last.angle_rad[k] - last.angle_rad[0]).abs() < 1e-9);
    }
    for k in [3, 5] {
        assert!((last.angle_rad[k] - last.angle_rad[1]).abs() < 1e-9);
    }
    let (p, _) = w.clock();
    let c = cfg.walk.corner_fraction;
    let a0 = clock_angle_smooth(p, cfg.walk.duty, cfg.walk.sweep_rad, 0.0, c).0;
    let a1 = clock_angle_smooth(p + 0.5, cfg.walk.duty, cfg.walk.sweep_rad, 0.0, c).0;
    let d = ((last.angle_rad[0] - last.angle_rad[1]) - (a0 - a1)).rem_euclid(TAU);
    assert!(d < 1e-6 || TAU - d < 1e-6, "{d}");
    // Several turns done.
    assert!(last.angle_rad[0] < -3.0 * TAU);
}

#[test]
fn feed_forward_matches_the_motion() {
    let cfg = Config::default();
    let (_, out) = walk_forward(&cfg, 0.7, 6.0);
    let mut worst: f64 = 0.0;
    for pair in out.windows(2) {
        for k in 0..LEG_COUNT {
            let fd = (pair[1].angle_rad[k] - pair[0].angle_rad[k]) / DT;
            // Compare away from the stance/flight corners where the slope switches.
            let v = pair[1].velocity_rad_s[k];
            if (fd - v).abs() > 0.5 * v.abs().max(1.0) {
                continue;
            }
            worst = worst.max((fd - v).abs());
        }
    }
    assert!(worst < 0.2, "{worst}");
}

#[test]
fn negative_speed_runs_the_clock_in_reverse() {
    let cfg = Config::default();
    let (w, out) = walk_forward(&cfg, -1.0, 6.0);
    for pair in out.windows(2) {
        for k in 0..LEG_COUNT {
            assert!(pair[1].angle_rad[k] >= pair[0].angle_rad[k] - 1e-9);
        }
    }
    assert!(w.clock().1 < 0.0);
    assert!(out[out.len() - 1].angle_rad[0] > 2.0 * TAU);
}

#[test]
fn speed_maps_to_the_period_range() {
    let w = WalkConfig::default();
    assert_eq!(speed_to_frequency_hz(&w, 0.0), 0.0);
    assert!((speed_to_frequency_hz(&w, 1.0) - 1.0 / w.period_s).abs() < 1e-12);
    assert!((speed_to_frequency_hz(&w, -1.0) + 1.0 / w.period_s).abs() < 1e-12);
    assert!((speed_to_frequency_hz(&w, 1e-6) - 1.0 / w.max_period_s).abs() < 1e-6);
    assert!((speed_to_frequency_hz(&w, 7.0) - 1.0 / w.period_s).abs() < 1e-12);
}

/// The clock's flight rate at full speed, (2π − φ_s)/((1 − d)·t_c), with a margin for the
/// corner blends: no target step may be faster.
fn max_flight_rate(cfg: &Config) -> f64 {
    1.1 * (TAU - cfg.walk.sweep_rad) / ((1.0 - cfg.walk.duty) * cfg.walk.period_s)
}

#[test]
fn start_is_smooth() {
    let cfg = Config::default();
    let (_, out) = walk_forward(&cfg, 1.0, 4.0);
    // No target jump bigger than what 6 rad/s allows, and the first cycle barely moves.
    assert!((out[0].angle_rad[1] - cfg.walk.offset_rad).abs() < 1e-3);
    let n = (cfg.walk.ramp_s / DT).round() as usize;
    for (i, pair) in out.windows(2).enumerate() {
        // The start swing is a minimum-jerk half turn (peak 1.875·π/ramp_s); afterwards the
        // flight speed grows with the clock to (2π − φ_s)/((1 − d)·t_c).
        let bound = if i < n { 6.0 } else { max_flight_rate(&cfg) };
        for k in 0..LEG_COUNT {
            assert!((pair[1].angle_rad[k] - pair[0].angle_rad[k]).abs() < bound * DT);
        }
    }
    // Tripod {0,2,4} holds mid-stance while {1,3,5} swings to mid-flight (π back).
    let at = out[n - 1];
    assert!((at.angle_rad[0] - cfg.walk.offset_rad).abs() < 1e-9);
    assert!((at.angle_rad[1] - (cfg.walk.offset_rad - std::f64::consts::PI)).abs() < 1e-9);
}

#[test]
fn a_start_swing_blocked_behind_its_toe_yields_instead_of_pushing_at_the_limit() {
    let cfg = Config::default();
    let mut obs = obs_at([cfg.walk.offset_rad; 6]);
    let mut w = Walk::new(&cfg, &obs, None);
    run(&mut w, &obs, cfg.walk.ramp_s + 0.1);
    assert!(w.is_standing());
    w.set_walk_command(1.0, 0.0);
    // Leg 5 (tripod B) cannot swing out of the standing pose: a face behind it holds it at
    // its limit, pushing backward (θ decreasing) toward its receding start target.
    let limit_nm =
        cfg.motor.torque_constant_nm_per_a * cfg.motor.gear_ratio * cfg.drive.current_limit_a;
    obs.current_limit_a = [cfg.drive.current_limit_a; LEG_COUNT];
    obs.torque_nm[5] = -limit_nm;
    let n = (0.5 * cfg.walk.ramp_s / DT).round() as usize;
    let mut yielded_at = None;
    let mut lagging_from = None;
    for i in 0..n {
        let t = w.step(&obs, DT);
        if yielded_at.is_none()
            && (t.angle_rad[5] - obs.angle_rad[5]).abs() > cfg.walk.stall_error_rad
        {
            lagging_from.get_or_insert(i as f64 * DT);
        }
        if w.status().walk.is_some_and(|s| s.yielding[5]) {
            yielded_at.get_or_insert(i as f64 * DT);
            // The demand the drive's cascade sees is bounded: the target is drawn back to
            // within the yield fraction's reach of where the leg is.
            let k_vel = cfg.drive.vel_gain * cfg.motor.gear_ratio.powi(2) / TAU;
            let pg = compliance::walk_gains(&cfg, GaitPhase::Stance).pos_gain;
            let e = t.angle_rad[5] - obs.angle_rad[5];
            let tau = k_vel * (pg * e + t.velocity_rad_s[5] - obs.velocity_rad_s[5]);
            assert!(
                tau.abs() <= cfg.walk.yield_current_fraction * limit_nm * (1.0 + 1e-9),
                "{tau} N·m"
            );
        }
    }
    let at = yielded_at.expect("the blocked start swing yields");
    let from = lagging_from.expect("the swing got ahead of the leg");
    assert!(at - from <= cfg.walk.stall_s + 2.0 * DT, "{from} → {at}");
}

#[test]
fn stop_ends_standing_at_the_offset_same_direction() {
    let cfg = Config::default();
    let (mut w, _) = walk_forward(&cfg, 1.0, 5.3);
    let obs = obs_at([0.0; 6]);
    w.set_walk_command(0.0, 0.0);
    let out = run(&mut w, &obs, 5.0);
    assert!(w.is_standing());
    for pair in out.windows(2) {
        for k in 0..LEG_COUNT {
            assert!(
                pair[1].angle_rad[k] <= pair[0].angle_rad[k] + 1e-9,
                "leg {k}"
            );
            let d = (pair[1].angle_rad[k] - pair[0].angle_rad[k]).abs();
            assert!(
                d < max_flight_rate(&cfg) * DT,
                "{d} leg {k} {:?} {:?}",
                pair[0],
                pair[1]
            );
        }
    }
    let last = out[out.len() - 1];
    for a in last.angle_rad {
        let r = (a - cfg.walk.offset_rad) / TAU;
        assert!((r - r.round()).abs() < 1e-9, "{last:?}");
    }
    assert_eq!(last.velocity_rad_s, [0.0; 6]);
    // And it starts again from there.
    w.set_walk_command(0.5, 0.0);
    run(&mut w, &obs, 3.0);
    assert!(!w.is_standing() && w.clock().1 > 0.0);
}

#[test]
fn turn_changes_the_sweeps_differentially() {
    let cfg = Config::default();
    let obs = obs_at([0.0; 6]);
    let mut w = Walk::new(&cfg, &obs, None);
    run(&mut w, &obs, 1.2);
    w.set_walk_command(1.0, 1.0);
    run(&mut w, &obs, 3.0);
    let g = cfg.walk.turn_gain;
    assert!((w.sweep_of(0) - cfg.walk.sweep_rad * (1.0 - g)).abs() < 1e-9);
    assert!((w.sweep_of(4) - cfg.walk.sweep_rad * (1.0 + g)).abs() < 1e-9);
    assert_eq!(w.walk_state().1, 1.0);
}

#[test]
fn the_reported_walk_speed_is_the_ramped_command_not_the_clock_rate() {
    let cfg = Config::default();
    for speed in [0.5, 1.0, 0.1] {
        let (w, _) = walk_forward(&cfg, speed, 6.0);
        let (reported, _) = w.walk_state();
        assert!((reported - speed).abs() < 1e-9, "{speed}: {reported}");
    }
    // Backward, and the map's two ends.
    let (w, _) = walk_forward(&cfg, -0.5, 6.0);
    assert!((w.walk_state().0 + 0.5).abs() < 1e-9);
    let wc = &cfg.walk;
    assert_eq!(frequency_to_speed(wc, 0.0), 0.0);
    assert_eq!(frequency_to_speed(wc, 0.1 / wc.max_period_s), 0.0);
    assert!((frequency_to_speed(wc, 1.0 / wc.period_s) - 1.0).abs() < 1e-12);
    for s in [-1.0, -0.3, 0.2, 0.7] {
        let f = speed_to_frequency_hz(wc, s);
        assert!((frequency_to_speed(wc, f) - s).abs() < 1e-12);
    }
}

#[test]
fn turning_in_place_runs_the_sides_in_opposite_directions_with_the_tripods_alternating() {
    let cfg = Config::default();
    let obs = obs_at([0.0; 6]);
    let mut w = Walk::new(&cfg, &obs, None);
    run(&mut w, &obs, cfg.walk.ramp_s + 0.1);
    w.set_walk_command(0.0, 1.0);
    run(&mut w, &obs, 4.0);
    assert!(
        !w.is_standing() && w.clock().1 > 0.0,
        "the clock runs at speed 0"
    );
    let (speed, turn) = w.walk_state();
    assert_eq!(speed, 0.0);
    assert!((turn - 1.0).abs() < 1e-9, "{turn}");
    let before = w.last.angle_rad;
    let stance = w.stance_flags();
    run(&mut w, &obs, 2.0);
    for k in 0..LEG_COUNT {
        let moved = w.last.angle_rad[k] - before[k];
        // turn > 0 turns left: the right side walks forward (θ falls), the left backward.
        if is_left(k) {
            assert!(moved > 1.0, "leg {k}: {moved}");
        } else {
            assert!(moved < -1.0, "leg {k}: {moved}");
        }
    }
    // The left legs are in stance exactly with their right tripod-mates.
    for _ in 0..100 {
        run(&mut w, &obs, 0.013);
        let st = w.stance_flags();
        assert_eq!(st[0], st[4]);
        assert_eq!(st[2], st[4]);
        assert_eq!(st[1], st[3]);
        assert_eq!(st[1], st[5]);
    }
    assert!(stance.iter().any(|s| *s));
    // A walking command stops the spin (through the standing pose), then walks forward.
    w.set_walk_command(1.0, 0.0);
    let mut stood = false;
    for _ in 0..(6.0 / DT) as usize {
        w.step(&obs, DT);
        stood |= w.is_standing();
    }
    assert!(stood, "the gait changes through the standing pose");
    let before = w.last.angle_rad;
    run(&mut w, &obs, 1.0);
    assert!((0..LEG_COUNT).all(|k| w.last.angle_rad[k] < before[k] - 1.0));
}

#[test]
fn resume_keeps_the_command() {
    let cfg = Config::default();
    let (w, _) = walk_forward(&cfg, 0.6, 3.0);
    let r = w
        .walk_resume()
        .unwrap_or_else(|| panic!("walk has a resume"));
    assert_eq!((r.kind, r.speed, r.turn), (BehaviorKind::Walk, 0.6, 0.0));
    let obs = obs_at([0.2; 6]);
    let mut w2 = Walk::new(&cfg, &obs, Some(&r));
    run(&mut w2, &obs, 4.0);
    assert!(w2.clock().1 > 0.0);
}

#[test]
fn pause_stops_then_stands_reactively_and_resumes() {
    let cfg = Config::default();
    let (w, _) = walk_forward(&cfg, 1.0, 4.2);
    let obs = obs_at([0.0; 6]);
    let mut p = crate::behavior::pause(Box::new(w), &cfg, &obs);
    // Still walking (stopping) at first, then the reactive stand.
    assert_eq!(p.kind(), BehaviorKind::Walk);
    assert!(!p.is_settled());
    let mut prev: Option<LegTargets> = None;
    for _ in 0..(5.0 / DT) as usize {
        let t = p.step(&obs, DT);
        if let Some(q) = prev {
            for k in 0..LEG_COUNT {
                assert!((t.angle_rad[k] - q.angle_rad[k]).abs() < max_flight_rate(&cfg) * DT);
            }
        }
        prev = Some(t);
    }
    assert!(p.is_settled());
    assert_eq!(p.kind(), BehaviorKind::ReactiveStand);
    let r = p
        .walk_resume()
        .unwrap_or_else(|| panic!("pause keeps the resume"));
    assert_eq!(r.speed, 1.0);
    let mut again = crate::behavior::make(r.kind, &cfg, &obs, Some(&r));
    assert_eq!(again.kind(), BehaviorKind::Walk);
    for _ in 0..(4.0 / DT) as usize {
        again.step(&obs, DT);
    }
    assert!(again.walk_state().0 > 0.5);
}

/// The stiff walk, too, stops being "on its feet" when its legs are loaded where an upright
/// robot's never are (pointing out of the body's top), and reports it like the compliant one.
#[test]
fn the_stiff_walk_watches_its_footing_too() {
    for tracking in [WalkTracking::Stiff, WalkTracking::Compliant] {
        let mut cfg = Config::default();
        cfg.walk.tracking = tracking;
        let verdict = |top_nm: f64| {
            let mut obs = obs_at([cfg.walk.offset_rad; 6]);
            let mut w = Walk::new(&cfg, &obs, None);
            w.set_walk_command(1.0, 0.0);
            for _ in 0..(8.0 / DT) as usize {
                let t = w.step(&obs, DT);
                obs.angle_rad = t.angle_rad;
                // Legs pointing out of the top (within 1 rad of θ = π) carry `top_nm`, the
                // others a stance share.
                obs.torque_nm = t.angle_rad.map(|a| {
                    let from_top = a.rem_euclid(TAU) - PI;
                    if from_top.abs() < 1.0 { top_nm } else { 1.0 }
                });
            }
            let status = w.status();
            let walk = status.walk.expect("every walk reports its walking status");
            walk.off_feet
        };
        assert!(verdict(0.0).is_none(), "{tracking:?}");
        assert!(verdict(3.0).is_some(), "{tracking:?}");
    }
}

#[test]
fn an_extended_clock_keeps_the_nominal_stance_and_lengthens_it_at_both_ends() {
    let (d, sw, o, e) = (0.55, 1.1, 0.1, 0.12);
    for i in 0..=100 {
        // Every point of the nominal stance: the same angle.
        let p = 3.0 + d * i as f64 / 100.0 * 0.999;
        let (pe, de, se) = extended_clock(p, d, sw, e);
        let a = clock_angle(p, d, sw, o).0;
        let ae = clock_angle(pe, de, se, o).0;
        assert!((a - ae).abs() < 1e-9, "{p}: {a} {ae}");
        assert!(in_stance(pe, de));
    }
    // e/2 before and after it the leg is in stance too, and beyond that in flight.
    for (p, st) in [
        (3.0 - 0.05, true),
        (3.0 - 0.07, false),
        (3.0 + d + 0.05, true),
        (3.0 + d + 0.07, false),
    ] {
        let (pe, de, _) = extended_clock(p, d, sw, e);
        assert_eq!(in_stance(pe, de), st, "{p}");
    }
    // The angle stays continuous and one-way over a whole turn.
    assert_one_way_over_a_turn(d, sw, o, e);
    // No extension: the plain clock.
    assert_eq!(extended_clock(1.3, d, sw, 0.0), (1.3, d, sw));
}

#[test]
fn the_tilt_guard_holds_the_clock_and_the_turn_of_a_body_heading_for_its_pitch_limit() {
    use crate::model::attitude::ImuSample;
    let mut cfg = Config::default();
    cfg.walk.tilt_guard = true;
    let lim = cfg.walk.tilt_pitch_limit_rad;
    let mut obs = obs_at([0.0; 6]);
    let mut w = Walk::new(&cfg, &obs, None);
    run(&mut w, &obs, cfg.walk.ramp_s + 0.1);
    w.set_walk_command(1.0, 1.0);
    obs.body = Some(ImuSample::from_euler([0.0; 3], [0.0; 3]));
    run(&mut w, &obs, 3.0);
    let (c0, _) = w.clock();
    let sweep0 = w.sweep_of(0);
    assert!(w.status().walk.is_some_and(|s| s.tilt_clock_factor == 1.0));
    // Nose up past the slow band and still rising: within the horizon it would pass the
    // limit, so the clock holds and the turn ramps out; the body is not at the limit, so the
    // walk does not ask to stop.
    let rate = lim / cfg.walk.tilt_horizon_s;
    obs.body = Some(ImuSample::from_euler(
        [0.0, 0.6 * lim, 0.0],
        [0.0, rate, 0.0],
    ));
    run(&mut w, &obs, 0.5);
    let (c1, _) = w.clock();
    run(&mut w, &obs, 1.5);
    let (c2, _) = w.clock();
    assert!(c2 - c1 < 1e-9, "the clock moved {} cycles", c2 - c1);
    assert!(c1 > c0, "it ran before the guard");
    let g = cfg.walk.turn_gain;
    assert!(
        (w.sweep_of(0) - cfg.walk.sweep_rad).abs() < 1e-9,
        "turning: sweep {} (was {sweep0}, gain {g})",
        w.sweep_of(0)
    );
    let status = w.status().walk.expect("walk status");
    assert_eq!(status.tilt_clock_factor, cfg.walk.tilt_min_clock);
    assert!(status.tilt_stop.is_none());
    // Back to level: walking and turning again.
    obs.body = Some(ImuSample::from_euler([0.0; 3], [0.0; 3]));
    run(&mut w, &obs, 2.0);
    assert!(w.clock().0 > c2 + 0.5);
    assert!((w.sweep_of(0) - cfg.walk.sweep_rad * (1.0 - g)).abs() < 1e-9);
    // The body itself at the limit: the walk asks to stop.
    obs.body = Some(ImuSample::from_euler([0.0, lim, 0.0], [0.0; 3]));
    run(&mut w, &obs, 0.1);
    assert!(w.status().walk.is_some_and(|s| s.tilt_stop.is_some()));
}

#[test]
fn a_shortened_clock_keeps_the_inner_stance_and_cuts_both_ends() {
    let (d, sw, o, e) = (0.55, 1.1, 0.1, -0.1);
    let (_, de, se) = extended_clock(3.0, d, sw, e);
    assert!(
        (de - 0.45).abs() < 1e-12 && (se - 0.9).abs() < 1e-12,
        "{de} {se}"
    );
    // Every point of the shortened stance: the plain clock's angle (same stance speed).
    for i in 0..=100 {
        let p = 3.05 + 0.45 * i as f64 / 100.0 * 0.999;
        let (pe, de, se) = extended_clock(p, d, sw, e);
        let a = clock_angle(p, d, sw, o).0;
        let ae = clock_angle(pe, de, se, o).0;
        assert!((a - ae).abs() < 1e-9, "{p}: {a} {ae}");
        assert!(in_stance(pe, de));
    }
    // The nominal stance's first and last e/2 are flight now.
    for (p, st) in [
        (3.04, false),
        (3.06, true),
        (3.0 + d - 0.06, true),
        (3.0 + d - 0.04, false),
    ] {
        let (pe, de, _) = extended_clock(p, d, sw, e);
        assert_eq!(in_stance(pe, de), st, "{p}");
    }
    // Continuous and one-way over a whole turn.
    assert_one_way_over_a_turn(d, sw, o, e);
    // Never below a tenth of the stride.
    assert!((extended_clock(1.3, d, sw, -0.9).1 - 0.1).abs() < 1e-12);
}

/// The extended (or shortened, `e` < 0) clock's smoothed angle over phases 2.0 to 4.0:
/// continuous (no step of 0.1 rad or more) and one-way (never forward).
fn assert_one_way_over_a_turn(d: f64, sw: f64, o: f64, e: f64) {
    let (p0, d0, s0) = extended_clock(2.0, d, sw, e);
    let mut prev = clock_angle_smooth(p0, d0, s0, o, 0.1).0;
    for i in 1..=2000 {
        let p = 2.0 + i as f64 / 1000.0;
        let (pe, de, se) = extended_clock(p, d, sw, e);
        let a = clock_angle_smooth(pe, de, se, o, 0.1).0;
        assert!(a <= prev + 1e-12 && prev - a < 0.1, "{p}");
        prev = a;
    }
}

/// A wedged walk backs up and tries again: one leg held at its limit, pushing along its clock
/// and getting nowhere (its angle never changes), makes the clock run backward by about
/// `walk.backoff_cycles` once it has yielded for `walk.backoff_after_s`, and then forward again;
/// the free legs' feed-forward turns round with it. With the back-off off the clock only runs
/// forward, and the stuck leg yields for good.
#[test]
fn a_wedged_walk_backs_its_clock_up_and_walks_on() {
    let limit_nm = |cfg: &Config| {
        cfg.motor.torque_constant_nm_per_a * cfg.motor.gear_ratio * cfg.drive.current_limit_a
    };
    let wedged = |cfg: &Config| -> (Vec<f64>, Vec<LegTargets>, Walk) {
        let mut obs = obs_at([cfg.walk.offset_rad; 6]);
        let mut w = Walk::new(cfg, &obs, None);
        run(&mut w, &obs, cfg.walk.ramp_s + 0.1);
        w.set_walk_command(1.0, 0.0);
        obs.current_limit_a = [cfg.drive.current_limit_a; LEG_COUNT];
        obs.torque_nm[0] = -limit_nm(cfg);
        let mut clocks = Vec::new();
        let mut out = Vec::new();
        for _ in 0..(6.0 / DT) as usize {
            out.push(w.step(&obs, DT));
            clocks.push(w.clock().0);
        }
        (clocks, out, w)
    };
    let mut cfg = Config::default();
    cfg.walk.backoff_after_s = 1.5;
    let (clocks, out, w) = wedged(&cfg);
    let back: f64 = clocks
        .windows(2)
        .map(|c| (c[0] - c[1]).max(0.0))
        .sum::<f64>();
    assert!(
        back >= 0.8 * cfg.walk.backoff_cycles,
        "backed up {back} cycles"
    );
    let first_back = clocks
        .windows(2)
        .position(|c| c[1] < c[0])
        .expect("backs up");
    assert!(
        first_back as f64 * DT >= cfg.walk.backoff_after_s,
        "not before the leg is stuck"
    );
    // While backing up, a free leg's feed-forward runs the other way (θ increasing).
    let i = first_back + (0.15 / DT) as usize;
    assert!(out[i].velocity_rad_s[3] > 0.0, "{:?}", out[i]);
    // … and it walks on: the clock ends ahead of where it turned round.
    assert!(clocks.last().copied().unwrap_or(0.0) > clocks[first_back] + 0.5);
    assert!(w.backoff.count() >= 1);
    // Without the back-off the clock never runs backward.
    let mut off = cfg.clone();
    off.walk.backoff_after_s = 0.0;
    let (clocks, _, w) = wedged(&off);
    assert!(clocks.windows(2).all(|c| c[1] >= c[0]));
    assert_eq!(w.backoff.count(), 0);
}
