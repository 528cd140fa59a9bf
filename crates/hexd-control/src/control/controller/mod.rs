//! The controller: one control cycle, read → supervise → behave → limit → write → publish.
//!
//! It owns the [`Hardware`] (the ODrive CANSimple axes unless a test gives it another), the
//! [`Supervisor`], the running behavior, the safety stage and the telemetry. It has no clock of
//! its own: [`Controller::cycle`] takes the loop time, so the same code runs on the real clock
//! ([`super::runner`]) and in lockstep with the simulator (`hexd_rig::rig`). Building the snapshot
//! (`snapshot.rs`) and timing the cycle (`timing.rs`) live beside it.
//! The rest is split by stage: `observe.rs` reads the hardware and the attitude source and
//! watches the CAN links, `startup.rs` brings the drives up (start-up, an axis that rejoins),
//! `act.rs` carries out the supervisor's decisions and runs the behavior, the current guard and
//! the safety stage into `hw.write`.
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
use crate::control::supervisor::{Health, Supervisor};
use hexd_core::behavior::compliance::DriveGains;
use hexd_core::behavior::{self, Behavior, BehaviorKind, LegTargets, Observation};
use hexd_core::config::{Config, LEG_COUNT, ValidConfig};
use hexd_core::control::current_guard::CurrentGuard;
use hexd_core::model::attitude::{ImuFreshness, ImuSample, ImuSourceSpec, ImuWatch};
use hexd_core::telemetry::Telemetry;
use hexd_drive::drive::DriveError;
use hexd_drive::drive::hardware::{Hardware, OdriveHardware};
use hexd_drive::drive::motor_bus::{Freshness, MotorBus};

mod act;
mod observe;
mod snapshot;
mod startup;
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
}
