//! The writer thread: records to JSON and into MCAP chunks on a file that counts its bytes,
//! syncs each flush and fails on demand, and the [`Session`] that owns one recording.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::{CHANNELS, Overflow, Record, RecordError, RecordTap, Stats, ignore_file_size_signal};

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
pub(super) const POLL: Duration = Duration::from_millis(20);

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
    pub(super) path: PathBuf,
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
    pub(super) fn writer_stopped(&self) -> bool {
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
