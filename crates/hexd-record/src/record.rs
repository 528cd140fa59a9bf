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
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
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
        RecordError::Mcap(e.to_string())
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
}

// ---- the writer ---------------------------------------------------------------------------------

/// A `Write + Seek` that keeps the file's length in [`Stats::bytes`].
struct Counting<W> {
    inner: W,
    pos: u64,
    len: u64,
    stats: Arc<Stats>,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        if self.pos > self.len {
            self.len = self.pos;
            self.stats.bytes.store(self.len, Ordering::Relaxed);
        }
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Seek> Seek for Counting<W> {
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
    w: mcap::Writer<Counting<BufWriter<File>>>,
    channels: [u16; 7],
    sequence: [u32; 7],
    base_ns: u64,
    stats: Arc<Stats>,
    buf: Vec<u8>,
    /// Messages whose time could not be a log time (counted with the drops).
    last_flush: Instant,
}

/// Flush a chunk to the disk this often, so a crash loses at most this much.
const FLUSH_EVERY: Duration = Duration::from_secs(1);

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
            // Smaller chunks: each compression is a shorter burst.
            .chunk_size(Some(256 * 1024))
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
        if let Ok(mut g) = stats.error.lock() {
            *g = Some(e.to_string());
        }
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
        if let Some(s) = self.lock_session().as_ref() {
            return Err(RecordError::AlreadyRecording(s.path.display().to_string()));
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

    #[test]
    fn log_times_are_checked() {
        assert_eq!(log_time_ns(5, 1.0), Some(1_000_000_005));
        assert_eq!(log_time_ns(0, -1.0), None);
        assert_eq!(log_time_ns(0, f64::NAN), None);
        assert_eq!(log_time_ns(u64::MAX, 1.0), None);
    }
}
