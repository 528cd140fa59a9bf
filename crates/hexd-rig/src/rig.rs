//! Lockstep rig: the real controller, drive layer and codec against the simulated drives and
//! plant, advanced in simulated time. Tests and `hexd bench` use it: 30 s of robot time runs in
//! well under a second and gives the same numbers every run (the only non-deterministic values
//! are the measured compute times in `Snapshot::loop_stats`).
//!
//! One [`LockstepRig::step`] is one control period: the simulator advances by `dt`
//! (drives answer the previous targets, the plant moves, feedback frames go on the bus), then the
//! controller runs one cycle at the new time (poll → supervise → behave → limit → send).

use std::collections::VecDeque;
use std::sync::Arc;

use tokio::sync::oneshot;

use hexd_control::control::api::Attitude;
use hexd_control::control::api::{
    Command, CommandOutcome, CommandRequest, CommandSource, Refusal, RefusalKind, Snapshot,
    SystemState,
};
use hexd_control::control::controller::{ControlError, Controller};
use hexd_core::config::{Config, ValidConfig};
use hexd_core::model::attitude::ImuSourceSpec;
use hexd_drive::drive;
use hexd_drive::drive::loopback::{LoopbackBus, LoopbackBuses};
use hexd_drive::drive::motor_bus::MotorBus;
use hexd_sim::sim::imu::SimImu;
use hexd_sim::sim::robot::{SimError, SimRobot};

/// Errors building a rig: the config, the simulated robot, or the controller on top of it.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error("configuration: {0}")]
    Config(String),
    #[error("simulator: {0}")]
    Sim(#[from] SimError),
    #[error(transparent)]
    Control(#[from] ControlError),
    #[error("drive layer: {0}")]
    Drive(#[from] hexd_drive::drive::DriveError),
    #[error("simulated drives did not reach standby: {0}")]
    NoStandby(String),
}

/// Convert the plant's roll/pitch/yaw (z up, pitch > 0 nose down, yaw counter-clockwise) to the
/// aviation attitude of the snapshot (pitch > 0 nose up, roll > 0 right side down, yaw
/// clockwise). Lives here, with what wires a simulated robot to a controller: the controller
/// never learns the plant's conventions.
pub fn attitude_from_plant_rpy(rpy_rad: [f64; 3]) -> Attitude {
    Attitude {
        roll_rad: rpy_rad[0],
        pitch_rad: -rpy_rad[1],
        yaw_rad: -rpy_rad[2],
    }
}

/// The simulated robot and the controller in lockstep.
pub struct LockstepRig {
    /// The first bus (the only one unless the legs are split), and all of them by name.
    bus: LoopbackBus,
    buses: LoopbackBuses,
    robot: SimRobot,
    controller: Controller,
    queue: VecDeque<CommandRequest>,
    dt_s: f64,
    k: u64,
    snapshot: Arc<Snapshot>,
    /// The simulated IMU (`imu.source = "sim"`), fed from the plant after every step.
    imu: Option<SimImu>,
}

impl LockstepRig {
    /// Build the rig for `cfg` (the simulator is always used, whatever `can.interface` says).
    /// The config is validated here, where it enters (see [`LockstepRig::from_valid`]).
    pub fn new(cfg: &Config) -> Result<LockstepRig, RigError> {
        let cfg = ValidConfig::new(cfg.clone()).map_err(|e| RigError::Config(e.to_string()))?;
        LockstepRig::from_valid(&cfg)
    }

    /// [`LockstepRig::new`] on a configuration already validated.
    pub fn from_valid(cfg: &ValidConfig) -> Result<LockstepRig, RigError> {
        // One in-process bus per bus the legs name (`legs[k].bus`).
        let buses = LoopbackBuses::new(cfg.buses().into_iter().map(|b| b.name));
        let robot = SimRobot::on_buses(cfg, &buses)?;
        let mut sim_cfg = Config::clone(cfg);
        sim_cfg.can.interface = "sim".into();
        for (k, leg) in sim_cfg.legs.iter_mut().enumerate() {
            leg.bus = Some(cfg.leg_bus_name(k));
        }
        let motors = MotorBus::on_buses(cfg, drive::open_buses(&sim_cfg, Some(&buses))?)?;
        let controller = Controller::new(cfg, motors)?;
        let snapshot = controller.snapshot();
        let bus = buses
            .iter()
            .next()
            .map(|(_, b)| b.clone())
            .ok_or_else(|| RigError::Config("no legs, no CAN bus".into()))?;
        Ok(LockstepRig {
            bus,
            buses,
            robot,
            dt_s: controller.period_s(),
            controller,
            queue: VecDeque::new(),
            k: 0,
            snapshot,
            imu: (cfg.imu.spec() == ImuSourceSpec::Sim).then(|| SimImu::new(cfg)),
        })
    }

    /// A rig already in standby (all drives answered), or an error if they did not within 5 s.
    pub fn standby(cfg: &Config) -> Result<LockstepRig, RigError> {
        LockstepRig::standby_recorded(cfg, None)
    }

    /// [`LockstepRig::standby`], the controller following `recorder` from its first cycle.
    pub fn standby_recorded(
        cfg: &Config,
        recorder: Option<&Arc<hexd_record::record::Recorder>>,
    ) -> Result<LockstepRig, RigError> {
        let mut rig = LockstepRig::new(cfg)?;
        if recorder.is_some() {
            rig.controller.set_recorder(recorder);
        }
        if !rig.run_until(|r| r.snapshot().state != SystemState::Starting, 5.0)
            || rig.snapshot().state != SystemState::Standby
        {
            return Err(RigError::NoStandby(format!(
                "{:?} {:?}",
                rig.snapshot().state,
                rig.snapshot().faults
            )));
        }
        Ok(rig)
    }

    /// One control period.
    pub fn step(&mut self) -> Arc<Snapshot> {
        self.robot.step(self.dt_s);
        self.k += 1;
        let now = self.k as f64 * self.dt_s;
        if let Some(imu) = &mut self.imu {
            imu.observe(now, self.robot.plant().state().body_rpy_rad);
            if let Some((at_s, sample)) = imu.read(now) {
                self.controller.feed_imu(at_s, sample);
            }
        }
        let queue = &mut self.queue;
        let snap = self.controller.cycle(now, &mut || queue.pop_front());
        if snap.loop_stats.cycle_time_us > self.dt_s * 1e6 {
            self.controller.note_overrun();
        }
        self.snapshot = snap;
        Arc::clone(&self.snapshot)
    }

    /// Run for `seconds` of simulated time (whole periods, at least one).
    pub fn run_for(&mut self, seconds: f64) -> Arc<Snapshot> {
        let n = ((seconds / self.dt_s).round() as u64).max(1);
        for _ in 0..n {
            self.step();
        }
        Arc::clone(&self.snapshot)
    }

    /// Step until `pred` holds (checked after every step) or `max_s` passed; true if it held.
    pub fn run_until(&mut self, mut pred: impl FnMut(&LockstepRig) -> bool, max_s: f64) -> bool {
        let n = (max_s / self.dt_s).ceil() as u64;
        for _ in 0..n {
            self.step();
            if pred(self) {
                return true;
            }
        }
        false
    }

    /// Send a command (source `Internal`); it is processed at the next cycle, which this runs.
    pub fn command(&mut self, command: Command) -> CommandOutcome {
        self.command_from(command, CommandSource::Internal)
    }

    /// As [`LockstepRig::command`] with a given source.
    pub fn command_from(&mut self, command: Command, source: CommandSource) -> CommandOutcome {
        let (tx, mut rx) = oneshot::channel();
        self.queue.push_back(CommandRequest {
            command,
            source,
            reply: Some(tx),
        });
        self.step();
        rx.try_recv().unwrap_or_else(|_| {
            Err(Refusal {
                kind: RefusalKind::Unavailable,
                reason: "the command was not answered in its cycle".into(),
            })
        })
    }

    /// Queue a command for the next cycle and return where its answer will arrive (several
    /// commands in one cycle, as two links deliver them; `hexd bench campaign` checks each is
    /// answered in the cycle that takes it).
    pub fn submit(
        &mut self,
        command: Command,
        source: CommandSource,
    ) -> oneshot::Receiver<CommandOutcome> {
        let (tx, rx) = oneshot::channel();
        self.queue.push_back(CommandRequest {
            command,
            source,
            reply: Some(tx),
        });
        rx
    }

    /// Queue a request exactly as an operator link sends it on the command channel: its
    /// `reply`, if any, is answered by the cycle that takes it (the next [`LockstepRig::step`]),
    /// as the real-time runner does. Lets a test serve the links' `LinkHandle` from a rig.
    pub fn request(&mut self, request: CommandRequest) {
        self.queue.push_back(request);
    }

    /// Queue a command without waiting for its answer (e.g. `GcsLink`).
    pub fn queue(&mut self, command: Command, source: CommandSource) {
        self.queue.push_back(CommandRequest {
            command,
            source,
            reply: None,
        });
    }

    /// The snapshot of the last cycle.
    pub fn snapshot(&self) -> &Snapshot {
        &self.snapshot
    }

    /// The same, shared.
    pub fn snapshot_arc(&self) -> Arc<Snapshot> {
        Arc::clone(&self.snapshot)
    }

    /// Ground truth.
    pub fn sim(&self) -> &SimRobot {
        &self.robot
    }

    /// Ground truth and fault injection.
    pub fn sim_mut(&mut self) -> &mut SimRobot {
        &mut self.robot
    }

    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The (first) simulated CAN bus (to attach a sniffer, for example).
    pub fn can_bus(&self) -> &LoopbackBus {
        &self.bus
    }

    /// Every simulated CAN bus by name (`legs[k].bus`), e.g. to take one down.
    pub fn can_buses(&self) -> &LoopbackBuses {
        &self.buses
    }

    /// Loop time of the last cycle, s.
    pub fn time_s(&self) -> f64 {
        self.k as f64 * self.dt_s
    }

    /// Control period, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// Cycles run.
    pub fn cycles(&self) -> u64 {
        self.k
    }

    /// Graceful shutdown in simulated time: sit if armed, then idle. True once done.
    pub fn shutdown(&mut self, max_s: f64) -> bool {
        let now = self.time_s();
        self.controller.request_shutdown(now);
        if self.controller.shutdown_done() {
            self.step();
            return true;
        }
        self.run_until(|r| r.controller.shutdown_done(), max_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexd_core::behavior::BehaviorKind;

    #[test]
    fn attitude_signs() {
        let a = attitude_from_plant_rpy([0.1, 0.2, 0.3]);
        assert_eq!(a.roll_rad, 0.1);
        assert_eq!(a.pitch_rad, -0.2);
        assert_eq!(a.yaw_rad, -0.3);
    }

    #[test]
    fn reaches_standby_arms_and_stands() {
        let mut cfg = Config::default();
        // The simulator's IMU (the shipped config has none): the attitude is known.
        cfg.imu.source = "sim".into();
        let mut rig = LockstepRig::standby(&cfg).unwrap();
        assert!(rig.time_s() < 1.0, "standby after {} s", rig.time_s());
        rig.command(Command::Arm(true)).unwrap();
        rig.command(Command::SetBehavior(BehaviorKind::Stand))
            .unwrap();
        rig.run_for(3.0);
        let s = rig.snapshot();
        assert_eq!(s.state, SystemState::Active, "{:?}", s.faults);
        assert!(s.attitude.is_some());
        for leg in &s.legs {
            assert!(
                leg.angle_rad.abs() < 0.1,
                "{} at {}",
                leg.name,
                leg.angle_rad
            );
        }
        assert!(rig.sim().plant().state().body_up);
    }

    #[test]
    fn deterministic() {
        let cfg = Config::default();
        let run = || {
            let mut rig = LockstepRig::standby(&cfg).unwrap();
            rig.command(Command::Arm(true)).unwrap();
            rig.command(Command::SetBehavior(BehaviorKind::Stand))
                .unwrap();
            rig.run_for(1.0);
            let s = rig.snapshot();
            (
                s.legs.iter().map(|l| l.angle_rad).collect::<Vec<_>>(),
                s.power.copper_energy_j,
            )
        };
        assert_eq!(run(), run());
    }
}
