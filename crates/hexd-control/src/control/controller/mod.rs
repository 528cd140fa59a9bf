//! The controller: one control cycle, read → supervise → behave → limit → write → publish.
//!
//! It owns the [`Hardware`] (the ODrive CANSimple axes unless a test gives it another), the
//! [`Supervisor`], the running behavior, the safety stage and the telemetry. It has no clock of
//! its own: [`Controller::cycle`] takes the loop time, so the same code runs on the real clock
//! ([`super::runner`]) and in lockstep with the simulator (`hexd_rig::rig`). Building the snapshot
//! (`snapshot.rs`) and timing the cycle (`timing.rs`) live beside it.
//!
//! One cycle:
//! 1. `hw.read(now)`: the joint states in leg units, each with its freshness; the
//!    [`Observation`], the supervisor's health and the telemetry all come from them (so
//!    failsafes see this cycle's temperatures); link changes are said as events and a joint
//!    that (re)joined its link is configured again;
//! 2. start-up bookkeeping (all joints heard → standby);
//! 3. queued operator commands through the supervisor, each answered at once;
//! 4. failsafes (`Supervisor::check`);
//! 5. behavior step → safety stage → `hw.write` (leg angles with velocity feed-forward);
//! 6. publish a [`Snapshot`].

use std::sync::Arc;
use std::time::Instant;

use crate::control::api::{
    Attitude, CommandOutcome, CommandRequest, CommandSource, LoopStats, ParamValue, Refusal,
    RefusalKind, Severity, Snapshot, SystemState,
};
use crate::control::imu::ImuSource;
use crate::control::recording::ControlRecording;
use crate::control::safety::SafetyStage;
use crate::control::supervisor::{Health, Supervisor, Switch, SwitchHow};
use hexd_core::behavior::compliance::DriveGains;
use hexd_core::behavior::{self, Behavior, BehaviorKind, LegTargets, Observation};
use hexd_core::config::{Config, LEG_COUNT, ValidConfig};
use hexd_core::control::current_guard::{CurrentGuard, GuardInput};
use hexd_core::model::attitude::{ImuFreshness, ImuSample, ImuSourceSpec, ImuWatch};
use hexd_core::telemetry::{LegInput, Telemetry};
use hexd_drive::drive::DriveError;
use hexd_drive::drive::hardware::{Hardware, JointCommands, OdriveHardware};
use hexd_drive::drive::motor_bus::{Freshness, MotorBus};

mod snapshot;
mod timing;

pub use timing::{CycleTimer, percentile};

/// Errors of the control layer.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    #[error("drive layer: {0}")]
    Drive(#[from] DriveError),
    #[error("cannot start the control thread: {0}")]
    Thread(String),
}

/// Where the body attitude comes from (`imu.source`): none, the simulator's plant truth or a
/// MAVLink IMU; the controller judges its freshness.
pub type AttitudeSource = Box<dyn ImuSource>;

/// If not every axis has answered after this long, go to standby anyway: the warnings then name
/// the missing legs and arming is refused, which tells an operator more than "starting" forever.
pub const STARTUP_TIMEOUT_S: f64 = 3.0;

/// Re-send the drive set-up this often while starting, s (a drive may boot after hexd).
pub const SETUP_RETRY_S: f64 = 1.0;

/// Timing statistics window, s.
pub const TIMING_WINDOW_S: f64 = 2.0;

/// Shutdown progress.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Shutdown {
    Running,
    /// Sitting down; disarm at this time.
    Sitting {
        disarm_at_s: f64,
    },
    Done,
}

/// The control loop's state and one-cycle logic, on any [`Hardware`] (the ODrive CANSimple
/// one unless said otherwise).
pub struct Controller<H: Hardware = OdriveHardware> {
    cfg: ValidConfig,
    period_s: f64,
    hw: H,
    /// Each joint's freshness at the last read: the one definition, the hardware's.
    freshness: [Freshness; LEG_COUNT],
    sup: Supervisor,
    behavior: Box<dyn Behavior>,
    safety: SafetyStage,
    telemetry: Telemetry,
    attitude_source: Option<AttitudeSource>,
    attitude: Option<Attitude>,
    /// The latest IMU sample and its freshness.
    imu: ImuWatch,
    /// `imu.source` names a sensor (not `none`): its loss is a warning and slows the walks.
    imu_configured: bool,
    /// The lost-IMU warning was given (and the IMU has not been fresh since).
    imu_lost_warned: bool,
    timer: CycleTimer,
    obs: Observation,
    health: Health,
    targets: LegTargets,
    hold: Option<[f64; LEG_COUNT]>,
    applied_walk: Option<(f64, f64)>,
    /// Each axis's thermal budget, stall release and limp state.
    guard: CurrentGuard,
    /// Each axis's measured current at the last read, A.
    current_a: [f64; LEG_COUNT],
    /// What the measured bus voltage drives through a stalled winding, A (from the last read).
    stall_current_a: f64,
    /// The current limit each axis holds (as last sent), A.
    sent_current_limit_a: [f64; LEG_COUNT],
    /// This cycle's limits from the guard (taken when they are sent).
    guard_limits: Option<[f64; LEG_COUNT]>,
    /// The derating event was given (and its end not yet).
    derate_announced: bool,
    /// The controller gains each drive holds now (the `[drive]` gains, or a walk's own).
    sent_gains: [DriveGains; LEG_COUNT],
    last_time_s: Option<f64>,
    start_time_s: Option<f64>,
    last_setup_s: f64,
    setup_ok: bool,
    drive_error_latched: bool,
    /// Per bus: its CAN link could carry frames at the last cycle (the lost/restored events).
    can_link_up: Vec<bool>,
    shutdown: Shutdown,
    params: Arc<Vec<ParamValue>>,
    max_commands_per_cycle: usize,
    snapshot: Arc<Snapshot>,
    /// Feeds a recording when one runs ([`Controller::set_recorder`]).
    recording: Option<ControlRecording>,
}

impl Controller<OdriveHardware> {
    /// A controller for `cfg` on the ODrive axes of `bus`.
    pub fn new(cfg: &ValidConfig, bus: MotorBus) -> Result<Controller, ControlError> {
        Controller::with_hardware(cfg, OdriveHardware::new(cfg, bus))
    }

    /// The axis manager behind the hardware (raw feedback and counters, for tests and benches).
    pub fn motor_bus(&self) -> &MotorBus {
        self.hw.motor_bus()
    }
}

impl<H: Hardware> Controller<H> {
    /// A controller for `cfg` on `hw`. Sends the set-up at once (and again every
    /// [`SETUP_RETRY_S`] while starting). `cfg` is valid by type: six legs, a positive control
    /// rate, and every range checked.
    pub fn with_hardware(cfg: &ValidConfig, hw: H) -> Result<Controller<H>, ControlError> {
        let sit = cfg.sit.angle_rad;
        let obs = Observation {
            time_s: 0.0,
            angle_rad: [sit; LEG_COUNT],
            velocity_rad_s: [0.0; LEG_COUNT],
            torque_nm: [0.0; LEG_COUNT],
            online: [false; LEG_COUNT],
            winding_temp_c: [cfg.motor.ambient_temp_c; LEG_COUNT],
            current_limit_a: [cfg.drive.current_limit_a; LEG_COUNT],
            body: None,
        };
        let behavior = behavior::make(BehaviorKind::Sit, cfg, &obs, None);
        let window = (TIMING_WINDOW_S * cfg.control.rate_hz).ceil() as usize;
        let mut health = Health::nominal(cfg.motor.ambient_temp_c);
        health.online = [false; LEG_COUNT];
        health.stale = [true; LEG_COUNT];
        let can_link_up = vec![true; hw.link_count()];
        let mut c = Controller {
            cfg: cfg.clone(),
            period_s: 1.0 / cfg.control.rate_hz,
            hw,
            freshness: [Freshness::Lost; LEG_COUNT],
            sup: Supervisor::new(cfg),
            behavior,
            safety: SafetyStage::new(cfg),
            telemetry: Telemetry::new(cfg),
            attitude_source: None,
            attitude: None,
            imu: ImuWatch::default(),
            imu_configured: cfg.imu.spec() != ImuSourceSpec::None,
            imu_lost_warned: false,
            timer: CycleTimer::new(window),
            targets: LegTargets::hold(obs.angle_rad),
            obs,
            health,
            hold: None,
            applied_walk: None,
            guard: CurrentGuard::new(cfg),
            current_a: [0.0; LEG_COUNT],
            stall_current_a: hexd_core::model::motor::stall_current_a(
                &cfg.motor,
                cfg.motor.bus_voltage_v,
            ),
            sent_current_limit_a: [cfg.drive.current_limit_a; LEG_COUNT],
            guard_limits: None,
            derate_announced: false,
            sent_gains: [DriveGains::of_drive(cfg); LEG_COUNT],
            last_time_s: None,
            start_time_s: None,
            last_setup_s: 0.0,
            setup_ok: false,
            drive_error_latched: false,
            can_link_up,
            shutdown: Shutdown::Running,
            params: Arc::new(hexd_core::params::values(cfg)),
            max_commands_per_cycle: cfg.control.command_queue.max(1),
            snapshot: Arc::new(Snapshot::initial(cfg)),
            recording: None,
        };
        c.sup.set_error_names(H::error_names);
        c.setup_ok = c.hw.setup().is_ok();
        Ok(c)
    }

    /// Follow `recorder`: while it records, every cycle, command, event and raw CAN frame goes
    /// to its writer thread (never waiting for it). `None` stops following.
    pub fn set_recorder(&mut self, recorder: Option<&Arc<hexd_record::record::Recorder>>) {
        match recorder {
            Some(r) => {
                let (rec, tap) = ControlRecording::new(r);
                self.hw.set_frame_tap(Some(tap));
                self.recording = Some(rec);
            }
            None => {
                self.hw.set_frame_tap(None);
                self.recording = None;
            }
        }
    }

    /// The attitude source the controller reads every cycle (`imu.source`); `None`: none.
    pub fn set_attitude_source(&mut self, source: Option<AttitudeSource>) {
        self.attitude_source = source;
    }

    /// Hand over one IMU sample measured at loop time `at_s` (lockstep: the rig reads the
    /// plant itself between cycles).
    pub fn feed_imu(&mut self, at_s: f64, sample: ImuSample) {
        self.imu.sample(at_s, sample);
    }

    /// The IMU's freshness at the last cycle.
    pub fn imu_freshness(&self) -> ImuFreshness {
        self.imu.freshness()
    }

    pub fn supervisor(&self) -> &Supervisor {
        &self.sup
    }
    /// The hardware the controller drives.
    pub fn hardware(&self) -> &H {
        &self.hw
    }
    /// The current guard (thermal budgets, stall release, limp).
    pub fn current_guard(&self) -> &CurrentGuard {
        &self.guard
    }
    pub fn observation(&self) -> &Observation {
        &self.obs
    }
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }
    pub fn timer(&self) -> &CycleTimer {
        &self.timer
    }
    /// Axis health as the failsafes saw it this cycle (online = answering within
    /// `can.drive_timeout_ms`; stale = encoder gap of more than `safety.stale_cycles` cycles).
    pub fn health(&self) -> &Health {
        &self.health
    }

    /// The targets sent last cycle (leg angles, rad).
    pub fn targets(&self) -> &LegTargets {
        &self.targets
    }
    pub fn config(&self) -> &Config {
        &self.cfg
    }
    pub fn period_s(&self) -> f64 {
        self.period_s
    }
    /// The latest snapshot.
    pub fn snapshot(&self) -> Arc<Snapshot> {
        Arc::clone(&self.snapshot)
    }
    /// A running-behavior status report (reactive stand convergence …).
    pub fn behavior_status(&self) -> hexd_core::behavior::BehaviorStatus {
        self.behavior.status()
    }

    /// The law that produced this cycle's targets, as the safety stage classed it. It differs
    /// from the supervisor's behavior while a paused walk stops (the supervisor already says
    /// reactive_stand; the walk is still finishing its step, outside the standing range).
    pub fn running_behavior(&self) -> BehaviorKind {
        self.behavior.kind()
    }

    /// Count a missed deadline (the runner knows; lockstep counts compute > period itself).
    pub fn note_overrun(&mut self) {
        self.timer.overruns += 1;
    }

    /// Start a graceful shutdown: an armed, active robot sits down over `sit.duration_s`, then
    /// every axis goes idle. Keep calling [`Controller::cycle`] until
    /// [`Controller::shutdown_done`].
    pub fn request_shutdown(&mut self, now_s: f64) {
        if self.shutdown != Shutdown::Running {
            return;
        }
        if self.sup.state() == SystemState::Active && self.sup.armed() {
            self.sup
                .force_sit(now_s, "shutting down: sitting before the axes go idle");
            self.behavior = behavior::make(BehaviorKind::Sit, &self.cfg, &self.obs, None);
            self.applied_walk = None;
            self.shutdown = Shutdown::Sitting {
                disarm_at_s: now_s + self.cfg.sit.duration_s + 0.25,
            };
        } else {
            self.finish_shutdown(now_s);
        }
    }

    /// Last resort after a panic inside a cycle: idle every axis, touch nothing else.
    pub fn emergency_idle(&mut self) {
        let _ = self.hw.disarm();
        self.shutdown = Shutdown::Done;
    }

    /// Idle every axis now and end the shutdown (a graceful one that took too long).
    pub fn force_idle(&mut self, now_s: f64) {
        self.finish_shutdown(now_s);
    }

    fn finish_shutdown(&mut self, now_s: f64) {
        let _ = self.sup.handle(
            now_s,
            &crate::control::api::Command::Arm(false),
            CommandSource::Internal,
        );
        self.apply_actions();
        // Idle even if the supervisor thought the axes were already idle.
        let _ = self.hw.disarm();
        self.sup.note(now_s, Severity::Info, "shut down: axes idle");
        self.shutdown = Shutdown::Done;
    }

    pub fn shutdown_done(&self) -> bool {
        self.shutdown == Shutdown::Done
    }

    /// One control cycle at loop time `now_s`. `next_command` yields queued operator commands
    /// (at most `control.command_queue` are taken per cycle so a flood cannot stall the loop).
    pub fn cycle(
        &mut self,
        now_s: f64,
        next_command: &mut dyn FnMut() -> Option<CommandRequest>,
    ) -> Arc<Snapshot> {
        let t0 = Instant::now();
        let dt = match self.last_time_s {
            Some(t) if now_s > t => now_s - t,
            _ => self.period_s,
        };
        self.last_time_s = Some(now_s);
        self.start_time_s.get_or_insert(now_s);

        self.observe(now_s, dt);
        self.watch_link(now_s);
        self.reconfigure_returned(now_s);
        self.startup(now_s);
        if let Some(why) = self
            .recording
            .as_mut()
            .and_then(ControlRecording::take_failure)
        {
            self.sup.note(
                now_s,
                Severity::Warning,
                format!("recording stopped: {why}; the robot keeps running"),
            );
        }

        for _ in 0..self.max_commands_per_cycle {
            let Some(req) = next_command() else { break };
            self.handle_request(now_s, req);
        }

        self.sup.check(now_s, &self.health);
        self.apply_actions();
        if let Shutdown::Sitting { disarm_at_s } = self.shutdown
            && (now_s >= disarm_at_s || self.sup.state() != SystemState::Active)
        {
            self.finish_shutdown(now_s);
        }

        self.act(now_s, dt);
        let status = self.behavior.status();
        self.sup.note_behavior_status(now_s, &status);

        let mut snap = self.build_snapshot(now_s, &status);
        if let Some(rec) = &mut self.recording {
            // Inside the timed part: what recording costs the loop shows in its cycle time.
            rec.cycle(&snap, &self.targets, &self.freshness, self.timer.last_us);
        }
        let us = t0.elapsed().as_secs_f64() * 1e6;
        self.timer.record(us);
        snap.loop_stats = LoopStats {
            rate_hz: self.cfg.control.rate_hz,
            cycles: self.timer.cycles,
            overruns: self.timer.overruns,
            cycle_time_us: us,
            cycle_time_us_p50: self.timer.p50_us,
            cycle_time_us_p99: self.timer.p99_us,
        };
        self.snapshot = Arc::new(snap);
        Arc::clone(&self.snapshot)
    }

    fn handle_request(&mut self, now_s: f64, req: CommandRequest) {
        let outcome: CommandOutcome = if self.shutdown != Shutdown::Running {
            Err(Refusal {
                kind: RefusalKind::Unavailable,
                reason: "hexd is shutting down".into(),
            })
        } else {
            let r = self.sup.handle(now_s, &req.command, req.source);
            self.apply_actions();
            r
        };
        if let Some(rec) = &mut self.recording {
            rec.command(now_s, &req.command, req.source, &outcome);
        }
        if let Some(reply) = req.reply {
            // The requester may have given up waiting; that is its business.
            let _ = reply.send(outcome);
        }
    }

    /// Read the hardware: the observation the behaviors see, the health the supervisor judges
    /// and the telemetry's inputs, all from one set of joint states.
    fn observe(&mut self, now_s: f64, dt: f64) {
        self.observe_imu(now_s);
        let states = self.hw.read(now_s);
        let mut inputs = [LegInput::default(); LEG_COUNT];
        for (k, (input, j)) in inputs.iter_mut().zip(states.iter()).enumerate() {
            // No reading yet: the legs are taken to be where they were (at first, sitting).
            if let Some(a) = j.angle_rad {
                self.obs.angle_rad[k] = a;
                self.obs.velocity_rad_s[k] = j.velocity_rad_s;
            }
            self.obs.torque_nm[k] = j.torque_nm.unwrap_or(0.0);
            let online = j.freshness.online();
            let fresh = j.freshness == Freshness::Fresh;
            self.freshness[k] = j.freshness;
            self.obs.online[k] = fresh && j.armed && j.error_bits == 0;
            self.health.online[k] = online;
            self.health.stale[k] = !fresh;
            self.health.link_down[k] = j.link_down;
            self.health.axis_errors[k] = j.error_bits;
            self.health.closed_loop[k] = j.armed;
            self.current_a[k] = j.current_a.unwrap_or(0.0);
            *input = LegInput {
                iq_a: j.current_a.unwrap_or(0.0),
                motor_temp_c: j.motor_temp_c,
                bus_voltage_v: j.bus_voltage_v,
                bus_current_a: j.bus_current_a,
                online,
            };
        }
        self.obs.time_s = now_s;
        self.telemetry.update(&inputs, dt);
        for (t, leg) in self
            .health
            .winding_temp_c
            .iter_mut()
            .zip(self.telemetry.legs())
        {
            *t = leg.winding_temp_c;
        }
        self.obs.winding_temp_c = self.health.winding_temp_c;
        // The drives' mean bus reading (telemetry's), or the nominal bus before the first one.
        let bus_v = self.telemetry.totals().bus_voltage_v;
        let bus_v = if bus_v.is_finite() && bus_v > 0.0 {
            bus_v
        } else {
            self.cfg.motor.bus_voltage_v
        };
        self.stall_current_a = hexd_core::model::motor::stall_current_a(&self.cfg.motor, bus_v);
        for k in 0..LEG_COUNT {
            self.obs.current_limit_a[k] = self.sent_current_limit_a[k].min(self.stall_current_a);
        }
    }

    /// Read the attitude source, judge its freshness and say when it changes: a configured IMU
    /// that goes quiet (or never answers within [`STARTUP_TIMEOUT_S`]) is a warning on both
    /// links, and the walks slow to `imu.lost_speed` while it lasts.
    fn observe_imu(&mut self, now_s: f64) {
        if let Some(src) = &mut self.attitude_source
            && let Some((at_s, sample)) = src.read(now_s)
        {
            self.imu.sample(at_s.min(now_s), sample);
        }
        let (stale_s, lost_s) = (self.cfg.imu.stale_s, self.cfg.imu.lost_s);
        let changed = self.imu.judge(now_s, stale_s, lost_s);
        self.obs.body = self.imu.fresh();
        self.attitude = self.imu.shown().map(|s| Attitude {
            roll_rad: s.roll_rad,
            pitch_rad: s.pitch_rad,
            yaw_rad: s.yaw_rad,
        });
        if !self.imu_configured {
            return;
        }
        let lost = self.imu.freshness() == ImuFreshness::Lost;
        let started = self
            .start_time_s
            .is_some_and(|t| now_s - t >= STARTUP_TIMEOUT_S);
        if lost && !self.imu_lost_warned && (self.imu.heard() || started) {
            self.imu_lost_warned = true;
            let why = match self.imu.age_s(now_s) {
                Some(a) => format!("no attitude for {a:.2} s"),
                None => "no attitude heard since start".into(),
            };
            self.sup.note(
                now_s,
                Severity::Warning,
                format!(
                    "IMU lost ({}): {why}; walks slowed to {:.0} % and the tilt guard is off                      (upside down from the legs' load)",
                    self.cfg.imu.source,
                    self.cfg.imu.lost_speed * 100.0
                ),
            );
        } else if changed == Some(ImuFreshness::Fresh) && self.imu_lost_warned {
            self.imu_lost_warned = false;
            self.sup.note(
                now_s,
                Severity::Info,
                format!("IMU fresh again ({})", self.cfg.imu.source),
            );
        }
    }

    /// The most a walk may be commanded now: `imu.lost_speed` while a configured IMU is lost.
    fn imu_speed_cap(&self) -> f64 {
        if self.imu_configured && self.imu.freshness() == ImuFreshness::Lost {
            self.cfg.imu.lost_speed
        } else {
            1.0
        }
    }

    /// Say when a bus's CAN link stops carrying frames (socketcand connection lost, SocketCAN
    /// bus-off) and when it carries them again, naming the bus and its legs. Those legs are then
    /// stale at once (held) and time out like silent drives, and the supervisor faults for them
    /// as for any axis gone; the other buses' legs carry on. This event says why.
    fn watch_link(&mut self, now_s: f64) {
        for i in 0..self.can_link_up.len() {
            // Every cycle only the flag (no allocation on the loop's path); the details on a
            // change.
            if self.hw.link_connected(i) == self.can_link_up[i] {
                continue;
            }
            let Some(info) = self.hw.link_info(i) else {
                continue;
            };
            let link = info.status;
            if link.connected == self.can_link_up[i] {
                continue; // flipped back between the two reads
            }
            self.can_link_up[i] = link.connected;
            let (bus, iface, legs) = (info.name, info.interface, info.legs);
            let legs = legs
                .iter()
                .map(|&k| format!("{k} {}", self.cfg.legs[k].name))
                .collect::<Vec<_>>()
                .join(", ");
            if link.connected {
                self.sup.note(
                    now_s,
                    Severity::Info,
                    format!("CAN link {iface} (bus {bus}: legs {legs}) up again"),
                );
            } else {
                let why = link.last_error.unwrap_or_else(|| "no reason given".into());
                self.sup.note(
                    now_s,
                    Severity::Critical,
                    format!("CAN link {iface} (bus {bus}: legs {legs}) down: {why}"),
                );
            }
        }
    }

    /// An axis heard for the first time, or again after an outage longer than the drive
    /// timeout, gets its configuration at once: a rebooted ODrive without saved settings runs
    /// on firmware defaults (vel_limit 2 turn/s, 10 A), too weak and slow to stand, and an
    /// operator re-arming after the offline fault must get the configured drive back. Said as an
    /// event unless it is part of the start-up (which also retries the set-up).
    fn reconfigure_returned(&mut self, now_s: f64) {
        let starting = self.sup.state() == SystemState::Starting;
        for (leg, rejoined) in self.hw.configure_rejoined().into_iter().enumerate() {
            let Some(rejoined) = rejoined else { continue };
            // Either way the axis holds the `[drive]` gains and current limit again (the
            // set-up sent them): the guard's limit goes out anew on the next cycle.
            self.sent_gains[leg] = DriveGains::of_drive(&self.cfg);
            self.sent_current_limit_a[leg] = self.cfg.drive.current_limit_a;
            let name = &self.cfg.legs[leg].name;
            match (rejoined.after_outage, starting) {
                (true, _) => self.sup.note(
                    now_s,
                    Severity::Warning,
                    format!(
                        "leg {leg} ({name}) back on the bus after an outage: drive configuration sent again"
                    ),
                ),
                (false, false) => self.sup.note(
                    now_s,
                    Severity::Info,
                    format!("leg {leg} ({name}) first heard after start-up: drive configured"),
                ),
                _ => {}
            }
            self.drive_result(now_s, "set-up", rejoined.result);
        }
    }

    fn startup(&mut self, now_s: f64) {
        if self.sup.state() != SystemState::Starting {
            return;
        }
        let started = self.start_time_s.unwrap_or(now_s);
        let all = self.health.online.iter().all(|&o| o);
        if all || now_s - started >= STARTUP_TIMEOUT_S {
            if !all {
                let missing: Vec<String> = (0..LEG_COUNT)
                    .filter(|&k| !self.health.online[k])
                    .map(|k| format!("leg {k} ({})", self.cfg.legs[k].name))
                    .collect();
                self.sup.note(
                    now_s,
                    Severity::Critical,
                    format!(
                        "start-up: no feedback from {} after {STARTUP_TIMEOUT_S} s",
                        missing.join(", ")
                    ),
                );
            }
            self.sup.drives_ready(now_s);
        } else if now_s - self.last_setup_s >= SETUP_RETRY_S {
            self.last_setup_s = now_s;
            self.setup_ok = self.hw.setup().is_ok();
        }
    }

    /// Carry out what the supervisor decided.
    fn apply_actions(&mut self) {
        let a = self.sup.take_actions();
        if a.is_empty() {
            return;
        }
        let now_s = self.obs.time_s;
        if a.estop {
            let r = self.hw.estop();
            self.drive_result(now_s, "estop", r);
            self.hold = None;
            self.behavior = behavior::make(BehaviorKind::Sit, &self.cfg, &self.obs, None);
        }
        if a.disarm {
            let r = self.hw.disarm();
            self.drive_result(now_s, "disarm", r);
            // Latched errors (ESTOP_REQUESTED, a watchdog disarm reason) would otherwise block
            // the next arm; a real fault raises its error again.
            for k in 0..LEG_COUNT {
                let _ = self.hw.clear_errors(k);
            }
            self.hold = None;
            self.behavior = behavior::make(BehaviorKind::Sit, &self.cfg, &self.obs, None);
        }
        if let Some(cfg) = a.config {
            self.set_config(*cfg);
        }
        if a.arm {
            let r = self.hw.arm();
            self.drive_result(now_s, "arm", r);
            self.safety.reset();
            self.hold = None;
        }
        if let Some(sw) = a.switch {
            self.switch(sw);
        }
        if a.fault_hold {
            self.hold = Some(self.obs.angle_rad);
        }
        // After the hold (both may come in one cycle): a winding reached the warning level in the fault
        // hold, so the healthy axes sit from where the legs are; `act` keeps the faulted axes'
        // targets.
        if a.fault_lower {
            self.behavior = behavior::make(BehaviorKind::Sit, &self.cfg, &self.obs, None);
            self.applied_walk = None;
        }
        if a.walk.is_some() {
            // Applied (with derating) in `act`.
            self.applied_walk = None;
        }
        if let Some(angle) = a.calibrate_rad {
            let mut result = Ok(());
            for k in 0..LEG_COUNT {
                let r = self.hw.calibrate(k, angle);
                if result.is_ok() {
                    result = r;
                }
            }
            self.drive_result(now_s, "calibrate", result);
            // The legs did not move but their readings did: nothing held from before stays
            // held (arming then starts every behavior from the new readings).
            self.hold = None;
        }
    }

    fn set_config(&mut self, cfg: ValidConfig) {
        self.behavior.set_config(&cfg);
        self.safety.set_config(&cfg);
        self.guard.set_config(&cfg);
        self.telemetry.set_config(&cfg);
        self.params = Arc::new(hexd_core::params::values(&cfg));
        self.cfg = cfg;
        self.applied_walk = None;
    }

    fn switch(&mut self, sw: Switch) {
        let cfg = &self.cfg;
        self.behavior = match sw.how {
            SwitchHow::Start => behavior::make(sw.kind, cfg, &self.obs, None),
            SwitchHow::Pause => {
                let sit = behavior::make(BehaviorKind::Sit, cfg, &self.obs, None);
                let walk = std::mem::replace(&mut self.behavior, sit);
                behavior::pause(walk, cfg, &self.obs)
            }
            SwitchHow::Resume => {
                let resume = self.behavior.walk_resume();
                behavior::make(sw.kind, cfg, &self.obs, resume.as_ref())
            }
        };
        self.applied_walk = None;
    }

    fn drive_result(&mut self, now_s: f64, what: &str, r: Result<(), DriveError>) {
        match r {
            Ok(()) => self.drive_error_latched = false,
            Err(e) => {
                if !self.drive_error_latched {
                    self.sup.note(
                        now_s,
                        Severity::Warning,
                        format!("drive {what} failed: {e}"),
                    );
                }
                self.drive_error_latched = true;
            }
        }
    }

    /// Log an axis going offline and coming back, whatever the state (the supervisor's events
    /// cover only what changes its state), at most once per leg per second: a flapping axis is
    /// logged with its latest state. Silent until the drives have answered once.
    fn act(&mut self, now_s: f64, dt: f64) {
        let fresh: [bool; LEG_COUNT] = std::array::from_fn(|k| !self.health.stale[k]);
        let derate = self.sup.derate();
        let active = matches!(
            (self.sup.state(), self.sup.armed()),
            (SystemState::Active, true)
        );
        let out = match (self.sup.state(), self.sup.armed()) {
            (SystemState::Active, true) => {
                let (speed, turn) = self.sup.walk_command();
                let cap = self.imu_speed_cap();
                let want = ((speed * derate).clamp(-cap, cap), turn);
                if self.applied_walk != Some(want) {
                    self.behavior.set_walk_command(want.0, want.1);
                    self.applied_walk = Some(want);
                }
                let kind = self.behavior.kind();
                let mut wanted = self.behavior.step(&self.obs, dt);
                self.guard_step(&mut wanted, &fresh, derate, dt);
                Some(
                    self.safety
                        .apply(kind, &wanted, &self.obs.angle_rad, &fresh, derate, dt),
                )
            }
            (SystemState::Fault, true) => {
                let wanted = if self.sup.lowering_in_fault() {
                    // Over-temperature in the fault hold: the sit (started in `apply_actions`)
                    // lowers the body on the healthy axes. A faulted axis keeps the target it
                    // was last sent (its hold, or where the sit had brought it when it faulted),
                    // exactly as the hold treats it: idle or unreachable, it follows nothing,
                    // and nothing new is sent that it could act on if it came back.
                    let mut t = self.behavior.step(&self.obs, dt);
                    let faulted = self.sup.faulted_legs();
                    for k in (0..LEG_COUNT).filter(|&k| faulted[k]) {
                        t.angle_rad[k] = self.targets.angle_rad[k];
                        t.velocity_rad_s[k] = 0.0;
                    }
                    t
                } else {
                    LegTargets::hold(self.hold.unwrap_or(self.obs.angle_rad))
                };
                // The fault hold and its lowering carry current too: the guard bounds it.
                let mut wanted = wanted;
                self.guard_step(&mut wanted, &fresh, derate, dt);
                // Sit: no joint-limit clamp (the hold is exactly where the legs are; the sit
                // folds beyond the standing range by design); rate limit, derating and stale →
                // hold apply as to every behavior.
                Some(self.safety.apply(
                    BehaviorKind::Sit,
                    &wanted,
                    &self.obs.angle_rad,
                    &fresh,
                    derate,
                    dt,
                ))
            }
            _ => None,
        };
        let Some(out) = out else {
            self.targets = LegTargets::hold(self.obs.angle_rad);
            self.safety.reset();
            self.guard.reset();
            self.send_current_limits(now_s, derate);
            return;
        };
        self.targets = out.targets;
        let r = self.hw.write(&JointCommands {
            angle_rad: out.targets.angle_rad,
            velocity_rad_s: out.targets.velocity_rad_s,
        });
        self.drive_result(now_s, "position targets", r);
        // A walk's own per-phase gains while it runs; the `[drive]` gains otherwise. Sent only on
        // a change (a few frames per stride).
        let stiff = DriveGains::of_drive(&self.cfg);
        let want = if active {
            self.behavior.drive_gains().unwrap_or([stiff; LEG_COUNT])
        } else {
            [stiff; LEG_COUNT]
        };
        for (k, g) in want.iter().enumerate() {
            if *g != self.sent_gains[k] {
                let r = self
                    .hw
                    .set_gains(k, g.pos_gain, g.vel_gain, g.vel_integrator_gain);
                if r.is_ok() {
                    self.sent_gains[k] = *g;
                }
                self.drive_result(now_s, "gains", r);
            }
        }
        self.send_current_limits(now_s, derate);
    }

    /// One cycle of the current guard on the targets about to pass the safety stage: limp legs
    /// and legs backing off a stall get their targets replaced; each axis's limit is kept for
    /// [`Controller::send_current_limits`]; a leg going limp is a critical event on both links.
    fn guard_step(
        &mut self,
        wanted: &mut LegTargets,
        fresh: &[bool; LEG_COUNT],
        derate: f64,
        dt: f64,
    ) {
        let winding_temp_c = self.health.winding_temp_c;
        let sent_target_rad = self.targets.angle_rad;
        let input = GuardInput {
            thermal: self.telemetry.thermal_models(),
            winding_temp_c: &winding_temp_c,
            current_a: &self.current_a,
            torque_nm: &self.obs.torque_nm,
            angle_rad: &self.obs.angle_rad,
            velocity_rad_s: &self.obs.velocity_rad_s,
            fresh,
            drive_limit_a: self.safety.current_limit_a(derate),
            stall_current_a: self.stall_current_a,
            held_limit_a: &self.sent_current_limit_a,
            sent_target_rad: &sent_target_rad,
        };
        let was_limp = self.guard.limp();
        let out = self.guard.step(&input, wanted, dt);
        self.guard_limits = Some(out.current_limit_a);
        let now_s = self.obs.time_s;
        for k in 0..LEG_COUNT {
            let name = &self.cfg.legs[k].name;
            if out.went_limp[k] {
                self.sup.note(
                    now_s,
                    Severity::Critical,
                    format!(
                        "{name} limp: winding {:.0} °C at its thermal limit; the axis carries no current until it cools",
                        winding_temp_c[k]
                    ),
                );
            } else if was_limp[k] && !out.limp[k] {
                self.sup.note(
                    now_s,
                    Severity::Info,
                    format!(
                        "{name} cooled to {:.0} °C: the axis carries current again",
                        winding_temp_c[k]
                    ),
                );
            }
        }
        self.sup.set_limp(out.limp);
    }

    /// Send each axis the current limit the guard gave it this cycle (the derated drive limit
    /// when it did not run). A lower limit goes out at once when it falls by more than 2 % of
    /// the drives' limit (and at once to 0 for a limp axis), a higher one when it rises by 5 %:
    /// a budget moves with the winding's temperature, so this is a few frames a second at
    /// most, not one per cycle. An event when the derating starts and when it ends; the
    /// budget's own steps only log.
    fn send_current_limits(&mut self, now_s: f64, derate: f64) {
        let full = self.cfg.drive.current_limit_a;
        let derated = self.safety.current_limit_a(derate);
        // Disarmed (no guard this cycle): a limp axis stays at 0 so that arming cannot put
        // current into it before the guard's first cycle.
        let limp = self.guard.limp();
        let want = self
            .guard_limits
            .take()
            .unwrap_or_else(|| std::array::from_fn(|k| if limp[k] { 0.0 } else { derated }));
        let was_derated = self.derate_announced;
        let now_derated = derated < full - 1e-9;
        for (k, &w) in want.iter().enumerate() {
            let sent = self.sent_current_limit_a[k];
            let restoring = w >= full - 1e-9 && sent < full - 1e-9;
            let to_zero = w <= 0.0 && sent > 0.0;
            let change = w < sent - 0.02 * full || w > sent + 0.05 * full;
            if (restoring || to_zero || change) && self.hw.set_current_limit(k, w).is_ok() {
                tracing::debug!("{} current limit {w:.2} A", self.cfg.legs[k].name);
                self.sent_current_limit_a[k] = w;
            }
        }
        if now_derated && !was_derated {
            self.sup.note(
                now_s,
                Severity::Warning,
                format!("drive current limit derated to {derated:.1} A"),
            );
        } else if !now_derated && was_derated {
            self.sup.note(
                now_s,
                Severity::Info,
                format!("drive current limit restored to {full:.1} A"),
            );
        }
        self.derate_announced = now_derated;
    }
}
