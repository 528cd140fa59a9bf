//! `hexd bench …`: deterministic lockstep simulated experiments.
//!
//! [`paper`] reproduces the shape of the paper's Tables II, III and IV. Everything runs in
//! simulated time through the real stack — controller, supervisor, behaviors, safety stage,
//! `MotorBus`, the CANSimple codec — against the simulated drives and the quasi-static plant, so
//! the same config gives the same numbers bit for bit.

pub mod loop_bench;
pub mod paper;

use crate::config::Config;
use crate::control::api::{Command, CommandOutcome, CommandRequest, CommandSource, Snapshot};
use crate::control::controller::{ControlError, Controller};
use crate::drive::motor_bus::MotorBus;
use crate::drive::transport::SimTransport;
use crate::sim::bus::SimBus;
use crate::sim::plant::PlantState;
use crate::sim::robot::SimRobot;
use std::sync::Arc;

/// Errors of a bench run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("building the simulated robot: {0}")]
    Sim(#[from] crate::sim::robot::SimError),
    #[error("drive layer: {0}")]
    Drive(#[from] crate::drive::DriveError),
    #[error("control layer: {0}")]
    Control(#[from] ControlError),
    #[error("{what} was refused: {reason}")]
    Refused { what: String, reason: String },
    #[error("{0}")]
    Timeout(String),
}

/// The controller and the simulated robot advanced together in simulated time: one control
/// cycle, then one control period of simulation (the frames the cycle sent act in it).
pub struct Rig {
    robot: SimRobot,
    ctl: Controller,
    time_s: f64,
    dt_s: f64,
    snapshot: Arc<Snapshot>,
}

impl Rig {
    /// Build and start: wait (simulated time, bounded) until the drives have answered.
    pub fn new(cfg: &Config) -> Result<Rig, BenchError> {
        let bus = SimBus::new();
        let robot = SimRobot::new(cfg, &bus)?;
        let motor_bus = MotorBus::new(cfg, Box::new(SimTransport::new(bus.attach())))?;
        let ctl = Controller::new(cfg, motor_bus)?;
        let snapshot = ctl.snapshot();
        let mut rig = Rig {
            robot,
            ctl,
            time_s: 0.0,
            dt_s: cfg.control_dt_s(),
            snapshot,
        };
        let mut waited = 0.0;
        while rig.snapshot.state == crate::control::api::SystemState::Starting {
            rig.run_for(0.1, |_, _| {});
            waited += 0.1;
            if waited > 5.0 {
                return Err(BenchError::Timeout("drives did not come up in 5 s".into()));
            }
        }
        Ok(rig)
    }

    /// One cycle with `cmd` queued; its answer.
    pub fn command(&mut self, cmd: Command) -> CommandOutcome {
        let (tx, mut rx) = tokio::sync::oneshot::channel();
        let mut req = Some(CommandRequest {
            command: cmd,
            source: CommandSource::Internal,
            reply: Some(tx),
        });
        self.cycle(&mut || req.take());
        rx.try_recv().unwrap_or_else(|_| {
            Err(crate::control::api::Refusal::temporarily(
                "no answer within one cycle",
            ))
        })
    }

    /// `command`, turning a refusal into an error naming `what`.
    pub fn must(&mut self, what: &str, cmd: Command) -> Result<(), BenchError> {
        self.command(cmd).map_err(|r| BenchError::Refused {
            what: what.into(),
            reason: r.reason,
        })
    }

    fn cycle(&mut self, next: &mut dyn FnMut() -> Option<CommandRequest>) {
        self.snapshot = self.ctl.cycle(self.time_s, next);
        self.robot.step(self.dt_s);
        self.time_s += self.dt_s;
    }

    /// Run `seconds` of simulated time; `each` sees every cycle's snapshot and plant state.
    pub fn run_for(&mut self, seconds: f64, mut each: impl FnMut(&Snapshot, &Sample)) {
        let n = (seconds / self.dt_s).round() as u64;
        for _ in 0..n {
            self.cycle(&mut || None);
            let axes = self.robot.axes();
            let s = Sample {
                time_s: self.time_s,
                copper_loss_w: self.robot.copper_loss_w(),
                electrical_w: axes.iter().map(|a| a.electrical_w()).sum(),
                leg_copper_w: std::array::from_fn(|k| axes[k].copper_loss_w()),
                angle_rad: std::array::from_fn(|k| axes[k].true_angle_rad()),
                target_rad: self.ctl.targets().angle_rad,
                body_up: self.robot.plant().state().body_up,
                distance_m: self.robot.plant().state().distance_travelled_m,
            };
            each(&self.snapshot, &s);
        }
    }

    /// The latest snapshot.
    pub fn snapshot(&self) -> &Snapshot {
        &self.snapshot
    }

    /// Ground truth of the plant.
    pub fn plant(&self) -> &PlantState {
        self.robot.plant().state()
    }

    pub fn robot(&self) -> &SimRobot {
        &self.robot
    }

    pub fn controller(&self) -> &Controller {
        &self.ctl
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }
}

/// Ground truth of one cycle, for the bench statistics.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    pub time_s: f64,
    /// Σ Iq²·R of the simulated motors, W.
    pub copper_loss_w: f64,
    /// Bus power drawn by the simulated drives, W.
    pub electrical_w: f64,
    pub leg_copper_w: [f64; crate::config::LEG_COUNT],
    /// True leg angles (simulator), rad.
    pub angle_rad: [f64; crate::config::LEG_COUNT],
    /// Targets the controller sent this cycle (after the safety stage), rad.
    pub target_rad: [f64; crate::config::LEG_COUNT],
    pub body_up: bool,
    pub distance_m: f64,
}
