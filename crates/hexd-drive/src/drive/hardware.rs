//! The controller's one view of the motors: a hardware interface in the manner of
//! ros2_control's `read → update → write`. The controller reads joint states in leg units
//! (rad, rad/s, N·m at the hip), decides, and writes joint commands; it never builds a CAN frame,
//! converts motor turns or names a drive state. [`OdriveHardware`] is the ODrive CANSimple
//! implementation: the [`MotorBus`] behind it, with each leg's direction, the gear ratio and the
//! torque constant.
//!
//! Freshness has one definition, the drive layer's ([`Freshness`]): the states carry it, and the
//! supervisor, the snapshot, the recording and the logs all read it from there.

use super::DriveError;
use super::codec::AxisState;
use super::motor_bus::{BusCounters, DriveCounters, FrameTap, Freshness, MotorBus, Returned};
use super::transport::LinkStatus;
use hexd_core::config::{LEG_COUNT, ValidConfig};
use hexd_core::model;

/// One joint (hip) as the hardware last reported it, in leg units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointState {
    /// Leg angle, rad; `None` before the first position reading.
    pub angle_rad: Option<f64>,
    /// Leg velocity, rad/s (0 before the first reading).
    pub velocity_rad_s: f64,
    /// Hip torque from the motor current (Kt · N · Iq), N·m; `None` before the first current
    /// reading or for a reading that is not a number.
    pub torque_nm: Option<f64>,
    /// Motor current (Iq), A; `None` before the first reading.
    pub current_a: Option<f64>,
    /// Winding (motor thermistor) temperature, °C; `None` for a drive without a thermistor.
    pub motor_temp_c: Option<f64>,
    /// Supply voltage at the drive, V, and the current it draws, A; `None` before a reading.
    pub bus_voltage_v: Option<f64>,
    pub bus_current_a: Option<f64>,
    /// How current this joint's feedback is.
    pub freshness: Freshness,
    /// The link the joint is on (its CAN bus) carries no frames: a reason for its silence.
    pub link_down: bool,
    /// Servoing (the drive in closed-loop control).
    pub armed: bool,
    /// The drive's error bits, 0 when it reports none; [`Hardware::error_names`] names them.
    pub error_bits: u32,
}

/// Every joint, leg order.
pub type JointStates = [JointState; LEG_COUNT];

/// Position targets with velocity feed-forward, in leg units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointCommands {
    pub angle_rad: [f64; LEG_COUNT],
    pub velocity_rad_s: [f64; LEG_COUNT],
}

/// A joint that came onto its link since the last call, and the result of configuring it.
#[derive(Debug)]
pub struct Rejoined {
    /// First heard, or back after an outage longer than the drive timeout.
    pub after_outage: bool,
    /// Sending its configuration (limits, gains, feedback rates).
    pub result: Result<(), DriveError>,
}

/// One link (a CAN bus) as the controller reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkInfo {
    /// Its name (`legs[k].bus`).
    pub name: String,
    /// The interface it runs on, as the operator configured it.
    pub interface: String,
    /// The legs on it.
    pub legs: Vec<usize>,
    /// Its transport's state and last error.
    pub status: LinkStatus,
}

/// The motors, as the controller drives them. Every method is called from the control thread
/// only, once per cycle at most; none may block.
pub trait Hardware: Send {
    /// Take in what arrived since the last call and return every joint's state at `now_s`.
    fn read(&mut self, now_s: f64) -> &JointStates;
    /// Send position targets to every joint.
    fn write(&mut self, cmd: &JointCommands) -> Result<(), DriveError>;
    /// Configure every joint (limits, gains, feedback); sent at start-up and repeated while
    /// starting (a drive may boot after hexd).
    fn setup(&mut self) -> Result<(), DriveError>;
    /// Configure each joint that (re)joined its link since the last call (a rebooted drive runs
    /// on its firmware defaults); one entry per joint that did.
    fn configure_rejoined(&mut self) -> [Option<Rejoined>; LEG_COUNT];
    /// Servo every joint.
    fn arm(&mut self) -> Result<(), DriveError>;
    /// Stop servoing every joint (the legs go limp).
    fn disarm(&mut self) -> Result<(), DriveError>;
    /// Emergency stop of every joint.
    fn estop(&mut self) -> Result<(), DriveError>;
    /// Clear one joint's latched errors (after a disarm).
    fn clear_errors(&mut self, leg: usize) -> Result<(), DriveError>;
    /// Tell one joint that it stands at `angle_rad` now (calibration).
    fn calibrate(&mut self, leg: usize, angle_rad: f64) -> Result<(), DriveError>;
    /// Servo gains of one joint, in the drive's own units (position gain (turn/s)/turn,
    /// velocity gain N·m/(turn/s), integrator N·m/turn).
    fn set_gains(
        &mut self,
        leg: usize,
        pos_gain: f64,
        vel_gain: f64,
        vel_integrator_gain: f64,
    ) -> Result<(), DriveError>;
    /// Motor current limit of one joint, A (the thermal budget, derating, limp at 0).
    fn set_current_limit(&mut self, leg: usize, current_limit_a: f64) -> Result<(), DriveError>;

    /// The drive's name of one joint's state (`CLOSED_LOOP_CONTROL`).
    fn state_name(&self, leg: usize) -> &'static str;
    /// The names of error bits as [`JointState::error_bits`] carries them (a plain function:
    /// the supervisor holds it to name faults).
    fn error_names(bits: u32) -> Vec<String>
    where
        Self: Sized;
    /// The link one joint is on.
    fn link_of_leg(&self, leg: usize) -> &str;
    /// How many links there are.
    fn link_count(&self) -> usize;
    /// Whether link `i` carried frames at the last [`Hardware::read`] (cheap: every cycle).
    fn link_connected(&self, i: usize) -> bool;
    /// Link `i` in full (on a change only: it allocates).
    fn link_info(&self, i: usize) -> Option<LinkInfo>;
    /// Counters of every link together and of each.
    fn counters(&self) -> DriveCounters;
    fn link_counters(&self) -> Vec<BusCounters>;
    /// See every raw frame sent and received (recordings); hardware without frames ignores it.
    fn set_frame_tap(&mut self, tap: Option<FrameTap>);
}

/// The ODrive CANSimple implementation: six axes on a [`MotorBus`], leg angle =
/// direction · motor turns · 2π / N, hip torque = direction · Kt · N · Iq.
pub struct OdriveHardware {
    bus: MotorBus,
    directions: [i8; LEG_COUNT],
    gear_ratio: f64,
    torque_constant_nm_per_a: f64,
    states: JointStates,
}

impl OdriveHardware {
    pub fn new(cfg: &ValidConfig, bus: MotorBus) -> OdriveHardware {
        let mut directions = [1i8; LEG_COUNT];
        for (d, l) in directions.iter_mut().zip(&cfg.legs) {
            *d = l.direction;
        }
        OdriveHardware {
            bus,
            directions,
            gear_ratio: cfg.motor.gear_ratio,
            torque_constant_nm_per_a: cfg.motor.torque_constant_nm_per_a,
            states: [JointState::default(); LEG_COUNT],
        }
    }

    /// The axis manager behind it (its counters and raw feedback, for tests and benches).
    pub fn motor_bus(&self) -> &MotorBus {
        &self.bus
    }

    fn to_turns(&self, leg: usize, rad: f64) -> f64 {
        model::leg_rad_to_motor_turns(rad, self.directions[leg], self.gear_ratio)
    }
}

impl Hardware for OdriveHardware {
    fn read(&mut self, now_s: f64) -> &JointStates {
        self.bus.poll(now_s);
        let freshness = self.bus.freshness();
        let link_down = self.bus.link_down();
        let (n, kt) = (self.gear_ratio, self.torque_constant_nm_per_a);
        for (k, s) in self.states.iter_mut().enumerate() {
            let fb = self.bus.feedback(k);
            let d = self.directions[k];
            let encoder = fb.encoder_time_s.is_some();
            let iq = fb.iq_time_s.map(|_| fb.iq_measured_a);
            *s = JointState {
                angle_rad: encoder.then(|| model::motor_turns_to_leg_rad(fb.pos_turns, d, n)),
                velocity_rad_s: if encoder {
                    model::motor_turns_to_leg_rad(fb.vel_turns_s, d, n)
                } else {
                    0.0
                },
                torque_nm: iq
                    .filter(|i| i.is_finite())
                    .map(|i| model::iq_to_leg_torque_nm(i, d, kt, n)),
                current_a: iq,
                // An ODrive without a thermistor reports NaN, or nothing at all.
                motor_temp_c: fb
                    .temperature_time_s
                    .map(|_| fb.motor_temp_c)
                    .filter(|t| t.is_finite() && *t > -60.0),
                bus_voltage_v: fb.bus_time_s.map(|_| fb.bus_voltage_v),
                bus_current_a: fb.bus_time_s.map(|_| fb.bus_current_a),
                freshness: freshness[k],
                link_down: link_down[k],
                armed: fb.is_armed(),
                error_bits: fb.axis_error | fb.active_errors,
            };
        }
        &self.states
    }

    fn write(&mut self, cmd: &JointCommands) -> Result<(), DriveError> {
        let pos: [f64; LEG_COUNT] = std::array::from_fn(|k| self.to_turns(k, cmd.angle_rad[k]));
        let vel: [f64; LEG_COUNT] =
            std::array::from_fn(|k| self.to_turns(k, cmd.velocity_rad_s[k]));
        self.bus.send_positions(&pos, &vel)
    }

    fn setup(&mut self) -> Result<(), DriveError> {
        self.bus.setup()
    }

    fn configure_rejoined(&mut self) -> [Option<Rejoined>; LEG_COUNT] {
        let returned = self.bus.take_returned();
        std::array::from_fn(|leg| match returned[leg] {
            Returned::No => None,
            Returned::AfterOutage => Some(Rejoined {
                after_outage: true,
                result: self.bus.configure_axis(leg),
            }),
            Returned::First => Some(Rejoined {
                after_outage: false,
                result: self.bus.setup_axis(leg),
            }),
        })
    }

    fn arm(&mut self) -> Result<(), DriveError> {
        self.bus.arm()
    }

    fn disarm(&mut self) -> Result<(), DriveError> {
        self.bus.disarm()
    }

    fn estop(&mut self) -> Result<(), DriveError> {
        self.bus.estop()
    }

    fn clear_errors(&mut self, leg: usize) -> Result<(), DriveError> {
        self.bus.clear_errors(leg)
    }

    fn calibrate(&mut self, leg: usize, angle_rad: f64) -> Result<(), DriveError> {
        let turns = self.to_turns(leg, angle_rad);
        self.bus.set_absolute_position(leg, turns)
    }

    fn set_gains(
        &mut self,
        leg: usize,
        pos_gain: f64,
        vel_gain: f64,
        vel_integrator_gain: f64,
    ) -> Result<(), DriveError> {
        self.bus
            .set_gains(leg, pos_gain, vel_gain, vel_integrator_gain)
    }

    fn set_current_limit(&mut self, leg: usize, current_limit_a: f64) -> Result<(), DriveError> {
        self.bus.set_current_limit(leg, current_limit_a)
    }

    fn state_name(&self, leg: usize) -> &'static str {
        axis_state_name(self.bus.feedback(leg).axis_state)
    }

    fn error_names(bits: u32) -> Vec<String> {
        super::codec::axis_error::names(bits)
    }

    fn link_of_leg(&self, leg: usize) -> &str {
        self.bus.bus_of_leg(leg)
    }

    fn link_count(&self) -> usize {
        self.bus.bus_count()
    }

    fn link_connected(&self, i: usize) -> bool {
        self.bus.bus_connected(i)
    }

    fn link_info(&self, i: usize) -> Option<LinkInfo> {
        let status = self.bus.bus_link_status(i)?;
        let (name, interface, legs) = self.bus.bus_info(i)?;
        Some(LinkInfo {
            name: name.to_string(),
            interface,
            legs: legs.to_vec(),
            status,
        })
    }

    fn counters(&self) -> DriveCounters {
        self.bus.counters()
    }

    fn link_counters(&self) -> Vec<BusCounters> {
        self.bus.bus_counters()
    }

    fn set_frame_tap(&mut self, tap: Option<FrameTap>) {
        self.bus.set_frame_tap(tap);
    }
}

/// ODrive axis-state name as in the DBC (`CLOSED_LOOP_CONTROL`).
pub fn axis_state_name(s: Option<AxisState>) -> &'static str {
    use AxisState::*;
    match s {
        None | Some(Undefined) => "UNDEFINED",
        Some(Idle) => "IDLE",
        Some(StartupSequence) => "STARTUP_SEQUENCE",
        Some(FullCalibrationSequence) => "FULL_CALIBRATION_SEQUENCE",
        Some(MotorCalibration) => "MOTOR_CALIBRATION",
        Some(SensorlessControl) => "SENSORLESS_CONTROL",
        Some(EncoderIndexSearch) => "ENCODER_INDEX_SEARCH",
        Some(EncoderOffsetCalibration) => "ENCODER_OFFSET_CALIBRATION",
        Some(ClosedLoopControl) => "CLOSED_LOOP_CONTROL",
        Some(LockinSpin) => "LOCKIN_SPIN",
        Some(EncoderDirFind) => "ENCODER_DIR_FIND",
        Some(Homing) => "HOMING",
        Some(EncoderHallPolarityCalibration) => "ENCODER_HALL_POLARITY_CALIBRATION",
        Some(EncoderHallPhaseCalibration) => "ENCODER_HALL_PHASE_CALIBRATION",
        Some(AnticoggingCalibration) => "ANTICOGGING_CALIBRATION",
    }
}
