//! The controller's one view of the body's attitude, as [`Hardware`] is its view of the motors:
//! whatever the source (the simulator's plant truth, a MAVLink IMU or autopilot board), it
//! hands over [`ImuSample`]s stamped with the loop time they were measured at. Freshness is
//! judged in the controller (`hexd_core::model::attitude::ImuWatch`), as for the drives.
//!
//! [`Hardware`]: hexd_drive::drive::hardware::Hardware

pub use hexd_core::model::attitude::{ImuFreshness, ImuSample};

/// An attitude source. Called from the control thread once per cycle; must not block.
pub trait ImuSource: Send {
    /// The newest sample that arrived since the last call, with the loop time it was measured
    /// at (at most `now_s`: a source's latency makes it older); `None` when nothing new came.
    fn read(&mut self, now_s: f64) -> Option<(f64, ImuSample)>;
}

/// Any closure of the same shape is a source (tests, the simulator's wiring).
impl<F> ImuSource for F
where
    F: FnMut(f64) -> Option<(f64, ImuSample)> + Send,
{
    fn read(&mut self, now_s: f64) -> Option<(f64, ImuSample)> {
        self(now_s)
    }
}
