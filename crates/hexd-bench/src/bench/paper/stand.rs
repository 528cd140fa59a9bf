//! Tables II and III: the stand and pause rows (open loop against reactive from sitting, and
//! after a walk), their reduction to a row, and the tables' markdown.

use crate::bench::{BenchError, Rig, Sample};
use hexd_control::control::api::{Command, Snapshot};
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::{Config, LEG_COUNT};
use serde::Serialize;

use super::{
    Comparison, LIMIT_CYCLE_FLOOR_W, LIMIT_CYCLE_WINDOW_S, MEAN_WINDOW_S, PAUSE_WALK_S, REACTIVE_S,
    STAND_HOLD_S, Trace, leg_names, mean, open_loop_stand, opt, rig_for, std_dev, tail_mean,
    trace_legs, wrap_about_turn, yes,
};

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

/// "last 2 s: 15.628 W", the table's mean.
fn stand_note(w: f64) -> String {
    format!("last {MEAN_WINDOW_S:.0} s: {w:.3} W")
}

/// Oscillation verdict over the last window: the targets keep reversing with a visible
/// amplitude, or the copper loss keeps swinging. A limit cycle fails however low its mean.
pub fn oscillating(loss_std_w: f64, mean_w: f64, target_p2p_deg: f64, reversals: u32) -> bool {
    (target_p2p_deg > 0.25 && reversals >= 3) || loss_std_w > 0.05 + 0.1 * mean_w
}

/// Heat and current-limit figures of a row from its samples, in order: the hottest winding,
/// °C, and the longest unbroken run of any leg at its current limit, s (a control cycle counts
/// when its drive was limited for at least half of it, as [`crate::bench::LimitRuns`]).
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

pub(super) fn summarise(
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
