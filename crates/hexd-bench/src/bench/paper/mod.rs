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
//!
//! Where things are: this module holds the constants, the traces and the helpers the tables
//! share; `stand` Tables II and III, `walk` Table IV, `turn` the turning table.

use super::{BenchError, Rig, Sample};
use hexd_control::control::api::Command;
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::{Config, LEG_COUNT};
use std::f64::consts::TAU;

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

mod stand;
mod turn;
mod walk;

pub use stand::{
    StandRow, StandTable, bench_pause_on, bench_pause_traced, bench_stand_on, bench_stand_traced,
    met, oscillating, pause_row, pause_row_traced, stand_row, stand_row_traced,
};
pub use turn::{TURN_MEASURE_S, TurnRow, TurnTable, bench_turn_on, turn_row};
pub use walk::{
    CORNER_SECTOR_RAD, SECTORS, WalkMean, WalkTable, WalkTrial, bench_walk_on, bench_walk_traced,
    leg_sector, out_of_stance, trial_terrain, walk_trial, walk_trial_traced,
};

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

fn leg_names(cfg: &Config) -> Vec<String> {
    cfg.legs.iter().map(|l| l.name.clone()).collect()
}

fn opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "–".into())
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "**no**" }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use super::stand::summarise;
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
