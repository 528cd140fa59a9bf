//! Telemetry stream schedule (pure; time is passed in): which message ids are due, at which
//! interval, as changed by SET_MESSAGE_INTERVAL.

use ::mavlink::MessageData;
use ::mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, BATTERY_STATUS_DATA, ESC_INFO_DATA, ESC_STATUS_DATA,
    ESC_TELEMETRY_1_TO_4_DATA, ESC_TELEMETRY_5_TO_8_DATA, HEARTBEAT_DATA, NAMED_VALUE_FLOAT_DATA,
    SYS_STATUS_DATA,
};
use std::time::{Duration, Instant};

/// Fastest interval a ground station may ask for (100 Hz); faster requests are clamped.
pub const MIN_INTERVAL: Duration = Duration::from_millis(10);

/// Slowest interval a ground station may ask for; slower requests are clamped. MESSAGE_INTERVAL
/// reports the interval as i32 µs, so ~35 min is the most it can say; an hour-scale stream is
/// as good as disabled anyway. The bound also keeps every `Instant + interval` far from
/// overflow whatever number a peer sends (an unauthenticated 1e25 µs used to panic there).
pub const MAX_INTERVAL: Duration = Duration::from_secs(2000);

/// The streamed messages and their default rates (`api/mavlink.md` "Streams").
pub const DEFAULT_STREAMS: &[(u32, &str, f64)] = &[
    (HEARTBEAT_DATA::ID, "HEARTBEAT", 1.0),
    (SYS_STATUS_DATA::ID, "SYS_STATUS", 1.0),
    (BATTERY_STATUS_DATA::ID, "BATTERY_STATUS", 1.0),
    (ESC_TELEMETRY_1_TO_4_DATA::ID, "ESC_TELEMETRY_1_TO_4", 2.0),
    (ESC_TELEMETRY_5_TO_8_DATA::ID, "ESC_TELEMETRY_5_TO_8", 2.0),
    (ESC_STATUS_DATA::ID, "ESC_STATUS", 10.0),
    (ESC_INFO_DATA::ID, "ESC_INFO", 1.0),
    (ATTITUDE_DATA::ID, "ATTITUDE", 10.0),
    (ATTITUDE_QUATERNION_DATA::ID, "ATTITUDE_QUATERNION", 10.0),
    (NAMED_VALUE_FLOAT_DATA::ID, "NAMED_VALUE_FLOAT", 2.0),
];

#[derive(Debug, Clone)]
struct Entry {
    msg_id: u32,
    default: Duration,
    /// `None` = disabled.
    interval: Option<Duration>,
    next_due: Instant,
}

#[derive(Debug, Clone)]
pub struct Streams {
    entries: Vec<Entry>,
}

/// Why SET_MESSAGE_INTERVAL was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntervalError {
    #[error("message {0} is not streamed")]
    NotStreamed(u32),
    #[error("bad interval {0} us")]
    BadInterval(f32),
}

impl Streams {
    /// All default streams, first send at `now` (so a new ground station sees everything at once).
    pub fn new(now: Instant) -> Streams {
        Streams {
            entries: DEFAULT_STREAMS
                .iter()
                .map(|&(msg_id, _, hz)| {
                    // Compile-time table of positive rates.
                    let d = Duration::try_from_secs_f64(1.0 / hz).unwrap_or(Duration::from_secs(1));
                    Entry {
                        msg_id,
                        default: d,
                        interval: Some(d),
                        next_due: now,
                    }
                })
                .collect(),
        }
    }

    pub fn is_streamed(&self, msg_id: u32) -> bool {
        self.entries.iter().any(|e| e.msg_id == msg_id)
    }

    /// Message ids due at `now`, in table order; each is rescheduled one interval later (or to
    /// `now + interval` after a stall, so a late tick does not cause a burst).
    pub fn due(&mut self, now: Instant) -> Vec<u32> {
        let mut out = Vec::new();
        for e in &mut self.entries {
            if let Some(iv) = e.interval
                && now >= e.next_due
            {
                out.push(e.msg_id);
                // Intervals are bounded by MAX_INTERVAL, so these sums cannot overflow in
                // practice; checked anyway so that no peer-chosen number can panic the link.
                let next = e.next_due.checked_add(iv).unwrap_or(now);
                e.next_due = if next <= now {
                    now.checked_add(iv).unwrap_or(now)
                } else {
                    next
                };
            }
        }
        out
    }

    /// Streamed and not disabled.
    pub fn is_enabled(&self, msg_id: u32) -> bool {
        self.entries
            .iter()
            .any(|e| e.msg_id == msg_id && e.interval.is_some())
    }

    /// Make `msg_id` due now (its rhythm restarts from `now`).
    pub fn reset(&mut self, msg_id: u32, now: Instant) {
        if let Some(e) = self.entries.iter_mut().find(|e| e.msg_id == msg_id) {
            e.next_due = now;
        }
    }

    /// Earliest time something is due (for the endpoint's sleep).
    pub fn next_due(&self) -> Option<Instant> {
        self.entries
            .iter()
            .filter(|e| e.interval.is_some())
            .map(|e| e.next_due)
            .min()
    }

    /// SET_MESSAGE_INTERVAL: −1 disables, 0 restores the default, > 0 is µs (clamped to
    /// [`MIN_INTERVAL`] ..= [`MAX_INTERVAL`]). The value comes from the network: every
    /// conversion is checked, none can panic.
    pub fn set_interval(
        &mut self,
        msg_id: u32,
        interval_us: f32,
        now: Instant,
    ) -> Result<(), IntervalError> {
        let e = self
            .entries
            .iter_mut()
            .find(|e| e.msg_id == msg_id)
            .ok_or(IntervalError::NotStreamed(msg_id))?;
        e.interval = if interval_us == -1.0 {
            None
        } else if interval_us == 0.0 {
            Some(e.default)
        } else if interval_us.is_finite() && interval_us > 0.0 {
            // `try_from` fails only above ~1.8e19 s; that is "slower than MAX_INTERVAL" too.
            let d =
                Duration::try_from_secs_f64(f64::from(interval_us) * 1e-6).unwrap_or(MAX_INTERVAL);
            Some(d.clamp(MIN_INTERVAL, MAX_INTERVAL))
        } else {
            return Err(IntervalError::BadInterval(interval_us));
        };
        e.next_due = now;
        Ok(())
    }

    /// MESSAGE_INTERVAL's answer: µs, −1 disabled, 0 not available.
    pub fn interval_us(&self, msg_id: u32) -> i32 {
        match self.entries.iter().find(|e| e.msg_id == msg_id) {
            Some(Entry {
                interval: Some(d), ..
            }) => d.as_micros().min(i32::MAX as u128) as i32,
            Some(_) => -1,
            None => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_and_intervals() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut s = Streams::new(t0);
        assert_eq!(s.due(t0).len(), DEFAULT_STREAMS.len(), "all at start");
        assert!(s.due(at(50)).is_empty());
        assert_eq!(
            s.due(at(100)),
            vec![
                ESC_STATUS_DATA::ID,
                ATTITUDE_DATA::ID,
                ATTITUDE_QUATERNION_DATA::ID
            ]
        );
        let mut heartbeats = 0;
        for ms in (110..=3000).step_by(10) {
            heartbeats += s
                .due(at(ms))
                .iter()
                .filter(|&&id| id == HEARTBEAT_DATA::ID)
                .count();
        }
        assert_eq!(heartbeats, 3, "1 Hz");
        assert_eq!(s.interval_us(HEARTBEAT_DATA::ID), 1_000_000);
        // Disable, set, restore.
        s.set_interval(ATTITUDE_DATA::ID, -1.0, at(3000)).unwrap();
        assert_eq!(s.interval_us(ATTITUDE_DATA::ID), -1);
        for ms in (3010..=4000).step_by(10) {
            assert!(!s.due(at(ms)).contains(&ATTITUDE_DATA::ID));
        }
        s.set_interval(SYS_STATUS_DATA::ID, 200_000.0, at(4000))
            .unwrap();
        let n: usize = (4000..5000)
            .step_by(10)
            .map(|ms| {
                s.due(at(ms))
                    .iter()
                    .filter(|&&id| id == SYS_STATUS_DATA::ID)
                    .count()
            })
            .sum();
        assert_eq!(n, 5, "5 Hz");
        s.set_interval(SYS_STATUS_DATA::ID, 1.0, at(5000)).unwrap();
        assert_eq!(s.interval_us(SYS_STATUS_DATA::ID), 10_000, "clamped");
        s.set_interval(SYS_STATUS_DATA::ID, 0.0, at(5000)).unwrap();
        assert_eq!(s.interval_us(SYS_STATUS_DATA::ID), 1_000_000, "default");
        assert_eq!(
            s.set_interval(12345, 0.0, t0),
            Err(IntervalError::NotStreamed(12345))
        );
        assert_eq!(
            s.set_interval(SYS_STATUS_DATA::ID, -3.0, t0),
            Err(IntervalError::BadInterval(-3.0))
        );
        assert_eq!(s.interval_us(12345), 0);
        assert!(s.next_due().is_some());
        // Huge intervals from a peer are clamped, never a panic (Duration or Instant overflow).
        for huge in [1e25_f32, 1e30, f32::MAX, 3.0e9] {
            s.set_interval(SYS_STATUS_DATA::ID, huge, at(5000)).unwrap();
            assert_eq!(
                s.interval_us(SYS_STATUS_DATA::ID),
                MAX_INTERVAL.as_micros() as i32
            );
            assert!(s.due(at(5000)).contains(&SYS_STATUS_DATA::ID));
            assert!(!s.due(at(6000)).contains(&SYS_STATUS_DATA::ID));
        }
        for bad in [f32::INFINITY, f32::NAN, -2.0] {
            assert!(s.set_interval(SYS_STATUS_DATA::ID, bad, t0).is_err());
        }
        s.set_interval(SYS_STATUS_DATA::ID, 0.0, at(5000)).unwrap();
        assert!(s.is_enabled(HEARTBEAT_DATA::ID));
        s.set_interval(HEARTBEAT_DATA::ID, -1.0, at(5000)).unwrap();
        assert!(!s.is_enabled(HEARTBEAT_DATA::ID));
        s.set_interval(HEARTBEAT_DATA::ID, 0.0, at(5000)).unwrap();
        s.due(at(5000));
        assert!(!s.due(at(5010)).contains(&HEARTBEAT_DATA::ID));
        s.reset(HEARTBEAT_DATA::ID, at(5010));
        assert!(s.due(at(5010)).contains(&HEARTBEAT_DATA::ID), "due at once");
    }
}
