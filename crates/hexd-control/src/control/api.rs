//! What crosses between the control loop and the operator links (HTTP, MAVLink).
//!
//! Commands go in on a bounded channel and each gets exactly one answer; the latest state comes
//! out as a [`Snapshot`] on a `watch` channel. Nothing else is shared (ARCHITECTURE.md §2). The
//! types are pure and live in [`hexd_core::control::api`] (the supervisor speaks them), re-exported
//! here; the channels are here.

pub use hexd_core::control::api::*;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{mpsc, oneshot, watch};

/// A command in flight with its reply channel.
#[derive(Debug)]
pub struct CommandRequest {
    pub command: Command,
    pub source: CommandSource,
    pub reply: Option<oneshot::Sender<CommandOutcome>>,
}

/// The operator links' handle to the loop: send a command and wait (bounded) for the answer.
#[derive(Debug, Clone)]
pub struct CommandSender {
    tx: mpsc::Sender<CommandRequest>,
    timeout: Duration,
}

impl CommandSender {
    pub fn new(tx: mpsc::Sender<CommandRequest>, timeout: Duration) -> CommandSender {
        CommandSender { tx, timeout }
    }

    /// Send and await the supervisor's answer; a full queue or a silent loop is `Unavailable`.
    pub async fn request(&self, command: Command, source: CommandSource) -> CommandOutcome {
        let (reply, rx) = oneshot::channel();
        let req = CommandRequest {
            command,
            source,
            reply: Some(reply),
        };
        let unavailable = |why: &str| Refusal {
            kind: RefusalKind::Unavailable,
            reason: why.to_string(),
        };
        match tokio::time::timeout(self.timeout, self.tx.send(req)).await {
            Ok(Ok(())) => {}
            Ok(Err(_)) => return Err(unavailable("control loop has stopped")),
            Err(_) => return Err(unavailable("control loop command queue is full")),
        }
        match tokio::time::timeout(self.timeout, rx).await {
            Ok(Ok(outcome)) => outcome,
            Ok(Err(_)) => Err(unavailable("control loop dropped the command")),
            Err(_) => Err(unavailable("control loop did not answer in time")),
        }
    }

    /// Fire and forget (informational commands such as [`Command::GcsLink`]); false if full.
    pub fn try_notify(&self, command: Command, source: CommandSource) -> bool {
        self.tx
            .try_send(CommandRequest {
                command,
                source,
                reply: None,
            })
            .is_ok()
    }
}

/// Receiving side of the snapshot stream.
pub type SnapshotReceiver = watch::Receiver<Arc<Snapshot>>;

/// What the app hands to each operator link.
#[derive(Debug, Clone)]
pub struct LinkHandle {
    pub commands: CommandSender,
    pub snapshots: SnapshotReceiver,
}
