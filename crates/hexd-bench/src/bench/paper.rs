//! The paper's experiments in the lockstep simulator: Table II (`bench stand`), Table III
//! (`bench pause`) and Table IV (`bench walk`).
//!
//! Each run builds a fresh simulated robot (sitting, disarmed) from the config with the row's
//! terrain (and seed), drives it through the real controller with operator commands, and measures
//! ground truth from the simulator: copper loss Σ Iq²·R (the paper's static "thermal" cost),
//! electrical energy, true leg angles, and whether the belly stayed off the ground.
//!
//! Targets (reported, not asserted): reactive stand copper loss ≥ 90 % below the
//! open-loop stand or ≤ 0.2 W where the open loop is already nearly free, 90 % of the way to the
//! final value within 2 s, |θ| ≤ 30°, body up, no oscillation; reactive walk peak per-leg copper
//! energy ≥ 30 % below normal with total energy ≤ +6 %.

use super::{BenchError, LimitRuns, Rig, Sample};
use hexd_control::control::api::{Command, Snapshot};
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::{Config, LEG_COUNT, TerrainSpec, WalkTracking};
use serde::Serialize;
use std::f64::consts::{PI, TAU};

/// Table II terrains.
pub const STAND_TERRAINS: [&str; 6] = [
    "flat",
    "rocks:1",
    "rocks:2",
    "slope:-14:11",
    "slope:1.2:5.5",
    "slope:19:0",
];

/// Table III terrains.
pub const PAUSE_TERRAINS: [&str; 3] = ["flat", "slope:10.6:0", "rubble:1"];

/// Table IV terrain.
pub const WALK_TERRAIN: &str = "step:0.092";

/// Open-loop hold after the stand ramp, s (mean over the last [`MEAN_WINDOW_S`]).
pub const STAND_HOLD_S: f64 = 5.0;
/// Reactive stand duration, s (15 s: the limit-cycle check looks at the last 5 s).
pub const REACTIVE_S: f64 = 15.0;
/// The limit-cycle window at the end of the reactive stand, s.
pub const LIMIT_CYCLE_WINDOW_S: f64 = 5.0;
/// Below this rise over the minimum a cost change is noise (Iq noise, a re-engagement's dither),
/// not a limit cycle, W: a quarter of the ≤ 0.2 W "already free" target.
pub const LIMIT_CYCLE_FLOOR_W: f64 = 0.05;
/// Averaging window at the end of each phase, s.
pub const MEAN_WINDOW_S: f64 = 2.0;
/// Walk before the pause (Table III), s.
pub const PAUSE_WALK_S: f64 = 5.0;
/// Table IV trial distance, m: the left rear toe starts ≈ 0.2 m behind the body centre and the
/// block spans x = 0.6 … 1.0 m, so 1.3 m takes every left leg over it and down again.
pub const WALK_DISTANCE_M: f64 = 1.3;
/// Give up a walk trial after this long, s.
pub const WALK_TIMEOUT_S: f64 = 60.0;

/// The walk runs at its commanded speed ("full speed" for the bench's default command of 1) once
/// its ramped command (`Snapshot::walk_speed`, in the command's units) reaches this fraction of
/// the command.
pub const FULL_SPEED_FRACTION: f64 = 0.99;
/// Table IV seeds.
pub const WALK_SEEDS: u64 = 10;

/// One Table II/III row.
#[derive(Debug, Clone, Serialize)]
pub struct StandRow {
    pub terrain: String,
    /// Open-loop stand copper loss (mean of the last 2 s of the hold), W.
    pub stand_w: f64,
    /// Reactive stand copper loss (mean of the last 2 s), W.
    pub reactive_w: f64,
    /// (reactive − stand) / stand, % (negative = saving).
    pub change_pct: f64,
    /// Time from the start of the reactive stand until the copper loss (0.1 s mean) stays within
    /// 10 % of the way from its start to its final value, s.
    pub t90_s: f64,
    /// The behavior's own convergence report, s since (re-)engagement.
    pub converge_time_s: Option<f64>,
    pub reengagements: u32,
    /// Largest |θ| of any leg during the reactive stand (true angle, about the nearest turn), deg.
    pub max_angle_deg: f64,
    /// No belly contact during the whole reactive stand.
    pub body_up: bool,
    /// Copper-loss standard deviation over the last 2 s, W.
    pub loss_std_w: f64,
    /// Largest peak-to-peak target motion of any leg over the last 2 s, deg.
    pub target_p2p_deg: f64,
    /// Most direction reversals of any leg's target over the last 2 s.
    pub target_reversals: u32,
    /// Oscillation verdict (see [`oscillating`]).
    pub oscillating: bool,
    /// Lowest copper loss (0.5 s mean) of the reactive stand, W.
    pub min_w: f64,
    /// Highest copper loss (0.5 s mean) over the last [`LIMIT_CYCLE_WINDOW_S`], W.
    pub tail_max_w: f64,
    /// A limit cycle: the tail's highest cost is more than 10 % (and [`LIMIT_CYCLE_FLOOR_W`])
    /// above the minimum.
    pub limit_cycle: bool,
    /// The reactive stand ended above the open-loop stand it started from.
    pub ended_above_start: bool,
    /// Times the guard backed off.
    pub backoffs: u32,
    /// The row meets the targets.
    pub meets_targets: bool,
    /// Table II only: how far the body's centre moved over the ground (horizontally) from
    /// sitting to the end of the open-loop hold, m. Standing up on flat ground moves it ~0.17 m
    /// forward (the legs roll the body over the toes); much more, or a yaw change, means the
    /// plant's belly → toes hand-over failed to solve and the body jumped (see docs/results.md).
    pub stand_travel_m: Option<f64>,
    /// Table II only: body yaw change over the same interval, deg.
    pub stand_yaw_deg: Option<f64>,
    /// Quasi-static solves that did not converge during the row (plant steps).
    pub plant_failures: u64,
    /// Hottest winding over the whole row (stand-up, hold and reactive stand), °C.
    pub hottest_winding_c: f64,
    /// Longest unbroken stretch any leg's drive spent at its current limit over the row, s.
    pub longest_limit_run_s: f64,
    /// Stalls over the row: legs the current guard let go, plus the walks' own stalls.
    pub stalls: u32,
    /// The fault the robot was in when the reactive stand was due, if any (a drive tripped
    /// during the stand-up): the row then measures the fault hold and fails its targets.
    pub fault: Option<String>,
}

/// Table II or III.
#[derive(Debug, Clone, Serialize)]
pub struct StandTable {
    pub title: String,
    pub rows: Vec<StandRow>,
}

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
    /// Hottest winding over the trial, °C.
    pub hottest_winding_c: f64,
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

/// Rate of the time series kept for `--plot`, Hz (every n-th control cycle).
pub const TRACE_RATE_HZ: f64 = 50.0;

/// One run's time series for the plots (`hexd bench … --plot DIR`), ground truth from the
/// simulator at [`TRACE_RATE_HZ`]. Recorded only when plots are asked for.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// What ran: "open-loop stand", "reactive stand", "walk", …
    pub label: String,
    /// The run's numbers as the table reports them, for the figure's caption.
    pub note: String,
    /// Time since the run's command, s.
    pub time_s: Vec<f64>,
    /// Copper loss of each leg's motor, W.
    pub leg_copper_w: Vec<[f64; LEG_COUNT]>,
    /// True leg angles, rad (unwrapped: a walking leg keeps turning).
    pub angle_rad: Vec<[f64; LEG_COUNT]>,
    every: usize,
    seen: usize,
}

impl Trace {
    /// An empty trace for a loop at `dt` s per cycle.
    pub fn new(label: &str, dt: f64) -> Trace {
        Trace {
            label: label.into(),
            every: ((1.0 / (TRACE_RATE_HZ * dt)).round() as usize).max(1),
            ..Trace::default()
        }
    }

    /// Keep every n-th sample, timed from `t0` (the command's time).
    pub fn record(&mut self, t0: f64, s: &Sample) {
        if self.seen.is_multiple_of(self.every) {
            self.time_s.push(s.time_s - t0);
            self.leg_copper_w.push(s.leg_copper_w);
            self.angle_rad.push(s.angle_rad);
        }
        self.seen += 1;
    }

    /// With this caption note.
    pub fn noted(mut self, note: String) -> Trace {
        self.note = note;
        self
    }

    /// A trace of consecutive samples, timed from one cycle before the first (the command).
    pub fn of(label: &str, samples: &[Sample], dt: f64) -> Trace {
        let mut t = Trace::new(label, dt);
        let t0 = samples.first().map_or(0.0, |s| s.time_s - dt);
        for s in samples {
            t.record(t0, s);
        }
        t
    }
}

/// "last 2 s: 15.628 W", the table's mean.
fn stand_note(w: f64) -> String {
    format!("last {MEAN_WINDOW_S:.0} s: {w:.3} W")
}

/// Open loop against reactive on one terrain: the two runs a `--plot` figure compares.
#[derive(Debug, Clone)]
pub struct Comparison {
    /// `stand`, `pause` or `walk`.
    pub bench: String,
    pub terrain: String,
    /// The walk's simulator seed.
    pub seed: Option<u64>,
    pub leg_names: Vec<String>,
    pub open_loop: Trace,
    pub reactive: Trace,
}

/// Oscillation verdict over the last window: the targets keep reversing with a visible
/// amplitude, or the copper loss keeps swinging. A limit cycle fails however low its mean.
pub fn oscillating(loss_std_w: f64, mean_w: f64, target_p2p_deg: f64, reversals: u32) -> bool {
    (target_p2p_deg > 0.25 && reversals >= 3) || loss_std_w > 0.05 + 0.1 * mean_w
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().sum::<f64>() / v.len() as f64
}

fn std_dev(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn wrap_about_turn(a: f64) -> f64 {
    a - TAU * (a / TAU).round()
}

/// Mean copper loss of the last `window_s` of `samples`.
fn tail_mean(samples: &[Sample], dt: f64, window_s: f64) -> f64 {
    let n = ((window_s / dt).round() as usize).min(samples.len());
    let v: Vec<f64> = samples[samples.len() - n..]
        .iter()
        .map(|s| s.copper_loss_w)
        .collect();
    mean(&v)
}

fn rig_for(cfg: &Config, terrain: &str, seed: Option<u64>) -> Result<Rig, BenchError> {
    let mut c = cfg.clone();
    c.sim.terrain = terrain.to_string();
    if let Some(s) = seed {
        c.sim.seed = s;
    }
    c.can.interface = "sim".into();
    Rig::new(&c)
}

/// Arm and stand up open loop, then hold; returns the hold's samples.
fn open_loop_stand(rig: &mut Rig, cfg: &Config, hold_s: f64) -> Result<Vec<Sample>, BenchError> {
    if std::env::var("HEXD_TRACE").is_ok() {
        let p = rig.plant();
        eprintln!(
            "at start t={:.2}: rpy={:?} pos={:?}",
            rig.time_s(),
            p.body_rpy_rad.map(|a| a.to_degrees()),
            p.body_position_m
        );
    }
    rig.must("arm", Command::Arm(true))?;
    rig.run_for(1.0, |_, _| {});
    rig.must("stand", Command::SetBehavior(BehaviorKind::Stand))?;
    let mut v = Vec::new();
    let trace = std::env::var("HEXD_TRACE").is_ok();
    rig.run_for(cfg.stand.duration_s + hold_s, |snap, s| {
        if trace && v.len().is_multiple_of(20) {
            eprintln!(
                "stand-up t={:.2} {:?} P={:.1} tq=[{}] true=[{}]",
                s.time_s,
                snap.state,
                s.copper_loss_w,
                trace_legs(snap.legs.iter().map(|l| l.torque_nm), 2),
                trace_legs(s.angle_rad, 2)
            );
        }
        v.push(*s)
    });
    Ok(v)
}

/// Six per-leg values for a `HEXD_TRACE` line: signed, `decimals` places, space-separated.
fn trace_legs(values: impl IntoIterator<Item = f64>, decimals: usize) -> String {
    values
        .into_iter()
        .map(|v| format!("{v:+.decimals$}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Heat and current-limit figures of a row from its samples, in order: the hottest winding,
/// °C, and the longest unbroken run of any leg at its current limit, s (a control cycle counts
/// when its drive was limited for at least half of it, as [`super::LimitRuns`]).
fn heat_and_limits(parts: &[&[Sample]], dt: f64) -> (f64, f64) {
    let mut hottest = f64::NEG_INFINITY;
    let mut longest: f64 = 0.0;
    let mut run = [0.0; LEG_COUNT];
    let mut last: Option<[f64; LEG_COUNT]> = None;
    for s in parts.iter().flat_map(|p| p.iter()) {
        for k in 0..LEG_COUNT {
            hottest = hottest.max(s.winding_temp_c[k]);
            let limited = last.is_some_and(|l| s.leg_limited_time_s[k] - l[k] >= 0.5 * dt);
            run[k] = if limited { run[k] + dt } else { 0.0 };
            longest = longest.max(run[k]);
        }
        last = Some(s.leg_limited_time_s);
    }
    (hottest, longest)
}

/// Fill a row's heat, limit and stall figures, and hold it to the heat target: a row whose
/// hottest winding reached the warning level does not meet its targets.
fn note_heat(row: &mut StandRow, cfg: &Config, parts: &[&[Sample]], dt: f64, snap: &Snapshot) {
    let (hottest, longest) = heat_and_limits(parts, dt);
    row.hottest_winding_c = hottest;
    row.longest_limit_run_s = longest;
    row.stalls = snap.stall_releases.saturating_add(snap.walking.stalls);
    if hottest.is_nan() || hottest >= cfg.safety.temp_warn_fraction * cfg.motor.max_temp_c {
        row.meets_targets = false;
    }
}

/// Run the reactive phase and reduce it to a row.
fn reactive_row(
    rig: &mut Rig,
    terrain: &str,
    stand_w: f64,
    dt: f64,
    start: impl FnOnce(&mut Rig) -> Result<(), BenchError>,
) -> Result<(StandRow, Vec<Sample>), BenchError> {
    start(rig)?;
    let mut samples: Vec<Sample> = Vec::new();
    let mut last: Option<Snapshot> = None;
    let trace = std::env::var("HEXD_TRACE").is_ok();
    let mut i = 0usize;
    rig.run_for(REACTIVE_S, |snap, s| {
        if trace && i.is_multiple_of(10) {
            eprintln!(
                "t={:.2} P={:.3} conv={} tq=[{}] tgt=[{}] true=[{}]",
                i as f64 * dt,
                s.copper_loss_w,
                snap.reactive.converged,
                trace_legs(snap.legs.iter().map(|l| l.torque_nm), 3),
                trace_legs(s.target_rad, 3),
                trace_legs(s.angle_rad, 3)
            );
        }
        i += 1;
        samples.push(*s);
        last = Some(snap.clone());
    });
    let row = summarise(terrain, stand_w, &samples, dt, last.as_ref());
    Ok((row, samples))
}

fn summarise(
    terrain: &str,
    stand_w: f64,
    samples: &[Sample],
    dt: f64,
    last: Option<&Snapshot>,
) -> StandRow {
    let reactive_w = tail_mean(samples, dt, MEAN_WINDOW_S);
    // 0.1 s moving mean of the copper loss.
    let w = ((0.1 / dt).round() as usize).max(1);
    let smooth: Vec<f64> = (0..samples.len())
        .map(|i| {
            let lo = (i + 1).saturating_sub(w);
            mean(
                &samples[lo..=i]
                    .iter()
                    .map(|s| s.copper_loss_w)
                    .collect::<Vec<_>>(),
            )
        })
        .collect();
    let p0 = stand_w;
    let thr = reactive_w + 0.1 * (p0 - reactive_w).abs();
    let last_above = smooth.iter().rposition(|p| *p > thr);
    let t90_s = match last_above {
        None => 0.0,
        Some(i) => (i + 1) as f64 * dt,
    };
    let max_angle_deg = samples
        .iter()
        .flat_map(|s| s.angle_rad.iter().map(|a| wrap_about_turn(*a).abs()))
        .fold(0.0, f64::max)
        .to_degrees();
    let body_up = samples.iter().all(|s| s.body_up);
    let n = ((MEAN_WINDOW_S / dt).round() as usize).min(samples.len());
    let tail = &samples[samples.len() - n..];
    let loss_std_w = std_dev(&tail.iter().map(|s| s.copper_loss_w).collect::<Vec<_>>());
    let mut p2p: f64 = 0.0;
    let mut reversals = 0u32;
    for k in 0..LEG_COUNT {
        let t: Vec<f64> = tail.iter().map(|s| s.target_rad[k]).collect();
        let hi = t.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let lo = t.iter().cloned().fold(f64::INFINITY, f64::min);
        p2p = p2p.max(hi - lo);
        let mut rev = 0u32;
        let mut dir = 0.0;
        for pair in t.windows(2) {
            let d = pair[1] - pair[0];
            if d.abs() < 1e-7 {
                continue;
            }
            if dir != 0.0 && d.signum() != dir {
                rev += 1;
            }
            dir = d.signum();
        }
        reversals = reversals.max(rev);
    }
    let target_p2p_deg = p2p.to_degrees();
    let osc = oscillating(loss_std_w, reactive_w, target_p2p_deg, reversals);
    let w5 = ((0.5 / dt).round() as usize).max(1);
    let smooth5: Vec<f64> = samples
        .windows(w5.min(samples.len()).max(1))
        .map(|win| win.iter().map(|s| s.copper_loss_w).sum::<f64>() / win.len() as f64)
        .collect();
    let min_w = smooth5.iter().cloned().fold(f64::INFINITY, f64::min);
    let lc_n = ((LIMIT_CYCLE_WINDOW_S / dt).round() as usize).min(smooth5.len());
    let tail_max_w = smooth5[smooth5.len() - lc_n..]
        .iter()
        .cloned()
        .fold(f64::NEG_INFINITY, f64::max);
    let limit_cycle = tail_max_w > (1.1 * min_w).max(min_w + LIMIT_CYCLE_FLOOR_W);
    let ended_above_start = reactive_w > stand_w;
    let change_pct = 100.0 * (reactive_w - stand_w) / stand_w;
    let saving_ok = reactive_w <= 0.1 * stand_w || reactive_w <= 0.2;
    let meets_targets = saving_ok
        && t90_s <= 2.0
        && max_angle_deg <= 30.0 + 1e-6
        && body_up
        && !osc
        && !limit_cycle;
    let (converge_time_s, reengagements, backoffs) = last
        .map(|s| {
            (
                s.reactive.converge_time_s,
                s.reactive.reengagements,
                s.reactive.backoffs,
            )
        })
        .unwrap_or((None, 0, 0));
    StandRow {
        terrain: terrain.to_string(),
        stand_w,
        reactive_w,
        change_pct,
        t90_s,
        converge_time_s,
        reengagements,
        max_angle_deg,
        body_up,
        loss_std_w,
        target_p2p_deg,
        target_reversals: reversals,
        oscillating: osc,
        min_w,
        tail_max_w,
        limit_cycle,
        ended_above_start,
        backoffs,
        meets_targets,
        stand_travel_m: None,
        stand_yaw_deg: None,
        plant_failures: 0,
        hottest_winding_c: f64::NAN,
        longest_limit_run_s: f64::NAN,
        stalls: 0,
        fault: None,
    }
}

/// A row's "targets met" cell: yes, **no**, or **no** with the fault that ended it.
pub fn met(r: &StandRow) -> String {
    match &r.fault {
        Some(f) => format!("**no** (fault: {f})"),
        None if r.meets_targets => "yes".into(),
        None => "**no**".into(),
    }
}

/// Body position, yaw and the plant's failed-solve count.
fn pose_and_failures(rig: &Rig) -> (nalgebra::Vector3<f64>, f64, u64) {
    let p = rig.plant();
    (p.body_position_m, p.body_rpy_rad[2], p.failures)
}

/// One Table II row: sit → arm → open-loop stand (hold) → reactive stand.
pub fn stand_row(cfg: &Config, terrain: &str) -> Result<StandRow, BenchError> {
    stand_row_traced(cfg, terrain, false).map(|(row, _)| row)
}

fn leg_names(cfg: &Config) -> Vec<String> {
    cfg.legs.iter().map(|l| l.name.clone()).collect()
}

/// [`stand_row`], with the open-loop stand (from its command) and the reactive stand as traces
/// when `plot`.
pub fn stand_row_traced(
    cfg: &Config,
    terrain: &str,
    plot: bool,
) -> Result<(StandRow, Option<Comparison>), BenchError> {
    let mut rig = rig_for(cfg, terrain, None)?;
    let dt = cfg.control_dt_s();
    let (p0, yaw0, f0) = pose_and_failures(&rig);
    let hold = open_loop_stand(&mut rig, cfg, STAND_HOLD_S)?;
    let stand_w = tail_mean(&hold, dt, MEAN_WINDOW_S);
    let (p1, yaw1, _) = pose_and_failures(&rig);
    if std::env::var("HEXD_TRACE").is_ok() {
        let p = rig.plant();
        eprintln!(
            "after stand: rpy={:?} load={:?} contact={:?} pos={:?}",
            p.body_rpy_rad.map(|a| a.to_degrees()),
            p.hip_load_torque_nm,
            p.contact,
            p.body_position_m
        );
    }
    // A drive that tripped during the stand-up leaves the robot in its fault hold, where the
    // reactive stand is refused: a failed row (what a randomised plant must be able to show),
    // not the end of the bench.
    let fault = (rig.snapshot().state == hexd_control::control::api::SystemState::Fault)
        .then(|| rig.snapshot().faults.join("; "));
    let (mut row, reactive) = reactive_row(&mut rig, terrain, stand_w, dt, |r| {
        if fault.is_some() {
            return Ok(());
        }
        r.must(
            "reactive stand",
            Command::SetBehavior(BehaviorKind::ReactiveStand),
        )
    })?;
    if fault.is_some() {
        row.meets_targets = false;
        row.fault = fault;
    }
    let d = p1 - p0;
    row.stand_travel_m = Some(d.x.hypot(d.y));
    row.stand_yaw_deg = Some(wrap_about_turn(yaw1 - yaw0).to_degrees());
    row.plant_failures = pose_and_failures(&rig).2 - f0;
    note_heat(&mut row, cfg, &[&hold, &reactive], dt, rig.snapshot());
    let comparison = plot.then(|| Comparison {
        bench: "stand".into(),
        terrain: terrain.into(),
        seed: None,
        leg_names: leg_names(cfg),
        open_loop: Trace::of("open-loop stand (from sitting)", &hold, dt)
            .noted(stand_note(row.stand_w)),
        reactive: Trace::of("reactive stand (after the open-loop hold)", &reactive, dt)
            .noted(stand_note(row.reactive_w)),
    });
    Ok((row, comparison))
}

/// Table II (`hexd bench stand`) on these terrains; the paper's are [`STAND_TERRAINS`].
pub fn bench_stand_on<T: AsRef<str>>(
    cfg: &Config,
    terrains: &[T],
) -> Result<StandTable, BenchError> {
    bench_stand_traced(cfg, terrains, false).map(|(table, _)| table)
}

/// [`bench_stand_on`], with one [`Comparison`] per terrain when `plot`.
pub fn bench_stand_traced<T: AsRef<str>>(
    cfg: &Config,
    terrains: &[T],
    plot: bool,
) -> Result<(StandTable, Vec<Comparison>), BenchError> {
    stand_table("Table II: reactive stand from sitting", terrains, |t| {
        stand_row_traced(cfg, t, plot)
    })
}

/// One row per terrain.
fn stand_table<T: AsRef<str>>(
    title: &str,
    terrains: &[T],
    row: impl Fn(&str) -> Result<(StandRow, Option<Comparison>), BenchError>,
) -> Result<(StandTable, Vec<Comparison>), BenchError> {
    let mut rows = Vec::new();
    let mut comparisons = Vec::new();
    for t in terrains {
        let (r, c) = row(t.as_ref())?;
        rows.push(r);
        comparisons.extend(c);
    }
    Ok((
        StandTable {
            title: title.into(),
            rows,
        },
        comparisons,
    ))
}

/// Walk `PAUSE_WALK_S` at full speed, then command speed 0 and wait until the walk stands.
fn walk_then_stop(rig: &mut Rig, cfg: &Config) -> Result<(), BenchError> {
    open_loop_stand(rig, cfg, 1.0)?;
    rig.must("walk", Command::SetBehavior(BehaviorKind::Walk))?;
    rig.must(
        "walk command",
        Command::Walk {
            speed: 1.0,
            turn: 0.0,
        },
    )?;
    rig.run_for(PAUSE_WALK_S, |_, _| {});
    Ok(())
}

/// One Table III row: walk, then (a) stop and hold open loop vs (b) pause-and-stand, two
/// identical runs up to the split.
pub fn pause_row(cfg: &Config, terrain: &str) -> Result<StandRow, BenchError> {
    pause_row_traced(cfg, terrain, false).map(|(row, _)| row)
}

/// [`pause_row`], with (a)'s open-loop stand and (b)'s pause-and-stand, each from its command,
/// as traces when `plot`.
pub fn pause_row_traced(
    cfg: &Config,
    terrain: &str,
    plot: bool,
) -> Result<(StandRow, Option<Comparison>), BenchError> {
    let dt = cfg.control_dt_s();
    // (a) open loop: stop the walk (it ends standing on six legs at φ_0), then the stand behavior.
    let mut a = rig_for(cfg, terrain, None)?;
    walk_then_stop(&mut a, cfg)?;
    a.must(
        "stop",
        Command::Walk {
            speed: 0.0,
            turn: 0.0,
        },
    )?;
    a.run_for(3.0 * cfg.walk.ramp_s + 1.0, |_, _| {});
    a.must("stand", Command::SetBehavior(BehaviorKind::Stand))?;
    let mut hold = Vec::new();
    a.run_for(cfg.stand.duration_s + STAND_HOLD_S, |_, s| hold.push(*s));
    let stand_w = tail_mean(&hold, dt, MEAN_WINDOW_S);
    // (b) pause-and-stand from the same walk and the same stop.
    let mut b = rig_for(cfg, terrain, None)?;
    walk_then_stop(&mut b, cfg)?;
    b.must(
        "stop",
        Command::Walk {
            speed: 0.0,
            turn: 0.0,
        },
    )?;
    b.run_for(3.0 * cfg.walk.ramp_s + 1.0, |_, _| {});
    let (mut row, reactive) = reactive_row(&mut b, terrain, stand_w, dt, |r| {
        r.must("pause", Command::Pause)
    })?;
    row.plant_failures = a.plant().failures + b.plant().failures;
    note_heat(&mut row, cfg, &[&hold, &reactive], dt, b.snapshot());
    let comparison = plot.then(|| Comparison {
        bench: "pause".into(),
        terrain: terrain.into(),
        seed: None,
        leg_names: leg_names(cfg),
        open_loop: Trace::of("walk stopped, then open-loop stand", &hold, dt)
            .noted(stand_note(row.stand_w)),
        reactive: Trace::of("walk stopped, then pause-and-stand", &reactive, dt)
            .noted(stand_note(row.reactive_w)),
    });
    Ok((row, comparison))
}

/// Table III (`hexd bench pause`) on these terrains; the paper's are [`PAUSE_TERRAINS`].
pub fn bench_pause_on<T: AsRef<str>>(
    cfg: &Config,
    terrains: &[T],
) -> Result<StandTable, BenchError> {
    bench_pause_traced(cfg, terrains, false).map(|(table, _)| table)
}

/// [`bench_pause_on`], with one [`Comparison`] per terrain when `plot`.
pub fn bench_pause_traced<T: AsRef<str>>(
    cfg: &Config,
    terrains: &[T],
    plot: bool,
) -> Result<(StandTable, Vec<Comparison>), BenchError> {
    stand_table("Table III: pause-and-stand after walking", terrains, |t| {
        pause_row_traced(cfg, t, plot)
    })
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
    while rig.time_s() - t0 < WALK_TIMEOUT_S {
        rig.run_for(0.05, |snap, s| {
            limits.record(s);
            hottest_c = s.winding_temp_c.iter().copied().fold(hottest_c, f64::max);
            body_up &= s.body_up;
            if full.is_none() && snap.walk_speed >= FULL_SPEED_FRACTION * speed {
                full = Some((s.time_s, s.distance_m, s.leg_copper_energy_j));
            }
            if full.is_some() {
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
                    "t={:.2} x={:.2} tq=[{}] err=[{}] th=[{}] J=[{}] {:?} {:?} speed={:.2} faults={:?}",
                    s.time_s,
                    s.distance_m,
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
        hottest_winding_c: hottest_c,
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

/// One turning trial (`hexd bench turn`): yaw rate and forward speed at a walk command.
#[derive(Debug, Clone, Serialize)]
pub struct TurnRow {
    pub speed: f64,
    pub turn: f64,
    /// Mean yaw rate after the ramp, °/s (counter-clockwise positive, seen from above).
    pub yaw_rate_deg_s: f64,
    /// Mean forward speed along the body's heading, m/s.
    pub forward_m_s: f64,
    pub body_up: bool,
}

/// The turning table.
#[derive(Debug, Clone, Serialize)]
pub struct TurnTable {
    pub terrain: String,
    pub rows: Vec<TurnRow>,
}

/// Seconds of walking measured per turning trial (after the ramp).
pub const TURN_MEASURE_S: f64 = 8.0;

/// Walk with `speed`, `turn` on `terrain`; measure yaw rate and progress after the ramp.
pub fn turn_row(cfg: &Config, terrain: &str, speed: f64, turn: f64) -> Result<TurnRow, BenchError> {
    let mut rig = rig_for(cfg, terrain, None)?;
    open_loop_stand(&mut rig, cfg, 1.0)?;
    rig.must("walk", Command::SetBehavior(BehaviorKind::Walk))?;
    rig.must("walk command", Command::Walk { speed, turn })?;
    rig.run_for(3.0 * cfg.walk.ramp_s + cfg.walk.max_period_s, |_, _| {});
    // Heading and progress integrated in 0.1 s pieces: a fast turn goes past half a turn.
    let mut body_up = true;
    let mut yaw_prev = rig.plant().body_rpy_rad[2];
    let mut pos_prev = rig.plant().body_position_m;
    let (mut yaw_total, mut forward_m) = (0.0, 0.0);
    let pieces = (TURN_MEASURE_S / 0.1).round() as usize;
    for _ in 0..pieces {
        rig.run_for(0.1, |_, s| body_up &= s.body_up);
        let yaw = rig.plant().body_rpy_rad[2];
        let pos = rig.plant().body_position_m;
        let dyaw = wrap_about_turn(yaw - yaw_prev);
        let heading = yaw_prev + 0.5 * dyaw;
        let d = pos - pos_prev;
        forward_m += d.x * heading.cos() + d.y * heading.sin();
        yaw_total += dyaw;
        yaw_prev = yaw;
        pos_prev = pos;
    }
    Ok(TurnRow {
        speed,
        turn,
        yaw_rate_deg_s: yaw_total.to_degrees() / TURN_MEASURE_S,
        forward_m_s: forward_m / TURN_MEASURE_S,
        body_up,
    })
}

/// `hexd bench turn`: turn ±1 at speed 0 and 1, and the straight walk at speed 1 measured the
/// same way (after the ramp), the reference the turning rows' forward speed is read against.
/// (`bench walk`'s speed is over the whole trial from the walk command, start-up included, so
/// it is lower than this steady-state figure and not comparable with it.)
pub fn bench_turn_on(cfg: &Config, terrain: &str) -> Result<TurnTable, BenchError> {
    let mut rows = Vec::new();
    for (speed, turn) in [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (1.0, 1.0), (1.0, -1.0)] {
        rows.push(turn_row(cfg, terrain, speed, turn)?);
    }
    Ok(TurnTable {
        terrain: terrain.into(),
        rows,
    })
}

impl TurnTable {
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "### Turning on `{}` (`PUT /walk {{\"speed\": s, \"turn\": t}}`, {TURN_MEASURE_S} s after the ramp)\n\n",
            self.terrain
        );
        s.push_str(
            "| speed | turn | yaw rate °/s | forward m/s | body up |\n|---:|---:|---:|---:|---|\n",
        );
        for r in &self.rows {
            s.push_str(&format!(
                "| {:.0} | {:+.0} | {:+.1} | {:.3} | {} |\n",
                r.speed,
                r.turn,
                r.yaw_rate_deg_s,
                r.forward_m_s,
                yes(r.body_up)
            ));
        }
        s
    }
}

fn opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "–".into())
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "**no**" }
}

impl StandTable {
    /// Markdown.
    pub fn markdown(&self) -> String {
        let mut s = format!("### {}\n\n", self.title);
        s.push_str(
            "| terrain | stand W | reactive W | change | t90 s | converged s | max \\|θ\\| ° | body up | loss std W | target p-p ° | reversals | oscillation | min W | last-5 s max W | limit cycle | back-offs | targets met | stand-up travel m | stand-up yaw ° | failed solves | hottest winding °C | longest run at current limit s | stalls |\n",
        );
        s.push_str(
            "|---|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---|---:|---:|---|---:|---|---:|---:|---:|---:|---:|---:|\n",
        );
        for r in &self.rows {
            s.push_str(&format!(
                "| {} | {:.3} | {:.3} | {:+.1} % | {:.2} | {} | {:.1} | {} | {:.4} | {:.2} | {} | {} | {:.3} | {:.3} | {} | {} | {} | {} | {} | {} | {:.1} | {:.3} | {} |\n",
                r.terrain,
                r.stand_w,
                r.reactive_w,
                r.change_pct,
                r.t90_s,
                opt(r.converge_time_s),
                r.max_angle_deg,
                yes(r.body_up),
                r.loss_std_w,
                r.target_p2p_deg,
                r.target_reversals,
                if r.oscillating { "**yes**" } else { "no" },
                r.min_w,
                r.tail_max_w,
                if r.limit_cycle { "**yes**" } else { "no" },
                r.backoffs,
                met(r),
                r.stand_travel_m.map_or("–".into(), |v| format!("{v:.2}")),
                r.stand_yaw_deg.map_or("–".into(), |v| format!("{v:+.1}")),
                r.plant_failures,
                r.hottest_winding_c,
                r.longest_limit_run_s,
                r.stalls,
            ));
        }
        s
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn oscillation_verdict() {
        assert!(!oscillating(0.001, 0.05, 0.0, 0));
        assert!(oscillating(0.001, 0.05, 1.0, 6));
        assert!(oscillating(0.3, 0.5, 0.0, 0));
        assert!(!oscillating(0.01, 0.5, 0.1, 10));
    }

    #[test]
    fn summary_of_a_synthetic_decay() {
        let dt = 0.005;
        let samples: Vec<Sample> = (0..2000)
            .map(|i| {
                let t = i as f64 * dt;
                Sample {
                    time_s: t,
                    copper_loss_w: 0.1 + 5.0 * (-t / 0.5).exp(),
                    electrical_w: 0.0,
                    leg_copper_w: [0.0; 6],
                    leg_copper_energy_j: [0.0; 6],
                    angle_rad: [0.1; 6],
                    target_rad: [0.1; 6],
                    body_up: true,
                    distance_m: 0.0,
                    leg_limited_time_s: [0.0; 6],
                    winding_temp_c: [25.0; 6],
                    body_xy_m: [0.0; 2],
                    body_rpy_rad: [0.0; 3],
                }
            })
            .collect();
        let r = summarise("x", 5.1, &samples, dt, None);
        // 10 % of the way: 5·e^{−t/0.5} = 0.5 → t = 0.5·ln 10 ≈ 1.15 s (+ the 0.1 s mean).
        assert!((r.t90_s - 1.2).abs() < 0.1, "{}", r.t90_s);
        assert!((r.reactive_w - 0.1).abs() < 1e-3);
        assert!(r.meets_targets && !r.oscillating);
        assert!((r.max_angle_deg - 0.1f64.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn the_stance_arc_is_centred_on_the_offset_and_wraps() {
        let mut cfg = Config::default();
        cfg.walk.sweep_rad = 0.7;
        cfg.walk.offset_rad = 0.1;
        cfg.reactive_walk.max_offset_rad = 0.05;
        // Arc: 0.1 ± 0.4 rad, in any turn of the leg.
        for turns in [-2.0, 0.0, 3.0] {
            let a = |x: f64| x + turns * TAU;
            assert!(!out_of_stance(&cfg, a(0.1)));
            assert!(!out_of_stance(&cfg, a(0.49)));
            assert!(!out_of_stance(&cfg, a(-0.29)));
            assert!(out_of_stance(&cfg, a(0.51)));
            assert!(out_of_stance(&cfg, a(-0.31)));
            assert!(out_of_stance(&cfg, a(PI)));
        }
    }

    /// The plotted traces are the runs the table measured: their end means are the row's
    /// numbers (the traces are decimated, so within a few %), sampled at TRACE_RATE_HZ and
    /// timed from each command; nothing is recorded without `plot`.
    #[test]
    fn the_sectors_follow_the_turn_of_a_forward_walk() {
        let cfg = Config::default();
        let half = cfg.walk.sweep_rad / 2.0 + cfg.reactive_walk.max_offset_rad;
        assert_eq!(leg_sector(&cfg, 0.0), 0);
        assert_eq!(leg_sector(&cfg, -half - 0.1), 1);
        assert_eq!(leg_sector(&cfg, PI), 2);
        assert_eq!(leg_sector(&cfg, half + 0.1), 3);
        assert_eq!(leg_sector(&cfg, half + 0.1 + TAU), 3);
        for a in [-3.0, -1.0, -0.2, 0.5, 1.7, 3.0] {
            assert_eq!(leg_sector(&cfg, a) != 0, out_of_stance(&cfg, a), "{a}");
        }
    }

    #[test]
    fn traces_are_the_measured_runs() {
        let cfg = Config::default();
        let (row, c) = stand_row_traced(&cfg, "slope:19:0", true).expect("row");
        let c = c.expect("comparison");
        let close = |a: f64, b: f64| (a - b).abs() <= 0.05 * b.abs() + 1e-3;
        let ol = super::super::plot::tail_mean_w(&c.open_loop);
        let rs = super::super::plot::tail_mean_w(&c.reactive);
        assert!(close(ol, row.stand_w), "{ol} vs {}", row.stand_w);
        assert!(close(rs, row.reactive_w), "{rs} vs {}", row.reactive_w);
        let dt = cfg.control_dt_s();
        let rate = c.reactive.time_s.len() as f64 / REACTIVE_S;
        assert!((rate - TRACE_RATE_HZ).abs() < 1.0, "{rate} Hz");
        assert!((c.reactive.time_s[0] - dt).abs() < 1e-9);
        let end = *c.open_loop.time_s.last().expect("samples");
        assert!(
            (end - (cfg.stand.duration_s + STAND_HOLD_S)).abs() < 0.05,
            "{end}"
        );
        assert_eq!(c.leg_names.len(), LEG_COUNT);
        assert!(
            stand_row_traced(&cfg, "flat", false)
                .expect("row")
                .1
                .is_none()
        );

        let (table, c) = bench_walk_traced(&cfg, WALK_TERRAIN, 1, 1.0, true).expect("walk");
        let c = c.expect("comparison");
        assert_eq!((c.seed, c.bench.as_str()), (Some(1), "walk"));
        for (trace, trial) in [
            (&c.open_loop, &table.trials[0]),
            (&c.reactive, &table.trials[1]),
        ] {
            let end = *trace.time_s.last().expect("samples");
            assert!(
                (end - trial.time_s).abs() < 0.1,
                "{end} vs {}",
                trial.time_s
            );
            // The walk turns the legs: some angle passes a full turn.
            let a = trace.angle_rad.last().expect("samples");
            assert!(a.iter().any(|x| x.abs() > TAU), "{a:?}");
        }
    }

    /// The walking window starts once the walk runs at full speed, so it leaves out the start
    /// (the legs gathering, one tripod swinging into its clock position, the clock's ramp):
    /// faster than the trial's mean speed, and less copper than the whole trial.
    #[test]
    fn the_walking_window_leaves_out_the_start() {
        let cfg = Config::default();
        let t = walk_trial(&cfg, "flat", 1, false).expect("trial");
        assert!(t.reached);
        // Gather and start (ramp_s each) come before the clock's ramp (ramp_s at most).
        let ramp = cfg.walk.ramp_s;
        assert!(
            t.start_s > 2.0 * ramp && t.start_s < 3.0 * ramp + 0.5,
            "start {} s",
            t.start_s
        );
        assert!(
            t.walking_speed_m_s > 1.5 * t.speed_m_s,
            "walking {} vs trial {} m/s",
            t.walking_speed_m_s,
            t.speed_m_s
        );
        let window_s = t.time_s - t.start_s;
        let walked_m = t.walking_speed_m_s * window_s;
        assert!(walked_m > 0.5 && walked_m < WALK_DISTANCE_M, "{walked_m} m");
        assert!(
            (t.body_lengths_per_s - t.walking_speed_m_s / cfg.robot.body_length_m).abs() < 1e-12
        );
        for k in 0..LEG_COUNT {
            assert!(
                t.walking_leg_copper_j[k] > 0.0 && t.walking_leg_copper_j[k] < t.leg_copper_j[k],
                "leg {k}: {} of {} J",
                t.walking_leg_copper_j[k],
                t.leg_copper_j[k]
            );
        }
        assert!((0.0..=1.0).contains(&t.belly_contact_fraction));
    }
}
