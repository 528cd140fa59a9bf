//! The records the control thread hands over: plain data, serialised only on the writer.

use serde::Serialize;

use hexd_core::config::LEG_COUNT;

/// One leg of an observation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct LegObservation {
    pub index: usize,
    pub angle_rad: f64,
    pub velocity_rad_s: f64,
    pub torque_nm: f64,
    pub current_a: f64,
    pub winding_temp_c: f64,
    pub temp_source: &'static str,
    pub online: bool,
    /// `fresh`, `stale` or `lost`.
    pub freshness: &'static str,
}

/// `hexd.Observation`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Observation {
    pub time_s: f64,
    pub legs: [LegObservation; LEG_COUNT],
}

/// One leg's targets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct LegTarget {
    pub index: usize,
    pub angle_rad: f64,
    pub velocity_rad_s: f64,
}

/// `hexd.Targets`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Targets {
    pub time_s: f64,
    pub state: &'static str,
    pub behavior: &'static str,
    pub armed: bool,
    pub paused: bool,
    pub walk_speed: f64,
    pub walk_turn: f64,
    pub legs: [LegTarget; LEG_COUNT],
}

/// One leg's power.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct LegPower {
    pub index: usize,
    pub copper_loss_w: f64,
    pub copper_energy_j: f64,
}

/// `hexd.Telemetry`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Telemetry {
    pub time_s: f64,
    pub copper_loss_w: f64,
    pub copper_loss_w_avg: f64,
    pub electrical_w: f64,
    pub bus_voltage_v: f64,
    pub bus_current_a: f64,
    pub energy_j: f64,
    pub copper_energy_j: f64,
    pub cycle_time_us: f64,
    pub legs: [LegPower; LEG_COUNT],
}

/// `hexd.Imu`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImuRecord {
    pub time_s: f64,
    pub source: String,
    /// `fresh`, `stale` or `lost`.
    pub freshness: &'static str,
    pub age_s: Option<f64>,
    pub roll_rad: Option<f64>,
    pub pitch_rad: Option<f64>,
    pub yaw_rad: Option<f64>,
    pub roll_rate_rad_s: f64,
    pub pitch_rate_rad_s: f64,
    pub tilt_clock_factor: f64,
}

/// One control cycle: the per-cycle topics.
#[derive(Debug, Clone, PartialEq)]
pub struct Cycle {
    pub observation: Observation,
    pub targets: Targets,
    pub telemetry: Telemetry,
    /// `None`: no IMU configured (`imu.source = "none"`), nothing written.
    pub imu: Option<ImuRecord>,
}

/// `hexd.Command`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CommandRecord {
    pub time_s: f64,
    pub source: &'static str,
    pub command: &'static str,
    pub args: serde_json::Value,
    pub accepted: bool,
    pub refusal: Option<&'static str>,
    pub reason: Option<String>,
}

/// A supervisor event (written as `foxglove.Log`).
#[derive(Debug, Clone, PartialEq)]
pub struct EventRecord {
    pub time_s: f64,
    pub id: u64,
    /// `info`, `warning`, `critical`, `emergency`.
    pub severity: &'static str,
    pub text: String,
}

/// A raw CAN frame as the drive layer saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawFrame {
    pub id: u16,
    pub len: u8,
    pub data: [u8; 8],
    /// Sent by hexd (else received).
    pub tx: bool,
}

impl RawFrame {
    /// A frame of `id` with `payload` (at most 8 bytes are kept).
    pub fn new(id: u16, payload: &[u8], tx: bool) -> RawFrame {
        let n = payload.len().min(8);
        let mut data = [0u8; 8];
        data[..n].copy_from_slice(&payload[..n]);
        RawFrame {
            id,
            len: n as u8,
            data,
            tx,
        }
    }
}

/// What crosses from the control thread to the writer.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    Cycle(Box<Cycle>),
    Command(Box<CommandRecord>),
    Event(Box<EventRecord>),
    /// The frames of one cycle, all at that cycle's time.
    CanFrames {
        time_s: f64,
        frames: Vec<RawFrame>,
    },
}
