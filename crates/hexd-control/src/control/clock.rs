//! Time for the control loop, injected so the same runner works on the wall clock and in tests.
//!
//! The controller itself never reads a clock (it is handed `now_s`); only the runner does,
//! through this trait.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A monotonic clock in seconds since some origin, able to sleep to an absolute time.
pub trait Clock: Send {
    fn now_s(&self) -> f64;
    /// Block until `now_s() >= deadline_s` (returns at once if it already is).
    fn sleep_until(&self, deadline_s: f64);
}

/// The monotonic wall clock (`Instant`), origin at creation.
#[derive(Debug, Clone, Copy)]
pub struct RealClock {
    origin: Instant,
}

impl RealClock {
    pub fn new() -> RealClock {
        RealClock {
            origin: Instant::now(),
        }
    }
}

impl Default for RealClock {
    fn default() -> Self {
        RealClock::new()
    }
}

impl Clock for RealClock {
    fn now_s(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }

    fn sleep_until(&self, deadline_s: f64) {
        let now = self.now_s();
        if deadline_s > now {
            std::thread::sleep(Duration::from_secs_f64(deadline_s - now));
        }
    }
}

/// A clock that jumps: sleeping sets the time to the deadline at once (runner tests). Clones
/// share the time, so a test can also advance it (e.g. to fake a late cycle).
#[derive(Debug, Clone, Default)]
pub struct SteppedClock {
    bits: Arc<AtomicU64>,
}

impl SteppedClock {
    pub fn new() -> SteppedClock {
        SteppedClock::default()
    }

    pub fn set(&self, t_s: f64) {
        self.bits.store(t_s.to_bits(), Ordering::SeqCst);
    }

    pub fn advance(&self, dt_s: f64) {
        self.set(self.now_s() + dt_s);
    }
}

impl Clock for SteppedClock {
    fn now_s(&self) -> f64 {
        f64::from_bits(self.bits.load(Ordering::SeqCst))
    }

    fn sleep_until(&self, deadline_s: f64) {
        if deadline_s > self.now_s() {
            self.set(deadline_s);
        }
        // Let other threads run, as a real sleep would.
        std::thread::yield_now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stepped_clock_jumps_to_deadlines() {
        let c = SteppedClock::new();
        assert_eq!(c.now_s(), 0.0);
        c.sleep_until(0.005);
        assert_eq!(c.now_s(), 0.005);
        c.sleep_until(0.001);
        assert_eq!(c.now_s(), 0.005, "never backwards");
        let c2 = c.clone();
        c2.advance(1.0);
        assert_eq!(c.now_s(), 1.005);
    }

    #[test]
    fn real_clock_is_monotonic() {
        let c = RealClock::new();
        let a = c.now_s();
        c.sleep_until(a + 0.001);
        assert!(c.now_s() >= a + 0.001);
    }
}
