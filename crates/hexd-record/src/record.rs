//! Recordings for Foxglove: every control cycle, command, event and raw CAN frame into an MCAP
//! file (<https://mcap.dev>), each topic with a JSON schema Foxglove understands.
//!
//! The control thread never writes a file: it hands plain records to a [`RecordTap`] (a bounded
//! channel, `try_send`), and a writer thread of its own serialises them to JSON and writes them
//! with the `mcap` crate (zstd-compressed chunks). When the writer falls behind, the channel fills
//! and further records are counted as `dropped` and discarded: the loop is never blocked. (The
//! lockstep bench may choose [`Overflow::Block`] instead: it has no deadline, and a complete file
//! is worth more than its speed.)
//!
//! Topics (schema encoding `jsonschema`, message encoding `json`; log time = the control cycle's
//! time plus the recording's time base, so a `serve` recording shows wall-clock time and a bench
//! recording starts at 0):
//!
//! | topic | schema | one message per |
//! |---|---|---|
//! | `/hexd/observation` | `hexd.Observation` | control cycle: per-leg angle, velocity, torque, current, temperature, freshness |
//! | `/hexd/targets` | `hexd.Targets` | control cycle: state, behavior, armed, per-leg target angle and velocity |
//! | `/hexd/telemetry` | `hexd.Telemetry` | control cycle: power, energy, copper loss per leg and in total, cycle time |
//! | `/hexd/command` | `hexd.Command` | operator command (HTTP or MAVLink) with its answer |
//! | `/hexd/events` | `foxglove.Log` | supervisor event (Foxglove's Log panel shows them) |
//! | `/hexd/can` | `hexd.CanFrame` | raw CAN frame, either direction |
//! | `/hexd/imu` | `hexd.Imu` | control cycle: the IMU's attitude and rates, its source and freshness |
//!
//! [`Recorder`] is the shared start/stop switch (HTTP `POST /api/v1/recording`, `serve
//! --record`); the control loop follows it through a [`TapFollower`] that never waits for a lock.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use hexd_core::config::{LEG_COUNT, RecordConfig};

/// Errors of the recorder.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("MCAP: {0}")]
    Mcap(String),
    /// A file name a peer may not use (see [`check_file_name`]).
    #[error("invalid recording name: {0}")]
    InvalidName(String),
    /// The file is there already; recordings never overwrite.
    #[error("{0} exists already")]
    Exists(String),
    /// No `record.dir`: a peer may not choose where hexd writes.
    #[error("recording over the API needs `record.dir` in the config")]
    NoDirectory,
    #[error("already recording to {0}")]
    AlreadyRecording(String),
    #[error("not recording")]
    NotRecording,
    #[error("the recording writer thread: {0}")]
    Thread(String),
}

impl From<mcap::McapError> for RecordError {
    fn from(e: mcap::McapError) -> Self {
        match e {
            // The crate's message hides the OS error ("No space left on device", "File too
            // large"), which is the part the operator needs.
            mcap::McapError::Io(io) => RecordError::Mcap(format!("write error: {io}")),
            e => RecordError::Mcap(e.to_string()),
        }
    }
}

// ---- topics and schemas ------------------------------------------------------------------------

pub const TOPIC_OBSERVATION: &str = "/hexd/observation";
pub const TOPIC_TARGETS: &str = "/hexd/targets";
pub const TOPIC_TELEMETRY: &str = "/hexd/telemetry";
pub const TOPIC_COMMAND: &str = "/hexd/command";
pub const TOPIC_EVENTS: &str = "/hexd/events";
pub const TOPIC_CAN: &str = "/hexd/can";
pub const TOPIC_IMU: &str = "/hexd/imu";

/// (topic, schema name, JSON schema) of every channel, in channel-id order.
pub const CHANNELS: [(&str, &str, &str); 7] = [
    (TOPIC_OBSERVATION, "hexd.Observation", SCHEMA_OBSERVATION),
    (TOPIC_TARGETS, "hexd.Targets", SCHEMA_TARGETS),
    (TOPIC_TELEMETRY, "hexd.Telemetry", SCHEMA_TELEMETRY),
    (TOPIC_COMMAND, "hexd.Command", SCHEMA_COMMAND),
    (TOPIC_EVENTS, "foxglove.Log", SCHEMA_LOG),
    (TOPIC_CAN, "hexd.CanFrame", SCHEMA_CAN),
    (TOPIC_IMU, "hexd.Imu", SCHEMA_IMU),
];

const SCHEMA_IMU: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.Imu",
  "description": "The body attitude the control cycle had (imu.source), aviation convention: roll + right side down, pitch + nose up, yaw clockwise from above.",
  "type": "object",
  "properties": {
    "time_s": {"type": "number", "description": "control-loop time, s"},
    "source": {"type": "string", "description": "imu.source: none, sim or mavlink:…"},
    "freshness": {"type": "string", "enum": ["fresh", "stale", "lost"]},
    "age_s": {"type": ["number", "null"], "description": "age of the latest sample, s"},
    "roll_rad": {"type": ["number", "null"]},
    "pitch_rad": {"type": ["number", "null"]},
    "yaw_rad": {"type": ["number", "null"]},
    "roll_rate_rad_s": {"type": "number"},
    "pitch_rate_rad_s": {"type": "number"},
    "tilt_clock_factor": {"type": "number", "description": "the walks' tilt guard: clock factor (1 = not slowing)"}
  },
  "required": ["time_s", "source", "freshness", "roll_rate_rad_s", "pitch_rate_rad_s", "tilt_clock_factor"]
}"#;

const SCHEMA_OBSERVATION: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.Observation",
  "description": "What the control cycle measured, per leg (index 0 left-front … 5 right-rear).",
  "type": "object",
  "properties": {
    "time_s": {"type": "number", "description": "control-loop time, s"},
    "legs": {"type": "array", "minItems": 6, "maxItems": 6, "items": {
      "type": "object",
      "properties": {
        "index": {"type": "integer"},
        "angle_rad": {"type": "number", "description": "leg angle, 0 = straight down, + = toe forward, rad"},
        "velocity_rad_s": {"type": "number", "description": "leg angular velocity, rad/s"},
        "torque_nm": {"type": "number", "description": "hip torque from the measured Iq, N·m"},
        "current_a": {"type": "number", "description": "measured Iq, A"},
        "winding_temp_c": {"type": "number", "description": "winding temperature (drive reading or thermal model), °C"},
        "temp_source": {"type": "string", "description": "where winding_temp_c came from"},
        "online": {"type": "boolean", "description": "the axis answers on the bus"},
        "freshness": {"type": "string", "enum": ["fresh", "stale", "lost"]}
      },
      "required": ["index", "angle_rad", "velocity_rad_s", "torque_nm", "current_a", "winding_temp_c", "online", "freshness"]
    }}
  },
  "required": ["time_s", "legs"]
}"#;

const SCHEMA_TARGETS: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.Targets",
  "description": "What the control cycle sent to the drives (after the safety stage).",
  "type": "object",
  "properties": {
    "time_s": {"type": "number"},
    "state": {"type": "string", "enum": ["starting", "standby", "active", "fault"]},
    "behavior": {"type": "string"},
    "armed": {"type": "boolean"},
    "paused": {"type": "boolean"},
    "walk_speed": {"type": "number", "description": "walk speed command after ramping (the command the walk clock runs at now), -1..1"},
    "walk_turn": {"type": "number", "description": "turn command after ramping, -1..1"},
    "legs": {"type": "array", "minItems": 6, "maxItems": 6, "items": {
      "type": "object",
      "properties": {
        "index": {"type": "integer"},
        "angle_rad": {"type": "number", "description": "target leg angle, rad"},
        "velocity_rad_s": {"type": "number", "description": "velocity feed-forward, rad/s"}
      },
      "required": ["index", "angle_rad", "velocity_rad_s"]
    }}
  },
  "required": ["time_s", "state", "behavior", "armed", "legs"]
}"#;

const SCHEMA_TELEMETRY: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.Telemetry",
  "description": "Power and energy: copper loss is the paper's static cost Iq²·R per motor.",
  "type": "object",
  "properties": {
    "time_s": {"type": "number"},
    "copper_loss_w": {"type": "number", "description": "Σ Iq²·R, W"},
    "copper_loss_w_avg": {"type": "number", "description": "low-pass filtered copper loss, W"},
    "electrical_w": {"type": "number", "description": "bus power, W"},
    "bus_voltage_v": {"type": "number"},
    "bus_current_a": {"type": "number"},
    "energy_j": {"type": "number", "description": "electrical energy since start, J"},
    "copper_energy_j": {"type": "number", "description": "copper energy since start, J"},
    "cycle_time_us": {"type": "number", "description": "compute time of the previous control cycle, µs"},
    "legs": {"type": "array", "minItems": 6, "maxItems": 6, "items": {
      "type": "object",
      "properties": {
        "index": {"type": "integer"},
        "copper_loss_w": {"type": "number"},
        "copper_energy_j": {"type": "number"}
      },
      "required": ["index", "copper_loss_w", "copper_energy_j"]
    }}
  },
  "required": ["time_s", "copper_loss_w", "electrical_w", "energy_j", "copper_energy_j", "legs"]
}"#;

const SCHEMA_COMMAND: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.Command",
  "description": "An operator command as the control loop took it, with its answer.",
  "type": "object",
  "properties": {
    "time_s": {"type": "number"},
    "source": {"type": "string", "enum": ["http", "mavlink", "internal"]},
    "command": {"type": "string", "description": "set_behavior, arm, walk, pause, resume, set_params, gcs_link, gcs_lost, estop, calibrate"},
    "args": {"type": "object", "description": "the command's arguments"},
    "accepted": {"type": "boolean"},
    "refusal": {"type": ["string", "null"], "enum": ["denied", "temporarily_rejected", "invalid_value", "unavailable", null]},
    "reason": {"type": ["string", "null"], "description": "why it was refused"}
  },
  "required": ["time_s", "source", "command", "args", "accepted"]
}"#;

/// Foxglove's own `foxglove.Log` (https://docs.foxglove.dev/docs/visualization/message-schemas/log):
/// the Log panel lists these.
const SCHEMA_LOG: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "foxglove.Log",
  "description": "A log message",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "title": "time", "properties": {
      "sec": {"type": "integer", "minimum": 0},
      "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}
    }, "description": "Timestamp of log message"},
    "level": {"title": "foxglove.LogLevel", "type": "integer", "oneOf": [
      {"title": "UNKNOWN", "const": 0}, {"title": "DEBUG", "const": 1}, {"title": "INFO", "const": 2},
      {"title": "WARNING", "const": 3}, {"title": "ERROR", "const": 4}, {"title": "FATAL", "const": 5}
    ], "description": "Log level"},
    "message": {"type": "string", "description": "Log message"},
    "name": {"type": "string", "description": "Process or node name"},
    "file": {"type": "string", "description": "Filename"},
    "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"}
  }
}"#;

const SCHEMA_CAN: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.CanFrame",
  "description": "A raw CAN 2.0A data frame on the drive bus (ODrive CANSimple: id = node_id << 5 | cmd_id).",
  "type": "object",
  "properties": {
    "time_s": {"type": "number", "description": "the control cycle that sent or polled it, s"},
    "id": {"type": "integer", "minimum": 0, "maximum": 2047},
    "node_id": {"type": "integer", "minimum": 0, "maximum": 63},
    "cmd_id": {"type": "integer", "minimum": 0, "maximum": 31},
    "dlc": {"type": "integer", "minimum": 0, "maximum": 8},
    "data": {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255}, "maxItems": 8},
    "direction": {"type": "string", "enum": ["rx", "tx"]}
  },
  "required": ["time_s", "id", "dlc", "data", "direction"]
}"#;

// ---- records (what the control thread hands over) -----------------------------------------------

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

// ---- the tap (control-thread side) --------------------------------------------------------------

/// What to do when the writer falls behind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overflow {
    /// Count and drop (the real-time loop).
    Drop,
    /// Wait for room (lockstep runs, which have no deadline).
    Block,
}

/// Counters of one recording, shared by the tap, the writer and the status.
#[derive(Debug, Default)]
pub struct Stats {
    /// MCAP messages written.
    pub messages: AtomicU64,
    /// Bytes in the file so far.
    pub bytes: AtomicU64,
    /// Records the tap had to drop (the writer was behind).
    pub dropped: AtomicU64,
    /// The writer stopped on an error (disk full …): the reason.
    pub error: Mutex<Option<String>>,
    /// Set with `error`; taken once by [`RecordTap::take_failure`], so the control loop raises
    /// one warning event per failed recording.
    failure_unreported: AtomicBool,
    /// Fault injection ([`Recorder::inject_write_error`]): the OS error number every further
    /// write fails with, 0 for none.
    inject_os_error: AtomicI32,
}

/// The sending half the control loop holds. Cheap to clone.
#[derive(Debug, Clone)]
pub struct RecordTap {
    tx: SyncSender<Record>,
    stats: Arc<Stats>,
    overflow: Overflow,
    /// Record the raw CAN frames (`record.can_frames`).
    pub can_frames: bool,
}

impl RecordTap {
    /// Hand `r` to the writer; false if it was dropped (queue full, or the writer is gone).
    pub fn send(&self, r: Record) -> bool {
        match self.overflow {
            Overflow::Block => self.tx.send(r).is_ok(),
            Overflow::Drop => match self.tx.try_send(r) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) => {
                    self.stats.dropped.fetch_add(1, Ordering::Relaxed);
                    false
                }
                Err(TrySendError::Disconnected(_)) => false,
            },
        }
    }

    /// The writer's error, once: `Some` the first time it is asked after the writer stopped on
    /// a write error (disk full, file-size limit …), `None` before and after. Never waits: the
    /// writer has let go of the error's lock before it raises the flag.
    pub fn take_failure(&self) -> Option<String> {
        if !self.stats.failure_unreported.swap(false, Ordering::SeqCst) {
            return None;
        }
        let why = match self.stats.error.try_lock() {
            Ok(g) => g.clone(),
            Err(_) => None,
        };
        Some(why.unwrap_or_else(|| "write error".into()))
    }
}

// ---- the writer ---------------------------------------------------------------------------------

/// The file under the MCAP writer: keeps the file's length in [`Stats::bytes`], makes every
/// flush durable (`fdatasync`: the writer flushes a finished chunk once a second, so a power cut
/// loses at most that second) and fails on demand ([`Recorder::inject_write_error`]).
struct Counting {
    inner: BufWriter<File>,
    pos: u64,
    len: u64,
    stats: Arc<Stats>,
}

impl Counting {
    fn injected(&self) -> std::io::Result<()> {
        match self.stats.inject_os_error.load(Ordering::Relaxed) {
            0 => Ok(()),
            code => Err(std::io::Error::from_raw_os_error(code)),
        }
    }
}

impl Write for Counting {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.injected()?;
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        if self.pos > self.len {
            self.len = self.pos;
            self.stats.bytes.store(self.len, Ordering::Relaxed);
        }
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.injected()?;
        self.inner.flush()?;
        self.inner.get_ref().sync_data()
    }
}

impl Seek for Counting {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        self.pos = self.inner.seek(to)?;
        Ok(self.pos)
    }
}

/// Log time in ns: `base_ns` + `time_s`; `None` for a time that is not a finite, non-negative
/// number of seconds that fits.
pub fn log_time_ns(base_ns: u64, time_s: f64) -> Option<u64> {
    if !(time_s.is_finite() && (0.0..1.0e9).contains(&time_s)) {
        return None;
    }
    base_ns.checked_add((time_s * 1e9).round() as u64)
}

/// The Log level of a severity.
fn log_level(severity: &str) -> u8 {
    match severity {
        "info" => 2,
        "warning" => 3,
        "critical" => 4,
        "emergency" => 5,
        _ => 0,
    }
}

#[derive(Serialize)]
struct LogTime {
    sec: u64,
    nsec: u32,
}

#[derive(Serialize)]
struct LogMessage<'a> {
    timestamp: LogTime,
    level: u8,
    message: &'a str,
    name: &'a str,
    file: &'a str,
    line: u32,
}

#[derive(Serialize)]
struct CanMessage<'a> {
    time_s: f64,
    id: u16,
    node_id: u16,
    cmd_id: u16,
    dlc: u8,
    data: &'a [u8],
    direction: &'static str,
}

struct McapOut {
    w: mcap::Writer<Counting>,
    channels: [u16; 7],
    sequence: [u32; 7],
    base_ns: u64,
    stats: Arc<Stats>,
    buf: Vec<u8>,
    /// Messages whose time could not be a log time (counted with the drops).
    last_flush: Instant,
}

/// Close the open chunk and sync it to the disk this often, so a crash loses at most this much.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// Largest uncompressed chunk: a chunk is closed at this size or after [`FLUSH_EVERY`].
pub const CHUNK_BYTES: u64 = 256 * 1024;

impl McapOut {
    fn create(
        file: File,
        base_ns: u64,
        metadata: &BTreeMap<String, String>,
        stats: Arc<Stats>,
    ) -> Result<McapOut, RecordError> {
        let out = Counting {
            inner: BufWriter::new(file),
            pos: 0,
            len: 0,
            stats: Arc::clone(&stats),
        };
        let mut w = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("hexd ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            // The crate's default is one zstd worker per core: each chunk then takes every
            // core for a moment, the control thread's included (ms-long stalls of the loop in
            // `bench loop`). One thread, the writer's own, at zstd's fastest level.
            .compression_threads(0)
            .compression_level(1)
            // Smaller chunks: each compression is a shorter burst, and what a crash can take
            // with it is bounded (also in time: `FLUSH_EVERY` closes a chunk once a second).
            .chunk_size(Some(CHUNK_BYTES))
            .create(out)?;
        let mut channels = [0u16; 7];
        for (k, (topic, name, schema)) in CHANNELS.iter().enumerate() {
            let sid = w.add_schema(name, "jsonschema", schema.as_bytes())?;
            channels[k] = w.add_channel(sid, topic, "json", &BTreeMap::new())?;
        }
        if !metadata.is_empty() {
            w.write_metadata(&mcap::records::Metadata {
                name: "hexd".into(),
                metadata: metadata.clone(),
            })?;
        }
        Ok(McapOut {
            w,
            channels,
            sequence: [0; 7],
            base_ns,
            stats,
            buf: Vec::with_capacity(4096),
            last_flush: Instant::now(),
        })
    }

    fn put<T: Serialize>(&mut self, ch: usize, time_s: f64, msg: &T) -> Result<(), RecordError> {
        let Some(t) = log_time_ns(self.base_ns, time_s) else {
            self.stats.dropped.fetch_add(1, Ordering::Relaxed);
            return Ok(());
        };
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).map_err(|e| RecordError::Mcap(e.to_string()))?;
        self.sequence[ch] = self.sequence[ch].wrapping_add(1);
        self.w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.channels[ch],
                sequence: self.sequence[ch],
                log_time: t,
                publish_time: t,
            },
            &self.buf,
        )?;
        self.stats.messages.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    fn write(&mut self, r: Record) -> Result<(), RecordError> {
        // An injected error fails the next record, not only the next chunk written out, so a
        // lockstep run sees it at a known cycle.
        match self.stats.inject_os_error.load(Ordering::Relaxed) {
            0 => {}
            code => {
                return Err(RecordError::Mcap(format!(
                    "write error: {}",
                    std::io::Error::from_raw_os_error(code)
                )));
            }
        }
        match r {
            Record::Cycle(c) => {
                self.put(0, c.observation.time_s, &c.observation)?;
                self.put(1, c.targets.time_s, &c.targets)?;
                self.put(2, c.telemetry.time_s, &c.telemetry)?;
                if let Some(imu) = &c.imu {
                    self.put(6, imu.time_s, imu)?;
                }
            }
            Record::Command(c) => self.put(3, c.time_s, &*c)?,
            Record::Event(e) => {
                let t = log_time_ns(self.base_ns, e.time_s).unwrap_or(0);
                let msg = LogMessage {
                    timestamp: LogTime {
                        sec: t / 1_000_000_000,
                        nsec: (t % 1_000_000_000) as u32,
                    },
                    level: log_level(e.severity),
                    message: &e.text,
                    name: "hexd.supervisor",
                    file: "",
                    line: 0,
                };
                self.put(4, e.time_s, &msg)?;
            }
            Record::CanFrames { time_s, frames } => {
                for f in &frames {
                    let msg = CanMessage {
                        time_s,
                        id: f.id,
                        node_id: f.id >> 5,
                        cmd_id: f.id & 0x1F,
                        dlc: f.len,
                        data: &f.data[..usize::from(f.len.min(8))],
                        direction: if f.tx { "tx" } else { "rx" },
                    };
                    self.put(5, time_s, &msg)?;
                }
            }
        }
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.w.flush()?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    fn finish(mut self) -> Result<(), RecordError> {
        self.w.finish()?;
        let mut inner = self.w.into_inner();
        inner
            .flush()
            .map_err(|e| RecordError::Mcap(e.to_string()))?;
        Ok(())
    }
}

/// How often the writer drains the queue (and looks at the stop flag).
const POLL: Duration = Duration::from_millis(20);

fn writer_loop(
    mut out: McapOut,
    rx: Receiver<Record>,
    stop: Arc<AtomicBool>,
) -> Result<(), RecordError> {
    let stats = Arc::clone(&out.stats);
    let fail = |e: RecordError| {
        tracing::error!(
            "recording stopped: {e}; the robot keeps running (what was written up to the last second is kept)"
        );
        if let Ok(mut g) = stats.error.lock() {
            *g = Some(e.to_string());
        }
        stats.failure_unreported.store(true, Ordering::SeqCst);
        e
    };
    // Poll rather than block in `recv`: a sender then never has to wake this thread, and the
    // scheduler never hands it the control thread's core at the control thread's send.
    loop {
        let stopping = stop.load(Ordering::SeqCst);
        loop {
            match rx.try_recv() {
                Ok(r) => out.write(r).map_err(fail)?,
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => return out.finish().map_err(fail),
            }
        }
        if stopping {
            break;
        }
        std::thread::sleep(POLL);
    }
    out.finish().map_err(fail)
}

/// Run the writer thread at nice 10: when the machine is busy, the control loop (and the
/// links) come first; the writer catches up from its queue or counts drops.
#[cfg(target_os = "linux")]
fn lower_priority() {
    // SAFETY: gettid has no preconditions; setpriority on our own thread id only changes this
    // thread's nice value.
    let rc = unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, 10)
    };
    if rc != 0 {
        tracing::debug!(
            "recording writer: cannot lower its priority: {}",
            std::io::Error::last_os_error()
        );
    }
}

#[cfg(not(target_os = "linux"))]
fn lower_priority() {}

/// Final or current numbers of a recording (`GET /api/v1/recording`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct RecordingStatus {
    /// A recording is running.
    pub recording: bool,
    /// The file being (or last) written.
    pub file: Option<String>,
    /// Bytes written so far.
    pub bytes: u64,
    /// MCAP messages written so far.
    pub messages: u64,
    /// Records dropped because the writer was behind (the control loop never waits for it).
    pub dropped: u64,
    /// Why the writer stopped early, if it did (disk full …).
    pub error: Option<String>,
}

/// One open recording: its file, writer thread and tap.
pub struct Session {
    path: PathBuf,
    stats: Arc<Stats>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<(), RecordError>>>,
    tap: RecordTap,
}

impl Session {
    /// Create `path` (never overwriting) and start its writer thread.
    pub fn create(
        path: &Path,
        queue: usize,
        overflow: Overflow,
        can_frames: bool,
        base_ns: u64,
        metadata: &BTreeMap<String, String>,
    ) -> Result<Session, RecordError> {
        ignore_file_size_signal();
        let shown = path.display().to_string();
        let file = File::options()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| {
                if e.kind() == std::io::ErrorKind::AlreadyExists {
                    RecordError::Exists(shown.clone())
                } else {
                    RecordError::Io {
                        path: shown.clone(),
                        source: e,
                    }
                }
            })?;
        let stats = Arc::new(Stats::default());
        let out = match McapOut::create(file, base_ns, metadata, Arc::clone(&stats)) {
            Ok(o) => o,
            Err(e) => {
                let _ = std::fs::remove_file(path);
                return Err(e);
            }
        };
        let (tx, rx) = sync_channel(queue.max(1));
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("hexd-record".into())
            .spawn(move || {
                lower_priority();
                writer_loop(out, rx, flag)
            })
            .map_err(|e| RecordError::Thread(e.to_string()))?;
        tracing::info!("recording to {shown}");
        Ok(Session {
            path: path.to_path_buf(),
            tap: RecordTap {
                tx,
                stats: Arc::clone(&stats),
                overflow,
                can_frames,
            },
            stats,
            stop,
            thread: Some(thread),
        })
    }

    /// The tap to hand to the control loop.
    pub fn tap(&self) -> RecordTap {
        self.tap.clone()
    }

    /// Fault injection: every further write of this recording fails with OS error `os_error`
    /// (`libc::ENOSPC`, `libc::EFBIG` …), as a full disk or a file-size limit would make it.
    pub fn inject_write_error(&self, os_error: i32) {
        self.stats.inject_os_error.store(os_error, Ordering::SeqCst);
    }

    /// The writer stopped (on an error, since only `finish` stops it otherwise).
    fn writer_stopped(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    pub fn status(&self) -> RecordingStatus {
        RecordingStatus {
            recording: self.thread.as_ref().is_some_and(|t| !t.is_finished()),
            file: Some(self.path.display().to_string()),
            bytes: self.stats.bytes.load(Ordering::Relaxed),
            messages: self.stats.messages.load(Ordering::Relaxed),
            dropped: self.stats.dropped.load(Ordering::Relaxed),
            error: self.stats.error.lock().ok().and_then(|g| g.clone()),
        }
    }

    /// Write what is queued, finish the file (summary, index) and return its final numbers.
    /// Blocks until the writer is done (bounded by the queue it still has to write).
    pub fn finish(mut self) -> Result<RecordingStatus, RecordError> {
        self.stop.store(true, Ordering::SeqCst);
        let r = match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| RecordError::Thread("panicked".into()))
                .and_then(|r| r),
            None => Ok(()),
        };
        let mut s = self.status();
        s.recording = false;
        if r.is_ok() {
            tracing::info!(
                "recording {} closed: {} messages, {} bytes, {} dropped",
                self.path.display(),
                s.messages,
                s.bytes,
                s.dropped
            );
        }
        r.map(|()| s)
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        // A session dropped without `finish` still gets a complete file.
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

// ---- the shared switch --------------------------------------------------------------------------

/// Check a recording name a peer chose: a plain file name ending in `.mcap` (letters, digits,
/// `.`, `_`, `-`; not starting with `.`; at most 128 characters), so it can only land inside
/// `record.dir`.
pub fn check_file_name(name: &str) -> Result<(), RecordError> {
    let bad = |why: &str| Err(RecordError::InvalidName(format!("{name:?}: {why}")));
    if name.is_empty() || name.len() > 128 {
        return bad("must be 1 to 128 characters");
    }
    if name.starts_with('.') {
        return bad("must not start with '.'");
    }
    if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
    {
        return bad("only letters, digits, '.', '_' and '-' (a file name, not a path)");
    }
    if !name.ends_with(".mcap") || name.len() == ".mcap".len() {
        return bad("must end in .mcap");
    }
    Ok(())
}

/// The recording switch shared by the links (start/stop/status) and the control loop (which
/// follows it through [`Recorder::follower`]).
pub struct Recorder {
    cfg: RecordConfig,
    base_ns: u64,
    overflow: Overflow,
    metadata: BTreeMap<String, String>,
    /// The open session (start/stop/status take this lock, never the control thread).
    session: Mutex<Option<Session>>,
    /// The last finished session's numbers.
    last: Mutex<Option<RecordingStatus>>,
    /// The tap the control thread should use; it only ever `try_lock`s this.
    current: Mutex<Option<RecordTap>>,
    /// Bumped on every start/stop, so the control thread looks at `current` only then.
    generation: AtomicU64,
}

impl Recorder {
    /// A recorder with `cfg`'s directory and queue; log times are `base_ns` + loop time.
    pub fn new(cfg: &RecordConfig, base_ns: u64, overflow: Overflow) -> Arc<Recorder> {
        Arc::new(Recorder {
            cfg: cfg.clone(),
            base_ns,
            overflow,
            metadata: BTreeMap::new(),
            session: Mutex::new(None),
            last: Mutex::new(None),
            current: Mutex::new(None),
            generation: AtomicU64::new(0),
        })
    }

    /// As [`Recorder::new`], with key/value metadata written into every file (bench runs).
    pub fn with_metadata(
        cfg: &RecordConfig,
        base_ns: u64,
        overflow: Overflow,
        metadata: BTreeMap<String, String>,
    ) -> Arc<Recorder> {
        let mut r = Recorder::new(cfg, base_ns, overflow);
        if let Some(r) = Arc::get_mut(&mut r) {
            r.metadata = metadata;
        }
        r
    }

    /// The configured directory, if any.
    pub fn dir(&self) -> Option<&Path> {
        (!self.cfg.dir.is_empty()).then(|| Path::new(&self.cfg.dir))
    }

    fn lock_session(&self) -> std::sync::MutexGuard<'_, Option<Session>> {
        self.session.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn publish(&self, tap: Option<RecordTap>) {
        *self.current.lock().unwrap_or_else(|p| p.into_inner()) = tap;
        self.generation.fetch_add(1, Ordering::SeqCst);
    }

    /// Start recording to `path`, chosen by the local operator (`serve --record`): any path.
    pub fn start_path(&self, path: &Path) -> Result<RecordingStatus, RecordError> {
        let mut g = self.lock_session();
        self.retire_failed(&mut g);
        if let Some(s) = g.as_ref() {
            return Err(RecordError::AlreadyRecording(s.path.display().to_string()));
        }
        let s = Session::create(
            path,
            self.cfg.queue,
            self.overflow,
            self.cfg.can_frames,
            self.base_ns,
            &self.metadata,
        )?;
        self.publish(Some(s.tap()));
        let status = s.status();
        *g = Some(s);
        Ok(status)
    }

    /// Start recording to `name` inside `record.dir` (a peer's request), or to a name made from
    /// the wall-clock time when `name` is `None`.
    pub fn start_named(&self, name: Option<&str>) -> Result<RecordingStatus, RecordError> {
        let dir = self.dir().ok_or(RecordError::NoDirectory)?.to_path_buf();
        {
            let mut g = self.lock_session();
            self.retire_failed(&mut g);
            if let Some(s) = g.as_ref() {
                return Err(RecordError::AlreadyRecording(s.path.display().to_string()));
            }
        }
        let name = match name {
            Some(n) => {
                check_file_name(n)?;
                n.to_string()
            }
            None => default_name(),
        };
        std::fs::create_dir_all(&dir).map_err(|e| RecordError::Io {
            path: dir.display().to_string(),
            source: e,
        })?;
        self.start_path(&dir.join(name))
    }

    /// A session whose writer stopped on an error is over: its numbers (with the error) become
    /// the last recording's, so a new recording can start (after the disk was cleared).
    fn retire_failed(&self, g: &mut Option<Session>) {
        if g.as_ref().is_some_and(Session::writer_stopped)
            && let Some(s) = g.take()
        {
            self.publish(None);
            let mut st = s.status();
            let _ = s.finish();
            st.recording = false;
            *self.last.lock().unwrap_or_else(|p| p.into_inner()) = Some(st);
        }
    }

    /// Fault injection (the fault campaign, tests): the running recording's further writes fail
    /// with OS error `os_error`. False when nothing is recording.
    pub fn inject_write_error(&self, os_error: i32) -> bool {
        match self.lock_session().as_ref() {
            Some(s) => {
                s.inject_write_error(os_error);
                true
            }
            None => false,
        }
    }

    /// Stop and finish the file; its final numbers.
    pub fn stop(&self) -> Result<RecordingStatus, RecordError> {
        let s = self
            .lock_session()
            .take()
            .ok_or(RecordError::NotRecording)?;
        self.publish(None);
        let r = s.finish();
        let status = match &r {
            Ok(st) => st.clone(),
            Err(e) => RecordingStatus {
                error: Some(e.to_string()),
                ..RecordingStatus::default()
            },
        };
        *self.last.lock().unwrap_or_else(|p| p.into_inner()) = Some(status);
        r
    }

    /// The running recording's numbers, or the last one's.
    pub fn status(&self) -> RecordingStatus {
        if let Some(s) = self.lock_session().as_ref() {
            return s.status();
        }
        self.last
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
            .unwrap_or_default()
    }

    /// A follower for the control thread.
    pub fn follower(self: &Arc<Self>) -> TapFollower {
        TapFollower {
            recorder: Arc::clone(self),
            seen: u64::MAX,
            tap: None,
            fresh: false,
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Some(s) = self.session.get_mut().ok().and_then(|s| s.take()) {
            let _ = s.finish();
        }
    }
}

/// What [`recover`] kept.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Recovered {
    /// Messages copied into the new file.
    pub messages: u64,
    /// Metadata records copied.
    pub metadata: u64,
    /// The input was a finished MCAP file already (nothing was lost).
    pub input_complete: bool,
    /// Why reading the input stopped early (a torn last chunk, a truncated record …), if it did.
    pub stopped_at: Option<String>,
}

/// `hexd record recover IN OUT`: copy every message of a recording that did not finish (a crash,
/// SIGKILL, power cut, full disk) into a new, finished MCAP file at `output` (never
/// overwriting), which every MCAP reader opens, summary and index included.
///
/// The recording writer closes a chunk at [`CHUNK_BYTES`] or [`FLUSH_EVERY`] and syncs it, so an
/// unfinished file is a valid MCAP prefix: header, schemas, channels, metadata and whole chunks,
/// then at most one torn chunk. Reading stops at the first record that is cut short or whose
/// chunk CRC does not match; everything before it is kept.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, RecordError> {
    let io = |path: &Path| {
        let shown = path.display().to_string();
        move |e: std::io::Error| RecordError::Io {
            path: shown,
            source: e,
        }
    };
    let bytes = std::fs::read(input).map_err(io(input))?;
    let input_complete = mcap::Summary::read(&bytes).is_ok_and(|s| s.is_some());
    let lenient = mcap::read::Options::IgnoreEndMagic | mcap::read::Options::ValidateChunkCrcs;
    let file = File::options()
        .write(true)
        .create_new(true)
        .open(output)
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                RecordError::Exists(output.display().to_string())
            } else {
                io(output)(e)
            }
        })?;
    let result = (|| {
        let mut w = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("hexd ", env!("CARGO_PKG_VERSION"), " (recovered)"))
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .create(BufWriter::new(file))?;
        let mut metadata = 0u64;
        for r in mcap::read::LinearReader::new_with_options(&bytes, lenient)? {
            match r {
                Ok(mcap::records::Record::Metadata(m)) => {
                    w.write_metadata(&m)?;
                    metadata += 1;
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
        let mut messages = 0u64;
        let mut stopped_at = None;
        for m in mcap::MessageStream::new_with_options(&bytes, lenient)? {
            match m {
                Ok(m) => {
                    w.write(&m)?;
                    messages += 1;
                }
                Err(e) => {
                    stopped_at = Some(e.to_string());
                    break;
                }
            }
        }
        w.finish()?;
        let mut out = w.into_inner();
        out.flush().map_err(io(output))?;
        out.get_ref().sync_all().map_err(io(output))?;
        Ok(Recovered {
            messages,
            metadata,
            input_complete,
            stopped_at,
        })
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(output);
    }
    result
}

/// Check `record.dir` as a recording would use it: empty (the API cannot start recordings), or
/// a folder hexd can create files in, or a path whose nearest existing ancestor is one (it is
/// created on the first recording). A probe file is created and removed at once. `serve` and
/// `check-config` both run this, so a `record.dir` such as `/proc` fails before the robot runs.
pub fn check_dir(dir: &str) -> Result<(), String> {
    if dir.is_empty() {
        return Ok(());
    }
    let mut at = Path::new(dir);
    while !at.exists() {
        match at.parent() {
            Some(p) if !p.as_os_str().is_empty() => at = p,
            _ => {
                at = Path::new(".");
                break;
            }
        }
    }
    let meta = std::fs::metadata(at).map_err(|e| format!("{}: {e}", at.display()))?;
    if !meta.is_dir() {
        return Err(format!("{} is not a folder", at.display()));
    }
    let probe = at.join(format!(".hexd-write-probe-{}", std::process::id()));
    match File::options().write(true).create_new(true).open(&probe) {
        Ok(f) => {
            drop(f);
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(format!("cannot create files in {}: {e}", at.display())),
    }
}

/// Ignore SIGXFSZ for the whole process. Its default action kills the process (the robot armed
/// and standing) when a write crosses `RLIMIT_FSIZE`; ignored, that write fails with EFBIG
/// instead, and the recording stops as on a full disk while the robot keeps running. Nothing in
/// hexd relies on the signal.
#[cfg(unix)]
pub fn ignore_file_size_signal() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // SAFETY: setting a signal's disposition to SIG_IGN installs no handler code; it is
        // async-signal-safe and has no precondition.
        let prev = unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) };
        if prev == libc::SIG_ERR {
            tracing::warn!(
                "cannot ignore SIGXFSZ: {}; a file-size limit would end the process",
                std::io::Error::last_os_error()
            );
        }
    });
}

#[cfg(not(unix))]
pub fn ignore_file_size_signal() {}

/// `hexd-<unix seconds>.mcap`.
fn default_name() -> String {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    format!("hexd-{t}.mcap")
}

/// Nanoseconds since the Unix epoch now (the time base of a `serve` recording).
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// The control thread's view of a [`Recorder`]: the current tap, refreshed only when the
/// generation changed, through `try_lock` (a start or stop in progress delays the switch by a
/// cycle; the loop never waits).
pub struct TapFollower {
    recorder: Arc<Recorder>,
    seen: u64,
    tap: Option<RecordTap>,
    fresh: bool,
}

impl TapFollower {
    /// The tap to use this cycle, if recording.
    pub fn tap(&mut self) -> Option<&RecordTap> {
        let g = self.recorder.generation.load(Ordering::SeqCst);
        if g != self.seen
            && let Ok(cur) = self.recorder.current.try_lock()
        {
            self.tap = cur.clone();
            self.seen = g;
            self.fresh = self.tap.is_some();
        }
        self.tap.as_ref()
    }

    /// True once after the tap changed to a new recording (the caller resets what it tracks).
    pub fn take_new_session(&mut self) -> bool {
        std::mem::take(&mut self.fresh)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hexd-record-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn cycle(t: f64) -> Record {
        let legs = std::array::from_fn(|k| LegObservation {
            index: k,
            angle_rad: 0.1 * k as f64,
            freshness: "fresh",
            temp_source: "model",
            online: true,
            ..Default::default()
        });
        Record::Cycle(Box::new(Cycle {
            observation: Observation { time_s: t, legs },
            targets: Targets {
                time_s: t,
                state: "active",
                behavior: "stand",
                armed: true,
                paused: false,
                walk_speed: 0.0,
                walk_turn: 0.0,
                legs: std::array::from_fn(|k| LegTarget {
                    index: k,
                    angle_rad: -0.2,
                    velocity_rad_s: 0.0,
                }),
            },
            telemetry: Telemetry {
                time_s: t,
                copper_loss_w: 3.5,
                copper_loss_w_avg: 3.4,
                electrical_w: 10.0,
                bus_voltage_v: 24.0,
                bus_current_a: 0.4,
                energy_j: t * 10.0,
                copper_energy_j: t * 3.5,
                cycle_time_us: 20.0,
                legs: std::array::from_fn(|k| LegPower {
                    index: k,
                    ..Default::default()
                }),
            },
            imu: Some(ImuRecord {
                time_s: t,
                source: "sim".into(),
                freshness: "fresh",
                age_s: Some(0.01),
                roll_rad: Some(0.02),
                pitch_rad: Some(-0.1),
                yaw_rad: Some(0.0),
                roll_rate_rad_s: 0.0,
                pitch_rate_rad_s: 0.5,
                tilt_clock_factor: 1.0,
            }),
        }))
    }

    /// Everything written comes back through the `mcap` crate's reader: channels, schemas,
    /// encodings, counts, times and contents.
    #[test]
    fn round_trip_through_the_mcap_reader() {
        let d = tmp("rt");
        let path = d.join("rt.mcap");
        let base = 1_700_000_000_000_000_000;
        let s = Session::create(&path, 64, Overflow::Block, true, base, &BTreeMap::new()).unwrap();
        let tap = s.tap();
        for k in 0..10 {
            let t = k as f64 * 0.005;
            assert!(tap.send(cycle(t)));
            assert!(tap.send(Record::CanFrames {
                time_s: t,
                frames: vec![
                    RawFrame::new(0x009, &[1, 2, 3, 4, 5, 6, 7, 8], false),
                    RawFrame::new(0x00C, &[9], true),
                ],
            }));
        }
        assert!(tap.send(Record::Command(Box::new(CommandRecord {
            time_s: 0.02,
            source: "http",
            command: "arm",
            args: serde_json::json!({"armed": true}),
            accepted: false,
            refusal: Some("denied"),
            reason: Some("legs offline".into()),
        }))));
        assert!(tap.send(Record::Event(Box::new(EventRecord {
            time_s: 1.5,
            id: 7,
            severity: "warning",
            text: "over temperature".into(),
        }))));
        let st = s.finish().unwrap();
        assert_eq!(st.messages, 10 * 4 + 20 + 2, "four per cycle with the IMU");
        assert_eq!(st.dropped, 0);
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(st.bytes, bytes.len() as u64);

        let mut per_topic: BTreeMap<String, Vec<(u64, serde_json::Value)>> = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "jsonschema");
            assert_eq!(m.channel.message_encoding, "json");
            // The schema is valid JSON and names itself.
            let sj: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
            assert_eq!(sj["title"], schema.name.as_str());
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            per_topic
                .entry(m.channel.topic.clone())
                .or_default()
                .push((m.log_time, v));
        }
        assert_eq!(per_topic[TOPIC_OBSERVATION].len(), 10);
        assert_eq!(per_topic[TOPIC_TARGETS].len(), 10);
        assert_eq!(per_topic[TOPIC_TELEMETRY].len(), 10);
        assert_eq!(per_topic[TOPIC_CAN].len(), 20);
        assert_eq!(per_topic[TOPIC_IMU].len(), 10);
        assert_eq!(per_topic[TOPIC_IMU][0].1["pitch_rad"], -0.1);
        assert_eq!(per_topic[TOPIC_IMU][0].1["freshness"], "fresh");
        let obs = &per_topic[TOPIC_OBSERVATION];
        for w in obs.windows(2) {
            assert!(w[1].0 > w[0].0, "times increase");
        }
        assert_eq!(obs[0].0, base);
        assert_eq!(obs[3].0, base + 15_000_000);
        assert_eq!(obs[3].1["legs"][2]["angle_rad"], 0.2);
        assert_eq!(obs[3].1["legs"][2]["freshness"], "fresh");
        let can = &per_topic[TOPIC_CAN];
        assert_eq!(
            can[0].1["data"],
            serde_json::json!([1, 2, 3, 4, 5, 6, 7, 8])
        );
        assert_eq!(can[0].1["direction"], "rx");
        assert_eq!(can[1].1["node_id"], 0);
        assert_eq!(can[1].1["cmd_id"], 0x0C);
        assert_eq!(can[1].1["dlc"], 1);
        assert_eq!(can[1].1["direction"], "tx");
        let cmd = &per_topic[TOPIC_COMMAND][0].1;
        assert_eq!(cmd["command"], "arm");
        assert_eq!(cmd["accepted"], false);
        assert_eq!(cmd["reason"], "legs offline");
        let (t, log) = &per_topic[TOPIC_EVENTS][0];
        assert_eq!(*t, base + 1_500_000_000);
        assert_eq!(log["level"], 3);
        assert_eq!(log["message"], "over temperature");
        assert_eq!(log["timestamp"]["sec"], base / 1_000_000_000 + 1);
        assert_eq!(log["timestamp"]["nsec"], 500_000_000);
        // The summary counts what was written.
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let stats = summary.stats.unwrap();
        assert_eq!(stats.message_count, st.messages);
        assert_eq!(stats.channel_count, 7);
        let _ = std::fs::remove_dir_all(d);
    }

    /// A writer that cannot keep up never blocks the sender: the surplus is counted.
    #[test]
    fn a_full_queue_drops_and_counts() {
        let d = tmp("drop");
        let path = d.join("drop.mcap");
        let s = Session::create(&path, 4, Overflow::Drop, true, 0, &BTreeMap::new()).unwrap();
        let tap = s.tap();
        let t0 = Instant::now();
        let mut sent = 0u64;
        for k in 0..5000 {
            if tap.send(cycle(k as f64 * 0.001)) {
                sent += 1;
            }
        }
        assert!(t0.elapsed() < Duration::from_secs(2), "never waits");
        let st = s.finish().unwrap();
        assert!(st.dropped > 0);
        assert_eq!(st.dropped + sent, 5000);
        assert_eq!(st.messages, 4 * sent);
        let _ = std::fs::remove_dir_all(d);
    }

    #[test]
    fn names_a_peer_may_choose() {
        for ok in ["run.mcap", "walk-2026_12.16.mcap", "a.mcap"] {
            assert!(check_file_name(ok).is_ok(), "{ok}");
        }
        for bad in [
            "",
            ".mcap",
            ".hidden.mcap",
            "../x.mcap",
            "a/b.mcap",
            "/tmp/x.mcap",
            "x.txt",
            "x.mcap\0",
            "sp ace.mcap",
            "é.mcap",
        ] {
            assert!(
                matches!(check_file_name(bad), Err(RecordError::InvalidName(_))),
                "{bad:?}"
            );
        }
        assert!(check_file_name(&format!("{}.mcap", "a".repeat(124))).is_err());
    }

    /// Start/stop through the switch; the follower sees each change; refusals name the reason.
    #[test]
    fn recorder_start_stop_and_refusals() {
        let d = tmp("rec");
        let cfg = RecordConfig {
            dir: d.display().to_string(),
            ..RecordConfig::default()
        };
        let r = Recorder::new(&cfg, 0, Overflow::Drop);
        let mut f = r.follower();
        assert!(f.tap().is_none());
        assert!(matches!(r.stop(), Err(RecordError::NotRecording)));
        assert!(matches!(
            r.start_named(Some("../evil.mcap")),
            Err(RecordError::InvalidName(_))
        ));
        let st = r.start_named(Some("one.mcap")).unwrap();
        assert!(st.recording);
        assert!(matches!(
            r.start_named(Some("two.mcap")),
            Err(RecordError::AlreadyRecording(_))
        ));
        let tap = f.tap().expect("follower sees the start").clone();
        assert!(f.take_new_session());
        assert!(!f.take_new_session());
        assert!(tap.send(cycle(0.0)));
        let done = r.stop().unwrap();
        assert!(!done.recording);
        assert_eq!(done.messages, 4);
        assert!(f.tap().is_none(), "follower sees the stop");
        assert_eq!(r.status(), done);
        // Never overwrites.
        assert!(matches!(
            r.start_named(Some("one.mcap")),
            Err(RecordError::Exists(_))
        ));
        // Without a directory a peer cannot start one.
        let r2 = Recorder::new(&RecordConfig::default(), 0, Overflow::Drop);
        assert!(matches!(
            r2.start_named(None),
            Err(RecordError::NoDirectory)
        ));
        let _ = std::fs::remove_dir_all(d);
    }

    /// The file as a crash leaves it: the writer closes and syncs a chunk every second, so a
    /// copy taken while it runs (plus a torn tail, as a power cut mid-write leaves) is a valid
    /// prefix; `recover` turns it into a finished file the readers open, summary included.
    #[test]
    fn an_unfinished_recording_is_recovered_up_to_its_last_chunk() {
        let d = tmp("recover");
        let path = d.join("live.mcap");
        let meta = BTreeMap::from([("run".to_string(), "crash".to_string())]);
        let s = Session::create(&path, 4096, Overflow::Block, false, 0, &meta).unwrap();
        let tap = s.tap();
        let mut k = 0u64;
        let t0 = Instant::now();
        // More than one flush period of cycles, the writer keeping up.
        while t0.elapsed() < FLUSH_EVERY + Duration::from_millis(300) {
            assert!(tap.send(cycle(k as f64 * 0.002)));
            k += 1;
            std::thread::sleep(Duration::from_micros(500));
        }
        std::thread::sleep(POLL * 3);
        let mut crashed = std::fs::read(&path).unwrap();
        assert!(
            mcap::Summary::read(&crashed).is_err()
                || mcap::Summary::read(&crashed).unwrap().is_none(),
            "an open recording has no summary yet"
        );
        // A torn last record: a few bytes of a chunk header.
        crashed.extend_from_slice(&[0x06, 0xff, 0xff, 0x00]);
        let torn = d.join("torn.mcap");
        std::fs::write(&torn, &crashed).unwrap();
        drop(s);

        let out = d.join("recovered.mcap");
        let r = recover(&torn, &out).unwrap();
        assert!(!r.input_complete);
        assert!(r.stopped_at.is_some(), "{r:?}");
        assert_eq!(r.metadata, 1);
        assert!(r.messages > 0, "{r:?}");
        let bytes = std::fs::read(&out).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        assert_eq!(summary.stats.unwrap().message_count, r.messages);
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(msgs.len() as u64, r.messages);
        // Everything but the last second or so: the writer flushed at least once after 1 s.
        let last_s = msgs.iter().map(|m| m.log_time).max().unwrap() as f64 * 1e-9;
        let sent_s = (k - 1) as f64 * 0.002;
        assert!(
            last_s > 0.0 && sent_s - last_s < 2.0,
            "{last_s} of {sent_s}"
        );
        // Never overwrites; a finished file comes through whole.
        assert!(matches!(recover(&torn, &out), Err(RecordError::Exists(_))));
        let again = recover(&out, &d.join("again.mcap")).unwrap();
        assert!(again.input_complete);
        assert_eq!(again.messages, r.messages);
        let _ = std::fs::remove_dir_all(d);
    }

    /// A write error (here an injected ENOSPC) stops the writer: the error is kept in the status,
    /// reported once through the tap, the sender never waits, and the file keeps its chunks.
    #[test]
    fn a_write_error_stops_the_writer_and_is_reported_once() {
        let d = tmp("enospc");
        let cfg = RecordConfig {
            dir: d.display().to_string(),
            ..RecordConfig::default()
        };
        let r = Recorder::new(&cfg, 0, Overflow::Drop);
        let mut f = r.follower();
        r.start_named(Some("full.mcap")).unwrap();
        let tap = f.tap().unwrap().clone();
        assert!(tap.take_failure().is_none());
        assert!(r.inject_write_error(libc::ENOSPC));
        let t0 = Instant::now();
        let mut why = None;
        let mut k = 0;
        while why.is_none() && t0.elapsed() < Duration::from_secs(10) {
            tap.send(cycle(k as f64 * 0.002));
            k += 1;
            why = tap.take_failure();
            std::thread::sleep(Duration::from_millis(1));
        }
        let why = why.expect("the failure is reported");
        assert!(why.contains("No space left on device"), "{why}");
        assert!(tap.take_failure().is_none(), "once");
        let st = r.status();
        assert!(!st.recording);
        assert!(st.error.unwrap().contains("No space left"));
        // The failed session is retired by the next start, which works again.
        r.start_named(Some("next.mcap")).unwrap();
        assert!(r.status().recording);
        r.stop().unwrap();
        let _ = std::fs::remove_dir_all(d);
    }

    #[test]
    fn record_dir_must_take_files() {
        let d = tmp("dircheck");
        assert_eq!(check_dir(""), Ok(()));
        assert_eq!(check_dir(&d.display().to_string()), Ok(()));
        assert_eq!(check_dir(&d.join("not/yet").display().to_string()), Ok(()));
        let file = d.join("f");
        std::fs::write(&file, b"x").unwrap();
        assert!(
            check_dir(&file.display().to_string())
                .unwrap_err()
                .contains("not a folder")
        );
        let e = check_dir("/proc").unwrap_err();
        assert!(e.contains("cannot create files in /proc"), "{e}");
        let _ = std::fs::remove_dir_all(d);
    }

    #[test]
    fn log_times_are_checked() {
        assert_eq!(log_time_ns(5, 1.0), Some(1_000_000_005));
        assert_eq!(log_time_ns(0, -1.0), None);
        assert_eq!(log_time_ns(0, f64::NAN), None);
        assert_eq!(log_time_ns(u64::MAX, 1.0), None);
    }
}
