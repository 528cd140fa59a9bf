//! The simulated robot: six simulated ODrive axes on a [`LoopbackBus`] (or, with the legs split
//! across buses, each on the [`LoopbackBuses`] bus its `legs[k].bus` names) driving a [`SimPlant`] on its
//! terrain — the [`DynamicPlant`] (default) or the quasi-static [`Plant`], `sim.plant`. Lockstep:
//! the caller advances simulated time with [`SimRobot::step`]; [`super::realtime::RealtimeSim`]
//! runs it against the wall clock.
//!
//! One plant step (at `sim.plant_rate_hz`) is, in this order:
//! 1. apply pending injected faults;
//! 2. read every frame waiting on the robot's port and hand it to the addressed axis (frames sent
//!    before `step` is called act in its first plant step: the order of calls is the timestamp);
//! 3. quasi-static: `sim.drive_substeps` cascade sub-steps of every axis, each axis integrating
//!    its own hip against the hip loads of the previous plant solution, linearised with the
//!    plant's hip stiffness; then the plant solves the body's equilibrium for the new true leg
//!    angles → new hip loads.
//!    Dynamic: one cascade evaluation per axis on the encoder reading of the physics' leg angle
//!    ([`SimAxis::control`]) → motor torques; one physics step under them; the new true angles
//!    and velocities go back to the axes ([`SimAxis::track`]);
//! 5. per axis: powers, thermal model, over-temperature, watchdog;
//! 6. the cyclic feedback frames that are due, then Get_Error for axes whose errors changed.
//!
//! Everything is a function of the config, the seed and the frames received, processed in a fixed
//! order, so two robots fed the same frames produce the same frames bit for bit.
//!
//! # Files
//! This file holds the robot (its construction, its step loop's entry, its accessors and the
//! fault and jam controls); `cycle.rs` one plant step's stages (faults, frames in, the plant,
//! frames out), `sim_plant.rs` the [`SimPlant`] that wraps either plant, `bench.rs` the
//! simulator's speed bench.

use std::time::Instant;

use super::axis::{Handled, SimAxis};
use super::dynamic::DynamicPlant;
use super::faults::{FaultInjector, FaultRequest, PendingFault};
use super::motor::LoadLinearisation;
use super::plant::{Plant, PlantState};
use super::terrain::Terrain;
use hexd_core::config::{Config, LEG_COUNT, PlantKind, TerrainSpec, ValidConfig};
use hexd_core::model::leg_rad_to_motor_turns;
use hexd_drive::drive::CanFrame;
use hexd_drive::drive::codec::{self, Message};

mod bench;
mod cycle;
mod sim_plant;
#[cfg(test)]
mod tests;

pub use bench::{SimSpeed, bench_sim};
pub use sim_plant::SimPlant;

use hexd_drive::drive::loopback::{LoopbackBus, LoopbackBuses, LoopbackPort};

/// Errors building a simulated robot.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("sim.terrain: {0}")]
    Terrain(String),
    #[error("no simulated bus {0} (the legs name it)")]
    NoBus(String),
}

/// Counters of what the simulated drives received and sent.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SimStats {
    /// Frames read from the bus.
    pub rx_frames: u64,
    /// Commands obeyed.
    pub rx_handled: u64,
    /// Well-formed frames not acted on (feedback ids, unsupported requests, axis rebooting).
    pub rx_ignored: u64,
    /// Well-formed commands with bad values (NaN, negative limits, bad enum values).
    pub rx_rejected: u64,
    /// Frames the codec could not decode (unknown command id, wrong length).
    pub rx_malformed: u64,
    /// Frames for node ids no axis has.
    pub rx_other_node: u64,
    /// Frames lost by the frame-drop fault before reaching an axis.
    pub rx_dropped: u64,
    /// Frames addressed to an offline axis.
    pub rx_offline: u64,
    /// Frames put on the bus.
    pub tx_frames: u64,
    /// Frames lost by the frame-drop fault instead of being sent.
    pub tx_dropped: u64,
    /// Extra copies sent by the duplication fault.
    pub tx_duplicated: u64,
    /// Frames held back a step by the reordering fault.
    pub tx_reordered: u64,
    /// Plant steps run.
    pub plant_steps: u64,
    /// Plant steps whose equilibrium solve did not converge (the plant reports it; the loads of
    /// such a step are still used, they are the solver's best estimate).
    pub plant_not_converged: u64,
}

/// Due times of one axis's cyclic messages, s.
#[derive(Debug, Clone, Copy)]
struct Schedule {
    next_fast_s: f64,
    next_slow_s: f64,
    reported_errors: (u32, u32),
}

/// A jammed hip's obstacle: stiffness, N·m/rad (a jammed leg moves < 0.5° at the drive's
/// 13 N·m limit), and damping, N·m·s/rad (≈ 0.7 of critical with the reflected rotor inertia;
/// both well inside what the 1 kHz physics step integrates stably).
const JAM_STIFFNESS_NM_PER_RAD: f64 = 2000.0;
const JAM_DAMPING_NM_S_PER_RAD: f64 = 8.0;

/// The simulated robot. See the module doc for one step's order.
pub struct SimRobot {
    axes: Vec<SimAxis>,
    plant: SimPlant,
    /// One port per bus the axes are on (with the bus names), and each leg's port.
    ports: Vec<LoopbackPort>,
    port_names: Vec<String>,
    port_of_leg: [usize; LEG_COUNT],
    faults: FaultInjector,
    /// Jammed hips (tests and benches: a toe caught where no torque frees it): the angle each
    /// is held at (dynamic plant only).
    jams: [Option<f64>; LEG_COUNT],
    stats: SimStats,
    schedule: [Schedule; LEG_COUNT],
    node_to_leg: [Option<u8>; 64],
    loads: [LoadLinearisation; LEG_COUNT],
    plant_dt_s: f64,
    plant_rate_hz: f64,
    substeps: u32,
    fast_period_s: f64,
    slow_period_s: f64,
    ticks: u64,
    target_s: f64,
    rx_buf: Vec<CanFrame>,
    /// Frames to send this step, with the index of the port they go out on.
    tx_buf: Vec<(usize, CanFrame)>,
    send_buf: Vec<CanFrame>,
    /// Extra feedback latency, s, and the frames waiting for it (due time, port, frame).
    feedback_delay_s: f64,
    delayed: std::collections::VecDeque<(f64, usize, CanFrame)>,
    /// Frames the reordering fault held back (with their port); they go out after the next
    /// step's frames.
    held_back: Vec<(usize, CanFrame)>,
}

fn period_of(rate_hz: f64) -> f64 {
    if rate_hz > 0.0 && rate_hz.is_finite() {
        1.0 / rate_hz
    } else {
        f64::INFINITY
    }
}

impl SimRobot {
    /// Build the robot sitting at `sit.angle_rad` on `sim.terrain`, all axes IDLE with firmware
    /// defaults, every axis attached to `bus` (whatever `legs[k].bus` says).
    pub fn new(cfg: &ValidConfig, bus: &LoopbackBus) -> Result<SimRobot, SimError> {
        SimRobot::build(
            cfg,
            vec![bus.attach()],
            vec![cfg.default_bus_name()],
            [0; LEG_COUNT],
        )
    }

    /// As [`SimRobot::new`], each axis on the bus of `buses` its leg names (`legs[k].bus`).
    pub fn on_buses(cfg: &ValidConfig, buses: &LoopbackBuses) -> Result<SimRobot, SimError> {
        let specs = cfg.buses();
        let mut ports = Vec::with_capacity(specs.len());
        let mut port_of_leg = [0usize; LEG_COUNT];
        for spec in &specs {
            let bus = buses
                .get(&spec.name)
                .ok_or_else(|| SimError::NoBus(spec.name.clone()))?;
            for &k in &spec.legs {
                if let Some(slot) = port_of_leg.get_mut(k) {
                    *slot = ports.len();
                }
            }
            ports.push(bus.attach());
        }
        let names = specs.into_iter().map(|b| b.name).collect();
        SimRobot::build(cfg, ports, names, port_of_leg)
    }

    fn build(
        cfg: &ValidConfig,
        ports: Vec<LoopbackPort>,
        port_names: Vec<String>,
        port_of_leg: [usize; LEG_COUNT],
    ) -> Result<SimRobot, SimError> {
        // Six legs with distinct node ids ≤ 62, a positive plant rate and ≥ 1 drive substep:
        // valid by type.
        let rate = cfg.sim.plant_rate_hz;
        let mut node_to_leg = [None; 64];
        for (i, l) in cfg.legs.iter().enumerate() {
            if let Some(slot) = node_to_leg.get_mut(l.node_id as usize) {
                *slot = Some(i as u8);
            }
        }
        let spec = TerrainSpec::parse(&cfg.sim.terrain).map_err(SimError::Terrain)?;
        let terrain = Terrain::new(&spec, &cfg.sim);
        // The robot really simulated: the configured one, varied (`sim.plant_variation`).
        let real = cfg.sim.plant_variation.plant_config(cfg);
        let cfg = &real;
        let plant = SimPlant::new(cfg, terrain);
        let start = cfg.sit.angle_rad;
        // The dynamic plant settles with its hips locked at the sit angle: start the axes at the
        // true angles it settled at.
        let start_angles = match &plant {
            SimPlant::Dynamic(p) => p.hip_angles_rad(),
            SimPlant::QuasiStatic(_) => [start; LEG_COUNT],
        };
        let axes: Vec<SimAxis> = (0..LEG_COUNT)
            .map(|i| SimAxis::new(cfg, i, start_angles[i]))
            .collect();
        let fast_period_s = period_of(cfg.can.effective_feedback_rate_hz(cfg.control.rate_hz));
        let slow_period_s = period_of(cfg.can.slow_feedback_rate_hz);
        // Stagger the nodes evenly over one period so their frames do not all land at once.
        let schedule = std::array::from_fn(|i| {
            let frac = i as f64 / LEG_COUNT as f64;
            Schedule {
                next_fast_s: if fast_period_s.is_finite() {
                    frac * fast_period_s
                } else {
                    f64::INFINITY
                },
                next_slow_s: if slow_period_s.is_finite() {
                    frac * slow_period_s
                } else {
                    f64::INFINITY
                },
                reported_errors: (0, 0),
            }
        });
        let loads = std::array::from_fn(|_| LoadLinearisation {
            torque_nm: 0.0,
            slope_nm_per_rad: 0.0,
            angle_rad: start,
        });
        Ok(SimRobot {
            axes,
            plant,
            ports,
            port_names,
            port_of_leg,
            faults: FaultInjector::new(cfg.sim.seed),
            jams: [None; LEG_COUNT],
            stats: SimStats::default(),
            schedule,
            node_to_leg,
            loads,
            plant_dt_s: 1.0 / rate,
            plant_rate_hz: rate,
            substeps: cfg.sim.drive_substeps,
            fast_period_s,
            slow_period_s,
            ticks: 0,
            target_s: 0.0,
            rx_buf: Vec::with_capacity(64),
            tx_buf: Vec::with_capacity(64),
            send_buf: Vec::with_capacity(64),
            feedback_delay_s: cfg.sim.plant_variation.feedback_delay_cycles as f64
                / cfg.control.rate_hz,
            delayed: std::collections::VecDeque::new(),
            held_back: Vec::new(),
        })
    }

    /// Advance simulated time by `dt_s`: as many whole plant steps as fit (a remainder carries
    /// over to the next call, so any sequence of calls adds up to the right time).
    pub fn step(&mut self, dt_s: f64) {
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return;
        }
        self.target_s += dt_s;
        let target_ticks = (self.target_s * self.plant_rate_hz + 1e-6).floor() as u64;
        while self.ticks < target_ticks {
            self.plant_step();
        }
    }

    /// Simulated time, s (whole plant steps).
    pub fn time_s(&self) -> f64 {
        self.ticks as f64 * self.plant_dt_s
    }

    /// Plant step, s.
    pub fn plant_dt_s(&self) -> f64 {
        self.plant_dt_s
    }

    pub fn plant(&self) -> &SimPlant {
        &self.plant
    }

    pub fn plant_mut(&mut self) -> &mut SimPlant {
        &mut self.plant
    }

    /// Ground truth of one leg's axis. Panics if `leg` ≥ 6 (a programming error in a test).
    pub fn axis(&self, leg: usize) -> &SimAxis {
        &self.axes[leg]
    }

    /// All six axes, leg order.
    pub fn axes(&self) -> &[SimAxis] {
        &self.axes
    }

    pub fn faults(&mut self) -> &mut FaultInjector {
        &mut self.faults
    }

    /// The buses the axes are on, by name (index = `FaultRequest::BusDown::bus`).
    pub fn bus_names(&self) -> &[String] {
        &self.port_names
    }

    /// Apply a fault request: a bus going down or up here, everything else through the
    /// injector (`Clear` brings every bus up too).
    pub fn apply_fault(&mut self, req: FaultRequest) {
        match req {
            FaultRequest::BusDown { bus, down } => {
                if let Some(p) = self.ports.get(bus) {
                    p.set_bus_down(down);
                }
            }
            FaultRequest::Clear => {
                for p in &self.ports {
                    p.set_bus_down(false);
                }
                self.faults.apply(req);
            }
            other => self.faults.apply(other),
        }
    }

    /// Whether the offline fault holds a leg's axis off the bus.
    pub fn is_offline(&self, leg: usize) -> bool {
        self.faults.is_offline(leg)
    }

    /// Body roll, pitch, yaw of the last plant step, rad (the plant's convention: pitch > 0 is
    /// nose down).
    pub fn body_rpy_rad(&self) -> [f64; 3] {
        self.plant.state().body_rpy_rad
    }

    pub fn stats(&self) -> &SimStats {
        &self.stats
    }

    /// Hip loads of the last plant solution (ground → leg torque, its slope dτ/dθ, angle).
    pub fn hip_loads(&self) -> &[LoadLinearisation; LEG_COUNT] {
        &self.loads
    }

    /// Total copper loss of the last plant step, W (Σ Iq²R, ground truth).
    pub fn copper_loss_w(&self) -> f64 {
        self.axes.iter().map(SimAxis::copper_loss_w).sum()
    }

    /// Total bus current of all drives, A (Σ electrical power incl. drive overhead / V).
    pub fn bus_current_a(&self) -> f64 {
        self.axes.iter().map(SimAxis::bus_current_a).sum()
    }

    /// Jam leg `leg`'s hip where it is now (`true`), or free it: an obstacle no hip torque
    /// overcomes, for testing what the walks do with a leg that cannot follow its clock. Dynamic
    /// plant only (the quasi-static plant's hips have no obstacle torques); out-of-range legs are
    /// ignored.
    pub fn set_jammed(&mut self, leg: usize, jammed: bool) {
        let angle = self.axes.get(leg).map(|a| a.true_angle_rad());
        if let (Some(j), Some(a)) = (self.jams.get_mut(leg), angle) {
            *j = jammed.then_some(a);
        }
    }
}
