//! Runs a [`SimRobot`] in real time on its own thread: fixed simulated steps (1 ms by default),
//! each started at its wall-clock deadline, for `serve --sim` and `hexd sim-drive`.
//!
//! The thread sleeps to absolute deadlines (start + n·step), so sleep jitter does not accumulate.
//! If it falls more than [`MAX_LAG`] behind (a stalled machine), it stops trying to catch up,
//! restarts its deadlines from now and counts a lag event: simulated time then runs slower than
//! wall time for that moment instead of racing through a burst of steps.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::robot::SimRobot;

/// Default simulated step per wake-up.
pub const DEFAULT_STEP: Duration = Duration::from_millis(1);
/// Largest lag behind the wall clock that is caught up by running steps back to back.
pub const MAX_LAG: Duration = Duration::from_millis(100);

/// A [`SimRobot`] running in real time. Dropping it stops and joins the thread.
pub struct RealtimeSim {
    robot: Arc<Mutex<SimRobot>>,
    stop: Arc<AtomicBool>,
    lag_events: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
}

fn lock(m: &Mutex<SimRobot>) -> MutexGuard<'_, SimRobot> {
    // A panic inside `with_robot` must not take the simulator down with it.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl RealtimeSim {
    /// Start running `robot` in real time with [`DEFAULT_STEP`] (or its plant step if longer).
    pub fn spawn(robot: SimRobot) -> RealtimeSim {
        let step = Duration::from_secs_f64(robot.plant_dt_s()).max(DEFAULT_STEP);
        RealtimeSim::spawn_with_step(robot, step)
    }

    /// Start with a given simulated step per wake-up.
    pub fn spawn_with_step(robot: SimRobot, step: Duration) -> RealtimeSim {
        let robot = Arc::new(Mutex::new(robot));
        let stop = Arc::new(AtomicBool::new(false));
        let lag_events = Arc::new(AtomicU64::new(0));
        let thread = {
            let robot = Arc::clone(&robot);
            let stop = Arc::clone(&stop);
            let lag_events = Arc::clone(&lag_events);
            std::thread::Builder::new()
                .name("sim-realtime".into())
                .spawn(move || run(&robot, &stop, &lag_events, step))
                .ok()
        };
        RealtimeSim {
            robot,
            stop,
            lag_events,
            thread,
        }
    }

    /// Run `f` with the robot locked (the simulation waits meanwhile: keep it short).
    pub fn with_robot<R>(&self, f: impl FnOnce(&mut SimRobot) -> R) -> R {
        f(&mut lock(&self.robot))
    }

    /// Times the thread fell more than [`MAX_LAG`] behind and restarted its deadlines.
    pub fn lag_events(&self) -> u64 {
        self.lag_events.load(Ordering::Relaxed)
    }

    /// True while the simulation thread runs.
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stop the thread and wait for it.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for RealtimeSim {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn run(robot: &Mutex<SimRobot>, stop: &AtomicBool, lag_events: &AtomicU64, step: Duration) {
    let step_s = step.as_secs_f64();
    let mut next = Instant::now() + step;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
            continue;
        }
        if now - next > MAX_LAG {
            lag_events.fetch_add(1, Ordering::Relaxed);
            next = now;
        }
        lock(robot).step(step_s);
        next += step;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::drive::codec::{self, Message};
    use crate::sim::bus::SimBus;

    #[test]
    fn runs_in_real_time_serves_the_bus_and_stops() {
        let cfg = Config::default();
        let bus = SimBus::new();
        let host = bus.attach();
        let sim = RealtimeSim::spawn(SimRobot::new(&cfg, &bus).unwrap());
        assert!(sim.is_running());
        // Every node's heartbeat arrives within a bounded wait (10 Hz → ≤ 0.1 s of sim time).
        let mut seen = [false; 6];
        let deadline = Instant::now() + Duration::from_secs(10);
        while !seen.iter().all(|s| *s) && Instant::now() < deadline {
            if let Some(f) = host.recv_timeout(Duration::from_millis(100))
                && let Ok((n, Message::Heartbeat { .. })) = codec::decode(&f)
                && (n as usize) < 6
            {
                seen[n as usize] = true;
            }
        }
        assert!(seen.iter().all(|s| *s), "{seen:?}");
        // Commands reach it while it runs.
        host.send(codec::encode(
            3,
            &Message::SetAxisState { requested_state: 8 },
        ));
        let deadline = Instant::now() + Duration::from_secs(10);
        while sim.with_robot(|r| r.stats().rx_handled) == 0 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(sim.with_robot(|r| r.stats().rx_handled), 1);
        let t0 = sim.with_robot(|r| r.time_s());
        assert!(t0 > 0.0);
        sim.stop();
        // Stopped: the robot is gone with the thread, nothing more on the bus after a drain.
        while host.try_recv().is_some() {}
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(host.try_recv(), None);
    }
}
