//! The control thread's side: the bounded channel's sender, what to do when it is full, and
//! the counters both sides share.

use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::sync::{Arc, Mutex};

use super::Record;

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
    pub(super) failure_unreported: AtomicBool,
    /// Fault injection ([`Recorder::inject_write_error`]): the OS error number every further
    /// write fails with, 0 for none.
    pub(super) inject_os_error: AtomicI32,
}

/// The sending half the control loop holds. Cheap to clone.
#[derive(Debug, Clone)]
pub struct RecordTap {
    pub(super) tx: SyncSender<Record>,
    pub(super) stats: Arc<Stats>,
    pub(super) overflow: Overflow,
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
