//! Table IV: one walking trial (normal or reactive, one seed), its per-leg and per-sector
//! copper energy, the methods' means, and the table's markdown.
//!
//! [`walk_trial_traced`] is one function on purpose, as `thermal_run` is: the trial's figures
//! are kept by its one per-cycle closure over the trial's locals, read beside the row they fill.

use crate::bench::tilt_probe::{TiltPeaks, TiltProbe};
use crate::bench::{BenchError, LimitRuns};
use hexd_control::control::api::Command;
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::{Config, LEG_COUNT, TerrainSpec, WalkTracking};
use serde::Serialize;
use std::f64::consts::{PI, TAU};

use super::{
    Comparison, FULL_SPEED_FRACTION, Trace, WALK_DISTANCE_M, WALK_TIMEOUT_S, leg_names, mean,
    open_loop_stand, rig_for, trace_legs, wrap_about_turn, yes,
};

/// One Table IV trial.
#[derive(Debug, Clone, Serialize)]
pub struct WalkTrial {
    pub seed: u64,
    pub reactive: bool,
    /// `walk.tracking = "stiff"` (the walk before compliant tracking, the rough-ground baseline).
    pub stiff: bool,
    /// Stalls the compliant tracking detected (events; 0 for a stiff walk, which has none).
    pub stalls: u32,
    /// Time to cover the distance from the walk command, s (NaN if it timed out).
    pub time_s: f64,
    pub reached: bool,
    /// Electrical energy of the six motors (copper + mechanical) over the trial, J.
    pub energy_j: f64,
    /// Copper energy over the trial, J.
    pub copper_j: f64,
    /// Largest per-leg copper energy over the trial, J, and which leg.
    pub peak_leg_copper_j: f64,
    pub peak_leg: usize,
    /// Copper energy of each leg over the trial, J.
    pub leg_copper_j: [f64; LEG_COUNT],
    /// The part of `leg_copper_j` spent while the leg was out of its stance arc (see
    /// [`out_of_stance`]), J: recirculation, and a recirculating toe that meets the block early.
    pub leg_flight_copper_j: [f64; LEG_COUNT],
    /// Each leg's copper energy split by where on its turn the leg was ([`leg_sector`], in the
    /// order of [`SECTORS`]), J.
    pub leg_sector_copper_j: [[f64; SECTORS.len()]; LEG_COUNT],
    /// Each leg's copper energy had its motor only accelerated the reflected rotor inertia along
    /// the leg's true motion, Σ (J_r·N²·α / (K_t·N))²·R·dt, J (α from the true angles at the
    /// control rate). Over the leg's copper energy it says how much of the cost is inertial.
    pub leg_inertial_copper_j: [f64; LEG_COUNT],
    pub body_up: bool,
    /// Forward progress over the trial time, m/s (from the walk command: the start, standing
    /// still while the legs gather and one tripod swings into its clock position, and the clock's
    /// ramp are in it).
    pub speed_m_s: f64,
    /// Time from the walk command until the walk runs at full speed (its ramped command reaches
    /// the command), s; NaN if it never did. The walking window runs from here to the trial's end.
    pub start_s: f64,
    /// Forward progress over the walking window's time, m/s: the speed at full speed (NaN
    /// without a window of at least one stride).
    pub walking_speed_m_s: f64,
    /// The walking speed in body lengths per second.
    pub body_lengths_per_s: f64,
    /// Progress per stride at full speed (walking speed × one clock period), m.
    pub distance_per_stride_m: f64,
    /// Heading change per metre of progress, °/m (absolute, over the whole trial).
    pub yaw_drift_deg_per_m: f64,
    /// Fraction of the walking window's control cycles with the belly on the ground (the start
    /// stands on its legs, so counting it would dilute the fraction).
    pub belly_contact_fraction: f64,
    /// Each leg's copper energy over the walking window, J: the gait's cost without the start,
    /// which both methods spend the same way (the reactive walk adapts only once walking).
    pub walking_leg_copper_j: [f64; LEG_COUNT],
    /// Time each leg's drive spent at its current limit over the trial, s.
    pub leg_limit_time_s: [f64; LEG_COUNT],
    /// Longest unbroken stretch any leg's drive spent at its current limit, s (a control cycle
    /// counts when its drive was limited for at least half of it), and which leg.
    pub longest_limit_run_s: f64,
    pub longest_limit_leg: usize,
    /// When the longest run at the current limit ended, s after the walk command.
    pub longest_limit_end_s: f64,
    /// Hottest winding over the trial, °C.
    pub hottest_winding_c: f64,
    /// What the walks' tilt guard saw over the walking window, whether it is on or not
    /// (all zero without a fresh IMU, `imu.source`).
    pub tilt: TiltPeaks,
    /// Peak leg's copper energy over the mean leg's.
    pub peak_to_mean_leg: f64,
}

/// True when the leg angle is outside the walk's stance arc φ_0 ± (φ_s/2 + the reactive walk's
/// offset bound), i.e. the leg is recirculating. Eq. 35 adapts offsets in stance only, so copper
/// energy spent out of that arc is energy the reactive walk cannot share out.
pub fn out_of_stance(cfg: &Config, angle_rad: f64) -> bool {
    let half_arc = cfg.walk.sweep_rad / 2.0 + cfg.reactive_walk.max_offset_rad;
    let from_offset = (angle_rad - cfg.walk.offset_rad + PI).rem_euclid(TAU) - PI;
    from_offset.abs() > half_arc
}

/// The sectors of a leg's turn the bench splits copper energy by: the stance arc of
/// [`out_of_stance`], the [`CORNER_SECTOR_RAD`] after it (lift-off: the leg accelerates into its
/// recirculation), the [`CORNER_SECTOR_RAD`] before it (touch-down: the leg brakes, and a loaded
/// robot's toe meets the ground early), and the rest of the recirculation (flight).
pub const SECTORS: [&str; 4] = ["stance", "lift-off", "flight", "touch-down"];

/// Width of the lift-off and touch-down sectors beyond the stance arc, rad.
pub const CORNER_SECTOR_RAD: f64 = 0.8;

/// Which of [`SECTORS`] a leg angle is in, for a walk running forward (θ decreasing in stance).
pub fn leg_sector(cfg: &Config, angle_rad: f64) -> usize {
    let half_arc = cfg.walk.sweep_rad / 2.0 + cfg.reactive_walk.max_offset_rad;
    let a = (angle_rad - cfg.walk.offset_rad + PI).rem_euclid(TAU) - PI;
    if a.abs() <= half_arc {
        0
    } else if a < -half_arc && a >= -half_arc - CORNER_SECTOR_RAD {
        1
    } else if a > half_arc && a <= half_arc + CORNER_SECTOR_RAD {
        3
    } else {
        2
    }
}

/// Averages of one method.
#[derive(Debug, Clone, Serialize)]
pub struct WalkMean {
    pub method: String,
    pub time_s: f64,
    pub energy_j: f64,
    pub copper_j: f64,
    pub peak_leg_copper_j: f64,
    /// Mean share of the peak leg's copper energy spent out of stance, %.
    pub peak_leg_out_of_stance_pct: f64,
    /// The peak leg's copper energy by [`SECTORS`], J (mean over reached trials) …
    pub peak_leg_sector_j: [f64; SECTORS.len()],
    /// … and the mean leg's, J.
    pub mean_leg_sector_j: [f64; SECTORS.len()],
    /// The peak leg's rotor-inertia copper estimate over its copper energy, % (mean over reached
    /// trials; see [`WalkTrial::leg_inertial_copper_j`]).
    pub peak_leg_inertial_pct: f64,
    /// How often each leg was the peak leg.
    pub peak_leg_counts: [usize; LEG_COUNT],
    pub reached: usize,
    pub trials: usize,
    /// Locomotion, over every trial (reached or not): forward speed over the trial, m/s …
    pub speed_m_s: f64,
    /// … the time from the walk command to full speed, s …
    pub start_s: f64,
    /// … the walking speed (at full speed, [`WalkTrial::walking_speed_m_s`]), m/s …
    pub walking_speed_m_s: f64,
    /// … in body lengths per second …
    pub body_lengths_per_s: f64,
    /// … per stride, m …
    pub distance_per_stride_m: f64,
    /// … heading drift, °/m …
    pub yaw_drift_deg_per_m: f64,
    /// … and belly contact, fraction of the time.
    pub belly_contact_fraction: f64,
    /// Leg load, over every trial: the longest unbroken time a leg sat at its current limit, s
    /// (worst trial) …
    pub longest_limit_run_s: f64,
    /// … the most-limited leg's total time at the limit, s (mean over trials) …
    pub limit_time_s: f64,
    /// … the hottest winding, °C (worst trial) …
    pub hottest_winding_c: f64,
    /// … the peak leg's copper energy over the mean leg's (mean over trials) …
    pub peak_to_mean_leg: f64,
    /// … and stalls detected (total over trials).
    pub stalls: u32,
    /// The walking window (from full speed to the end; reached trials): copper energy of the
    /// six legs, J …
    pub walking_copper_j: f64,
    /// … and of the leg that used the most in it, J.
    pub walking_peak_leg_copper_j: f64,
}

/// Table IV.
#[derive(Debug, Clone, Serialize)]
pub struct WalkTable {
    pub terrain: String,
    /// Leg names in leg order (for the peak-leg column).
    pub leg_names: Vec<String>,
    pub distance_m: f64,
    /// The walk command, a fraction of full speed.
    pub speed: f64,
    pub trials: Vec<WalkTrial>,
    pub normal: WalkMean,
    pub reactive: WalkMean,
    /// The stiff walk (`walk.tracking = "stiff"`), when the config's walk is the compliant one.
    pub stiff: Option<WalkMean>,
    /// Improvement, % (positive = reactive better): time, energy, copper, peak leg copper.
    pub improvement_pct: [f64; 4],
    pub meets_targets: bool,
}

/// One Table IV trial on `terrain` with simulator seed `seed`.
pub fn walk_trial(
    cfg: &Config,
    terrain: &str,
    seed: u64,
    reactive: bool,
) -> Result<WalkTrial, BenchError> {
    walk_trial_traced(cfg, terrain, seed, reactive, 1.0, None)
}

/// [`walk_trial`] at `speed` (the walk command, a fraction of full speed), recording the trial
/// (from the walk command) into `trace` when given.
pub fn walk_trial_traced(
    cfg: &Config,
    terrain: &str,
    seed: u64,
    reactive: bool,
    speed: f64,
    mut trace: Option<&mut Trace>,
) -> Result<WalkTrial, BenchError> {
    let mut rig = rig_for(cfg, terrain, Some(seed))?;
    open_loop_stand(&mut rig, cfg, 1.0)?;
    let kind = if reactive {
        BehaviorKind::ReactiveWalk
    } else {
        BehaviorKind::Walk
    };
    rig.must("walk", Command::SetBehavior(kind))?;
    let e0: Vec<(f64, f64)> = rig
        .robot()
        .axes()
        .iter()
        .map(|a| (a.electrical_energy_j(), a.copper_energy_j()))
        .collect();
    let x0 = rig.plant().distance_travelled_m;
    rig.must("walk command", Command::Walk { speed, turn: 0.0 })?;
    let t0 = rig.time_s();
    let yaw0 = rig.plant().body_rpy_rad[2];
    let mut body_up = true;
    let mut belly_cycles = 0u64;
    let mut cycles = 0u64;
    let mut reached = false;
    // The walking window: (time, progress, each leg's copper energy) at full speed.
    let mut full: Option<(f64, f64, [f64; LEG_COUNT])> = None;
    let debug = std::env::var("HEXD_TRACE").is_ok();
    let mut last_j: [f64; LEG_COUNT] = std::array::from_fn(|k| e0[k].1);
    let mut leg_j = [0.0f64; LEG_COUNT];
    let mut flight_j = [0.0f64; LEG_COUNT];
    let mut sector_j = [[0.0f64; SECTORS.len()]; LEG_COUNT];
    let mut inertial_j = [0.0f64; LEG_COUNT];
    let dt = cfg.control_dt_s();
    let n = cfg.motor.gear_ratio;
    // Leg-side torque of the reflected rotor inertia per rad/s², over the torque per ampere.
    let j_per_a = cfg.motor.rotor_inertia_kg_m2 * n * n / (cfg.motor.torque_constant_nm_per_a * n);
    let mut prev_angles: Option<([f64; LEG_COUNT], [f64; LEG_COUNT])> = None;
    let mut limits = LimitRuns::new(&rig, cfg.control_dt_s());
    let mut hottest_c = f64::NEG_INFINITY;
    let mut probe = TiltProbe::new(&cfg.walk);
    while rig.time_s() - t0 < WALK_TIMEOUT_S {
        rig.run_for(0.05, |snap, s| {
            limits.record(s);
            hottest_c = s.winding_temp_c.iter().copied().fold(hottest_c, f64::max);
            body_up &= s.body_up;
            if full.is_none() && snap.walk_speed >= FULL_SPEED_FRACTION * speed {
                full = Some((s.time_s, s.distance_m, s.leg_copper_energy_j));
            }
            if full.is_some() {
                probe.record(snap, s.time_s, dt);
                cycles += 1;
                belly_cycles += u64::from(!s.body_up);
            }
            if let Some(tr) = trace.as_deref_mut() {
                tr.record(t0, s);
            }
            for k in 0..LEG_COUNT {
                let d = s.leg_copper_energy_j[k] - last_j[k];
                last_j[k] = s.leg_copper_energy_j[k];
                leg_j[k] += d;
                if out_of_stance(cfg, s.angle_rad[k]) {
                    flight_j[k] += d;
                }
                sector_j[k][leg_sector(cfg, s.angle_rad[k])] += d;
            }
            if let Some((a1, a2)) = prev_angles {
                for k in 0..LEG_COUNT {
                    let alpha = (s.angle_rad[k] - 2.0 * a1[k] + a2[k]) / (dt * dt);
                    let i_a = j_per_a * alpha;
                    inertial_j[k] += i_a * i_a * cfg.motor.phase_resistance_ohm * dt;
                }
            }
            prev_angles = Some((s.angle_rad, prev_angles.map_or(s.angle_rad, |p| p.0)));
            if debug && ((s.time_s * 200.0).round() as i64) % 4 == 0 {
                let lj: Vec<String> = leg_j.iter().map(|j| format!("{j:.1}")).collect();
                eprintln!(
                    "t={:.2} x={:.2} up={} rp=[{:+.2} {:+.2}] I=[{}] lim=[{}] tq=[{}] err=[{}] th=[{}] J=[{}] {:?} {:?} speed={:.2} faults={:?}",
                    s.time_s,
                    s.distance_m,
                    s.body_up,
                    s.body_rpy_rad[0],
                    s.body_rpy_rad[1],
                    trace_legs(snap.legs.iter().map(|l| l.current_a), 1),
                    trace_legs(snap.legs.iter().map(|l| l.current_limit_a), 1),
                    trace_legs(snap.legs.iter().map(|l| l.torque_nm), 2),
                    trace_legs((0..LEG_COUNT).map(|k| s.target_rad[k] - s.angle_rad[k]), 2),
                    trace_legs(s.angle_rad.map(|a| a.rem_euclid(TAU)), 2),
                    lj.join(" "),
                    snap.state,
                    snap.behavior,
                    snap.walk_speed,
                    snap.faults
                );
            }
        });
        if rig.plant().distance_travelled_m - x0 >= WALK_DISTANCE_M {
            reached = true;
            break;
        }
    }
    let time_s = rig.time_s() - t0;
    let progress_m = rig.plant().distance_travelled_m - x0;
    let yaw_deg = wrap_about_turn(rig.plant().body_rpy_rad[2] - yaw0).to_degrees();
    let speed_m_s = progress_m / time_s.max(1e-9);
    let (start_s, walking_speed_m_s, walking_leg_copper_j) = match full {
        Some((t, x, j)) => {
            let window_s = rig.time_s() - t;
            let speed = if window_s >= cfg.walk.period_s {
                (rig.plant().distance_travelled_m - x) / window_s
            } else {
                f64::NAN
            };
            let axes = rig.robot().axes();
            (
                t - t0,
                speed,
                std::array::from_fn(|k| axes[k].copper_energy_j() - j[k]),
            )
        }
        None => (f64::NAN, f64::NAN, [f64::NAN; LEG_COUNT]),
    };
    let axes = rig.robot().axes();
    let per_leg: Vec<(f64, f64)> = axes
        .iter()
        .zip(&e0)
        .map(|(a, (e, c))| (a.electrical_energy_j() - e, a.copper_energy_j() - c))
        .collect();
    let (peak_leg, peak) = per_leg.iter().enumerate().map(|(k, (_, c))| (k, *c)).fold(
        (0, f64::NEG_INFINITY),
        |acc, x| if x.1 > acc.1 { x } else { acc },
    );
    Ok(WalkTrial {
        seed,
        reactive,
        stiff: cfg.walk.tracking == WalkTracking::Stiff,
        stalls: rig.snapshot().walking.stalls,
        time_s: if reached { time_s } else { f64::NAN },
        reached,
        energy_j: per_leg.iter().map(|p| p.0).sum(),
        copper_j: per_leg.iter().map(|p| p.1).sum(),
        peak_leg_copper_j: peak,
        peak_leg,
        leg_copper_j: std::array::from_fn(|k| per_leg[k].1),
        leg_flight_copper_j: flight_j,
        leg_sector_copper_j: sector_j,
        leg_inertial_copper_j: inertial_j,
        body_up,
        speed_m_s,
        start_s,
        walking_speed_m_s,
        body_lengths_per_s: walking_speed_m_s / cfg.robot.body_length_m,
        distance_per_stride_m: walking_speed_m_s * cfg.walk.period_s,
        walking_leg_copper_j,
        yaw_drift_deg_per_m: yaw_deg.abs() / progress_m.abs().max(1e-3),
        belly_contact_fraction: belly_cycles as f64 / cycles.max(1) as f64,
        leg_limit_time_s: limits.total_s(),
        longest_limit_run_s: limits.longest_s,
        longest_limit_leg: limits.longest_leg,
        longest_limit_end_s: limits.longest_end_s - t0,
        hottest_winding_c: hottest_c,
        tilt: probe.peaks(),
        peak_to_mean_leg: peak * LEG_COUNT as f64
            / per_leg
                .iter()
                .map(|p| p.1)
                .sum::<f64>()
                .max(f64::MIN_POSITIVE),
    })
}

fn walk_mean(method: &str, trials: &[&WalkTrial]) -> WalkMean {
    let ok: Vec<&&WalkTrial> = trials.iter().filter(|t| t.reached).collect();
    let m = |f: &dyn Fn(&WalkTrial) -> f64| mean(&ok.iter().map(|t| f(t)).collect::<Vec<_>>());
    let all =
        |f: &dyn Fn(&WalkTrial) -> f64| mean(&trials.iter().map(|t| f(t)).collect::<Vec<_>>());
    // Over the trials that have the value (a trial that never reached full speed has none).
    let finite = |f: &dyn Fn(&WalkTrial) -> f64| {
        mean(
            &trials
                .iter()
                .map(|t| f(t))
                .filter(|v| v.is_finite())
                .collect::<Vec<_>>(),
        )
    };
    WalkMean {
        method: method.into(),
        time_s: m(&|t| t.time_s),
        energy_j: m(&|t| t.energy_j),
        copper_j: m(&|t| t.copper_j),
        peak_leg_copper_j: m(&|t| t.peak_leg_copper_j),
        peak_leg_out_of_stance_pct: m(&|t| {
            100.0 * t.leg_flight_copper_j[t.peak_leg] / t.peak_leg_copper_j.max(f64::MIN_POSITIVE)
        }),
        peak_leg_sector_j: std::array::from_fn(|i| m(&|t| t.leg_sector_copper_j[t.peak_leg][i])),
        mean_leg_sector_j: std::array::from_fn(|i| {
            m(&|t| t.leg_sector_copper_j.iter().map(|l| l[i]).sum::<f64>() / LEG_COUNT as f64)
        }),
        peak_leg_inertial_pct: m(&|t| {
            100.0 * t.leg_inertial_copper_j[t.peak_leg] / t.peak_leg_copper_j.max(f64::MIN_POSITIVE)
        }),
        peak_leg_counts: std::array::from_fn(|k| ok.iter().filter(|t| t.peak_leg == k).count()),
        reached: ok.len(),
        trials: trials.len(),
        speed_m_s: all(&|t| t.speed_m_s),
        start_s: finite(&|t| t.start_s),
        walking_speed_m_s: finite(&|t| t.walking_speed_m_s),
        body_lengths_per_s: finite(&|t| t.body_lengths_per_s),
        distance_per_stride_m: finite(&|t| t.distance_per_stride_m),
        yaw_drift_deg_per_m: all(&|t| t.yaw_drift_deg_per_m),
        belly_contact_fraction: all(&|t| t.belly_contact_fraction),
        longest_limit_run_s: trials
            .iter()
            .map(|t| t.longest_limit_run_s)
            .fold(0.0, f64::max),
        limit_time_s: all(&|t| t.leg_limit_time_s.iter().copied().fold(0.0, f64::max)),
        hottest_winding_c: trials
            .iter()
            .map(|t| t.hottest_winding_c)
            .fold(f64::NEG_INFINITY, f64::max),
        peak_to_mean_leg: all(&|t| t.peak_to_mean_leg),
        stalls: trials.iter().map(|t| t.stalls).sum(),
        walking_copper_j: m(&|t| t.walking_leg_copper_j.iter().sum()),
        walking_peak_leg_copper_j: m(&|t| {
            t.walking_leg_copper_j
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
        }),
    }
}

/// The terrain trial `seed` (1, 2, …) walks: `rocks:S`, `rubble:S` and `boulders:S` give every trial a
/// field of its own (`rocks:S+seed−1`), so ten seeds are ten fields, not one field ten times;
/// other terrains are the same for every trial (their seed only varies the noise and homing).
pub fn trial_terrain(terrain: &str, seed: u64) -> String {
    match TerrainSpec::parse(terrain) {
        Ok(TerrainSpec::Rocks { seed: s }) => {
            format!("rocks:{}", s.wrapping_add(seed.saturating_sub(1)))
        }
        Ok(TerrainSpec::Rubble { seed: s }) => {
            format!("rubble:{}", s.wrapping_add(seed.saturating_sub(1)))
        }
        Ok(TerrainSpec::Boulders { seed: s }) => {
            format!("boulders:{}", s.wrapping_add(seed.saturating_sub(1)))
        }
        _ => terrain.to_string(),
    }
}

/// How much lower the reactive walk's `r` is than the open-loop walk's `n`, % (positive =
/// reactive better).
fn improvement_pct_of(n: f64, r: f64) -> f64 {
    100.0 * (n - r) / n
}

/// Table IV's experiment on another terrain and number of seeds (`hexd bench walk --terrain …
/// --seeds …`): the same 1.3 m walk, normal vs. reactive, seeds 1..=`seeds`.
pub fn bench_walk_on(cfg: &Config, terrain: &str, seeds: u64) -> Result<WalkTable, BenchError> {
    bench_walk_traced(cfg, terrain, seeds, 1.0, false).map(|(table, _)| table)
}

/// [`bench_walk_on`], with seed 1's normal and reactive trials as a [`Comparison`] when `plot`.
pub fn bench_walk_traced(
    cfg: &Config,
    terrain: &str,
    seeds: u64,
    speed: f64,
    plot: bool,
) -> Result<(WalkTable, Option<Comparison>), BenchError> {
    let dt = cfg.control_dt_s();
    let mut traces = [Trace::new("walk", dt), Trace::new("reactive walk", dt)];
    let mut trials = Vec::new();
    for seed in 1..=seeds {
        for (i, reactive) in [false, true].into_iter().enumerate() {
            let trace = (plot && seed == 1).then_some(&mut traces[i]);
            let field = trial_terrain(terrain, seed);
            trials.push(walk_trial_traced(
                cfg, &field, seed, reactive, speed, trace,
            )?);
        }
    }
    // The baseline the compliant tracking is measured against: the same walk with the stand's
    // stiff gains and no stall handling (after the others, so trials 0 and 1 stay seed 1's).
    let mut stiff_cfg = cfg.clone();
    stiff_cfg.walk.tracking = WalkTracking::Stiff;
    if cfg.walk.tracking != WalkTracking::Stiff {
        for seed in 1..=seeds {
            let field = trial_terrain(terrain, seed);
            trials.push(walk_trial_traced(
                &stiff_cfg, &field, seed, false, speed, None,
            )?);
        }
    }
    let normal = walk_mean(
        "normal",
        &trials
            .iter()
            .filter(|t| !(t.reactive || t.stiff && cfg.walk.tracking != WalkTracking::Stiff))
            .collect::<Vec<_>>(),
    );
    let reactive = walk_mean(
        "reactive",
        &trials.iter().filter(|t| t.reactive).collect::<Vec<_>>(),
    );
    let stiff = (cfg.walk.tracking != WalkTracking::Stiff).then(|| {
        walk_mean(
            "stiff walk",
            &trials.iter().filter(|t| t.stiff).collect::<Vec<_>>(),
        )
    });
    let imp = improvement_pct_of;
    let improvement_pct = [
        imp(normal.time_s, reactive.time_s),
        imp(normal.energy_j, reactive.energy_j),
        imp(normal.copper_j, reactive.copper_j),
        imp(normal.peak_leg_copper_j, reactive.peak_leg_copper_j),
    ];
    let meets_targets = improvement_pct[3] >= 30.0
        && improvement_pct[1] >= -6.0
        && reactive.reached == reactive.trials
        && normal.reached == normal.trials;
    let table = WalkTable {
        terrain: terrain.into(),
        leg_names: leg_names(cfg),
        distance_m: WALK_DISTANCE_M,
        speed,
        trials,
        normal,
        reactive,
        stiff,
        improvement_pct,
        meets_targets,
    };
    let comparison = plot.then(|| {
        let note = |t: &WalkTrial| {
            let leg = table.leg_names.get(t.peak_leg).map_or("?", String::as_str);
            if t.reached {
                format!(
                    "{:.1} m in {:.2} s, copper {:.1} J, peak leg {leg} {:.1} J",
                    table.distance_m, t.time_s, t.copper_j, t.peak_leg_copper_j
                )
            } else {
                format!("did not reach {:.1} m", table.distance_m)
            }
        };
        let [open_loop, reactive] = traces;
        let open_loop = open_loop.noted(note(&table.trials[0]));
        let reactive = reactive.noted(note(&table.trials[1]));
        Comparison {
            bench: "walk".into(),
            terrain: terrain.into(),
            seed: Some(1),
            leg_names: leg_names(cfg),
            open_loop,
            reactive,
        }
    });
    Ok((table, comparison))
}

impl WalkTable {
    /// The methods' rows: normal, reactive, and the stiff walk when it ran.
    fn methods(&self) -> Vec<&WalkMean> {
        let mut v = vec![&self.normal, &self.reactive];
        v.extend(self.stiff.as_ref());
        v
    }

    /// "left_front 9, left_middle 1": which legs were the peak leg, most often first.
    fn peak_legs(&self, m: &WalkMean) -> String {
        let mut legs: Vec<(usize, usize)> = m
            .peak_leg_counts
            .iter()
            .copied()
            .enumerate()
            .filter(|(_, n)| *n > 0)
            .collect();
        legs.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        legs.iter()
            .map(|(k, n)| {
                let name = self.leg_names.get(*k).map_or("?", String::as_str);
                format!("{name} {n}")
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Markdown.
    pub fn markdown(&self) -> String {
        let side = if self.terrain.starts_with("step:") {
            " (left legs)"
        } else {
            ""
        };
        let at = if self.speed < 1.0 {
            format!(" at speed {}", self.speed)
        } else {
            String::new()
        };
        let mut s = format!(
            "### Table IV: walk {:.1} m over `{}`{side}{at}, {} seeds per method\n\n",
            self.distance_m, self.terrain, self.normal.trials
        );
        s.push_str("| method | trial time s | total energy J | copper energy J | peak leg copper J | reached | peak leg out of stance | peak leg (trials) |\n");
        s.push_str("|---|---:|---:|---:|---:|---:|---:|---|\n");
        for m in [&self.normal, &self.reactive] {
            s.push_str(&format!(
                "| {} | {:.2} | {:.2} | {:.2} | {:.2} | {}/{} | {:.0} % | {} |\n",
                m.method,
                m.time_s,
                m.energy_j,
                m.copper_j,
                m.peak_leg_copper_j,
                m.reached,
                m.trials,
                m.peak_leg_out_of_stance_pct,
                self.peak_legs(m),
            ));
        }
        let i = self.improvement_pct;
        s.push_str(&format!(
            "| improvement | {:+.1} % | {:+.1} % | {:+.1} % | {:+.1} % | | | |\n",
            i[0], i[1], i[2], i[3]
        ));
        let (n, r) = (&self.normal, &self.reactive);
        s.push_str(&format!(
            "\nWalking window (from the commanded speed, {:.1} s after the walk command, to the end; the start, which both methods spend the same way, left out): copper energy {:.2} J normal, {:.2} J reactive ({:+.1} %); peak leg {:.2} J normal, {:.2} J reactive ({:+.1} %).\n",
            n.start_s,
            n.walking_copper_j,
            r.walking_copper_j,
            improvement_pct_of(n.walking_copper_j, r.walking_copper_j),
            n.walking_peak_leg_copper_j,
            r.walking_peak_leg_copper_j,
            improvement_pct_of(n.walking_peak_leg_copper_j, r.walking_peak_leg_copper_j),
        ));
        s.push_str("\n| method | trial speed m/s | start s | walking speed m/s | body lengths/s | m per stride | yaw drift °/m | belly contact |\n|---|---:|---:|---:|---:|---:|---:|---:|\n");
        for m in self.methods() {
            s.push_str(&format!(
                "| {} | {:.3} | {:.2} | {:.3} | {:.2} | {:.3} | {:.2} | {:.1} % |\n",
                m.method,
                m.speed_m_s,
                m.start_s,
                m.walking_speed_m_s,
                m.body_lengths_per_s,
                m.distance_per_stride_m,
                m.yaw_drift_deg_per_m,
                100.0 * m.belly_contact_fraction,
            ));
        }
        s.push_str("\n| method | reached | peak leg copper J | longest run at current limit s | most-limited leg's time at limit s | hottest winding °C | peak / mean leg copper | stalls |\n|---|---:|---:|---:|---:|---:|---:|---:|\n");
        for m in self.methods() {
            s.push_str(&format!(
                "| {} | {}/{} | {:.2} | {:.3} | {:.2} | {:.1} | {:.2} | {} |\n",
                m.method,
                m.reached,
                m.trials,
                m.peak_leg_copper_j,
                m.longest_limit_run_s,
                m.limit_time_s,
                m.hottest_winding_c,
                m.peak_to_mean_leg,
                m.stalls,
            ));
        }
        s.push_str(&format!(
            "\nWhere the copper energy goes (reached trials; sectors of the turn: the stance arc φ_0 ± (φ_s/2 + offset bound), lift-off and touch-down {CORNER_SECTOR_RAD} rad beyond it, flight the rest):\n\n"
        ));
        s.push_str("| method | leg | stance J | lift-off J | flight J | touch-down J | rotor inertia (Jα)² share |\n|---|---|---:|---:|---:|---:|---:|\n");
        for m in self.methods() {
            for (leg, j, inertial) in [
                (
                    "peak",
                    m.peak_leg_sector_j,
                    format!("{:.0} %", m.peak_leg_inertial_pct),
                ),
                ("mean", m.mean_leg_sector_j, String::new()),
            ] {
                s.push_str(&format!(
                    "| {} | {leg} | {:.2} | {:.2} | {:.2} | {:.2} | {inertial} |\n",
                    m.method, j[0], j[1], j[2], j[3]
                ));
            }
        }
        // How far load sharing could take the open-loop walk's peak leg: the bench's evidence
        // for what the −30 % target asks. Sharing moves stance load between legs; it does not
        // remove the lift-off, flight and touch-down sectors, which the clock sets.
        let n = &self.normal;
        if n.peak_leg_copper_j > 0.0 {
            let even_j = n.copper_j / LEG_COUNT as f64;
            let stance_j = n.peak_leg_copper_j - (n.peak_leg_sector_j[0] - n.mean_leg_sector_j[0]);
            let pct = |j: f64| 100.0 * (j / n.peak_leg_copper_j - 1.0);
            s.push_str(&format!(
                "\nHow far sharing could go from the {} walk's peak leg ({:.2} J): every leg at the mean leg's copper energy (the same total), {even_j:.2} J ({:+.1} %); only the peak leg's stance sector brought to the mean leg's, the other sectors as they are, {stance_j:.2} J ({:+.1} %). The target is −30 %.\n",
                n.method,
                n.peak_leg_copper_j,
                pct(even_j),
                pct(stance_j),
            ));
        }
        s.push_str(&format!(
            "\nTargets met (peak leg ≥ 30 % better, energy ≤ +6 %): {}\n",
            yes(self.meets_targets)
        ));
        s
    }
}
