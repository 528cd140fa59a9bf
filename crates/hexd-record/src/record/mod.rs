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
//!
//! Where things are: `schema` the topics and their JSON schemas, `records` what the control
//! thread hands over, `tap` its side of the channel, `writer` the writer thread and the
//! [`Session`], `recorder` the switch and its follower, `recover` the recovery of an unfinished
//! file; this module the errors and the checks `serve` and `check-config` run.

use std::fs::File;
use std::path::Path;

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

mod recorder;
mod records;
mod recover;
mod schema;
mod tap;
mod writer;

pub use recorder::{Recorder, TapFollower, check_file_name, unix_now_ns};
pub use records::{
    CommandRecord, Cycle, EventRecord, ImuRecord, LegObservation, LegPower, LegTarget, Observation,
    RawFrame, Record, Targets, Telemetry,
};
pub use recover::{Recovered, recover};
pub use schema::{
    CHANNELS, TOPIC_CAN, TOPIC_COMMAND, TOPIC_EVENTS, TOPIC_IMU, TOPIC_OBSERVATION, TOPIC_TARGETS,
    TOPIC_TELEMETRY,
};
pub use tap::{Overflow, RecordTap, Stats};
pub use writer::{CHUNK_BYTES, FLUSH_EVERY, RecordingStatus, Session, log_time_ns};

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

#[cfg(test)]
mod tests;
