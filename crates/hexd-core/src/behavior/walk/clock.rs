//! The Buehler clock's formulas (the walk's module doc, "The clock"): each leg's phase and
//! angle, its smooth and extended variants, and the speed ↔ frequency map of the command.

use super::*;

/// Clock phase offset of leg k, cycles.
pub fn tripod_phase(leg: usize) -> f64 {
    if TRIPODS[0].contains(&leg) { 0.0 } else { 0.5 }
}

/// The Buehler clock: leg angle at unwrapped phase `p` (cycles), with ∂θ/∂p and ∂θ/∂φ_s.
pub fn clock_angle(p: f64, duty: f64, sweep_rad: f64, offset_rad: f64) -> (f64, f64, f64) {
    clock_angle_smooth(p, duty, sweep_rad, offset_rad, 0.0)
}

/// The Buehler clock with smoothed corners: around each stance ↔ flight transition the phase
/// rate of the angle blends linearly from one slope to the other over `corner` cycles, centred on
/// the transition. Because the blend is symmetric about the corner, the angle outside the blend
/// zones is exactly the piecewise-linear clock (stance still centred on φ_0 and sweeping φ_s
/// between the corner midpoints); inside, it deviates by at most |Δslope|·corner/8.
///
/// Why: the piecewise-linear clock steps the leg speed by ~10 rad/s at every lift-off and
/// touch-down; the position servo answers with a current-limited torque spike, and those spikes
/// dominate the walking copper loss. Spreading the step over ~0.1 period cuts that cost without
/// changing the gait's timing.
pub fn clock_angle_smooth(
    p: f64,
    duty: f64,
    sweep_rad: f64,
    offset_rad: f64,
    corner: f64,
) -> (f64, f64, f64) {
    let n = p.floor();
    let f = p - n;
    let v_st = -sweep_rad / duty;
    let v_fl = -(TAU - sweep_rad) / (1.0 - duty);
    let (mut theta, mut d_dp, d_dsweep) = if f < duty {
        (
            offset_rad + sweep_rad / 2.0 - sweep_rad * f / duty,
            v_st,
            0.5 - f / duty,
        )
    } else {
        let g = (f - duty) / (1.0 - duty);
        (
            offset_rad - sweep_rad / 2.0 - (TAU - sweep_rad) * g,
            v_fl,
            -0.5 + g,
        )
    };
    let w = corner.clamp(0.0, duty.min(1.0 - duty));
    if w > 0.0 {
        // Corners at f = 0 (flight → stance, touch-down) and f = d (stance → flight, lift-off).
        for (c, dv) in [(0.0, v_st - v_fl), (1.0, v_st - v_fl), (duty, v_fl - v_st)] {
            let u = f - (c - w / 2.0);
            if (0.0..=w).contains(&u) {
                let (s, ds) = if u < w / 2.0 {
                    (u * u / (2.0 * w), u / w)
                } else {
                    ((w - u) * (w - u) / (2.0 * w), -(w - u) / w)
                };
                theta += dv * s;
                d_dp += dv * ds;
            }
        }
    }
    (theta - TAU * n, d_dp, d_dsweep)
}

/// A leg's clock with its stance extended by `extension` cycles: (phase, duty, sweep) to give
/// [`clock_angle_smooth`]. The duty becomes d + e, the phase moves e/2 on so the stance (now
/// e/2 longer at each end) stays centred on φ_0, and the sweep becomes φ_s·(d + e)/d (at most
/// π), so the stance speed φ_s/d and the angle at every point of the stance both clocks share
/// are those of the plain clock. A negative e shortens the stance the same way, e/2 at each
/// end (the leg lands later and lifts off earlier at the same stance speed), down to a duty of
/// a tenth of the stride. e = 0 is the plain clock.
pub fn extended_clock(phase: f64, duty: f64, sweep_rad: f64, extension: f64) -> (f64, f64, f64) {
    if extension == 0.0 || !extension.is_finite() || duty <= 0.0 {
        return (phase, duty, sweep_rad);
    }
    let e = extension.max(0.1_f64.min(duty) - duty);
    let sweep = (sweep_rad * (duty + e) / duty).min(std::f64::consts::PI);
    (phase + e / 2.0, duty + e, sweep)
}

/// True when the fractional phase is in stance.
pub fn in_stance(p: f64, duty: f64) -> bool {
    p - p.floor() < duty
}

/// The operator speed whose clock frequency is `nu_hz` (the inverse of
/// [`speed_to_frequency_hz`]): what the ramped clock corresponds to in the command's units.
/// Below the slowest rate a nonzero command runs (1 / `walk.max_period_s`, reached only while
/// the clock starts or brakes) it is 0.
pub fn frequency_to_speed(cfg: &WalkConfig, nu_hz: f64) -> f64 {
    if nu_hz == 0.0 || !nu_hz.is_finite() {
        return 0.0;
    }
    let span_s = cfg.max_period_s - cfg.period_s;
    let s = if span_s <= 1e-9 {
        (nu_hz.abs() * cfg.period_s).min(1.0)
    } else {
        ((cfg.max_period_s - 1.0 / nu_hz.abs()) / span_s).clamp(0.0, 1.0)
    };
    s * nu_hz.signum()
}

/// Clock frequency for an operator speed, cycles/s (signed; 0 for 0).
pub fn speed_to_frequency_hz(cfg: &WalkConfig, speed: f64) -> f64 {
    let s = speed.clamp(-1.0, 1.0);
    if s == 0.0 {
        return 0.0;
    }
    let period = cfg.max_period_s + (cfg.period_s - cfg.max_period_s) * s.abs();
    s.signum() / period
}
