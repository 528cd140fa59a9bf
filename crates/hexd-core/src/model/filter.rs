//! The first-order low-pass filter on the six leg torques: one filter for the reactive behaviors
//! and the telemetry's reported torque, so both see the same signal for the same time constant
//! (`reactive_stand.filter_tau_s`, RS_FILT_TAU).

use crate::config::LEG_COUNT;

/// First-order low-pass filter on six channels, exact discretisation
/// (`y += (1 − e^{−dt/τ})·(x − y)`), so the corner frequency does not depend on the loop rate.
///
/// Why: the measured Iq is noisy (sensor noise, servo ripple); the reactive behaviors integrate a
/// torque-driven rate, and integrating raw noise would make the targets random-walk.
#[derive(Debug, Clone, PartialEq)]
pub struct LowPass6 {
    tau_s: f64,
    state: Option<[f64; LEG_COUNT]>,
}

impl LowPass6 {
    pub fn new(tau_s: f64) -> LowPass6 {
        LowPass6 {
            tau_s: tau_s.max(0.0),
            state: None,
        }
    }

    /// Change the time constant without losing the state (live retuning).
    pub fn set_tau(&mut self, tau_s: f64) {
        self.tau_s = tau_s.max(0.0);
    }

    /// Feed one sample; the first sample initialises the state (no start-up transient from 0).
    pub fn update(&mut self, x: &[f64; LEG_COUNT], dt_s: f64) -> [f64; LEG_COUNT] {
        let alpha = if self.tau_s <= 0.0 {
            1.0
        } else {
            1.0 - (-dt_s.max(0.0) / self.tau_s).exp()
        };
        match &mut self.state {
            None => {
                self.state = Some(*x);
                *x
            }
            Some(s) => {
                for (sk, xk) in s.iter_mut().zip(x) {
                    if xk.is_finite() {
                        *sk += alpha * (xk - *sk);
                    }
                }
                *s
            }
        }
    }

    /// Last output (zeros before the first sample).
    pub fn value(&self) -> [f64; LEG_COUNT] {
        self.state.unwrap_or([0.0; LEG_COUNT])
    }
}
