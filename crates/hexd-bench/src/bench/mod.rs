//! `hexd bench …`: deterministic lockstep simulated experiments.
//!
//! [`paper`] reproduces the shape of the paper's Tables II, III and IV. Everything runs in
//! simulated time through the real stack — controller, supervisor, behaviors, safety stage,
//! `MotorBus`, the CANSimple codec — against the simulated drives and the plant `sim.plant` names,
//! so the same config gives the same numbers bit for bit. [`sim_speed`] measures the simulator's
//! lockstep speed on both plants.

pub mod campaign;
pub mod loop_bench;
pub mod paper;
pub mod plot;
pub mod report;
pub mod robust;
pub mod sim_speed;
pub mod thermal;
pub mod tilt_probe;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use hexd_control::control::api::{Command, CommandOutcome, Snapshot, SystemState};
use hexd_control::control::controller::{ControlError, Controller};
use hexd_core::config::Config;
use hexd_record::record::{Overflow, RecordError, Recorder};
use hexd_rig::rig::{LockstepRig, RigError};
use hexd_sim::sim::plant::PlantState;
use hexd_sim::sim::robot::SimRobot;

/// Errors of a bench run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("control layer: {0}")]
    Control(#[from] ControlError),
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error("{what} was refused: {reason}")]
    Refused { what: String, reason: String },
    #[error("recording: {0}")]
    Record(#[from] RecordError),
    #[error("model: {0}")]
    Model(#[from] hexd_core::model::kinematics::ModelError),
}

/// Where `bench … --record FILE` puts its runs: the first to FILE, run n to FILE-n.mcap.
struct RecordPlan {
    base: PathBuf,
    runs: u32,
    written: Vec<PathBuf>,
}

/// The `--record` choice of this process (a CLI option that reaches every rig a bench builds,
/// however deep; `None` records nothing).
static RECORD_PLAN: Mutex<Option<RecordPlan>> = Mutex::new(None);

/// Record every rig built from now on (`bench … --record FILE`), or stop doing so (`None`).
pub fn record_runs(base: Option<PathBuf>) {
    *RECORD_PLAN.lock().unwrap_or_else(|p| p.into_inner()) = base.map(|base| RecordPlan {
        base,
        runs: 0,
        written: Vec::new(),
    });
}

/// The files recorded so far.
pub fn recorded_files() -> Vec<PathBuf> {
    RECORD_PLAN
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .as_ref()
        .map_or_else(Vec::new, |p| p.written.clone())
}

/// The file of run `n` (1-based) when recording to `base`.
pub fn run_file(base: &Path, n: u32) -> PathBuf {
    if n <= 1 {
        return base.to_path_buf();
    }
    let stem = base
        .file_stem()
        .map_or_else(|| "run".into(), |s| s.to_string_lossy().into_owned());
    base.with_file_name(format!("{stem}-{n}.mcap"))
}

/// A lockstep recorder for the next run, if `--record` was given: log time = simulated time
/// from 0, and the writer is waited for rather than dropping (lockstep has no deadline).
fn next_recorder(cfg: &Config) -> Result<Option<Arc<Recorder>>, BenchError> {
    let mut g = RECORD_PLAN.lock().unwrap_or_else(|p| p.into_inner());
    let Some(plan) = g.as_mut() else {
        return Ok(None);
    };
    plan.runs += 1;
    let path = run_file(&plan.base, plan.runs);
    let meta = BTreeMap::from([
        ("run".to_string(), plan.runs.to_string()),
        ("terrain".to_string(), cfg.sim.terrain.clone()),
        ("seed".to_string(), cfg.sim.seed.to_string()),
        ("plant".to_string(), format!("{:?}", cfg.sim.plant)),
        (
            "clock".to_string(),
            "lockstep simulated time from 0".to_string(),
        ),
    ]);
    let rec = Recorder::with_metadata(&cfg.record, 0, Overflow::Block, meta);
    rec.start_path(&path)?;
    plan.written.push(path);
    Ok(Some(rec))
}

/// The bench's view of [`LockstepRig`]: commands that must succeed, and per-cycle ground truth.
pub struct Rig {
    inner: LockstepRig,
    /// The run's recording (`--record`), finished when the rig is dropped.
    recorder: Option<Arc<Recorder>>,
}

impl Drop for Rig {
    fn drop(&mut self) {
        if let Some(r) = self.recorder.take()
            && let Err(e) = r.stop()
        {
            tracing::error!("bench recording: {e}");
        }
    }
}

impl Rig {
    /// Build the rig and wait (simulated time, bounded) until the drives are in standby.
    pub fn new(cfg: &Config) -> Result<Rig, BenchError> {
        let recorder = next_recorder(cfg)?;
        Ok(Rig {
            inner: LockstepRig::standby_recorded(cfg, recorder.as_ref())?,
            recorder,
        })
    }

    /// One cycle with `cmd`; its answer.
    pub fn command(&mut self, cmd: Command) -> CommandOutcome {
        self.inner.command(cmd)
    }

    /// `command`, turning a refusal into an error naming `what`.
    pub fn must(&mut self, what: &str, cmd: Command) -> Result<(), BenchError> {
        self.command(cmd).map_err(|r| BenchError::Refused {
            what: what.into(),
            reason: r.reason,
        })
    }

    /// Run `seconds` of simulated time; `each` sees every cycle's snapshot and ground truth.
    pub fn run_for(&mut self, seconds: f64, mut each: impl FnMut(&Snapshot, &Sample)) {
        let n = (seconds / self.inner.dt_s()).round() as u64;
        for _ in 0..n {
            let snap = self.inner.step();
            let sim = self.inner.sim();
            let axes = sim.axes();
            let plant = sim.plant().state();
            let s = Sample {
                time_s: self.inner.time_s(),
                copper_loss_w: sim.copper_loss_w(),
                electrical_w: axes.iter().map(|a| a.electrical_w()).sum(),
                leg_copper_w: std::array::from_fn(|k| axes[k].copper_loss_w()),
                leg_copper_energy_j: std::array::from_fn(|k| axes[k].copper_energy_j()),
                angle_rad: std::array::from_fn(|k| axes[k].true_angle_rad()),
                target_rad: self.inner.controller().targets().angle_rad,
                body_up: plant.body_up,
                distance_m: plant.distance_travelled_m,
                leg_limited_time_s: std::array::from_fn(|k| axes[k].limited_time_s()),
                winding_temp_c: std::array::from_fn(|k| axes[k].winding_temp_c()),
                body_xy_m: [plant.body_position_m.x, plant.body_position_m.y],
                body_rpy_rad: plant.body_rpy_rad,
            };
            each(&snap, &s);
        }
    }

    /// The latest snapshot.
    pub fn snapshot(&self) -> &Snapshot {
        self.inner.snapshot()
    }

    /// Ground truth of the plant.
    pub fn plant(&self) -> &PlantState {
        self.inner.sim().plant().state()
    }

    pub fn robot(&self) -> &SimRobot {
        self.inner.sim()
    }

    pub fn controller(&self) -> &Controller {
        self.inner.controller()
    }

    pub fn time_s(&self) -> f64 {
        self.inner.time_s()
    }

    /// Armed and active (not in fault).
    pub fn active(&self) -> bool {
        self.inner.snapshot().state == SystemState::Active
    }

    /// The underlying rig.
    pub fn lockstep(&mut self) -> &mut LockstepRig {
        &mut self.inner
    }
}

/// Time at the current limit, per leg, from the simulated drives' limited-time counters: a
/// control cycle counts when its drive was limited for at least half of it. Tracks each leg's
/// unbroken run, the longest so far (and whose), and the total since the start.
#[derive(Debug, Clone)]
pub struct LimitRuns {
    dt_s: f64,
    start: [f64; hexd_core::config::LEG_COUNT],
    last: [f64; hexd_core::config::LEG_COUNT],
    run_s: [f64; hexd_core::config::LEG_COUNT],
    pub longest_s: f64,
    pub longest_leg: usize,
    /// When the longest run ended (its last cycle), s of the rig's clock.
    pub longest_end_s: f64,
}

impl LimitRuns {
    /// Start counting from the rig's counters now.
    pub fn new(rig: &Rig, dt_s: f64) -> LimitRuns {
        let start = std::array::from_fn(|k| rig.robot().axes()[k].limited_time_s());
        LimitRuns {
            dt_s,
            start,
            last: start,
            run_s: [0.0; hexd_core::config::LEG_COUNT],
            longest_s: 0.0,
            longest_leg: 0,
            longest_end_s: f64::NAN,
        }
    }

    /// One cycle's sample.
    pub fn record(&mut self, s: &Sample) {
        for k in 0..hexd_core::config::LEG_COUNT {
            let limited = s.leg_limited_time_s[k] - self.last[k] >= 0.5 * self.dt_s;
            self.last[k] = s.leg_limited_time_s[k];
            self.run_s[k] = if limited {
                self.run_s[k] + self.dt_s
            } else {
                0.0
            };
            if self.run_s[k] > self.longest_s {
                (self.longest_s, self.longest_leg) = (self.run_s[k], k);
                self.longest_end_s = s.time_s;
            }
        }
    }

    /// Each leg's total time at the limit since the start, s.
    pub fn total_s(&self) -> [f64; hexd_core::config::LEG_COUNT] {
        std::array::from_fn(|k| self.last[k] - self.start[k])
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
    pub leg_copper_w: [f64; hexd_core::config::LEG_COUNT],
    /// Copper energy of each simulated motor since the rig started, J (integrated on the drive
    /// substeps, so differences between cycles are exact, not a sampled loss × dt).
    pub leg_copper_energy_j: [f64; hexd_core::config::LEG_COUNT],
    /// True leg angles (simulator), rad.
    pub angle_rad: [f64; hexd_core::config::LEG_COUNT],
    /// Targets the controller sent this cycle (after the safety stage), rad.
    pub target_rad: [f64; hexd_core::config::LEG_COUNT],
    pub body_up: bool,
    pub distance_m: f64,
    /// Time each simulated drive's cascade spent at its current limit since the rig started, s.
    pub leg_limited_time_s: [f64; hexd_core::config::LEG_COUNT],
    /// Winding temperature of each simulated motor, °C.
    pub winding_temp_c: [f64; hexd_core::config::LEG_COUNT],
    /// Body position in the ground plane (world x, y), m.
    pub body_xy_m: [f64; 2],
    /// Body roll, pitch, yaw (plant convention: pitch > 0 nose down), rad.
    pub body_rpy_rad: [f64; 3],
}
