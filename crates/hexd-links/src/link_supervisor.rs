//! Keeps the operator links (HTTP API, MAVLink endpoint) running.
//!
//! A link is a tokio task. If it panics or returns an error, the server must not go down with
//! it: the control thread keeps the robot safe on its own (a silent ground station is exactly
//! what its failsafe is for), the other link keeps serving, and this supervisor logs why the
//! task ended and starts it again after a backoff (so a link that fails at once does not spin).
//! Only shutdown ends a supervised link for good.

use std::fmt::Display;
use std::future::Future;
use std::time::{Duration, Instant};

use tokio::sync::watch;

/// Restart delays: the first restart waits `min`, each further one twice as long up to `max`;
/// a task that ran for `stable` before failing starts over at `min`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    pub min: Duration,
    pub max: Duration,
    pub stable: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        Backoff {
            min: Duration::from_millis(100),
            max: Duration::from_secs(5),
            stable: Duration::from_secs(30),
        }
    }
}

/// How one run of a link task ended (what the supervisor logs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkExit {
    /// Returned `Ok` although no shutdown was asked for.
    Returned,
    /// Returned an error.
    Failed(String),
    /// Panicked (or was cancelled).
    Panicked(String),
}

impl Display for LinkExit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LinkExit::Returned => write!(f, "stopped unexpectedly"),
            LinkExit::Failed(e) => write!(f, "failed: {e}"),
            LinkExit::Panicked(e) => write!(f, "panicked: {e}"),
        }
    }
}

/// Aborts the task it holds when dropped, so an aborted supervisor takes its link with it.
struct AbortOnDrop<T>(tokio::task::JoinHandle<T>);

impl<T> Drop for AbortOnDrop<T> {
    fn drop(&mut self) {
        self.0.abort();
    }
}

fn panic_text(e: tokio::task::JoinError) -> String {
    if e.is_cancelled() {
        return "cancelled".into();
    }
    let payload = e.into_panic();
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(non-string panic payload)".into()
    }
}

/// Resolves once shutdown is asked for (or its sender is gone); holds no guard across awaits.
async fn stopped(rx: &mut watch::Receiver<bool>) {
    let _ = rx.wait_for(|s| *s).await;
}

/// Run the link `name`: `start()` builds one run of it (it should end when `shutdown` turns
/// true, which it can watch itself). Every run that ends on its own is logged and followed by
/// a new one after the backoff; returns once `shutdown` is true (or its sender is gone) and
/// the current run has ended, with the list of unexpected exits (for tests and the final log).
pub async fn supervise<F, Fut, E>(
    name: &'static str,
    backoff: Backoff,
    mut shutdown: watch::Receiver<bool>,
    mut start: F,
) -> Vec<LinkExit>
where
    F: FnMut() -> Fut,
    Fut: Future<Output = Result<(), E>> + Send + 'static,
    E: Display + Send + 'static,
{
    let mut exits = Vec::new();
    let mut delay = backoff.min;
    loop {
        if *shutdown.borrow() {
            return exits;
        }
        let started = Instant::now();
        let mut task = AbortOnDrop(tokio::spawn(start()));
        let exit = tokio::select! {
            r = &mut task.0 => match r {
                Ok(Ok(())) => LinkExit::Returned,
                Ok(Err(e)) => LinkExit::Failed(e.to_string()),
                Err(e) => LinkExit::Panicked(panic_text(e)),
            },
            _ = stopped(&mut shutdown) => {
                // The run watches the same signal: let it finish (the caller bounds this).
                let _ = (&mut task.0).await;
                return exits;
            }
        };
        if *shutdown.borrow() {
            return exits;
        }
        if started.elapsed() >= backoff.stable {
            delay = backoff.min;
        }
        tracing::error!(
            link = name,
            "{name} {exit}; the control loop keeps the robot safe; restarting in {} ms",
            delay.as_millis()
        );
        exits.push(exit);
        tokio::select! {
            _ = tokio::time::sleep(delay) => {}
            _ = stopped(&mut shutdown) => return exits,
        }
        delay = (delay * 2).min(backoff.max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU32, Ordering};

    /// A run that panics, one that fails and one that returns are each restarted (the
    /// supervisor itself never panics); shutdown ends the healthy fourth run and the supervisor.
    #[tokio::test]
    async fn failed_and_panicked_runs_are_restarted_until_shutdown() {
        let runs = Arc::new(AtomicU32::new(0));
        let (stop_tx, stop_rx) = watch::channel(false);
        let backoff = Backoff {
            min: Duration::from_millis(5),
            max: Duration::from_millis(20),
            stable: Duration::from_secs(30),
        };
        let r = Arc::clone(&runs);
        let rx = stop_rx.clone();
        let sup = tokio::spawn(supervise("test link", backoff, stop_rx, move || {
            let n = r.fetch_add(1, Ordering::SeqCst);
            let mut rx = rx.clone();
            async move {
                match n {
                    0 => panic!("boom"),
                    1 => Err("bad socket".to_string()),
                    2 => Ok(()),
                    _ => {
                        let _ = rx.wait_for(|s| *s).await;
                        Ok(())
                    }
                }
            }
        }));
        let t0 = Instant::now();
        while runs.load(Ordering::SeqCst) < 4 && t0.elapsed() < Duration::from_secs(5) {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        assert_eq!(runs.load(Ordering::SeqCst), 4);
        // Backoff: 5 + 10 + 20 ms at least before the fourth run.
        assert!(
            t0.elapsed() >= Duration::from_millis(30),
            "{:?}",
            t0.elapsed()
        );
        stop_tx.send_replace(true);
        let exits = tokio::time::timeout(Duration::from_secs(5), sup)
            .await
            .expect("supervisor ends on shutdown")
            .expect("supervisor did not panic");
        assert_eq!(
            exits,
            vec![
                LinkExit::Panicked("boom".into()),
                LinkExit::Failed("bad socket".into()),
                LinkExit::Returned,
            ]
        );
        assert_eq!(runs.load(Ordering::SeqCst), 4, "no run after shutdown");
    }
}
