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
//! A walk created with a [`WalkResume`] (after pause-and-stand) starts from wherever the legs are,
//! gathers them into the standing pose, and walks on with the paused command (and, for the
//! reactive walk, the paused phase offsets).

use super::compliance::{self, DriveGains, GaitPhase, StallGuard};
use super::filter::{Ramp6, nearest_equivalent};
use super::phase_adapter::PhaseAdapter;
use super::{Behavior, BehaviorKind, BehaviorStatus, LegTargets, Observation, WalkStatus};
use crate::config::{Config, LEG_COUNT, WalkConfig, WalkTracking};
use crate::model::{TRIPODS, is_left};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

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

/// Clock phase offset of leg k, cycles.
pub fn tripod_phase(leg: usize) -> f64 {
    if TRIPODS[0].contains(&leg) { 0.0 } else { 0.5 }
}

/// The Buehler clock: leg angle at unwrapped phase `p` (cycles), with ∂θ/∂p and ∂θ/∂φ_s.
pub fn clock_angle(p: f64, duty: f64, sweep_rad: f64, offset_rad: f64) -> (f64, f64, f64) {
    clock_angle_smooth(p, duty, sweep_rad, offset_rad, 0.0)
}

/// The Buehler clock with smoothed corners: around each stance ↔ flight transition the phase
/// rate of the angle blends linearly from one slope to the other over `corner` cycles, centred on
/// the transition. Because the blend is symmetric about the corner, the angle outside the blend
/// zones is exactly the piecewise-linear clock (stance still centred on φ_0 and sweeping φ_s
/// between the corner midpoints); inside, it deviates by at most |Δslope|·corner/8.
///
/// Why: the piecewise-linear clock steps the leg speed by ~10 rad/s at every lift-off and
/// touch-down; the position servo answers with a current-limited torque spike, and those spikes
/// dominate the walking copper loss. Spreading the step over ~0.1 period cuts that cost without
/// changing the gait's timing.
pub fn clock_angle_smooth(
    p: f64,
    duty: f64,
    sweep_rad: f64,
    offset_rad: f64,
    corner: f64,
) -> (f64, f64, f64) {
    let n = p.floor();
    let f = p - n;
    let v_st = -sweep_rad / duty;
    let v_fl = -(TAU - sweep_rad) / (1.0 - duty);
    let (mut theta, mut d_dp, d_dsweep) = if f < duty {
        (
            offset_rad + sweep_rad / 2.0 - sweep_rad * f / duty,
            v_st,
            0.5 - f / duty,
        )
    } else {
        let g = (f - duty) / (1.0 - duty);
        (
            offset_rad - sweep_rad / 2.0 - (TAU - sweep_rad) * g,
            v_fl,
            -0.5 + g,
        )
    };
    let w = corner.clamp(0.0, duty.min(1.0 - duty));
    if w > 0.0 {
        // Corners at f = 0 (flight → stance, touch-down) and f = d (stance → flight, lift-off).
        for (c, dv) in [(0.0, v_st - v_fl), (1.0, v_st - v_fl), (duty, v_fl - v_st)] {
            let u = f - (c - w / 2.0);
            if (0.0..=w).contains(&u) {
                let (s, ds) = if u < w / 2.0 {
                    (u * u / (2.0 * w), u / w)
                } else {
                    ((w - u) * (w - u) / (2.0 * w), -(w - u) / w)
                };
                theta += dv * s;
                d_dp += dv * ds;
            }
        }
    }
    (theta - TAU * n, d_dp, d_dsweep)
}

/// A leg's clock with its stance extended by `extension` cycles: (phase, duty, sweep) to give
/// [`clock_angle_smooth`]. The duty grows to d + e, the phase moves e/2 on so the stance (now
/// e/2 longer at each end) stays centred on φ_0, and the sweep grows to φ_s·(d + e)/d (at most
/// π), so the stance speed φ_s/d and the angle at every point of the nominal stance are those
/// of the plain clock. e ≤ 0 is the plain clock.
pub fn extended_clock(phase: f64, duty: f64, sweep_rad: f64, extension: f64) -> (f64, f64, f64) {
    if extension <= 0.0 || !extension.is_finite() {
        return (phase, duty, sweep_rad);
    }
    let sweep = (sweep_rad * (duty + extension) / duty).min(std::f64::consts::PI);
    (phase + extension / 2.0, duty + extension, sweep)
}

/// True when the fractional phase is in stance.
pub fn in_stance(p: f64, duty: f64) -> bool {
    p - p.floor() < duty
}

/// The operator speed whose clock frequency is `nu_hz` (the inverse of
/// [`speed_to_frequency_hz`]): what the ramped clock corresponds to in the command's units.
/// Below the slowest rate a nonzero command runs (1 / `walk.max_period_s`, reached only while
/// the clock starts or brakes) it is 0.
pub fn frequency_to_speed(cfg: &WalkConfig, nu_hz: f64) -> f64 {
    if nu_hz == 0.0 || !nu_hz.is_finite() {
        return 0.0;
    }
    let span_s = cfg.max_period_s - cfg.period_s;
    let s = if span_s <= 1e-9 {
        (nu_hz.abs() * cfg.period_s).min(1.0)
    } else {
        ((cfg.max_period_s - 1.0 / nu_hz.abs()) / span_s).clamp(0.0, 1.0)
    };
    s * nu_hz.signum()
}

/// Clock frequency for an operator speed, cycles/s (signed; 0 for 0).
pub fn speed_to_frequency_hz(cfg: &WalkConfig, speed: f64) -> f64 {
    let s = speed.clamp(-1.0, 1.0);
    if s == 0.0 {
        return 0.0;
    }
    let period = cfg.max_period_s + (cfg.period_s - cfg.max_period_s) * s.abs();
    s.signum() / period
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
        }
    }

    /// Per-leg phases for the gains: a leg not on a running clock stands (stance gains); a leg
    /// in the last `walk.landing_fraction` of its flight lands.
    fn gain_phases(&self) -> [GaitPhase; LEG_COUNT] {
        match self.mode {
            Mode::Running | Mode::Stopping(_) => std::array::from_fn(|k| {
                let (p, d, _) = self.leg_clock(k, self.clock);
                let f = p - p.floor();
                // Flight progress 0 → 1 in the leg's own direction of motion along its clock.
                let g = (f - d) / (1.0 - d);
                let g = if self.dir * self.leg_dir(k) < 0.0 {
                    1.0 - g
                } else {
                    g
                };
                if f < d {
                    GaitPhase::Stance
                } else if g >= 1.0 - self.cfg.landing_fraction {
                    GaitPhase::Landing
                } else {
                    GaitPhase::Flight
                }
            }),
            _ => [GaitPhase::Stance; LEG_COUNT],
        }
    }

    /// Compliant tracking: bound a stalled leg's demand (after the clock targets are set).
    fn shape(&mut self, obs: &Observation, dt_s: f64) {
        let phases = self.gain_phases();
        let gains: [f64; LEG_COUNT] =
            std::array::from_fn(|k| compliance::walk_gains(&self.root, phases[k]).pos_gain);
        // The legs' motion along the clock: θ decreases while the clock runs forward.
        let clock_sign = if self.nu_hz != 0.0 {
            -self.nu_hz.signum()
        } else {
            -self.dir
        };
        let motion_sign: [f64; LEG_COUNT] = std::array::from_fn(|k| clock_sign * self.leg_dir(k));
        if let Some(g) = &mut self.guard {
            let in_stance = phases.map(|p| p == GaitPhase::Stance);
            g.apply(obs, &mut self.last, &gains, &motion_sign, &in_stance, dt_s);
            for (w, s) in self.wrap_rad.iter_mut().zip(g.take_skips_rad()) {
                *w += s;
            }
        }
    }

    /// Clock-rate factor of a stalled leg (1 without compliant tracking).
    fn stall_factor(&self) -> f64 {
        self.guard.as_ref().map_or(1.0, StallGuard::clock_factor)
    }

    /// Clock acceleration bound, cycles/s².
    fn accel(&self) -> f64 {
        (1.0 / self.cfg.period_s) / self.cfg.ramp_s
    }

    /// The gait the command asks for: `Some(false)` walk, `Some(true)` turn in place, `None`
    /// stand still.
    fn wanted_gait(&self) -> Option<bool> {
        if self.cmd_speed != 0.0 {
            Some(false)
        } else if self.cmd_turn != 0.0 {
            Some(true)
        } else {
            None
        }
    }

    /// The command that sets the clock's rate in the running gait: speed, or turn in place.
    fn clock_command(&self) -> f64 {
        if self.spin {
            self.cmd_turn
        } else {
            self.cmd_speed
        }
    }

    /// Leg k's clock runs backward (the left legs while turning in place).
    fn mirrored(&self, leg: usize) -> bool {
        self.spin && is_left(leg)
    }

    /// Sign of leg k's phase rate relative to the clock's.
    fn leg_dir(&self, leg: usize) -> f64 {
        if self.mirrored(leg) { -1.0 } else { 1.0 }
    }

    /// Leg k's phase at clock phase `clock`, cycles.
    fn leg_phase(&self, leg: usize, clock: f64) -> f64 {
        if self.mirrored(leg) {
            self.cfg.duty - clock + tripod_phase(leg)
        } else {
            clock + tripod_phase(leg)
        }
    }

    /// Leg k's stance extension, cycles: the reactive walk's `share` law lengthens a leg's
    /// stance by this (half before, half after the nominal stance); 0 while turning in place
    /// and for the plain walk.
    fn extension_of(&self, leg: usize) -> f64 {
        if self.spin {
            return 0.0;
        }
        self.adapter.as_ref().map_or(0.0, |a| a.extensions()[leg])
    }

    /// Leg k's clock at clock phase `clock`: its phase, duty and sweep with its stance
    /// extension e (duty d + e, the phase shifted by e/2 so the stance stays centred on φ_0, the
    /// sweep widened by (d + e)/d so the stance speed φ_s/d, and with it the angle at every
    /// point of the nominal stance, is unchanged).
    fn leg_clock(&self, leg: usize, clock: f64) -> (f64, f64, f64) {
        extended_clock(
            self.leg_phase(leg, clock),
            self.cfg.duty,
            self.sweep_of(leg),
            self.extension_of(leg),
        )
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

    fn sweep_of(&self, leg: usize) -> f64 {
        if self.spin {
            return self
                .cfg
                .turn_in_place_sweep_rad
                .clamp(0.0, std::f64::consts::PI);
        }
        let g = self.cfg.turn_gain * self.turn;
        let s = if is_left(leg) { 1.0 - g } else { 1.0 + g };
        (self.cfg.sweep_rad * s).clamp(0.0, std::f64::consts::PI)
    }

    fn offsets(&self) -> [f64; LEG_COUNT] {
        self.adapter
            .as_ref()
            .map(|a| a.offsets())
            .unwrap_or_default()
    }

    /// Leg angles on the clock at phase `clock` (with the current sweep/offsets) and their
    /// velocities for clock rate `nu_hz`.
    fn clock_targets(&self, clock: f64, nu_hz: f64, offset_rate: &[f64; LEG_COUNT]) -> LegTargets {
        let offs = self.offsets();
        let turn_rate = if self.spin {
            0.0
        } else {
            self.cfg.sweep_rad * self.cfg.turn_gain * self.turn_rate
        };
        let mut out = LegTargets::hold([0.0; LEG_COUNT]);
        for k in 0..LEG_COUNT {
            let (p, duty, sweep) = self.leg_clock(k, clock);
            let (a, d_dp, d_ds) = clock_angle_smooth(
                p,
                duty,
                sweep,
                self.cfg.offset_rad + offs[k],
                self.cfg.corner_fraction,
            );
            out.angle_rad[k] = a + self.wrap_rad[k];
            let side = if is_left(k) { -1.0 } else { 1.0 };
            out.velocity_rad_s[k] =
                d_dp * nu_hz * self.leg_dir(k) + d_ds * side * turn_rate + offset_rate[k];
        }
        out
    }

    /// The clock phase at which the walk starts: tripod {0,2,4} in mid-stance.
    fn start_phase(&self) -> f64 {
        self.cfg.duty / 2.0
    }

    fn begin_start(&mut self, dir: f64) {
        self.dir = dir;
        self.clock = self.start_phase();
        self.nu_hz = 0.0;
        self.wrap_rad = [0.0; LEG_COUNT];
        let raw = self.clock_targets(self.clock, 0.0, &[0.0; LEG_COUNT]);
        // Pick each leg's copy of its clock angle in the recirculation direction (a leg already
        // there moves at most a margin backward, never a full turn).
        let margin = 0.5;
        let mut end = [0.0; LEG_COUNT];
        for k in 0..LEG_COUNT {
            let from = self.pose_rad[k];
            let a = raw.angle_rad[k];
            let m = if dir * self.leg_dir(k) > 0.0 {
                // a + 2πm ∈ (from − 2π + margin, from + margin]
                ((from + margin - a) / TAU).floor()
            } else {
                // a + 2πm ∈ [from − margin, from + 2π − margin)
                ((from - margin - a) / TAU).ceil()
            };
            self.wrap_rad[k] = TAU * m;
            end[k] = a + TAU * m;
        }
        self.mode = Mode::Starting(Ramp6::new(self.pose_rad, end, self.cfg.ramp_s));
    }

    /// Next phase ≥ `from` (dir > 0) or ≤ `from` (dir < 0) where one tripod is in mid-stance.
    fn stop_point(&self, from: f64, dir: f64) -> f64 {
        let base = self.cfg.duty / 2.0;
        let x = (from - base) / 0.5;
        let n = if dir >= 0.0 {
            (x - 1e-9).ceil()
        } else {
            (x + 1e-9).floor()
        };
        base + 0.5 * n
    }

    fn begin_finish(&mut self) {
        let dir = self.dir;
        self.nu_hz = 0.0;
        let now = self.clock_targets(self.clock, 0.0, &[0.0; LEG_COUNT]);
        let offs = self.offsets();
        let mut end = now.angle_rad;
        for (k, e) in end.iter_mut().enumerate() {
            let (pk, duty, sweep) = self.leg_clock(k, self.clock);
            if !in_stance(pk, duty) {
                // Continue along the clock to this leg's next mid-stance.
                let target_p = pk + 0.5 * dir * self.leg_dir(k);
                let (a, _, _) = clock_angle_smooth(
                    target_p,
                    duty,
                    sweep,
                    self.cfg.offset_rad + offs[k],
                    self.cfg.corner_fraction,
                );
                *e = a + self.wrap_rad[k];
            }
        }
        self.mode = Mode::Finishing(Ramp6::new(now.angle_rad, end, self.cfg.ramp_s));
    }

    /// Per-leg stance flags for the current clock (false when not running).
    fn stance_flags(&self) -> [bool; LEG_COUNT] {
        match self.mode {
            Mode::Running | Mode::Stopping(_) => std::array::from_fn(|k| {
                let (p, duty, _) = self.leg_clock(k, self.clock);
                in_stance(p, duty)
            }),
            _ => [false; LEG_COUNT],
        }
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

    fn ramp_turn(&mut self, dt_s: f64) {
        let step = dt_s / self.cfg.ramp_s;
        let d = (self.cmd_turn - self.turn).clamp(-step, step);
        self.turn += d;
        self.turn_rate = if dt_s > 0.0 { d / dt_s } else { 0.0 };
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
            Mode::Gather(r) => {
                let (a, v) = r.advance(dt_s);
                let done = r.done();
                self.last = LegTargets {
                    angle_rad: a,
                    velocity_rad_s: v,
                };
                if done {
                    self.pose_rad = a;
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
            Mode::Finishing(r) => {
                let (a, v) = r.advance(dt_s);
                let done = r.done();
                self.last = LegTargets {
                    angle_rad: a,
                    velocity_rad_s: v,
                };
                if done {
                    self.pose_rad = a;
                    self.mode = Mode::Standing;
                }
                return self.last;
            }
            _ => {}
        }
        if let Mode::Starting(r) = &mut self.mode {
            let (a, v) = r.advance(dt_s);
            let done = r.done();
            self.last = LegTargets {
                angle_rad: a,
                velocity_rad_s: v,
            };
            if done {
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
        let cf = self.stall_factor() * self.tilt_factor;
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
                stall: guard.and_then(|g| g.report().cloned()),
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

#[cfg(test)]
mod tests {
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
        let (p0, d0, s0) = extended_clock(2.0, d, sw, e);
        let mut prev = clock_angle_smooth(p0, d0, s0, o, 0.1).0;
        for i in 1..=2000 {
            let p = 2.0 + i as f64 / 1000.0;
            let (pe, de, se) = extended_clock(p, d, sw, e);
            let a = clock_angle_smooth(pe, de, se, o, 0.1).0;
            assert!(a <= prev + 1e-12 && prev - a < 0.1, "{p}");
            prev = a;
        }
        // No extension: the plain clock.
        assert_eq!(extended_clock(1.3, d, sw, 0.0), (1.3, d, sw));
    }
}
