//! An in-process CAN bus: every frame one port sends is delivered to every *other* port, in send
//! order, as on a real bus (a node does not receive its own frames; with several hosts attached,
//! each host also sees the others' commands).
//!
//! Pure data structure, no I/O: a `Mutex` around one bounded queue per port plus a `Condvar` so a
//! thread (e.g. the socketcand server) can wait for traffic with a bounded timeout. A port whose
//! reader falls behind loses its *oldest* frames (as a CAN controller's receive FIFO overruns) and
//! the loss is counted, so a slow reader never blocks the senders.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crate::drive::CanFrame;

/// Default receive-queue depth of a port, frames. At 1 Mbit/s a CAN bus carries at most about
/// 8 000 frames/s, so this holds half a second of a saturated bus.
pub const DEFAULT_PORT_CAPACITY: usize = 4096;

#[derive(Debug)]
struct PortQueue {
    id: u64,
    capacity: usize,
    queue: VecDeque<CanFrame>,
    overflow_drops: u64,
}

#[derive(Debug, Default)]
struct BusInner {
    next_id: u64,
    ports: Vec<PortQueue>,
    frames_sent: u64,
    /// The bus is down (a cut cable, a controller gone bus-off): frames sent are lost.
    down: bool,
    /// Frames lost because the bus was down.
    lost_while_down: u64,
    /// Threads blocked in [`LoopbackPort::recv_timeout`]. A sender wakes the condition variable
    /// only when one waits: std's `notify_all` is a futex system call every time, waiter or not,
    /// and the lockstep simulator sends a dozen frames per control cycle with nobody waiting.
    waiters: usize,
}

#[derive(Debug, Default)]
struct Shared {
    inner: Mutex<BusInner>,
    traffic: Condvar,
}

impl Shared {
    /// The bus state; a poisoned lock (a panicking holder) cannot leave the queues half-updated
    /// in a way that matters here, so keep going with the data.
    fn lock(&self) -> MutexGuard<'_, BusInner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A handle to one simulated CAN bus; cheap to clone, all clones are the same bus.
#[derive(Debug, Clone, Default)]
pub struct LoopbackBus {
    shared: Arc<Shared>,
}

impl LoopbackBus {
    pub fn new() -> LoopbackBus {
        LoopbackBus::default()
    }

    /// Attach a new node with the default receive-queue depth.
    pub fn attach(&self) -> LoopbackPort {
        self.attach_with_capacity(DEFAULT_PORT_CAPACITY)
    }

    /// Attach a new node whose receive queue holds `capacity` frames (at least 1).
    pub fn attach_with_capacity(&self, capacity: usize) -> LoopbackPort {
        let mut g = self.shared.lock();
        let id = g.next_id;
        g.next_id += 1;
        let capacity = capacity.max(1);
        g.ports.push(PortQueue {
            id,
            capacity,
            queue: VecDeque::with_capacity(capacity.min(256)),
            overflow_drops: 0,
        });
        LoopbackPort {
            shared: Arc::clone(&self.shared),
            id,
        }
    }

    /// Frames sent on the bus since it was created (by any port).
    pub fn frames_sent(&self) -> u64 {
        self.shared.lock().frames_sent
    }

    /// Number of attached ports.
    pub fn port_count(&self) -> usize {
        self.shared.lock().ports.len()
    }

    /// Take the bus down (`true`: every frame sent is lost, every port reports it down, as a
    /// host's CAN controller reports bus-off) or bring it back up. Frames already queued at a
    /// port stay readable.
    pub fn set_down(&self, down: bool) {
        self.shared.lock().down = down;
    }

    /// Whether the bus is down.
    pub fn is_down(&self) -> bool {
        self.shared.lock().down
    }

    /// Frames lost because the bus was down.
    pub fn lost_while_down(&self) -> u64 {
        self.shared.lock().lost_while_down
    }
}

/// One in-process bus per bus name: the simulator's buses when the legs are split across
/// several (`legs[k].bus`). Cheap to clone; the clones are the same buses.
#[derive(Debug, Clone, Default)]
pub struct LoopbackBuses {
    buses: Vec<(String, LoopbackBus)>,
}

impl LoopbackBuses {
    /// A bus for every name (duplicates collapse into one).
    pub fn new<S: AsRef<str>>(names: impl IntoIterator<Item = S>) -> LoopbackBuses {
        let mut buses: Vec<(String, LoopbackBus)> = Vec::new();
        for n in names {
            let n = n.as_ref();
            if !buses.iter().any(|(m, _)| m == n) {
                buses.push((n.to_string(), LoopbackBus::new()));
            }
        }
        LoopbackBuses { buses }
    }

    /// Existing buses under the given names (e.g. a bus someone else runs a robot on).
    pub fn from_buses(buses: Vec<(String, LoopbackBus)>) -> LoopbackBuses {
        LoopbackBuses { buses }
    }

    /// The bus of that name.
    pub fn get(&self, name: &str) -> Option<&LoopbackBus> {
        self.buses.iter().find(|(n, _)| n == name).map(|(_, b)| b)
    }

    /// Every bus with its name, in creation order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &LoopbackBus)> {
        self.buses.iter().map(|(n, b)| (n.as_str(), b))
    }

    /// The names, in creation order.
    pub fn names(&self) -> Vec<String> {
        self.buses.iter().map(|(n, _)| n.clone()).collect()
    }

    /// Frames sent on all the buses together.
    pub fn frames_sent(&self) -> u64 {
        self.buses.iter().map(|(_, b)| b.frames_sent()).sum()
    }

    pub fn len(&self) -> usize {
        self.buses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.buses.is_empty()
    }
}

/// One node on a [`LoopbackBus`]. Dropping it detaches it.
#[derive(Debug)]
pub struct LoopbackPort {
    shared: Arc<Shared>,
    id: u64,
}

impl LoopbackPort {
    /// Put a frame on the bus: every other attached port receives it.
    pub fn send(&self, f: CanFrame) {
        let wake = {
            let mut g = self.shared.lock();
            if g.down {
                g.lost_while_down += 1;
                return;
            }
            g.frames_sent += 1;
            for p in g.ports.iter_mut().filter(|p| p.id != self.id) {
                if p.queue.len() >= p.capacity {
                    p.queue.pop_front();
                    p.overflow_drops += 1;
                }
                p.queue.push_back(f);
            }
            g.waiters > 0
        };
        if wake {
            self.shared.traffic.notify_all();
        }
    }

    /// Send several frames as one burst (one lock, one wake-up), in order.
    pub fn send_all(&self, frames: &[CanFrame]) {
        if frames.is_empty() {
            return;
        }
        let wake = {
            let mut g = self.shared.lock();
            if g.down {
                g.lost_while_down += frames.len() as u64;
                return;
            }
            g.frames_sent += frames.len() as u64;
            for p in g.ports.iter_mut().filter(|p| p.id != self.id) {
                for &f in frames {
                    if p.queue.len() >= p.capacity {
                        p.queue.pop_front();
                        p.overflow_drops += 1;
                    }
                    p.queue.push_back(f);
                }
            }
            g.waiters > 0
        };
        if wake {
            self.shared.traffic.notify_all();
        }
    }

    /// The oldest frame received and not yet read, if any.
    pub fn try_recv(&self) -> Option<CanFrame> {
        let mut g = self.shared.lock();
        g.ports
            .iter_mut()
            .find(|p| p.id == self.id)
            .and_then(|p| p.queue.pop_front())
    }

    /// Move every pending frame, oldest first, to the end of `out`.
    pub fn drain_into(&self, out: &mut Vec<CanFrame>) {
        let mut g = self.shared.lock();
        if let Some(p) = g.ports.iter_mut().find(|p| p.id == self.id) {
            out.extend(p.queue.drain(..));
        }
    }

    /// Wait up to `timeout` for a frame (for threads that serve the bus, e.g. socketcand).
    pub fn recv_timeout(&self, timeout: Duration) -> Option<CanFrame> {
        let deadline = Instant::now() + timeout;
        let mut g = self.shared.lock();
        loop {
            if let Some(f) = g
                .ports
                .iter_mut()
                .find(|p| p.id == self.id)
                .and_then(|p| p.queue.pop_front())
            {
                return Some(f);
            }
            let now = Instant::now();
            if now >= deadline {
                return None;
            }
            // Counted under the lock before waiting (the wait releases it atomically), so a
            // sender that takes the lock after sees the waiter and wakes it.
            g.waiters += 1;
            g = match self.shared.traffic.wait_timeout(g, deadline - now) {
                Ok((g, _)) => g,
                Err(p) => p.into_inner().0,
            };
            g.waiters -= 1;
        }
    }

    /// Frames this port lost because its queue was full (oldest dropped first).
    pub fn overflow_drops(&self) -> u64 {
        let g = self.shared.lock();
        g.ports
            .iter()
            .find(|p| p.id == self.id)
            .map_or(0, |p| p.overflow_drops)
    }

    /// Take the bus this port is on down or up (as [`LoopbackBus::set_down`]).
    pub fn set_bus_down(&self, down: bool) {
        self.shared.lock().down = down;
    }

    /// Whether the bus this port is on is down ([`LoopbackBus::set_down`]).
    pub fn bus_down(&self) -> bool {
        self.shared.lock().down
    }

    /// Frames waiting in this port's queue.
    pub fn pending(&self) -> usize {
        let g = self.shared.lock();
        g.ports
            .iter()
            .find(|p| p.id == self.id)
            .map_or(0, |p| p.queue.len())
    }
}

impl Drop for LoopbackPort {
    fn drop(&mut self) {
        let id = self.id;
        self.shared.lock().ports.retain(|p| p.id != id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u16, b: u8) -> CanFrame {
        CanFrame::from_raw(id, &[b]).unwrap()
    }

    #[test]
    fn delivers_to_every_other_port_in_order() {
        let bus = LoopbackBus::new();
        let a = bus.attach();
        let b = bus.attach();
        let c = bus.attach();
        a.send(frame(1, 1));
        b.send(frame(2, 2));
        a.send(frame(3, 3));
        assert_eq!(a.try_recv(), Some(frame(2, 2)));
        assert_eq!(a.try_recv(), None);
        let mut got = Vec::new();
        b.drain_into(&mut got);
        assert_eq!(got, vec![frame(1, 1), frame(3, 3)]);
        got.clear();
        c.drain_into(&mut got);
        assert_eq!(got, vec![frame(1, 1), frame(2, 2), frame(3, 3)]);
        assert_eq!(bus.frames_sent(), 3);
    }

    #[test]
    fn overflow_drops_oldest_and_counts() {
        let bus = LoopbackBus::new();
        let a = bus.attach();
        let b = bus.attach_with_capacity(3);
        for i in 0..5u8 {
            a.send(frame(i as u16, i));
        }
        assert_eq!(b.overflow_drops(), 2);
        assert_eq!(b.pending(), 3);
        let mut got = Vec::new();
        b.drain_into(&mut got);
        assert_eq!(got, vec![frame(2, 2), frame(3, 3), frame(4, 4)]);
        assert_eq!(a.overflow_drops(), 0);
    }

    #[test]
    fn dropped_port_detaches() {
        let bus = LoopbackBus::new();
        let a = bus.attach();
        {
            let _b = bus.attach();
            assert_eq!(bus.port_count(), 2);
        }
        assert_eq!(bus.port_count(), 1);
        a.send(frame(1, 1)); // nobody listens: no panic, still counted
        assert_eq!(bus.frames_sent(), 1);
    }

    #[test]
    fn recv_timeout_wakes_on_traffic_and_times_out() {
        let bus = LoopbackBus::new();
        let a = bus.attach();
        let b = bus.attach();
        assert_eq!(b.recv_timeout(Duration::from_millis(10)), None);
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            a.send(frame(7, 7));
            a
        });
        // Woken by the send, not by the timeout (the frame would be there after it, too).
        let waited = Instant::now();
        assert_eq!(b.recv_timeout(Duration::from_secs(10)), Some(frame(7, 7)));
        assert!(
            waited.elapsed() < Duration::from_secs(5),
            "{:?}",
            waited.elapsed()
        );
        drop(t.join().unwrap());
    }
}
