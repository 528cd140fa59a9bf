//! Walk: the RHex alternating-tripod Buehler clock (Saranli, Buehler, Koditschek 2001).
//!
//! # The clock
//! One clock phase P (unwrapped, in cycles) runs at ν cycles/s. Leg k has phase P_k = P + Δ_k with
//! Δ = 0 for tripod {0, 2, 4} and ½ for tripod {1, 3, 5}: the tripods are half a period apart.
//! With f = P_k − ⌊P_k⌋, duty d, sweep φ_s and offset φ_0:
//!
//! ```text
//! stance, f ∈ [0, d):   θ = φ_0 + φ_s/2 − φ_s·f/d                          (toe moves backward)
//! flight, f ∈ [d, 1):   θ = φ_0 − φ_s/2 − (2π − φ_s)·(f − d)/(1 − d)      (fast recirculation)
//! θ_k = that − 2π·⌊P_k⌋ + (a multiple of 2π fixed at start)
//! ```
//!
//! Stance is centred on φ_0 (f = d/2), the leg sweeps φ_s slowly (θ decreasing: the toe pushes
//! backward, the robot goes forward) and recirculates the remaining 2π − φ_s quickly in the same
//! rotational direction — θ is monotone and continuous, the angle keeps counting turns (the motor
//! encoders do too). Running the clock backward (ν < 0) walks backward.
//!
//! # Operator command
//! `speed` ∈ [−1, 1] sets the clock frequency: |speed| → period from `walk.max_period_s` (slowest)
//! to `walk.period_s` (full speed), sign = direction; 0 = stand still in the clock's standing pose
//! (all six legs in stance at φ_0). `turn` ∈ [−1, 1], positive turns left (counter-clockwise seen
//! from above, +z of the body frame): the right legs' sweep grows and the left legs' shrinks by
//! `turn_gain·turn·φ_s`.
//!
//! **Turning in place** (`speed` 0, `turn` ≠ 0): the two sides run their clocks in opposite
//! directions, as RHex-class robots turn on the spot. The left legs' phase is mirrored,
//! P_k = d − P + Δ_k, so each left leg is in stance exactly when its right tripod-mates are (the
//! tripods still alternate) but sweeps the other way; the clock runs at the frequency `|turn|`
//! would give as a speed, forward for `turn` > 0 (right side forward, left side backward: a turn
//! to the left), with the stance sweep `walk.turn_in_place_sweep_rad` on every leg. The mirrored and the plain phases agree at every stop point (one tripod in
//! mid-stance), so switching between walking and turning in place goes through the standing
//! pose: the walk stops, then starts in the other gait.
//!
//! # Smooth start and stop
//! * The clock frequency changes at most at (1/period_s)/ramp_s per second, from 0 at start.
//! * From standing, tripod {1, 3, 5} first swings (minimum-jerk, `ramp_s`, in the recirculation
//!   direction) to its mid-flight clock position while {0, 2, 4} stays in mid-stance; then the clock
//!   runs from 0 Hz.
//! * On speed 0 the clock brakes (at the same acceleration bound) to the next phase where one
//!   tripod is exactly in mid-stance; then the other tripod completes its recirculation
//!   (minimum-jerk, `ramp_s`) to mid-stance: the robot ends standing on six legs at φ_0.
//!
//! # Backing off a wedge
//! Compliant tracking only. A leg that has yielded for `walk.backoff_after_s` (counted over
//! stalls that follow each other within a stride) means the walk is wedged: the same legs
//! rejoin their clocks at the same place stride after stride and stall again. The clock then
//! turns round (its factor ramps from 1 to −1 in 0.2 s), runs backward `walk.backoff_cycles`,
//! and turns round again to walk on; the next attempt meets the obstacle at another phase of
//! the stride (`backoff.rs`). The stiff walk and a stopping clock never back off. Off by default
//! (`backoff_after_s = 0`): over randomised plants it has won as many trials as it has lost.
//!
//! A walk created with a [`WalkResume`] (after pause-and-stand) starts from wherever the legs are,
//! gathers them into the standing pose, and walks on with the paused command (and, for the
//! reactive walk, the paused phase offsets).
//!
//! # Files
//! This file holds the walk's state and its [`Behavior`] (one step: command, clock, targets);
//! `clock.rs` the Buehler clock's formulas above, `backoff.rs` the wedged walk's back-off,
//! `gait.rs` the walk's own bookkeeping (the
//! gait phases and gains, the clock's command and acceleration, each leg's phase and sweep, the
//! start and stop manoeuvres). [`Behavior::step`] stays one long function: it is one cycle in
//! the order it runs (the guards, the tilt verdict, the command's mode transitions, the clock,
//! the stop, the phase adaptation, the targets), each stage reading the mode the one before it
//! left and several returning early; its parts that stand alone are the helpers in `gait.rs`.

use super::compliance::{self, DriveGains, GaitPhase, StallGuard};
use super::filter::{Ramp6, nearest_equivalent};
use super::phase_adapter::PhaseAdapter;
use super::{Behavior, BehaviorKind, BehaviorStatus, LegTargets, Observation, WalkStatus};
use crate::config::{Config, LEG_COUNT, WalkConfig, WalkTracking};
use crate::model::{TRIPODS, is_left};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

mod backoff;
mod clock;
mod gait;
#[cfg(test)]
mod tests;

pub use clock::{
    clock_angle, clock_angle_smooth, extended_clock, frequency_to_speed, in_stance,
    speed_to_frequency_hz, tripod_phase,
};

/// What a pause remembers so that resume continues the paused walk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WalkResume {
    /// `Walk` or `ReactiveWalk`.
    pub kind: BehaviorKind,
    /// The operator's speed and turn command at the pause.
    pub speed: f64,
    pub turn: f64,
    /// Reactive walk: the adapted per-leg offsets φ_0,k, rad (zeros for the plain walk).
    pub phase_offsets_rad: [f64; LEG_COUNT],
}

#[derive(Debug, Clone)]
enum Mode {
    /// Gathering the legs into the standing pose (after creation).
    Gather(Ramp6),
    /// All legs in stance at φ_0, still.
    Standing,
    /// Tripod B swings to its clock position before the clock starts.
    Starting(Ramp6),
    /// The clock runs.
    Running,
    /// The clock brakes toward this phase.
    Stopping(f64),
    /// The clock has stopped; the flying tripod completes its recirculation.
    Finishing(Ramp6),
}

/// The walk behavior (and, with a [`PhaseAdapter`], the reactive walk of eq. 35).
#[derive(Debug, Clone)]
pub struct Walk {
    cfg: WalkConfig,
    mode: Mode,
    /// Clock phase, cycles (unwrapped).
    clock: f64,
    /// Clock rate, cycles/s.
    nu_hz: f64,
    /// Per-leg multiple of 2π added to the clock angle (fixed at each start).
    wrap_rad: [f64; LEG_COUNT],
    /// Standing pose (valid in `Standing`).
    pose_rad: [f64; LEG_COUNT],
    cmd_speed: f64,
    cmd_turn: f64,
    /// The running gait turns in place (the left legs' clocks mirrored; see the module doc).
    spin: bool,
    turn: f64,
    /// Rate of the ramped turn, 1/s (for the sweep-change feed-forward).
    turn_rate: f64,
    /// Direction of the last motion of the clock (±1), for a stop or finish from rest.
    dir: f64,
    adapter: Option<PhaseAdapter>,
    last: LegTargets,
    /// The whole configuration (compliant tracking needs the drive, motor and safety sections).
    root: Config,
    /// Compliant tracking's stall guard (`walk.tracking = "compliant"`), else `None`.
    guard: Option<StallGuard>,
    /// Speed factor the hottest winding imposes (1 = none; compliant tracking only).
    heat_factor: f64,
    /// Is the robot on its feet (every walk, stiff or compliant)?
    footing: super::inversion::FootingWatch,
    /// The tilt guard's clock factor now, and its stop reason once it asked to stop.
    tilt_factor: f64,
    tilt_stop: Option<String>,
    tilt_rates: super::tilt_guard::RateFilter,
    /// The wedged walk's back-off (compliant tracking; `backoff.rs`).
    backoff: backoff::BackOff,
}

impl Walk {
    /// Plain walk, from the measured angles.
    pub fn new(cfg: &Config, start: &Observation, resume: Option<&WalkResume>) -> Walk {
        Walk::build(cfg, start, resume, None)
    }

    pub(crate) fn build(
        cfg: &Config,
        start: &Observation,
        resume: Option<&WalkResume>,
        adapter: Option<PhaseAdapter>,
    ) -> Walk {
        let w = cfg.walk.clone();
        let offsets = adapter.as_ref().map(|a| a.offsets()).unwrap_or_default();
        let pose: [f64; LEG_COUNT] = std::array::from_fn(|k| {
            nearest_equivalent(w.offset_rad + offsets[k], start.angle_rad[k])
        });
        let gather = Ramp6::new(start.angle_rad, pose, w.ramp_s);
        let (cmd_speed, cmd_turn) = resume
            .map(|r| (r.speed.clamp(-1.0, 1.0), r.turn.clamp(-1.0, 1.0)))
            .unwrap_or((0.0, 0.0));
        Walk {
            cfg: w,
            mode: Mode::Gather(gather),
            clock: 0.0,
            nu_hz: 0.0,
            wrap_rad: [0.0; LEG_COUNT],
            pose_rad: pose,
            cmd_speed,
            cmd_turn,
            spin: false,
            turn: 0.0,
            turn_rate: 0.0,
            dir: 1.0,
            adapter,
            last: LegTargets::hold(start.angle_rad),
            root: cfg.clone(),
            guard: (cfg.walk.tracking == WalkTracking::Compliant).then(|| StallGuard::new(cfg)),
            heat_factor: 1.0,
            footing: Default::default(),
            tilt_factor: 1.0,
            tilt_stop: None,
            tilt_rates: Default::default(),
            backoff: Default::default(),
        }
    }

    /// Per-leg stance flags of the running clock (all false when it does not run).
    pub fn stance(&self) -> [bool; LEG_COUNT] {
        self.stance_flags()
    }

    /// The reactive walk's per-leg stance extensions, cycles (zeros for the plain walk, for
    /// the `paper` law and while turning in place).
    pub fn stance_extensions(&self) -> [f64; LEG_COUNT] {
        std::array::from_fn(|k| self.extension_of(k))
    }

    /// The walk is standing still on six legs (after a stop, or before a start).
    pub fn is_standing(&self) -> bool {
        matches!(self.mode, Mode::Standing)
    }

    /// Clock phase, cycles, and rate, cycles/s.
    pub fn clock(&self) -> (f64, f64) {
        (self.clock, self.nu_hz)
    }

    /// Current reactive phase offsets φ_0,k (zeros for the plain walk), rad.
    pub fn phase_offsets_rad(&self) -> [f64; LEG_COUNT] {
        self.offsets()
    }
}

impl Behavior for Walk {
    fn kind(&self) -> BehaviorKind {
        if self.adapter.is_some() {
            BehaviorKind::ReactiveWalk
        } else {
            BehaviorKind::Walk
        }
    }

    fn step(&mut self, obs: &Observation, dt_s: f64) -> LegTargets {
        let dt_s = dt_s.max(0.0);
        if self.guard.is_some() {
            let hottest = obs
                .winding_temp_c
                .iter()
                .copied()
                .filter(|t| t.is_finite())
                .fold(f64::NEG_INFINITY, f64::max);
            self.heat_factor = compliance::heat_speed_factor(&self.root, hottest);
        }
        // The start swing is guarded as the clock is: a tripod-B leg whose swing out of the
        // standing pose is blocked (a rock face behind its toe or shaft) yields, and rejoins its
        // clock when the body has moved on, instead of pushing at its limit into the face.
        if !matches!(
            self.mode,
            Mode::Running | Mode::Stopping(_) | Mode::Starting(_)
        ) && let Some(g) = &mut self.guard
        {
            g.reset();
        }
        if !matches!(self.mode, Mode::Running) {
            self.footing.reset();
            self.set_backoff(false, dt_s);
        }
        // The tilt guard acts on a running clock with a fresh attitude only.
        let body = obs.body.map(|b| self.tilt_rates.update(&b, dt_s));
        if body.is_none() {
            self.tilt_rates.reset();
        }
        let verdict = match (&self.mode, &body) {
            (Mode::Running | Mode::Stopping(_), Some(b)) if self.cfg.tilt_guard => {
                super::tilt_guard::judge(&self.cfg, b)
            }
            _ => super::tilt_guard::TiltVerdict::NONE,
        };
        self.tilt_factor = verdict.clock_factor;
        if verdict.stop
            && self.tilt_stop.is_none()
            && let Some(b) = &body
        {
            self.tilt_stop = Some(super::tilt_guard::stop_reason(&self.cfg, b));
        }
        // Mode transitions driven by the command.
        match &mut self.mode {
            // Gathering into the pose and finishing a stop both ramp into the standing pose.
            Mode::Gather(r) | Mode::Finishing(r) => {
                self.last = r.advance_targets(dt_s);
                if r.done() {
                    self.pose_rad = self.last.angle_rad;
                    self.mode = Mode::Standing;
                }
                return self.last;
            }
            Mode::Standing => {
                if let Some(spin) = self.wanted_gait() {
                    self.spin = spin;
                    self.begin_start(self.clock_command().signum());
                } else {
                    self.last = LegTargets::hold(self.pose_rad);
                    return self.last;
                }
            }
            _ => {}
        }
        if let Mode::Starting(r) = &mut self.mode {
            self.last = r.advance_targets(dt_s);
            if r.done() {
                self.mode = Mode::Running;
                self.nu_hz = 0.0;
            }
            self.shape(obs, dt_s);
            return self.last;
        }

        self.ramp_turn(dt_s);
        let a = self.accel();
        let target_nu = speed_to_frequency_hz(&self.cfg, self.clock_command() * self.heat_factor);
        // The gait the command asks for runs now; another one (or none) stops the clock first.
        let gait_on = self.wanted_gait() == Some(self.spin);
        if matches!(self.mode, Mode::Running) && gait_on {
            self.set_backoff(true, dt_s);
        }
        let cf = self.stall_factor() * self.tilt_factor * self.backoff.factor();
        match self.mode {
            Mode::Running => {
                if !gait_on {
                    let dir = self.dir;
                    let brake = self.nu_hz * self.nu_hz / (2.0 * a);
                    let stop = self.stop_point(self.clock + dir * brake, dir);
                    self.mode = Mode::Stopping(stop);
                } else {
                    let dv = (target_nu - self.nu_hz).clamp(-a * dt_s, a * dt_s);
                    self.nu_hz += dv;
                    self.clock += self.nu_hz * cf * dt_s;
                    if self.nu_hz != 0.0 {
                        self.dir = self.nu_hz.signum();
                    }
                }
            }
            Mode::Stopping(_) if gait_on => {
                self.mode = Mode::Running;
                let dv = (target_nu - self.nu_hz).clamp(-a * dt_s, a * dt_s);
                self.nu_hz += dv;
                self.clock += self.nu_hz * cf * dt_s;
                if self.nu_hz != 0.0 {
                    self.dir = self.nu_hz.signum();
                }
            }
            _ => {}
        }
        if let Mode::Stopping(stop) = self.mode {
            let rem = stop - self.clock;
            let dir = if rem < 0.0 { -1.0 } else { 1.0 };
            let allowed = (2.0 * a * rem.abs()).sqrt();
            // Never faster than now while braking (from rest: creep at the acceleration bound).
            let speed = self.nu_hz.abs().max(a * dt_s).min(allowed);
            self.nu_hz = dir * speed;
            let step = self.nu_hz * dt_s;
            if step.abs() >= rem.abs() || rem.abs() < 1e-9 {
                self.clock = stop;
                self.begin_finish();
                let (ang, vel) = match &self.mode {
                    Mode::Finishing(r) => r.sample(),
                    _ => (self.last.angle_rad, [0.0; LEG_COUNT]),
                };
                self.last = LegTargets {
                    angle_rad: ang,
                    velocity_rad_s: vel,
                };
                return self.last;
            }
            self.clock += step;
        }

        // Reactive adaptation of the per-leg offsets (stance legs only).
        let stance = self.stance_flags();
        // Every walk, stiff or compliant: a robot on its back is as upside down either way.
        if matches!(self.mode, Mode::Running) {
            if let Some(b) = &obs.body {
                self.footing.gravity(b);
            }
            self.footing.update(
                self.clock,
                &stance,
                &obs.angle_rad,
                &obs.torque_nm,
                &obs.online,
            );
        }
        let offset_rate = match &mut self.adapter {
            Some(ad) => ad.update(obs, &stance, self.nu_hz, dt_s),
            None => [0.0; LEG_COUNT],
        };
        let rate = if matches!(self.mode, Mode::Running) {
            self.nu_hz * cf
        } else {
            self.nu_hz
        };
        self.last = self.clock_targets(self.clock, rate, &offset_rate);
        self.shape(obs, dt_s);
        self.last
    }

    fn status(&self) -> BehaviorStatus {
        let guard = self.guard.as_ref();
        BehaviorStatus {
            converged: self.is_standing(),
            // The stiff walk has no stall handling and no heat constraint: no stalls, nobody
            // yielding, factors of 1; its footing watch reports as the compliant walk's does.
            walk: Some(WalkStatus {
                // A wedged walk that backed off says so with its latest stall.
                stall: guard.and_then(|g| g.report().cloned()).map(|mut r| {
                    let n = self.backoff.count();
                    if n > 0 {
                        r.reason.push_str(&format!("; wedged, backed off {n}×"));
                    }
                    r
                }),
                yielding: guard.map_or([false; LEG_COUNT], StallGuard::yielding),
                heat_speed_factor: self.heat_factor,
                stall_clock_factor: guard.map_or(1.0, StallGuard::clock_factor),
                off_feet: self.footing.verdict().cloned(),
                tilt_clock_factor: self.tilt_factor,
                tilt_stop: self.tilt_stop.clone(),
            }),
            ..BehaviorStatus::default()
        }
    }

    fn drive_gains(&self) -> Option<[DriveGains; LEG_COUNT]> {
        self.guard.as_ref()?;
        let phases = self.gain_phases();
        Some(std::array::from_fn(|k| {
            compliance::walk_gains(&self.root, phases[k])
        }))
    }

    fn set_config(&mut self, cfg: &Config) {
        // Geometry changes (sweep, duty, offset) would move the legs discontinuously mid-stride;
        // they apply at the next start from standing. Rates and gains apply now.
        let mut w = cfg.walk.clone();
        if !self.is_standing() {
            w.duty = self.cfg.duty;
            w.sweep_rad = self.cfg.sweep_rad;
            w.offset_rad = self.cfg.offset_rad;
        }
        self.cfg = w;
        if let Some(ad) = &mut self.adapter {
            ad.set_config(&cfg.reactive_walk);
        }
        self.root = cfg.clone();
        match (&mut self.guard, cfg.walk.tracking) {
            (Some(g), WalkTracking::Compliant) => g.set_config(cfg),
            (None, WalkTracking::Compliant) => self.guard = Some(StallGuard::new(cfg)),
            (_, WalkTracking::Stiff) => {
                self.guard = None;
                self.heat_factor = 1.0;
            }
        }
    }

    fn set_walk_command(&mut self, speed: f64, turn: f64) {
        self.cmd_speed = if speed.is_finite() {
            speed.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        self.cmd_turn = if turn.is_finite() {
            turn.clamp(-1.0, 1.0)
        } else {
            0.0
        };
    }

    fn walk_resume(&self) -> Option<WalkResume> {
        Some(WalkResume {
            kind: self.kind(),
            speed: self.cmd_speed,
            turn: self.cmd_turn,
            phase_offsets_rad: self.offsets(),
        })
    }

    fn is_settled(&self) -> bool {
        self.is_standing()
    }

    fn walk_state(&self) -> (f64, f64) {
        // The ramped command in the command's units (a command of 0.5 reads 0.5 once the clock
        // has ramped up, not the clock's 0.29 of the full-speed rate).
        // Turning in place: the clock's rate is the ramped turn command.
        let clock = frequency_to_speed(&self.cfg, self.nu_hz);
        if self.spin && !self.is_standing() {
            (0.0, clock)
        } else {
            (clock, self.turn)
        }
    }
}
