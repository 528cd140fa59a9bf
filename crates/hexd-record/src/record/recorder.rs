//! The shared start/stop switch ([`Recorder`]), the names a peer may choose, and the control
//! thread's lock-free view of it ([`TapFollower`]).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use hexd_core::config::RecordConfig;

use super::{Overflow, RecordError, RecordTap, RecordingStatus, Session};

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
