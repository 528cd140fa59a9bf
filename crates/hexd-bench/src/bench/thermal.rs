//! `hexd bench thermal`: minutes of walking (full speed unless told), and what it does to the windings.
//!
//! The 1.3 m trials of Table IV last seconds; the windings' time constants are tens of seconds
//! (winding) and minutes (housing), so heat only shows over a long walk. Each row walks the same
//! terrain for the same simulated time from a cold start, at one commanded speed (`--speed`,
//! default 1), with one method:
//! - `stiff walk`: `walk.tracking = "stiff"`, the stand's drive gains, no stall handling and no
//!   heat constraint (the walk as it was);
//! - `walk`: the default compliant tracking (walking gains, stall handling, heat slows the walk);
//! - `reactive walk`: the same with eq. 35's load sharing;
//! - `walk, no heat constraint` and `reactive walk, no heat constraint`: the same two with
//!   `walk.heat_min_speed = 1` (the walk never slows for heat; the supervisor's derating and
//!   over-temperature failsafe still act). With the constraint both compliant walks settle near
//!   the temperature where it holds them, so their difference shows as distance; without it, it
//!   shows as temperature, which is what Table IV's thermal claim is about.
//!
//! The bench steers like an operator keeping the robot on its line: each 0.1 s it sends the turn
//! command [`steer`] computes from the body's heading and its offset from the start line (y = 0,
//! heading +x). Without it a walk's few °/m of yaw drift walks it in circles over minutes, and on
//! `steps:` (the block under the left legs, repeated) it would walk off the blocks.
//!
//! It reports the hottest winding at the end and over the run, whether the supervisor warned
//! (derating) or its over-temperature failsafe stopped the walk, the distance and mean speed,
//! stalls, and the copper energy of the hottest and the mean leg. The rock field repeats and the
//! dynamic plant's ground follows the robot, so minutes of walking stay on the terrain asked for.
//!
//! [`thermal_run`] is one function on purpose: every figure of its row is a running extreme, a
//! sum or a first time kept by the one per-cycle closure of the run, over the run's own locals;
//! split, those twenty figures would travel as one struct between the halves of the same loop.

use super::tilt_probe::{TiltPeaks, TiltProbe};
use super::{BenchError, LimitRuns, Rig};
use hexd_control::control::api::{Command, SystemState};
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::{Config, LEG_COUNT, WalkTracking};
use serde::Serialize;

/// Default length of a run, min (the "10 minutes of walking").
pub const DEFAULT_MINUTES: f64 = 10.0;

/// One thermal run.
#[derive(Debug, Clone, Serialize)]
pub struct ThermalRow {
    pub method: String,
    /// Simulated walking time, s.
    pub duration_s: f64,
    /// Distance walked (the body's path length in the ground plane from the walk command), m,
    /// its mean rate, m/s, and the net heading change, ° (a walk that drifts walks in circles).
    pub distance_m: f64,
    pub mean_speed_m_s: f64,
    pub heading_change_deg: f64,
    /// Largest distance of the body from the start line, m (the steering's tracking error).
    pub max_cross_track_m: f64,
    /// Hottest winding at the end and over the whole run, °C, and which leg at the end.
    pub hottest_end_c: f64,
    pub hottest_max_c: f64,
    /// The hottest winding averaged over the run's last minute (or its last half when shorter),
    /// °C: the end temperature without the instant's luck (a block under a leg or not).
    pub hottest_last_minute_c: f64,
    pub hottest_leg: usize,
    /// Mean of the six windings at the end, °C: where the hottest would be if the walk shared
    /// its heat perfectly (the same total), so the most any load sharing could take off it.
    pub mean_winding_end_c: f64,
    /// First time any winding reached the warning level (the supervisor derates from there), s.
    pub warned_at_s: Option<f64>,
    /// Time the over-temperature failsafe (or a fault) stopped the walk, s.
    pub stopped_at_s: Option<f64>,
    /// Stalls the compliant tracking detected (0 for the stiff walk, which has none).
    pub stalls: u32,
    /// Fraction of the run the heat constraint slowed the walk.
    pub heat_slowed_fraction: f64,
    /// Copper energy of the hottest leg and of the mean leg, J.
    pub peak_leg_copper_j: f64,
    pub mean_leg_copper_j: f64,
    /// Longest unbroken time a leg spent at its current limit, s.
    pub longest_limit_run_s: f64,
    /// The body ended up on its back at some time of the run (the plant's truth), and when, s.
    pub flipped: bool,
    pub flipped_at_s: Option<f64>,
    /// Largest body pitch and roll over the run (plant truth), °.
    pub max_pitch_deg: f64,
    pub max_roll_deg: f64,
    /// Fraction of the run the tilt guard slowed the clock, and the times it paused the walk
    /// (each one resumed by the bench after [`TILT_RESUME_S`], as an operator would).
    pub tilt_slowed_fraction: f64,
    pub tilt_pauses: u32,
    /// What the tilt guard sees over the run, whether it is on or not ([`TiltProbe`]).
    pub tilt: TiltPeaks,
}

/// The bench resumes a walk the tilt guard paused after this long standing, s (an operator who
/// watched the robot settle).
pub const TILT_RESUME_S: f64 = 2.0;

/// The table.
#[derive(Debug, Clone, Serialize)]
pub struct ThermalTable {
    pub terrain: String,
    /// `sim.seed` and `imu.source` of the run (`none`: no tilt guard).
    pub seed: u64,
    pub imu_source: String,
    pub minutes: f64,
    /// Commanded walking speed, fraction of full speed.
    pub speed: f64,
    /// Warning level, °C (`safety.temp_warn_fraction`·T_max).
    pub warn_c: f64,
    pub rows: Vec<ThermalRow>,
}

/// Steering period, s: the turn command is recomputed this often (an operator's rate, well
/// below the walk's 1 s command ramp).
const STEER_PERIOD_S: f64 = 0.1;
/// Heading the steering aims for per metre of cross-track offset: aim at the start line this far
/// ahead, m (a pure-pursuit look-ahead of about two body lengths).
const STEER_LOOKAHEAD_M: f64 = 1.0;
/// Turn command per radian of heading error, and its bound (gentle: a full turn command while
/// walking costs speed).
const STEER_GAIN_PER_RAD: f64 = 3.0;
const STEER_MAX_TURN: f64 = 1.0;

/// The turn command that brings a body at cross-track offset `y_m` (left of the start line
/// positive) and heading `yaw_rad` (0 along the line, counter-clockwise positive) back onto the
/// line: aim at the line [`STEER_LOOKAHEAD_M`] ahead, turn in proportion to the heading error.
/// Positive turn is counter-clockwise (left), as `PUT /walk`.
pub fn steer(y_m: f64, yaw_rad: f64) -> f64 {
    if !y_m.is_finite() || !yaw_rad.is_finite() {
        return 0.0;
    }
    let want = (-y_m).atan2(STEER_LOOKAHEAD_M);
    let err = (want - yaw_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
        - std::f64::consts::PI;
    (STEER_GAIN_PER_RAD * err).clamp(-STEER_MAX_TURN, STEER_MAX_TURN)
}

/// Walk `seconds` on `terrain` from a cold start with `tracking`, reactive or not, with the
/// heat constraint (`walk.heat_min_speed` as configured) or without it (1: never slow).
pub fn thermal_run(
    cfg: &Config,
    terrain: &str,
    seconds: f64,
    tracking: WalkTracking,
    reactive: bool,
    heat_constraint: bool,
    speed: f64,
) -> Result<ThermalRow, BenchError> {
    let mut c = cfg.clone();
    c.walk.tracking = tracking;
    if !heat_constraint {
        c.walk.heat_min_speed = 1.0;
    }
    c.sim.terrain = terrain.to_string();
    c.can.interface = "sim".into();
    let mut rig = Rig::new(&c)?;
    rig.must("arm", Command::Arm(true))?;
    rig.run_for(1.0, |_, _| {});
    rig.must("stand", Command::SetBehavior(BehaviorKind::Stand))?;
    rig.run_for(c.stand.duration_s + 0.5, |_, _| {});
    let kind = if reactive {
        BehaviorKind::ReactiveWalk
    } else {
        BehaviorKind::Walk
    };
    rig.must("walk", Command::SetBehavior(kind))?;
    rig.must("walk command", Command::Walk { speed, turn: 0.0 })?;
    let e0: [f64; LEG_COUNT] = std::array::from_fn(|k| rig.robot().axes()[k].copper_energy_j());
    let p0 = rig.plant().body_position_m;
    let mut last_xy = [p0.x, p0.y];
    let mut path_m = 0.0f64;
    let yaw0 = rig.plant().body_rpy_rad[2];
    let t0 = rig.time_s();
    let mut limits = LimitRuns::new(&rig, c.control_dt_s());
    let warn_c = c.safety.temp_warn_fraction * c.motor.max_temp_c;
    let mut hottest_max_c = f64::NEG_INFINITY;
    let mut warned_at_s = None;
    let mut stopped_at_s = None;
    let mut stalls = 0u32;
    let mut slowed_cycles = 0u64;
    let mut cycles = 0u64;
    let mut max_cross_track_m = 0.0f64;
    let tail_from_s = seconds - (seconds / 2.0).min(60.0);
    let (mut tail_sum_c, mut tail_n) = (0.0f64, 0u64);
    let chunks = (seconds / STEER_PERIOD_S).round().max(1.0) as u64;
    let dt_s = c.control_dt_s();
    let trace = std::env::var("HEXD_TRACE").ok();
    let fine = trace.as_deref() == Some("fine");
    let trace = trace.is_some();
    let mut flipped_at_s: Option<f64> = None;
    let (mut max_pitch, mut max_roll) = (0.0f64, 0.0f64);
    let mut tilt_cycles = 0u64;
    let mut tilt_pauses = 0u32;
    let mut paused_since: Option<f64> = None;
    let mut probe = TiltProbe::new(&c.walk);
    for i in 0..chunks {
        // A walk the tilt guard paused: resumed after TILT_RESUME_S, as an operator would.
        {
            let snap = rig.snapshot();
            if stopped_at_s.is_none() && snap.paused && snap.paused_behavior == Some(kind) {
                let now = rig.time_s();
                let since = *paused_since.get_or_insert_with(|| {
                    tilt_pauses += 1;
                    now
                });
                if now - since >= TILT_RESUME_S {
                    let _ = rig.command(Command::Resume);
                    paused_since = None;
                }
            } else {
                paused_since = None;
            }
        }
        let pose = rig.plant();
        let y_m = pose.body_position_m.y - p0.y;
        let turn = steer(y_m, pose.body_rpy_rad[2] - yaw0);
        if fine {
            let snap = rig.snapshot();
            eprintln!(
                "t={:.1} x={:.2} rpy={:?} rate p={:+.0} r={:+.0} tilt_cf={:.2} turn={turn:+.2} legs={:?} paused={}",
                rig.time_s() - t0,
                pose.body_position_m.x - p0.x,
                pose.body_rpy_rad.map(|a| a.to_degrees().round()),
                snap.imu.pitch_rate_rad_s.to_degrees(),
                snap.imu.roll_rate_rad_s.to_degrees(),
                snap.imu.tilt_clock_factor,
                snap.legs
                    .iter()
                    .map(|l| l
                        .angle_rad
                        .rem_euclid(std::f64::consts::TAU)
                        .to_degrees()
                        .round())
                    .collect::<Vec<_>>(),
                snap.paused,
            );
        } else if trace && i.is_multiple_of(10) {
            let snap = rig.snapshot();
            eprintln!(
                "t={:.1} x={:.2} y={:.2} yaw={:+.0}° turn={turn:+.2} rpy={:?} {:?} {:?} temps={:?} faults={:?}",
                rig.time_s() - t0,
                pose.body_position_m.x - p0.x,
                y_m,
                (pose.body_rpy_rad[2] - yaw0).to_degrees(),
                pose.body_rpy_rad.map(|a| a.to_degrees().round()),
                snap.state,
                snap.behavior,
                rig.robot()
                    .axes()
                    .iter()
                    .map(|a| a.winding_temp_c().round())
                    .collect::<Vec<_>>(),
                snap.faults,
            );
        }
        // A command takes one control cycle of the period (its cycle is not sampled; every
        // figure here is a running extreme, a path or a cumulative counter, so none misses it).
        let mut period_s = STEER_PERIOD_S;
        if stopped_at_s.is_none() {
            // The walk's answer does not matter to the run: once the failsafe has stopped it,
            // the command is refused and the robot stands, which the row reports.
            let _ = rig.command(Command::Walk { speed, turn });
            period_s -= dt_s;
        }
        rig.run_for(period_s, |snap, s| {
            let t = s.time_s - t0;
            cycles += 1;
            path_m += (s.body_xy_m[0] - last_xy[0]).hypot(s.body_xy_m[1] - last_xy[1]);
            last_xy = s.body_xy_m;
            max_cross_track_m = max_cross_track_m.max((s.body_xy_m[1] - p0.y).abs());
            if t >= tail_from_s {
                tail_sum_c += s.winding_temp_c.iter().copied().fold(f64::MIN, f64::max);
                tail_n += 1;
            }
            for k in 0..LEG_COUNT {
                let w = s.winding_temp_c[k];
                hottest_max_c = hottest_max_c.max(w);
                if w >= warn_c && warned_at_s.is_none() {
                    warned_at_s = Some(t);
                }
            }
            limits.record(s);
            let [r, p, _] = s.body_rpy_rad;
            probe.record(snap, t, dt_s);
            if r.cos() * p.cos() < 0.0 && flipped_at_s.is_none() {
                flipped_at_s = Some(t);
                if trace {
                    eprintln!("flipped at {t:.2} s; last rose through the guard's fraction (fraction, s before): {:?}", probe.lead_s(t));
                }
            }
            max_roll = max_roll.max(s.body_rpy_rad[0].abs());
            max_pitch = max_pitch.max(s.body_rpy_rad[1].abs());
            tilt_cycles += u64::from(snap.imu.tilt_clock_factor < 1.0);
            // A pause by the tilt guard is not a stop: the bench resumes it.
            let tilt_paused = snap.paused && snap.paused_behavior == Some(kind);
            if stopped_at_s.is_none()
                && !tilt_paused
                && (snap.behavior != kind || snap.state != SystemState::Active)
            {
                stopped_at_s = Some(t);
            }
            stalls = stalls.max(snap.walking.stalls);
            slowed_cycles += u64::from(snap.walking.heat_speed_factor < 1.0);
        });
    }
    let seconds = chunks as f64 * STEER_PERIOD_S;
    let axes = rig.robot().axes();
    let temps: Vec<f64> = axes.iter().map(|a| a.winding_temp_c()).collect();
    let (hottest_leg, hottest_end_c) = temps
        .iter()
        .copied()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
    let mean_winding_end_c = temps.iter().sum::<f64>() / temps.len().max(1) as f64;
    let leg_j: Vec<f64> = (0..LEG_COUNT)
        .map(|k| axes[k].copper_energy_j() - e0[k])
        .collect();
    let distance_m = path_m;
    let turned = rig.plant().body_rpy_rad[2] - yaw0;
    let heading_change_deg =
        (turned + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    let method = match (tracking, reactive) {
        (WalkTracking::Stiff, false) => "stiff walk",
        (WalkTracking::Stiff, true) => "stiff reactive walk",
        (WalkTracking::Compliant, false) => "walk",
        (WalkTracking::Compliant, true) => "reactive walk",
    };
    // The stiff walk has no heat constraint to turn off.
    let method = if heat_constraint || tracking == WalkTracking::Stiff {
        method.to_string()
    } else {
        format!("{method}, no heat constraint")
    };
    Ok(ThermalRow {
        method,
        duration_s: seconds,
        distance_m,
        mean_speed_m_s: distance_m / seconds.max(1e-9),
        heading_change_deg: heading_change_deg.to_degrees(),
        max_cross_track_m,
        hottest_end_c,
        hottest_max_c,
        hottest_last_minute_c: tail_sum_c / tail_n.max(1) as f64,
        hottest_leg,
        mean_winding_end_c,
        warned_at_s,
        stopped_at_s,
        stalls,
        heat_slowed_fraction: slowed_cycles as f64 / cycles.max(1) as f64,
        peak_leg_copper_j: leg_j.iter().copied().fold(0.0, f64::max),
        mean_leg_copper_j: leg_j.iter().sum::<f64>() / LEG_COUNT as f64,
        longest_limit_run_s: limits.longest_s,
        flipped: flipped_at_s.is_some(),
        flipped_at_s,
        max_pitch_deg: max_pitch.to_degrees(),
        max_roll_deg: max_roll.to_degrees(),
        tilt_slowed_fraction: tilt_cycles as f64 / cycles.max(1) as f64,
        tilt_pauses,
        tilt: probe.peaks(),
    })
}

/// One row of the table: a walk and whether its heat constraint is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThermalMethod {
    /// `walk.tracking = "stiff"`, no stall handling, no heat constraint.
    Stiff,
    /// The default compliant walk.
    Walk,
    /// The compliant walk with eq. 35's load sharing.
    Reactive,
    /// The compliant walk, `walk.heat_min_speed = 1`.
    WalkNoHeat,
    /// The reactive walk, `walk.heat_min_speed = 1`.
    ReactiveNoHeat,
}

impl ThermalMethod {
    /// Every row, in the table's order.
    pub const ALL: [ThermalMethod; 5] = [
        ThermalMethod::Stiff,
        ThermalMethod::Walk,
        ThermalMethod::Reactive,
        ThermalMethod::WalkNoHeat,
        ThermalMethod::ReactiveNoHeat,
    ];

    /// Tracking, reactive, heat constraint.
    fn setup(self) -> (WalkTracking, bool, bool) {
        match self {
            ThermalMethod::Stiff => (WalkTracking::Stiff, false, true),
            ThermalMethod::Walk => (WalkTracking::Compliant, false, true),
            ThermalMethod::Reactive => (WalkTracking::Compliant, true, true),
            ThermalMethod::WalkNoHeat => (WalkTracking::Compliant, false, false),
            ThermalMethod::ReactiveNoHeat => (WalkTracking::Compliant, true, false),
        }
    }
}

/// Stiff walk, compliant walk and compliant reactive walk (with and without the heat
/// constraint), `minutes` each on `terrain`; `methods` picks the rows (empty: all of them, in
/// [`ThermalMethod::ALL`]'s order).
pub fn bench_thermal(
    cfg: &Config,
    terrain: &str,
    minutes: f64,
    speed: f64,
    methods: &[ThermalMethod],
) -> Result<ThermalTable, BenchError> {
    let seconds = minutes * 60.0;
    let methods = if methods.is_empty() {
        &ThermalMethod::ALL[..]
    } else {
        methods
    };
    let rows = methods
        .iter()
        .map(|m| {
            let (t, r, h) = m.setup();
            thermal_run(cfg, terrain, seconds, t, r, h, speed)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(ThermalTable {
        terrain: terrain.into(),
        seed: cfg.sim.seed,
        imu_source: cfg.imu.source.clone(),
        minutes,
        speed,
        warn_c: cfg.safety.temp_warn_fraction * cfg.motor.max_temp_c,
        rows,
    })
}

impl ThermalTable {
    /// Markdown.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "### Thermal run: {:.1} min of walking at speed {} on `{}` (warning level {:.0} °C; seed {}, IMU {})\n\n",
            self.minutes, self.speed, self.terrain, self.warn_c, self.seed, self.imu_source
        );
        s.push_str("| method | distance walked m | mean speed m/s | net heading change ° | farthest off the line m | hottest winding at end °C | mean winding at end °C | hottest, last minute's mean °C | hottest over the run °C | warned at s | failsafe stopped the walk at s | stalls | heat-slowed | peak / mean leg copper J | longest run at current limit s | flipped at s | max pitch / roll ° | tilt-slowed | tilt pauses | guard's peak fraction (p99.9) |\n");
        s.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
        let t = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:.0}"));
        for r in &self.rows {
            s.push_str(&format!(
                "| {} | {:.1} | {:.3} | {:+.0} | {:.2} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {} | {:.0} % | {:.0} / {:.0} | {:.3} | {} | {:.0} / {:.0} | {:.0} % | {} | {:.2} ({:.2}) |\n",
                r.method,
                r.distance_m,
                r.mean_speed_m_s,
                r.heading_change_deg,
                r.max_cross_track_m,
                r.hottest_end_c,
                r.mean_winding_end_c,
                r.hottest_last_minute_c,
                r.hottest_max_c,
                t(r.warned_at_s),
                t(r.stopped_at_s),
                r.stalls,
                100.0 * r.heat_slowed_fraction,
                r.peak_leg_copper_j,
                r.mean_leg_copper_j,
                r.longest_limit_run_s,
                t(r.flipped_at_s),
                r.max_pitch_deg,
                r.max_roll_deg,
                100.0 * r.tilt_slowed_fraction,
                r.tilt_pauses,
                r.tilt.max_fraction,
                r.tilt.p999_fraction,
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steering_turns_back_toward_the_line_and_is_bounded() {
        assert_eq!(steer(0.0, 0.0), 0.0);
        // Left of the line, heading along it: turn right (clockwise, negative).
        assert!(steer(0.2, 0.0) < 0.0);
        assert!(steer(-0.2, 0.0) > 0.0);
        // On the line but heading left: turn right.
        assert!(steer(0.0, 0.1) < 0.0);
        assert!((steer(0.0, 0.1) + STEER_GAIN_PER_RAD * 0.1).abs() < 1e-12);
        // Heading back toward the line at the look-ahead's angle: nothing to correct.
        assert!(steer(0.3, (-0.3f64).atan2(STEER_LOOKAHEAD_M)).abs() < 1e-12);
        // Wrapped: a heading of 350° is −10°.
        let a = steer(0.0, 350f64.to_radians());
        let b = steer(0.0, -10f64.to_radians());
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        for (y, yaw) in [
            (5.0, 3.0),
            (-5.0, -3.0),
            (f64::NAN, 0.0),
            (0.0, f64::INFINITY),
        ] {
            let t = steer(y, yaw);
            assert!(t.abs() <= STEER_MAX_TURN && t.is_finite(), "{y} {yaw}: {t}");
        }
    }

    /// The mean winding bounds what sharing could do: it lies between the coolest and the
    /// hottest winding, and a short walk warms the windings it works.
    #[test]
    fn the_mean_winding_is_the_sharing_bound() {
        let cfg = Config::default();
        let r =
            thermal_run(&cfg, "flat", 8.0, WalkTracking::Compliant, true, true, 1.0).expect("run");
        assert!(r.distance_m > 1.0, "{} m", r.distance_m);
        assert!(
            r.mean_winding_end_c < r.hottest_end_c && r.mean_winding_end_c > 20.0,
            "mean {} hottest {}",
            r.mean_winding_end_c,
            r.hottest_end_c
        );
    }
}
