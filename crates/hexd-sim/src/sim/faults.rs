//! Fault injection for the simulated robot (reliability tests, `hexd bench campaign`): axes going
//! offline, lost, delayed, duplicated and reordered frames, axis errors, hot motors, Iq sensor
//! bias and spikes, pushes and friction changes.
//!
//! The injector only *records* requests; [`super::robot::SimRobot`] applies them at the start of
//! its next plant step, so a fault lands at a well-defined simulated time and runs stay
//! deterministic. Frame loss uses its own seeded RNG stream, independent of the axes' noise.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hexd_core::config::LEG_COUNT;

/// RNG stream of the frame-drop draws (axes use streams 1..=6).
const DROP_STREAM: u64 = 1000;

/// A one-shot fault waiting for the next plant step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PendingFault {
    /// Set these axis error bits (the axis disarms, like a firmware fault).
    RaiseError { leg: usize, bits: u32 },
    /// Add heat to a winding, K.
    Heat { leg: usize, delta_k: f64 },
    /// Add `amplitude_a` to the measured Iq of a leg for `duration_s`.
    IqSpike {
        leg: usize,
        amplitude_a: f64,
        duration_s: f64,
    },
    /// Push the body with a world-frame force for a duration.
    Push {
        force_world_n: Vector3<f64>,
        duration_s: f64,
    },
    /// Change the toe/ground friction coefficient.
    Friction { mu: f64 },
}

/// A fault an operator asks a running simulator for (`POST /api/v1/sim/fault`), sent over the
/// real-time simulator's command channel and applied by the simulation thread between two plant
/// steps. Values are checked by whoever builds the request; [`FaultInjector::apply`] still
/// ignores out-of-range legs and non-finite numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultRequest {
    /// Take a leg's axis off the bus, or put it back.
    Offline { leg: usize, offline: bool },
    /// Raise axis error bits on a leg's axis.
    AxisError { leg: usize, bits: u32 },
    /// Heat a leg's winding, K.
    Heat { leg: usize, delta_k: f64 },
    /// Push the body with a world-frame force for a duration.
    Push {
        force_world_n: Vector3<f64>,
        duration_s: f64,
    },
    /// Lose this fraction of the drives' frames.
    DropFrames { fraction: f64 },
    /// Change the toe/ground friction.
    Friction { mu: f64 },
    /// Take a whole CAN bus down (`down: true`: a cut cable or a controller gone bus-off; every
    /// frame on it is lost and the host's transport reports it down) or bring it back. `bus` is
    /// the index in `Config::buses()` order; the robot applies it, not the injector.
    BusDown { bus: usize, down: bool },
    /// Every drive back on the bus, every bus up, no frames dropped.
    Clear,
}

/// Records faults for a [`super::robot::SimRobot`]; get it with `SimRobot::faults()`.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    offline: [bool; LEG_COUNT],
    drop_fraction: f64,
    /// Extra latency of the drives' frames, s (on top of `sim.plant_variation`'s).
    extra_delay_s: f64,
    /// Fraction of the drives' frames sent twice.
    duplicate_fraction: f64,
    /// Fraction of the drives' frames held back one plant step, so they arrive after newer ones.
    reorder_fraction: f64,
    iq_bias_a: [f64; LEG_COUNT],
    pending: Vec<PendingFault>,
    rng: ChaCha8Rng,
}

impl FaultInjector {
    pub fn new(seed: u64) -> FaultInjector {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(DROP_STREAM);
        FaultInjector {
            offline: [false; LEG_COUNT],
            drop_fraction: 0.0,
            extra_delay_s: 0.0,
            duplicate_fraction: 0.0,
            reorder_fraction: 0.0,
            iq_bias_a: [0.0; LEG_COUNT],
            pending: Vec::new(),
            rng,
        }
    }

    /// Take a leg's axis off the bus (or back): offline, it neither sends nor hears frames, but
    /// keeps running (so its watchdog expires as on a real robot whose CAN wire came loose).
    pub fn set_offline(&mut self, leg: usize, offline: bool) {
        if let Some(o) = self.offline.get_mut(leg) {
            *o = offline;
        }
    }

    pub fn is_offline(&self, leg: usize) -> bool {
        self.offline.get(leg).copied().unwrap_or(false)
    }

    /// Drop this fraction (0..=1) of the frames the simulated drives send *and* receive.
    pub fn set_drop_fraction(&mut self, fraction: f64) {
        self.drop_fraction = if fraction.is_finite() {
            fraction.clamp(0.0, 1.0)
        } else {
            0.0
        };
    }

    pub fn drop_fraction(&self) -> f64 {
        self.drop_fraction
    }

    /// Delay every frame the drives send by `delay_s` more (a congested bus or a slow gateway);
    /// frames stay in order. Non-finite or negative: no extra delay; at most 10 s.
    pub fn set_extra_delay_s(&mut self, delay_s: f64) {
        self.extra_delay_s = if delay_s.is_finite() {
            delay_s.clamp(0.0, 10.0)
        } else {
            0.0
        };
    }

    pub fn extra_delay_s(&self) -> f64 {
        self.extra_delay_s
    }

    /// Send this fraction (0..=1) of the drives' frames twice (a gateway that retransmits).
    pub fn set_duplicate_fraction(&mut self, fraction: f64) {
        self.duplicate_fraction = unit_fraction(fraction);
    }

    pub fn duplicate_fraction(&self) -> f64 {
        self.duplicate_fraction
    }

    /// Hold back this fraction (0..=1) of the drives' frames by one plant step, so each arrives
    /// after the next step's frames (an older encoder estimate after a newer one).
    pub fn set_reorder_fraction(&mut self, fraction: f64) {
        self.reorder_fraction = unit_fraction(fraction);
    }

    pub fn reorder_fraction(&self) -> f64 {
        self.reorder_fraction
    }

    /// Every bus impairment off: no loss, delay, duplication or reordering.
    pub fn clear_bus_impairments(&mut self) {
        self.set_drop_fraction(0.0);
        self.extra_delay_s = 0.0;
        self.duplicate_fraction = 0.0;
        self.reorder_fraction = 0.0;
    }

    /// Constant bias on a leg's measured Iq, A (0 removes it).
    pub fn set_iq_bias(&mut self, leg: usize, bias_a: f64) {
        if let Some(b) = self.iq_bias_a.get_mut(leg)
            && bias_a.is_finite()
        {
            *b = bias_a;
        }
    }

    pub fn iq_bias_a(&self, leg: usize) -> f64 {
        self.iq_bias_a.get(leg).copied().unwrap_or(0.0)
    }

    /// Raise axis error bits on a leg's axis.
    pub fn raise_axis_error(&mut self, leg: usize, bits: u32) {
        self.pending.push(PendingFault::RaiseError { leg, bits });
    }

    /// Heat a leg's motor winding by `delta_k`.
    pub fn heat_motor(&mut self, leg: usize, delta_k: f64) {
        self.pending.push(PendingFault::Heat { leg, delta_k });
    }

    /// Spike a leg's measured Iq by `amplitude_a` for `duration_s`.
    pub fn spike_iq(&mut self, leg: usize, amplitude_a: f64, duration_s: f64) {
        self.pending.push(PendingFault::IqSpike {
            leg,
            amplitude_a,
            duration_s,
        });
    }

    /// Push the body (delegates to `Plant::push_body`).
    pub fn push_body(&mut self, force_world_n: Vector3<f64>, duration_s: f64) {
        self.pending.push(PendingFault::Push {
            force_world_n,
            duration_s,
        });
    }

    /// Change friction (delegates to `Plant::set_friction`).
    pub fn set_friction(&mut self, mu: f64) {
        self.pending.push(PendingFault::Friction { mu });
    }

    /// Record an operator's fault request.
    pub fn apply(&mut self, req: FaultRequest) {
        match req {
            FaultRequest::Offline { leg, offline } => self.set_offline(leg, offline),
            FaultRequest::AxisError { leg, bits } => self.raise_axis_error(leg, bits),
            FaultRequest::Heat { leg, delta_k } => self.heat_motor(leg, delta_k),
            FaultRequest::Push {
                force_world_n,
                duration_s,
            } => self.push_body(force_world_n, duration_s),
            FaultRequest::DropFrames { fraction } => self.set_drop_fraction(fraction),
            FaultRequest::Friction { mu } => self.set_friction(mu),
            // A bus is the robot's, not the injector's (`SimRobot::apply_fault`).
            FaultRequest::BusDown { .. } => {}
            FaultRequest::Clear => {
                self.offline = [false; LEG_COUNT];
                self.clear_bus_impairments();
            }
        }
    }

    /// Take the pending one-shot faults (the robot applies them).
    pub(crate) fn take_pending(&mut self) -> Vec<PendingFault> {
        std::mem::take(&mut self.pending)
    }

    /// One draw: should this frame be lost? Draws only while a drop fraction is set, so enabling
    /// drops does not change the other random streams.
    pub(crate) fn drop_frame(&mut self) -> bool {
        self.drop_fraction > 0.0 && self.rng.random::<f64>() < self.drop_fraction
    }

    /// One draw: send this frame twice? (Draws only while duplication is on.)
    pub(crate) fn duplicate_frame(&mut self) -> bool {
        self.duplicate_fraction > 0.0 && self.rng.random::<f64>() < self.duplicate_fraction
    }

    /// One draw: hold this frame back a step? (Draws only while reordering is on.)
    pub(crate) fn reorder_frame(&mut self) -> bool {
        self.reorder_fraction > 0.0 && self.rng.random::<f64>() < self.reorder_fraction
    }
}

fn unit_fraction(fraction: f64) -> f64 {
    if fraction.is_finite() {
        fraction.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drop_fraction_is_respected_and_seeded() {
        let mut f = FaultInjector::new(7);
        assert!(!(0..1000).any(|_| f.drop_frame()));
        f.set_drop_fraction(0.3);
        let n = 100_000;
        let dropped = (0..n).filter(|_| f.drop_frame()).count();
        let frac = dropped as f64 / n as f64;
        // Binomial σ = sqrt(0.3·0.7/n) ≈ 0.0014; allow 5σ.
        assert!((frac - 0.3).abs() < 0.0075, "{frac}");
        let mut g = FaultInjector::new(7);
        g.set_drop_fraction(0.3);
        let mut h = FaultInjector::new(7);
        h.set_drop_fraction(0.3);
        let a: Vec<bool> = (0..100).map(|_| g.drop_frame()).collect();
        let b: Vec<bool> = (0..100).map(|_| h.drop_frame()).collect();
        assert_eq!(a, b);
        f.set_drop_fraction(f64::NAN);
        assert_eq!(f.drop_fraction(), 0.0);
    }

    #[test]
    fn pending_faults_are_taken_once() {
        let mut f = FaultInjector::new(1);
        f.heat_motor(2, 10.0);
        f.set_friction(0.2);
        assert_eq!(f.take_pending().len(), 2);
        assert!(f.take_pending().is_empty());
        f.set_offline(9, true); // out of range: ignored, no panic
        assert!(!f.is_offline(9));
    }

    #[test]
    fn requests_record_and_clear() {
        let mut f = FaultInjector::new(1);
        f.apply(FaultRequest::Offline {
            leg: 3,
            offline: true,
        });
        f.apply(FaultRequest::DropFrames { fraction: 0.5 });
        f.apply(FaultRequest::Heat {
            leg: 1,
            delta_k: 5.0,
        });
        assert!(f.is_offline(3));
        assert_eq!(f.drop_fraction(), 0.5);
        assert_eq!(
            f.take_pending(),
            vec![PendingFault::Heat {
                leg: 1,
                delta_k: 5.0
            }]
        );
        f.set_extra_delay_s(0.02);
        f.set_duplicate_fraction(0.1);
        f.set_reorder_fraction(2.0);
        assert_eq!(f.reorder_fraction(), 1.0);
        f.apply(FaultRequest::Clear);
        assert!(!f.is_offline(3));
        assert_eq!(f.drop_fraction(), 0.0);
        assert_eq!(f.extra_delay_s(), 0.0);
        assert_eq!(f.duplicate_fraction(), 0.0);
        assert_eq!(f.reorder_fraction(), 0.0);
        f.set_extra_delay_s(f64::INFINITY);
        assert_eq!(f.extra_delay_s(), 0.0);
    }
}
