//! Worst-case CAN bus load of the configured traffic, checked at start.
//!
//! A saturated CAN bus does not fail loudly: low-priority frames (higher ids — here the
//! higher node ids) are delayed without bound, so a leg's feedback goes stale while the others
//! look fine. hexd therefore refuses a configuration whose worst case (every frame at its
//! maximum stuffed length) exceeds 80 % of the bitrate, and warns above 60 %.
//!
//! Traffic per axis (CANSimple, all 8-byte frames):
//! - host → drive: Set_Input_Pos at the control rate;
//! - drive → host, cyclic: Get_Encoder_Estimates, Get_Iq, Get_Torques at the feedback rate
//!   (`can.feedback_rate_hz`, 0 = the control rate);
//! - drive → host, slow: Heartbeat, Get_Temperature, Get_Bus_Voltage_Current at
//!   `can.slow_feedback_rate_hz`.
//!
//! Event traffic (set-up, arm, Get_Error on change) is rare and not part of the steady load.

use super::error::DriveError;
use super::frame::CanFrame;
use crate::config::Config;

/// Refuse to start above this fraction of the bitrate.
pub const LOAD_LIMIT: f64 = 0.80;
/// Warn above this fraction.
pub const LOAD_WARN: f64 = 0.60;

/// Frames per axis per cycle in each traffic class.
const CONTROL_FRAMES: f64 = 1.0;
const CYCLIC_FRAMES: f64 = 3.0;
const SLOW_FRAMES: f64 = 3.0;
/// Every CANSimple frame in the budget carries 8 bytes.
const FRAME_BYTES: usize = 8;

/// The figure, with what it was computed from.
#[derive(Debug, Clone, PartialEq)]
pub struct BusBudget {
    pub axes: usize,
    pub bitrate: u32,
    pub control_rate_hz: f64,
    pub feedback_rate_hz: f64,
    pub slow_rate_hz: f64,
    /// Worst-case length of one 8-byte frame, bits (with stuffing and interframe space).
    pub frame_bits: u32,
    /// Worst-case bits per second of the whole configured traffic.
    pub bits_per_s: f64,
    /// `bits_per_s / bitrate`.
    pub load: f64,
}

/// The worst-case load of `cfg`'s traffic (no judgement).
pub fn bus_budget(cfg: &Config) -> BusBudget {
    let control = cfg.control.rate_hz;
    let feedback = cfg.can.effective_feedback_rate_hz(control);
    let slow = cfg.can.slow_feedback_rate_hz;
    let frame_bits = CanFrame::worst_case_bits(FRAME_BYTES);
    let axes = cfg.legs.len();
    let frames_per_s =
        axes as f64 * (CONTROL_FRAMES * control + CYCLIC_FRAMES * feedback + SLOW_FRAMES * slow);
    let bits_per_s = frames_per_s * frame_bits as f64;
    BusBudget {
        axes,
        bitrate: cfg.can.bitrate,
        control_rate_hz: control,
        feedback_rate_hz: feedback,
        slow_rate_hz: slow,
        frame_bits,
        bits_per_s,
        load: if cfg.can.bitrate > 0 {
            bits_per_s / cfg.can.bitrate as f64
        } else {
            f64::INFINITY
        },
    }
}

/// The highest control rate whose worst-case load stays within [`LOAD_LIMIT`], Hz. When the
/// cyclic feedback follows the control rate (`can.feedback_rate_hz = 0`) it scales too.
/// 0 if even the rate-independent traffic does not fit.
pub fn max_control_rate_hz(cfg: &Config) -> f64 {
    let frame_bits = CanFrame::worst_case_bits(FRAME_BYTES) as f64;
    let axes = cfg.legs.len() as f64;
    let budget = LOAD_LIMIT * cfg.can.bitrate as f64;
    let slow = cfg.can.slow_feedback_rate_hz;
    // load(r) = axes · bits · (per_hz · r + fixed)
    let (per_hz, fixed) = if cfg.can.feedback_rate_hz > 0.0 {
        (
            CONTROL_FRAMES,
            CYCLIC_FRAMES * cfg.can.feedback_rate_hz + SLOW_FRAMES * slow,
        )
    } else {
        (CONTROL_FRAMES + CYCLIC_FRAMES, SLOW_FRAMES * slow)
    };
    if axes == 0.0 {
        return f64::INFINITY;
    }
    ((budget / (axes * frame_bits) - fixed) / per_hz).max(0.0)
}

/// [`bus_budget`], refused above 80 % (with the figure in the error), warned above 60 %.
pub fn check_budget(cfg: &Config) -> Result<BusBudget, DriveError> {
    let b = bus_budget(cfg);
    if b.load.is_nan() || b.load > LOAD_LIMIT {
        return Err(DriveError::BusOverload {
            load_pct: b.load * 100.0,
            limit_pct: LOAD_LIMIT * 100.0,
            bitrate: b.bitrate,
            control_rate_hz: b.control_rate_hz,
            feedback_rate_hz: b.feedback_rate_hz,
            slow_rate_hz: b.slow_rate_hz,
            max_control_rate_hz: max_control_rate_hz(cfg),
        });
    }
    if b.load > LOAD_WARN {
        tracing::warn!(
            "CAN bus worst-case load {:.1} % of {} bit/s (above {:.0} %: little headroom for \
             retransmissions; highest control rate within {:.0} %: {:.0} Hz)",
            b.load * 100.0,
            b.bitrate,
            LOAD_WARN * 100.0,
            LOAD_LIMIT * 100.0,
            max_control_rate_hz(cfg)
        );
    } else {
        tracing::info!(
            "CAN bus worst-case load {:.1} % of {} bit/s",
            b.load * 100.0,
            b.bitrate
        );
    }
    Ok(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_at_200_hz_by_hand() {
        let cfg = Config::default();
        assert_eq!(cfg.control.rate_hz, 200.0);
        let b = bus_budget(&cfg);
        // 8-byte frame: 34 + 64 = 98 stuffable bits → 24 stuff bits; + 13 fixed + 3 IFS = 138.
        assert_eq!(b.frame_bits, 138);
        // Per axis: 1×200 + 3×200 + 3×10 = 830 frames/s; × 6 axes × 138 bits = 687 240 bit/s.
        assert_eq!(b.bits_per_s, 687_240.0);
        assert!((b.load - 0.68724).abs() < 1e-12);
        // Above the warning level, below the limit: accepted.
        assert!(check_budget(&cfg).is_ok());
    }

    #[test]
    fn max_rate_by_hand() {
        let cfg = Config::default();
        // 0.8 × 1e6 / (6 × 138) = 966.18…; minus 30 slow frames; / 4 frames per Hz = 234.04 Hz.
        let r = max_control_rate_hz(&cfg);
        assert!((r - (800_000.0 / 828.0 - 30.0) / 4.0).abs() < 1e-9, "{r}");
        assert!((r - 234.046).abs() < 1e-3, "{r}");
        // At that rate the load is exactly the limit.
        let mut at = cfg.clone();
        at.control.rate_hz = r;
        assert!((bus_budget(&at).load - LOAD_LIMIT).abs() < 1e-12);
    }

    #[test]
    fn fixed_feedback_rate_only_scales_the_commands() {
        let mut cfg = Config::default();
        cfg.can.feedback_rate_hz = 100.0;
        // Per axis: 1×200 + 3×100 + 3×10 = 530 frames/s → 6 × 530 × 138 = 438 840 bit/s.
        assert_eq!(bus_budget(&cfg).bits_per_s, 438_840.0);
        // 966.18 − 300 − 30 = 636.18 Hz of Set_Input_Pos.
        let r = max_control_rate_hz(&cfg);
        assert!((r - (800_000.0 / 828.0 - 330.0)).abs() < 1e-9, "{r}");
    }

    #[test]
    fn overload_is_refused_with_the_figure() {
        let mut cfg = Config::default();
        cfg.control.rate_hz = 400.0;
        // 6 × 138 × (1600 + 30) = 1 349 640 bit/s = 135.0 %.
        match check_budget(&cfg) {
            Err(e @ DriveError::BusOverload { load_pct, .. }) => {
                assert!((load_pct - 134.964).abs() < 1e-9, "{load_pct}");
                let text = e.to_string();
                assert!(text.contains("135.0 %"), "{text}");
                assert!(text.contains("234 Hz"), "{text}");
            }
            other => panic!("{other:?}"),
        }
        let mut slow_bus = Config::default();
        slow_bus.can.bitrate = 500_000;
        assert!(check_budget(&slow_bus).is_err());
        assert_eq!(
            max_control_rate_hz(&Config {
                can: crate::config::CanConfig {
                    bitrate: 10_000,
                    ..Default::default()
                },
                ..Default::default()
            }),
            0.0
        );
    }
}
