//! Runs a [`SimRobot`] in real time on its own thread: fixed simulated steps (1 ms by default),
//! each started at its wall-clock deadline, for `serve --sim` and `hexd sim-drive`.
//!
//! The thread sleeps to absolute deadlines (start + n·step), so sleep jitter does not accumulate.
//! If it falls more than [`MAX_LAG`] behind (a stalled machine), it stops trying to catch up,
//! restarts its deadlines from now and counts a lag event: simulated time then runs slower than
//! wall time for that moment instead of racing through a burst of steps.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::faults::FaultRequest;
use super::robot::SimRobot;

/// Default simulated step per wake-up.
pub const DEFAULT_STEP: Duration = Duration::from_millis(1);
/// Largest lag behind the wall clock that is caught up by running steps back to back.
pub const MAX_LAG: Duration = Duration::from_millis(100);

/// A question for the simulation thread: runs between two steps with the robot borrowed.
type Query = Box<dyn FnOnce(&SimRobot) + Send>;

/// What the other threads send the simulation thread.
enum Request {
    Fault(FaultRequest),
    Query(Query),
}

/// The simulator's ground truth that other threads read without waiting for the simulation:
/// written by the simulation thread after every step, read lock-free (each value is one atomic
/// word; a reader may see roll from one step and pitch from the next, which at 1 kHz is harmless
/// for an attitude report).
#[derive(Debug, Default)]
pub struct SimTruth {
    time_s: AtomicU64,
    rpy_rad: [AtomicU64; 3],
}

impl SimTruth {
    fn publish(&self, robot: &SimRobot) {
        self.time_s
            .store(robot.time_s().to_bits(), Ordering::Relaxed);
        for (cell, v) in self.rpy_rad.iter().zip(robot.body_rpy_rad()) {
            cell.store(v.to_bits(), Ordering::Relaxed);
        }
    }

    /// Simulated time of the last step, s.
    pub fn time_s(&self) -> f64 {
        f64::from_bits(self.time_s.load(Ordering::Relaxed))
    }

    /// Body roll, pitch, yaw of the last step, rad (the plant's convention).
    pub fn body_rpy_rad(&self) -> [f64; 3] {
        std::array::from_fn(|i| f64::from_bits(self.rpy_rad[i].load(Ordering::Relaxed)))
    }
}

/// The simulation thread has stopped: the request was not delivered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the simulator is not running")]
pub struct SimStopped;

/// A [`SimRobot`] running in real time on a thread that owns it. Other threads reach it only
/// through a command channel (faults, queries) and read its truth from [`SimTruth`]; nothing
/// locks the robot, so no caller ever waits for a plant step. Dropping it stops and joins the
/// thread.
pub struct RealtimeSim {
    requests: mpsc::Sender<Request>,
    truth: Arc<SimTruth>,
    stop: Arc<AtomicBool>,
    lag_events: Arc<AtomicU64>,
    /// The robot's buses by name (`FaultRequest::BusDown` takes the index).
    bus_names: Vec<String>,
    thread: Option<JoinHandle<()>>,
}

impl RealtimeSim {
    /// Start running `robot` in real time with [`DEFAULT_STEP`] (or its plant step if longer).
    pub fn spawn(robot: SimRobot) -> RealtimeSim {
        let step = Duration::try_from_secs_f64(robot.plant_dt_s())
            .unwrap_or(DEFAULT_STEP)
            .max(DEFAULT_STEP);
        RealtimeSim::spawn_with_step(robot, step)
    }

    /// Start with a given simulated step per wake-up.
    pub fn spawn_with_step(robot: SimRobot, step: Duration) -> RealtimeSim {
        let (requests, rx) = mpsc::channel();
        let bus_names = robot.bus_names().to_vec();
        let truth = Arc::new(SimTruth::default());
        truth.publish(&robot);
        let stop = Arc::new(AtomicBool::new(false));
        let lag_events = Arc::new(AtomicU64::new(0));
        let thread = {
            let truth = Arc::clone(&truth);
            let stop = Arc::clone(&stop);
            let lag_events = Arc::clone(&lag_events);
            let spawned = std::thread::Builder::new()
                .name("sim-realtime".into())
                .spawn(move || run(robot, &rx, &truth, &stop, &lag_events, step));
            match spawned {
                Ok(t) => Some(t),
                Err(e) => {
                    tracing::error!("cannot start the simulation thread: {e}");
                    None
                }
            }
        };
        RealtimeSim {
            requests,
            bus_names,
            truth,
            stop,
            lag_events,
            thread,
        }
    }

    /// Inject a fault; it lands before the next plant step.
    pub fn inject(&self, fault: FaultRequest) -> Result<(), SimStopped> {
        self.requests
            .send(Request::Fault(fault))
            .map_err(|_| SimStopped)
    }

    /// Ask the simulation thread a question and wait up to `timeout` for the answer (blocking:
    /// for tests and tools, never for the control thread or an async handler).
    pub fn query<R: Send + 'static>(
        &self,
        timeout: Duration,
        f: impl FnOnce(&SimRobot) -> R + Send + 'static,
    ) -> Result<R, SimStopped> {
        let (tx, rx) = mpsc::sync_channel(1);
        self.requests
            .send(Request::Query(Box::new(move |r| {
                let _ = tx.send(f(r));
            })))
            .map_err(|_| SimStopped)?;
        rx.recv_timeout(timeout).map_err(|_| SimStopped)
    }

    /// The lock-free ground truth (attitude, time).
    pub fn truth(&self) -> Arc<SimTruth> {
        Arc::clone(&self.truth)
    }

    /// Times the thread fell more than [`MAX_LAG`] behind and restarted its deadlines.
    pub fn lag_events(&self) -> u64 {
        self.lag_events.load(Ordering::Relaxed)
    }

    /// The simulated buses by name, in `Config::buses()` order.
    pub fn bus_names(&self) -> &[String] {
        &self.bus_names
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

fn run(
    mut robot: SimRobot,
    requests: &mpsc::Receiver<Request>,
    truth: &SimTruth,
    stop: &AtomicBool,
    lag_events: &AtomicU64,
    step: Duration,
) {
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
        while let Ok(req) = requests.try_recv() {
            match req {
                Request::Fault(f) => robot.apply_fault(f),
                Request::Query(q) => q(&robot),
            }
        }
        robot.step(step_s);
        truth.publish(&robot);
        next += step;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A test's config, validated as every constructor requires.
    fn valid(cfg: &Config) -> ValidConfig {
        ValidConfig::new(cfg.clone()).expect("valid test config")
    }
    use hexd_core::config::{Config, ValidConfig};
    use hexd_drive::drive::codec::{self, Message};
    use hexd_drive::drive::loopback::LoopbackBus;

    #[test]
    fn runs_in_real_time_serves_the_bus_and_stops() {
        let cfg = Config::default();
        let bus = LoopbackBus::new();
        let host = bus.attach();
        let sim = RealtimeSim::spawn(SimRobot::new(&valid(&cfg), &bus).unwrap());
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
        let handled = || sim.query(Duration::from_secs(5), |r| r.stats().rx_handled);
        while handled() == Ok(0) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(handled(), Ok(1));
        assert!(sim.truth().time_s() > 0.0);
        sim.inject(FaultRequest::Offline {
            leg: 2,
            offline: true,
        })
        .unwrap();
        let offline = sim.query(Duration::from_secs(5), |r| {
            r.axes()
                .iter()
                .enumerate()
                .filter(|(i, _)| r.is_offline(*i))
                .count()
        });
        assert_eq!(offline, Ok(1));
        let truth = sim.truth();
        sim.stop();
        let t_stop = truth.time_s();
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(truth.time_s(), t_stop, "no step after stop");
        // Stopped: the robot is gone with the thread, nothing more on the bus after a drain.
        while host.try_recv().is_some() {}
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(host.try_recv(), None);
    }
}
