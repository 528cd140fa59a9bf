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

/// The body plant the simulated axes drive (`sim.plant`).
pub enum SimPlant {
    /// Static equilibrium each plant step; the axes integrate their own hips under its loads.
    QuasiStatic(Box<Plant>),
    /// Rigid-body dynamics; the physics integrates the hips under the axes' torques.
    Dynamic(Box<DynamicPlant>),
}

impl SimPlant {
    /// Build the plant `cfg.sim.plant` names, sitting on `terrain`.
    pub fn new(cfg: &Config, terrain: Terrain) -> SimPlant {
        match cfg.sim.plant {
            PlantKind::QuasiStatic => SimPlant::QuasiStatic(Box::new(Plant::new(cfg, terrain))),
            PlantKind::Dynamic => SimPlant::Dynamic(Box::new(DynamicPlant::new(cfg, terrain))),
        }
    }

    pub fn kind(&self) -> PlantKind {
        match self {
            SimPlant::QuasiStatic(_) => PlantKind::QuasiStatic,
            SimPlant::Dynamic(_) => PlantKind::Dynamic,
        }
    }

    /// The last reported state (the same fields for both plants).
    pub fn state(&self) -> &PlantState {
        match self {
            SimPlant::QuasiStatic(p) => p.state(),
            SimPlant::Dynamic(p) => p.state(),
        }
    }

    pub fn terrain(&self) -> &Terrain {
        match self {
            SimPlant::QuasiStatic(p) => p.terrain(),
            SimPlant::Dynamic(p) => p.terrain(),
        }
    }

    /// The body has tipped over: its belly no longer faces down (roll or pitch past 90°).
    /// hexd has no self-righting behavior; an operator has to turn the robot over.
    pub fn tipped_over(&self) -> bool {
        let [roll, pitch, _] = self.state().body_rpy_rad;
        roll.cos() * pitch.cos() < 0.0
    }

    /// The operator's hand: set a tipped-over robot down on its belly where it lies (both
    /// plants).
    pub fn right_on_belly(&mut self) {
        match self {
            SimPlant::QuasiStatic(p) => p.right_on_belly(),
            SimPlant::Dynamic(p) => p.right_on_belly(),
        }
    }

    /// Fault injection: an external force on the body centre for `duration_s`.
    pub fn push_body(&mut self, force_world_n: nalgebra::Vector3<f64>, duration_s: f64) {
        match self {
            SimPlant::QuasiStatic(p) => p.push_body(force_world_n, duration_s),
            SimPlant::Dynamic(p) => p.push_body(force_world_n, duration_s),
        }
    }

    /// Fault injection: the toe/belly–ground friction coefficient.
    pub fn set_friction(&mut self, mu: f64) {
        match self {
            SimPlant::QuasiStatic(p) => p.set_friction(mu),
            SimPlant::Dynamic(p) => p.set_friction(mu),
        }
    }

    pub fn quasi_static(&self) -> Option<&Plant> {
        match self {
            SimPlant::QuasiStatic(p) => Some(p),
            SimPlant::Dynamic(_) => None,
        }
    }

    pub fn dynamic(&self) -> Option<&DynamicPlant> {
        match self {
            SimPlant::Dynamic(p) => Some(p),
            SimPlant::QuasiStatic(_) => None,
        }
    }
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

    fn apply_faults(&mut self) {
        let now = self.time_s();
        for f in self.faults.take_pending() {
            match f {
                PendingFault::RaiseError { leg, bits } => {
                    if let Some(a) = self.axes.get_mut(leg) {
                        a.raise_error(bits);
                    }
                }
                PendingFault::Heat { leg, delta_k } => {
                    if let Some(a) = self.axes.get_mut(leg) {
                        a.heat_winding(delta_k);
                    }
                }
                PendingFault::IqSpike {
                    leg,
                    amplitude_a,
                    duration_s,
                } => {
                    if let Some(a) = self.axes.get_mut(leg)
                        && amplitude_a.is_finite()
                        && duration_s.is_finite()
                    {
                        a.iq_disturbance.spike_a = amplitude_a;
                        a.iq_disturbance.spike_until_s = now + duration_s;
                    }
                }
                PendingFault::Push {
                    force_world_n,
                    duration_s,
                } => self.plant.push_body(force_world_n, duration_s),
                PendingFault::Friction { mu } => self.plant.set_friction(mu),
            }
        }
        for (i, a) in self.axes.iter_mut().enumerate() {
            a.iq_disturbance.bias_a = self.faults.iq_bias_a(i);
        }
    }

    fn receive(&mut self) {
        for p in 0..self.ports.len() {
            self.receive_on(p);
        }
    }

    fn receive_on(&mut self, port: usize) {
        let now = self.time_s();
        self.rx_buf.clear();
        self.ports[port].drain_into(&mut self.rx_buf);
        for f in &self.rx_buf {
            self.stats.rx_frames += 1;
            let (node, _) = codec::split_id(f.raw_id());
            // A node answers only on its own bus.
            let Some(leg) = self.node_to_leg[node as usize & 63]
                .map(usize::from)
                .filter(|&k| self.port_of_leg[k] == port)
            else {
                self.stats.rx_other_node += 1;
                continue;
            };
            if self.faults.is_offline(leg) {
                self.stats.rx_offline += 1;
                continue;
            }
            if self.faults.drop_frame() {
                self.stats.rx_dropped += 1;
                continue;
            }
            let msg = match codec::decode(f) {
                Ok((_, m)) => m,
                Err(_) => {
                    self.stats.rx_malformed += 1;
                    continue;
                }
            };
            match self.axes[leg].handle(&msg, now) {
                Handled::Ok => self.stats.rx_handled += 1,
                Handled::Ignored => self.stats.rx_ignored += 1,
                Handled::Rejected => self.stats.rx_rejected += 1,
            }
        }
    }

    fn plant_step(&mut self) {
        self.apply_faults();
        self.receive();
        let st = match &mut self.plant {
            SimPlant::QuasiStatic(plant) => {
                let h = self.plant_dt_s / self.substeps as f64;
                for _ in 0..self.substeps {
                    for (a, load) in self.axes.iter_mut().zip(self.loads.iter()) {
                        a.substep(load, h);
                    }
                }
                let angles: [f64; LEG_COUNT] =
                    std::array::from_fn(|i| self.axes[i].true_angle_rad());
                plant.step(&angles, self.plant_dt_s)
            }
            SimPlant::Dynamic(plant) => {
                // One physics step per plant step and one cascade evaluation per physics step:
                // the cascade reads the physics' angle, its torque acts for the step, the
                // physics hands the new angle back. `drive_substeps` does not apply: sub-stepping
                // the cascade against a frozen angle changes nothing, each extra physics step
                // costs a whole rapier step (mostly the multibodies' mass matrices), and the
                // cascade's fastest mode (vel_gain·N²/2π over J ≈ 170 /s) is resolved at 1 kHz
                // (h·ω ≈ 0.17).
                let dt = self.plant_dt_s;
                let mut torque: [f64; LEG_COUNT] =
                    std::array::from_fn(|i| self.axes[i].control(dt));
                let (angle, vel) = (plant.hip_angles_rad(), plant.hip_velocities_rad_s());
                for (i, jam) in self.jams.iter().enumerate() {
                    if let Some(at) = jam {
                        // A stiff, well-damped obstacle torque that holds the hip at `at`.
                        torque[i] -= JAM_STIFFNESS_NM_PER_RAD * (angle[i] - at)
                            + JAM_DAMPING_NM_S_PER_RAD * vel[i];
                    }
                }
                plant.step(&torque, dt);
                let angle = plant.hip_angles_rad();
                let vel = plant.hip_velocities_rad_s();
                for (i, a) in self.axes.iter_mut().enumerate() {
                    a.track(angle[i], vel[i], dt);
                }
                plant.state()
            }
        };
        let angles: [f64; LEG_COUNT] = std::array::from_fn(|i| self.axes[i].true_angle_rad());
        if !st.converged {
            self.stats.plant_not_converged += 1;
        }
        for (i, load) in self.loads.iter_mut().enumerate() {
            *load = LoadLinearisation {
                torque_nm: st.hip_load_torque_nm[i],
                slope_nm_per_rad: st.hip_load_stiffness_nm_per_rad[i],
                angle_rad: angles[i],
            };
        }
        self.ticks += 1;
        self.stats.plant_steps += 1;
        let now = self.time_s();
        for a in &mut self.axes {
            a.end_plant_step(now);
        }
        self.emit(now);
    }

    fn emit(&mut self, now: f64) {
        // Frames due during the step just finished, [now − dt, now), go out now; half a step of
        // slack keeps float round-off from moving a frame by a whole step.
        let due = now - 0.5 * self.plant_dt_s;
        self.tx_buf.clear();
        for i in 0..LEG_COUNT {
            let offline = self.faults.is_offline(i);
            let silent = offline || self.axes[i].is_rebooting();
            let s = &mut self.schedule[i];
            let fast = s.next_fast_s <= due;
            if fast {
                s.next_fast_s += self.fast_period_s;
                if s.next_fast_s <= due {
                    s.next_fast_s = now + self.fast_period_s;
                }
            }
            let slow = s.next_slow_s <= due;
            if slow {
                s.next_slow_s += self.slow_period_s;
                if s.next_slow_s <= due {
                    s.next_slow_s = now + self.slow_period_s;
                }
            }
            let errors = (self.axes[i].active_errors(), self.axes[i].disarm_reason());
            let error_changed = errors != s.reported_errors;
            s.reported_errors = errors;
            if silent {
                continue;
            }
            let node = self.axes[i].node_id();
            let port = self.port_of_leg[i];
            let a = &mut self.axes[i];
            let tx = &mut self.tx_buf;
            if slow {
                tx.push((port, codec::encode(node, &a.heartbeat())));
            }
            // What the loop uses every cycle at the feedback rate: the encoder and Iq. Get_Torques
            // repeats the Iq sample scaled by Kt and goes at the slow rate (drive::budget).
            if fast {
                let enc = a.encoder_estimates();
                let iq = a.iq(now);
                tx.push((port, codec::encode(node, &enc)));
                tx.push((port, codec::encode(node, &iq)));
            }
            if slow {
                tx.push((port, codec::encode(node, &a.torques())));
                tx.push((port, codec::encode(node, &a.temperature())));
                tx.push((port, codec::encode(node, &a.bus_voltage_current())));
            }
            if error_changed {
                tx.push((port, codec::encode(node, &a.error_message())));
            }
        }
        if self.faults.drop_fraction() > 0.0 {
            let faults = &mut self.faults;
            let before = self.tx_buf.len();
            self.tx_buf.retain(|_| !faults.drop_frame());
            self.stats.tx_dropped += (before - self.tx_buf.len()) as u64;
        }
        if self.faults.duplicate_fraction() > 0.0 {
            let mut out = Vec::with_capacity(2 * self.tx_buf.len());
            for f in self.tx_buf.drain(..) {
                if self.faults.duplicate_frame() {
                    out.push(f);
                    self.stats.tx_duplicated += 1;
                }
                out.push(f);
            }
            self.tx_buf = out;
        }
        if self.faults.reorder_fraction() > 0.0 || !self.held_back.is_empty() {
            // Last step's held-back frames go out after this step's: older after newer.
            let earlier = std::mem::take(&mut self.held_back);
            let mut keep = Vec::with_capacity(self.tx_buf.len() + earlier.len());
            for f in self.tx_buf.drain(..) {
                if self.faults.reorder_frame() {
                    self.held_back.push(f);
                    self.stats.tx_reordered += 1;
                } else {
                    keep.push(f);
                }
            }
            keep.extend(earlier);
            self.tx_buf = keep;
        }
        self.stats.tx_frames += self.tx_buf.len() as u64;
        let delay_s = self.feedback_delay_s + self.faults.extra_delay_s();
        if delay_s > 0.0 || !self.delayed.is_empty() {
            // Latency (`sim.plant_variation.feedback_delay_cycles`, the delay fault): hold the
            // frames, in order (a frame never overtakes an earlier one when the delay shrinks).
            let due = now + delay_s;
            self.delayed
                .extend(self.tx_buf.drain(..).map(|(p, f)| (due, p, f)));
            while self
                .delayed
                .front()
                .is_some_and(|(t, _, _)| *t <= now + 0.5 * self.plant_dt_s)
            {
                if let Some((_, p, f)) = self.delayed.pop_front() {
                    self.tx_buf.push((p, f));
                }
            }
        }
        for (p, port) in self.ports.iter().enumerate() {
            self.send_buf.clear();
            self.send_buf
                .extend(self.tx_buf.iter().filter(|(q, _)| *q == p).map(|(_, f)| *f));
            port.send_all(&self.send_buf);
        }
    }
}

/// Lockstep speed of the whole robot as a multiple of real time: the robot starts sitting, a
/// trivial in-process host configures the six axes as `drive` says (limits, gains), arms them and
/// sends Set_Input_Pos at 200 Hz, ramping the legs to `stand.angle_rad` over `stand.duration_s`
/// and then holding (reading and discarding the feedback), for `sim_seconds` of simulated time.
/// Returns simulated seconds per wall-clock second and per CPU second of the calling thread (the
/// second is what the machine could do unshared: on a loaded machine the wall clock also counts
/// the time other processes had the core), or zeros if the robot cannot be built.
pub fn bench_sim(cfg: &Config, sim_seconds: f64) -> SimSpeed {
    let Ok(cfg) = ValidConfig::new(cfg.clone()) else {
        return SimSpeed::default();
    };
    let cfg = &cfg;
    let bus = LoopbackBus::new();
    let Ok(mut robot) = SimRobot::new(cfg, &bus) else {
        return SimSpeed::default();
    };
    let host = bus.attach();
    let d = &cfg.drive;
    for l in &cfg.legs {
        for m in [
            Message::SetLimits {
                velocity_limit_turns_s: d.vel_limit_turns_s as f32,
                current_limit_a: d.current_limit_a as f32,
            },
            Message::SetPosGain {
                pos_gain: d.pos_gain as f32,
            },
            Message::SetVelGains {
                vel_gain: d.vel_gain as f32,
                vel_integrator_gain: d.vel_integrator_gain as f32,
            },
            Message::SetAxisState { requested_state: 8 },
        ] {
            host.send(codec::encode(l.node_id, &m));
        }
    }
    let host_dt = 1.0 / 200.0;
    let cycles = (sim_seconds / host_dt).ceil() as u64;
    let mut feedback = Vec::with_capacity(256);
    let started = Instant::now();
    let cpu_started = thread_cpu_s();
    for k in 0..cycles {
        let t = k as f64 * host_dt;
        let s = if cfg.stand.duration_s > 0.0 {
            (t / cfg.stand.duration_s).min(1.0)
        } else {
            1.0
        };
        let angle = cfg.sit.angle_rad + s * (cfg.stand.angle_rad - cfg.sit.angle_rad);
        let vel = if s < 1.0 {
            (cfg.stand.angle_rad - cfg.sit.angle_rad) / cfg.stand.duration_s
        } else {
            0.0
        };
        for l in &cfg.legs {
            let m = Message::SetInputPos {
                input_pos_turns: leg_rad_to_motor_turns(angle, l.direction, cfg.motor.gear_ratio)
                    as f32,
                vel_ff_turns_s: leg_rad_to_motor_turns(vel, l.direction, cfg.motor.gear_ratio)
                    as f32,
                torque_ff_nm: 0.0,
            };
            host.send(codec::encode(l.node_id, &m));
        }
        robot.step(host_dt);
        feedback.clear();
        host.drain_into(&mut feedback);
        std::hint::black_box(&feedback);
    }
    let wall = started.elapsed().as_secs_f64();
    let cpu = thread_cpu_s() - cpu_started;
    let per = |s: f64| {
        if s > 0.0 {
            robot.time_s() / s
        } else {
            f64::INFINITY
        }
    };
    SimSpeed {
        wall: per(wall),
        cpu: per(cpu),
    }
}

/// What [`bench_sim`] measured: simulated seconds per second of wall clock and of thread CPU time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SimSpeed {
    pub wall: f64,
    pub cpu: f64,
}

/// CPU time the calling thread has used, s (`CLOCK_THREAD_CPUTIME_ID`; 0 if unavailable).
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer to a local.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A test's config, validated as every constructor requires.
    fn valid(cfg: &Config) -> ValidConfig {
        ValidConfig::new(cfg.clone()).expect("valid test config")
    }
    use hexd_drive::drive::codec::{AxisState, axis_error, cmd};

    /// A minimal host on the bus: sends commands, collects decoded feedback.
    struct Host {
        port: LoopbackPort,
        log: Vec<(u8, Message)>,
    }

    impl Host {
        fn new(bus: &LoopbackBus) -> Host {
            Host {
                port: bus.attach(),
                log: Vec::new(),
            }
        }
        fn send(&self, node: u8, m: Message) {
            self.port.send(codec::encode(node, &m));
        }
        fn collect(&mut self) {
            let mut v = Vec::new();
            self.port.drain_into(&mut v);
            for f in v {
                if let Ok(x) = codec::decode(&f) {
                    self.log.push(x);
                }
            }
        }
        fn last_heartbeat(&self, node: u8) -> Option<(u32, u8)> {
            self.log.iter().rev().find_map(|(n, m)| match m {
                Message::Heartbeat {
                    axis_error,
                    axis_state,
                    ..
                } if *n == node => Some((*axis_error, *axis_state)),
                _ => None,
            })
        }
        fn count(&self, node: u8, cmd_id: u8) -> usize {
            self.log
                .iter()
                .filter(|(n, m)| *n == node && m.cmd_id() == cmd_id)
                .count()
        }
        fn hold(&self, robot: &SimRobot) {
            for a in robot.axes() {
                self.send(
                    a.node_id(),
                    Message::SetInputPos {
                        input_pos_turns: a.encoder_pos_turns() as f32,
                        vel_ff_turns_s: 0.0,
                        torque_ff_nm: 0.0,
                    },
                );
            }
        }
    }

    fn setup(cfg: &Config) -> (LoopbackBus, SimRobot, Host) {
        let bus = LoopbackBus::new();
        let robot = SimRobot::new(&valid(cfg), &bus).unwrap();
        let host = Host::new(&bus);
        (bus, robot, host)
    }

    /// `sim.plant_variation.feedback_delay_cycles` holds every feedback frame that long, in
    /// order; nothing is lost.
    #[test]
    fn feedback_delay_holds_frames_in_order() {
        let first_encoder_s = |delay: u32| {
            let mut cfg = Config::default();
            cfg.sim.plant = hexd_core::config::PlantKind::QuasiStatic;
            cfg.sim.plant_variation.feedback_delay_cycles = delay;
            let bus = LoopbackBus::new();
            let mut r = SimRobot::new(&valid(&cfg), &bus).unwrap();
            let mut h = Host::new(&bus);
            let mut count = 0;
            for k in 1..=200 {
                r.step(0.001);
                h.collect();
                let n = h
                    .log
                    .iter()
                    .filter(|(_, m)| matches!(m, Message::EncoderEstimates { .. }))
                    .count();
                if n > 0 && count == 0 {
                    count = k;
                }
            }
            (count, r.stats().tx_frames)
        };
        let (t0, n0) = first_encoder_s(0);
        let (t2, n2) = first_encoder_s(2);
        // Two 5 ms control cycles later, the same number of frames sent.
        assert_eq!(t2, t0 + 10, "{t0} ms vs {t2} ms");
        assert_eq!(n0, n2);
    }

    /// The campaign's bus faults: duplication sends every chosen frame twice; reordering
    /// delivers an encoder estimate after a newer one; the delay fault holds frames in order.
    #[test]
    fn duplicated_reordered_and_delayed_frames() {
        let run = |dup: f64, reorder: f64, delay_s: f64| {
            let mut cfg = Config::default();
            cfg.sim.plant = hexd_core::config::PlantKind::QuasiStatic;
            let bus = LoopbackBus::new();
            let mut r = SimRobot::new(&valid(&cfg), &bus).unwrap();
            r.faults().set_duplicate_fraction(dup);
            r.faults().set_reorder_fraction(reorder);
            r.faults().set_extra_delay_s(delay_s);
            let mut h = Host::new(&bus);
            let mut first = None;
            for k in 1..=200 {
                r.step(0.001);
                h.collect();
                if first.is_none() && !h.log.is_empty() {
                    first = Some(k);
                }
            }
            (first, h.log.len(), r.stats().clone())
        };
        let (first0, n0, s0) = run(0.0, 0.0, 0.0);
        let (_, n_dup, s_dup) = run(1.0, 0.0, 0.0);
        assert_eq!(s_dup.tx_duplicated, s0.tx_frames);
        assert_eq!(n_dup, 2 * n0);
        let (_, n_re, s_re) = run(0.0, 0.5, 0.0);
        assert!(s_re.tx_reordered > n0 as u64 / 4, "{}", s_re.tx_reordered);
        // Held back, not lost: at most the last step's held frames are still in flight.
        assert!(n_re + 40 >= n0 && n_re <= n0, "{n_re} vs {n0}");
        let (first_d, _, _) = run(0.0, 0.0, 0.02);
        assert_eq!(first_d.unwrap(), first0.unwrap() + 20);
    }

    /// A robot the simulator cannot build is not a [`ValidConfig`]: the checks it once made
    /// itself are made once, where the config enters.
    #[test]
    fn configs_the_simulator_cannot_build_are_not_valid() {
        let refused = |edit: fn(&mut Config), key: &str| {
            let mut c = Config::default();
            edit(&mut c);
            let e = ValidConfig::new(c).expect_err(key);
            assert!(
                e.issues().iter().any(|i| i.path.starts_with(key)),
                "{key}: {e}"
            );
        };
        refused(|c| drop(c.legs.pop()), "legs");
        refused(|c| c.sim.terrain = "moon".into(), "sim.terrain");
        refused(|c| c.legs[1].node_id = 0, "legs[1].node_id");
        refused(|c| c.sim.plant_rate_hz = f64::NAN, "sim.plant_rate_hz");
        refused(|c| c.sim.drive_substeps = 0, "sim.drive_substeps");
    }

    #[test]
    fn cyclic_feedback_rates_and_arming() {
        let cfg = Config::default();
        let (_bus, mut robot, mut host) = setup(&cfg);
        robot.step(1.0);
        host.collect();
        for n in 0..6u8 {
            // 10 Hz slow messages (Get_Torques among them: the loop takes torque from Iq),
            // 200 Hz fast ones (what the loop reads every cycle), over one second.
            assert_eq!(host.count(n, cmd::HEARTBEAT), 10, "node {n}");
            assert_eq!(host.count(n, cmd::GET_TEMPERATURE), 10);
            assert_eq!(host.count(n, cmd::GET_BUS_VOLTAGE_CURRENT), 10);
            assert_eq!(host.count(n, cmd::GET_TORQUES), 10);
            assert_eq!(host.count(n, cmd::GET_ENCODER_ESTIMATES), 200);
            assert_eq!(host.count(n, cmd::GET_IQ), 200);
            assert_eq!(host.count(n, cmd::GET_ERROR), 0);
            assert_eq!(host.last_heartbeat(n), Some((0, 1)), "starts IDLE");
        }
        host.send(2, Message::SetAxisState { requested_state: 8 });
        host.hold(&robot);
        robot.step(0.2);
        host.collect();
        assert_eq!(host.last_heartbeat(2), Some((0, 8)));
        assert_eq!(host.last_heartbeat(1), Some((0, 1)));
        assert_eq!(robot.axis(2).state(), AxisState::ClosedLoopControl);
        // Staggered: in the first 10 ms the nodes' first heartbeats are spread out, not all in
        // one plant step.
        let bus = LoopbackBus::new();
        let mut r = SimRobot::new(&valid(&cfg), &bus).unwrap();
        let mut h = Host::new(&bus);
        let mut first = Vec::new();
        for k in 0..100 {
            r.step(1e-3);
            h.collect();
            for n in 0..6u8 {
                if h.count(n, cmd::HEARTBEAT) == 1 && !first.iter().any(|(m, _)| *m == n) {
                    first.push((n, k));
                }
            }
        }
        let steps: std::collections::BTreeSet<_> = first.iter().map(|(_, k)| *k).collect();
        assert_eq!(first.len(), 6);
        assert_eq!(steps.len(), 6, "{first:?}");
    }

    #[test]
    fn watchdog_estop_and_clear_errors_on_the_wire() {
        let cfg = Config::default();
        let (_bus, mut robot, mut host) = setup(&cfg);
        host.send(0, Message::SetAxisState { requested_state: 8 });
        host.send(1, Message::SetAxisState { requested_state: 8 });
        robot.step(0.3);
        // Only axis 1 gets inputs from now on.
        for _ in 0..50 {
            host.send(
                1,
                Message::SetInputPos {
                    input_pos_turns: robot.axis(1).encoder_pos_turns() as f32,
                    vel_ff_turns_s: 0.0,
                    torque_ff_nm: 0.0,
                },
            );
            robot.step(0.01);
        }
        host.collect();
        assert_eq!(robot.axis(0).state(), AxisState::Idle);
        assert_eq!(robot.axis(1).state(), AxisState::ClosedLoopControl);
        let wd = axis_error::WATCHDOG_TIMER_EXPIRED;
        assert_eq!(host.last_heartbeat(0), Some((wd, 1)));
        assert!(host.log.iter().any(|(n, m)| *n == 0
            && *m
                == Message::GetError {
                    active_errors: wd,
                    disarm_reason: wd
                }));
        assert_eq!(host.count(0, cmd::GET_ERROR), 1, "reported once, on change");
        host.send(1, Message::Estop);
        robot.step(0.2);
        host.collect();
        assert_eq!(
            host.last_heartbeat(1),
            Some((axis_error::ESTOP_REQUESTED, 1))
        );
        host.send(0, Message::ClearErrors { identify: 0 });
        host.send(1, Message::ClearErrors { identify: 0 });
        robot.step(0.2);
        host.collect();
        assert_eq!(host.last_heartbeat(0), Some((0, 1)));
        assert_eq!(host.last_heartbeat(1), Some((0, 1)));
        assert_eq!(robot.axis(1).active_errors(), 0);
    }

    #[test]
    fn offline_axis_is_silent_and_deaf() {
        let cfg = Config::default();
        let (_bus, mut robot, mut host) = setup(&cfg);
        robot.faults().set_offline(4, true);
        host.send(4, Message::SetAxisState { requested_state: 8 });
        robot.step(1.0);
        host.collect();
        assert_eq!(host.log.iter().filter(|(n, _)| *n == 4).count(), 0);
        assert_eq!(host.count(3, cmd::HEARTBEAT), 10);
        assert_eq!(robot.axis(4).state(), AxisState::Idle);
        assert_eq!(robot.stats().rx_offline, 1);
        robot.faults().set_offline(4, false);
        robot.step(0.5);
        host.collect();
        assert_eq!(host.count(4, cmd::HEARTBEAT), 5);
    }

    #[test]
    fn frame_drop_fraction_is_close_to_requested() {
        let cfg = Config::default();
        let (_bus, mut robot, mut host) = setup(&cfg);
        robot.faults().set_drop_fraction(0.25);
        for _ in 0..40 {
            robot.step(0.1);
            host.collect();
        }
        assert_eq!(host.port.overflow_drops(), 0);
        let s = robot.stats();
        let offered = s.tx_frames + s.tx_dropped;
        // 6 nodes × (2·200 + 4·10) frames/s × 4 s.
        assert_eq!(offered, 6 * 440 * 4);
        let frac = s.tx_dropped as f64 / offered as f64;
        // σ = sqrt(0.25·0.75/10560) ≈ 0.0042; allow ~5σ.
        assert!((frac - 0.25).abs() < 0.021, "{frac}");
        assert_eq!(host.log.len() as u64, s.tx_frames);
        // Incoming frames are dropped too.
        for _ in 0..1000 {
            host.send(
                0,
                Message::SetInputTorque {
                    input_torque_nm: 0.0,
                },
            );
        }
        robot.step(0.001);
        let s = robot.stats();
        let f = s.rx_dropped as f64 / 1000.0;
        assert!((f - 0.25).abs() < 0.07, "{f}");
    }

    #[test]
    fn malformed_and_foreign_frames_are_counted_not_fatal() {
        let cfg = Config::default();
        let (_bus, mut robot, host) = setup(&cfg);
        let bad_len = CanFrame::from_raw(codec::can_id(0, cmd::SET_INPUT_POS), &[1, 2]).unwrap();
        let unknown = CanFrame::from_raw(codec::can_id(0, 0x1F), &[]).unwrap();
        let other = codec::encode(40, &Message::Estop);
        let nan = codec::encode(
            1,
            &Message::SetLimits {
                velocity_limit_turns_s: f32::NAN,
                current_limit_a: 1.0,
            },
        );
        for f in [bad_len, unknown, other, nan] {
            host.port.send(f);
        }
        robot.step(0.01);
        let s = robot.stats();
        assert_eq!(s.rx_frames, 4);
        assert_eq!(s.rx_malformed, 2);
        assert_eq!(s.rx_other_node, 1);
        assert_eq!(s.rx_rejected, 1);
        assert_eq!(robot.axis(1).settings().vel_limit_turns_s, 2.0);
    }

    #[test]
    fn reboot_is_silent_then_back_to_defaults() {
        let cfg = Config::default();
        let (_bus, mut robot, mut host) = setup(&cfg);
        host.send(
            5,
            Message::SetLimits {
                velocity_limit_turns_s: 50.0,
                current_limit_a: 8.0,
            },
        );
        host.send(5, Message::Reboot { action: 0 });
        robot.step(0.4);
        host.collect();
        assert_eq!(host.log.iter().filter(|(n, _)| *n == 5).count(), 0);
        robot.step(0.6);
        host.collect();
        assert!(host.count(5, cmd::HEARTBEAT) >= 4);
        assert_eq!(robot.axis(5).settings().vel_limit_turns_s, 2.0);
    }

    #[test]
    fn iq_bias_and_spike_show_in_feedback() {
        let mut cfg = Config::default();
        cfg.sim.iq_noise_a = 0.0;
        let (_bus, mut robot, mut host) = setup(&cfg);
        robot.faults().set_iq_bias(0, 0.5);
        robot.faults().spike_iq(1, 3.0, 0.05);
        robot.step(0.02);
        host.collect();
        let iq_of = |h: &Host, node: u8| {
            h.log.iter().rev().find_map(|(n, m)| match m {
                Message::Iq { measured_a, .. } if *n == node => Some(*measured_a),
                _ => None,
            })
        };
        assert_eq!(iq_of(&host, 0), Some(0.5));
        assert_eq!(iq_of(&host, 1), Some(3.0));
        assert_eq!(
            robot.axis(1).iq_a(),
            0.0,
            "a measurement fault, not a real current"
        );
        robot.step(0.1);
        host.log.clear();
        host.collect();
        assert_eq!(iq_of(&host, 1), Some(0.0));
    }

    /// Stand up like a host would (configure, arm, ramp, hold) and return the robot.
    fn stand(cfg: &Config, robot: &mut SimRobot, host: &mut Host, seconds: f64) {
        let d = &cfg.drive;
        for l in &cfg.legs {
            host.send(
                l.node_id,
                Message::SetLimits {
                    velocity_limit_turns_s: d.vel_limit_turns_s as f32,
                    current_limit_a: d.current_limit_a as f32,
                },
            );
            host.send(
                l.node_id,
                Message::SetVelGains {
                    vel_gain: d.vel_gain as f32,
                    vel_integrator_gain: d.vel_integrator_gain as f32,
                },
            );
            host.send(l.node_id, Message::SetAxisState { requested_state: 8 });
        }
        let n = (seconds * 200.0) as usize;
        for k in 0..n {
            let s = (k as f64 / 200.0 / cfg.stand.duration_s).min(1.0);
            let angle = cfg.sit.angle_rad + s * (cfg.stand.angle_rad - cfg.sit.angle_rad);
            for l in &cfg.legs {
                host.send(
                    l.node_id,
                    Message::SetInputPos {
                        input_pos_turns: leg_rad_to_motor_turns(
                            angle,
                            l.direction,
                            cfg.motor.gear_ratio,
                        ) as f32,
                        vel_ff_turns_s: 0.0,
                        torque_ff_nm: 0.0,
                    },
                );
            }
            robot.step(0.005);
            host.collect();
        }
    }

    #[test]
    fn stands_up_and_copper_loss_is_sum_iq_squared_r() {
        // The default plant rate and the cheaper one the benchmark also reports.
        for (rate, sub) in [(1000.0, 4), (500.0, 8)] {
            let mut cfg = Config::default();
            cfg.sim.plant_rate_hz = rate;
            cfg.sim.drive_substeps = sub;
            stand_and_check_copper_loss(&cfg);
        }
    }

    fn stand_and_check_copper_loss(cfg: &Config) {
        let cfg = cfg.clone();
        let (_bus, mut robot, mut host) = setup(&cfg);
        stand(&cfg, &mut robot, &mut host, cfg.stand.duration_s + 2.0);
        for a in robot.axes() {
            assert_eq!(a.state(), AxisState::ClosedLoopControl, "leg {}", a.leg());
            // The leg sits where the encoder's wrong zero puts it: θ = target − homing error.
            let expect = cfg.stand.angle_rad - a.homing_error_rad();
            assert!(
                (a.true_angle_rad() - expect).abs() < 0.01,
                "leg {}: {} vs {}",
                a.leg(),
                a.true_angle_rad(),
                expect
            );
        }
        let st = robot.plant().state();
        assert!(st.body_up && st.converged, "{st:?}");
        // The motors carry the legs' loads: Σ|τ| clearly non-zero, and the motor torque
        // balances the ground's.
        for (a, l) in robot.axes().iter().zip(robot.hip_loads()) {
            assert!((a.leg_torque_nm() + l.torque_nm).abs() < 0.05 + 0.02 * l.torque_nm.abs());
        }
        // Copper loss: one more plant step at steady state, then compare with Σ Iq²R.
        robot.step(robot.plant_dt_s());
        let sum: f64 = robot.axes().iter().map(|a| a.iq_a().powi(2) * 3.38).sum();
        let cl = robot.copper_loss_w();
        assert!(sum > 0.01, "{sum}");
        assert!((cl - sum).abs() < 1e-3 * sum, "{cl} vs {sum}");
        // Bus current: electrical power (copper + mechanical ≈ 0 at rest) + overhead, over V.
        let i_bus = robot.bus_current_a();
        let expect = (cl + 6.0 * super::super::motor::DRIVE_OVERHEAD_W) / 24.0;
        assert!(
            (i_bus - expect).abs() < 0.01 * expect,
            "{i_bus} vs {expect}"
        );
    }

    #[test]
    fn injected_errors_heat_and_pushes_take_effect() {
        let cfg = Config::default();
        let (_bus, mut robot, mut host) = setup(&cfg);
        stand(&cfg, &mut robot, &mut host, cfg.stand.duration_s + 1.0);
        let before = robot.plant().state().body_position_m;
        robot.faults().raise_axis_error(0, axis_error::DRV_FAULT);
        robot.faults().heat_motor(1, 150.0);
        // 120 N sideways for 0.3 s: more than μ·m·g = 0.8·9·9.81 ≈ 71 N, so the toes slide.
        robot
            .faults()
            .push_body(nalgebra::Vector3::new(0.0, 120.0, 0.0), 0.3);
        stand(&cfg, &mut robot, &mut host, 0.5);
        assert_eq!(robot.axis(0).state(), AxisState::Idle);
        assert_eq!(host.last_heartbeat(0), Some((axis_error::DRV_FAULT, 1)));
        assert_eq!(robot.axis(1).state(), AxisState::Idle);
        assert_ne!(
            robot.axis(1).active_errors() & axis_error::MOTOR_OVER_TEMP,
            0
        );
        let after = robot.plant().state().body_position_m;
        assert!(
            (after.y - before.y).abs() > 0.005,
            "pushed body moved {} m",
            after.y - before.y
        );
        // Friction reaches the plant too: nearly frictionless ground lets a small push slide.
        robot.faults().set_friction(0.05);
        let before = robot.plant().state().body_position_m;
        robot
            .faults()
            .push_body(nalgebra::Vector3::new(30.0, 0.0, 0.0), 0.3);
        stand(&cfg, &mut robot, &mut host, 0.5);
        let after = robot.plant().state().body_position_m;
        assert!((after.x - before.x).abs() > 0.005, "{}", after.x - before.x);
    }

    #[test]
    fn same_seed_same_frames_same_states() {
        let cfg = Config::default();
        let run = || {
            let (_bus, mut robot, mut host) = setup(&cfg);
            stand(&cfg, &mut robot, &mut host, 2.0);
            robot.faults().set_drop_fraction(0.1);
            robot.faults().spike_iq(2, 1.0, 0.1);
            stand(&cfg, &mut robot, &mut host, 0.5);
            let frames: Vec<(u8, Message)> = host.log.clone();
            let states: Vec<(u64, u64, u64)> = robot
                .axes()
                .iter()
                .map(|a| {
                    (
                        a.true_angle_rad().to_bits(),
                        a.iq_a().to_bits(),
                        a.winding_temp_c().to_bits(),
                    )
                })
                .collect();
            (frames, states, robot.stats().clone())
        };
        let (f1, s1, st1) = run();
        let (f2, s2, st2) = run();
        assert!(f1.len() > 5_000, "{}", f1.len());
        assert_eq!(f1.len(), f2.len());
        // Bitwise: compare the re-encoded frames, not f32 PartialEq.
        for (a, b) in f1.iter().zip(&f2) {
            assert_eq!(codec::encode(a.0, &a.1), codec::encode(b.0, &b.1));
        }
        assert_eq!(s1, s2);
        assert_eq!(st1, st2);
        // A different seed gives a different trace (the seed is really used).
        let mut other = cfg.clone();
        other.sim.seed = 2;
        let (_bus, mut robot, mut host) = setup(&other);
        stand(&other, &mut robot, &mut host, 2.0);
        assert_ne!(robot.axis(0).true_angle_rad().to_bits(), s1[0].0);
    }
}
