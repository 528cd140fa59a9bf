//! Which supervisor request runs next (pure; time is passed in).
//!
//! The endpoint runs supervisor requests on two workers, one request each at a time. Requests
//! wait in two lanes:
//! - the ground station's lane (`mavlink.gcs_system_id` and `mavlink.extra_gcs_system_ids`):
//!   first in first out, at most one of them in flight (a disarm never overtakes the same
//!   station's earlier arm), and it may use either worker, so it never waits for another peer's
//!   request, queued or in flight. Commands that make the robot safe ([`is_safety`]: disarm,
//!   emergency stop, pause, sit) are admitted up to [`SAFETY_LANE`], far above anything but
//!   the station flooding itself, others up to [`GCS_LANE`];
//! - everyone else's lane, served by one worker only: at most [`OTHERS_LANE`] requests and
//!   [`PER_PEER`] of one peer, so one peer's flood cannot starve the others, and each peer's
//!   commands are rate-limited ([`TokenBucket`], [`PEER_COMMAND_RATE_HZ`]).
//!
//! A refused request is answered at once with TEMPORARILY_REJECTED (by the endpoint).

use hexd_control::control::api::{BehaviorKind, Command};
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::time::Instant;

/// Requests waiting in the ground station's lane (besides safety commands).
pub const GCS_LANE: usize = 16;
/// Requests waiting in the ground station's lane when the new one makes the robot safe.
pub const SAFETY_LANE: usize = 64;
/// Requests waiting from all other peers together.
pub const OTHERS_LANE: usize = 32;
/// Requests waiting from one other peer.
pub const PER_PEER: usize = 4;
/// Commands per second one peer that is not the ground station may send (sustained).
pub const PEER_COMMAND_RATE_HZ: f64 = 20.0;
/// Commands such a peer may send at once.
pub const PEER_COMMAND_BURST: f64 = 20.0;

/// Commands that make the robot safe: from the ground station they never wait for others.
pub fn is_safety(c: &Command) -> bool {
    matches!(
        c,
        Command::Arm(false)
            | Command::Estop
            | Command::Pause
            | Command::SetBehavior(BehaviorKind::Sit)
    )
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lane {
    Gcs,
    Others,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Worker {
    /// Runs ground-station requests only.
    Priority,
    /// Runs everyone's (ground-station requests when the priority worker is busy).
    Normal,
}

/// Why a request was not queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    #[error("endpoint busy")]
    Full,
    #[error("too many requests from this peer")]
    PeerFull,
}

#[derive(Debug)]
pub struct Queue<J> {
    gcs: VecDeque<J>,
    others: VecDeque<(SocketAddr, J)>,
    gcs_in_flight: bool,
    busy: [Option<Lane>; 2],
}

impl<J> Default for Queue<J> {
    fn default() -> Self {
        Queue {
            gcs: VecDeque::new(),
            others: VecDeque::new(),
            gcs_in_flight: false,
            busy: [None, None],
        }
    }
}

fn slot(w: Worker) -> usize {
    match w {
        Worker::Priority => 0,
        Worker::Normal => 1,
    }
}

impl<J> Queue<J> {
    /// Queue a request from `peer`; `gcs` is whether it comes from the ground station.
    pub fn push(
        &mut self,
        peer: SocketAddr,
        gcs: bool,
        safety: bool,
        job: J,
    ) -> Result<(), (J, Refused)> {
        if gcs {
            let cap = if safety { SAFETY_LANE } else { GCS_LANE };
            if self.gcs.len() >= cap {
                return Err((job, Refused::Full));
            }
            self.gcs.push_back(job);
        } else {
            if self.others.len() >= OTHERS_LANE {
                return Err((job, Refused::Full));
            }
            if self.others.iter().filter(|(p, _)| *p == peer).count() >= PER_PEER {
                return Err((job, Refused::PeerFull));
            }
            self.others.push_back((peer, job));
        }
        Ok(())
    }

    /// The requests to start now, each with the worker it goes to (marked busy until
    /// [`Queue::finished`]).
    pub fn dispatch(&mut self) -> Vec<(Worker, Lane, J)> {
        let mut out = Vec::new();
        if !self.gcs_in_flight {
            let free = [Worker::Priority, Worker::Normal]
                .into_iter()
                .find(|w| self.busy[slot(*w)].is_none());
            if let Some(w) = free
                && let Some(j) = self.gcs.pop_front()
            {
                self.gcs_in_flight = true;
                self.busy[slot(w)] = Some(Lane::Gcs);
                out.push((w, Lane::Gcs, j));
            }
        }
        if self.busy[slot(Worker::Normal)].is_none()
            && let Some((_, j)) = self.others.pop_front()
        {
            self.busy[slot(Worker::Normal)] = Some(Lane::Others);
            out.push((Worker::Normal, Lane::Others, j));
        }
        out
    }

    /// `worker` answered its request.
    pub fn finished(&mut self, worker: Worker) {
        if self.busy[slot(worker)].take() == Some(Lane::Gcs) {
            self.gcs_in_flight = false;
        }
    }

    /// Requests waiting (not in flight).
    pub fn waiting(&self) -> usize {
        self.gcs.len() + self.others.len()
    }
}

/// A token bucket: `rate_hz` sustained, `burst` at once.
#[derive(Debug, Clone)]
pub struct TokenBucket {
    rate_hz: f64,
    burst: f64,
    tokens: f64,
    last: Option<Instant>,
}

impl TokenBucket {
    pub fn new(rate_hz: f64, burst: f64) -> TokenBucket {
        TokenBucket {
            rate_hz,
            burst,
            tokens: burst,
            last: None,
        }
    }

    /// Take one token if there is one.
    pub fn allow(&mut self, now: Instant) -> bool {
        if let Some(t) = self.last {
            let dt = now.saturating_duration_since(t).as_secs_f64();
            self.tokens = (self.tokens + dt * self.rate_hz).min(self.burst);
        }
        self.last = Some(now);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn peer(p: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], p))
    }

    /// Robustness finding: another station's 20 k/s DO_SET_MODE filled the one queue and the
    /// ground station's DISARM was TEMPORARILY_REJECTED. Its requests now have a lane of their
    /// own that never waits for another peer's, and a flooder gets PER_PEER places.
    #[test]
    fn the_ground_station_never_waits_for_other_peers() {
        let mut q: Queue<&str> = Queue::default();
        for _ in 0..100 {
            let _ = q.push(peer(2), false, false, "flood");
        }
        assert_eq!(q.waiting(), PER_PEER, "one peer holds PER_PEER places");
        assert_eq!(
            q.push(peer(2), false, false, "x"),
            Err(("x", Refused::PeerFull))
        );
        assert!(q.push(peer(3), false, false, "other peer").is_ok());
        // The flood's first request goes out on the normal worker...
        let d = q.dispatch();
        assert_eq!(d, vec![(Worker::Normal, Lane::Others, "flood")]);
        // ...and the ground station's disarm on the priority worker at once.
        q.push(peer(1), true, true, "disarm").unwrap();
        assert_eq!(q.dispatch(), vec![(Worker::Priority, Lane::Gcs, "disarm")]);
        // Its next command waits for its own disarm only, then takes whichever worker is free.
        q.push(peer(1), true, false, "arm").unwrap();
        assert!(
            q.dispatch().is_empty(),
            "one ground-station request at a time"
        );
        q.finished(Worker::Normal);
        q.finished(Worker::Priority);
        let d = q.dispatch();
        assert_eq!(
            d,
            vec![
                (Worker::Priority, Lane::Gcs, "arm"),
                (Worker::Normal, Lane::Others, "flood")
            ]
        );
        // The lane's bounds: safety commands far past the others.
        let mut q: Queue<u32> = Queue::default();
        for i in 0..GCS_LANE as u32 {
            q.push(peer(1), true, false, i).unwrap();
        }
        assert_eq!(q.push(peer(1), true, false, 99), Err((99, Refused::Full)));
        assert!(q.push(peer(1), true, true, 100).is_ok());
        for p in 0..100u16 {
            let _ = q.push(peer(100 + p), false, false, 7);
        }
        assert_eq!(q.waiting(), GCS_LANE + 1 + OTHERS_LANE);
    }

    #[test]
    fn safety_commands_and_the_bucket() {
        assert!(is_safety(&Command::Arm(false)) && is_safety(&Command::Estop));
        assert!(is_safety(&Command::Pause));
        assert!(is_safety(&Command::SetBehavior(BehaviorKind::Sit)));
        assert!(!is_safety(&Command::Arm(true)));
        assert!(!is_safety(&Command::SetBehavior(BehaviorKind::Walk)));
        let t0 = Instant::now();
        let mut b = TokenBucket::new(10.0, 5.0);
        assert_eq!((0..20).filter(|_| b.allow(t0)).count(), 5);
        assert!(b.allow(t0 + Duration::from_millis(100)));
        assert!(!b.allow(t0 + Duration::from_millis(100)));
        assert_eq!(
            (0..20)
                .filter(|_| b.allow(t0 + Duration::from_secs(60)))
                .count(),
            5,
            "never more than the burst"
        );
    }
}
