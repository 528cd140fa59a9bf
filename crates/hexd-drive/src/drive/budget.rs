//! Worst-case CAN bus load of the configured traffic, per bus, checked at start (and by
//! `hexd check-config`).
//!
//! A saturated CAN bus does not fail loudly: low-priority frames (higher ids — here the
//! higher node ids) are delayed without bound, so a leg's feedback goes stale while the others
//! look fine. hexd therefore refuses a configuration whose worst case on any bus (every frame at
//! its maximum stuffed length) exceeds 80 % of the bitrate, and warns above 60 %. Each bus
//! (`legs[k].bus`, [`hexd_core::config::Config::buses`]) carries only its own legs' traffic and has
//! its own budget; all buses run at `can.bitrate`.
//!
//! Traffic per axis (CANSimple, all 8-byte frames), and which field of
//! [`super::motor_bus::AxisFeedback`] each message feeds:
//!
//! | class | rate | message | feeds | read by |
//! |---|---|---|---|---|
//! | control | control rate | Set_Input_Pos (host → drive) | — | the drive's position loop |
//! | cyclic | `can.feedback_rate_hz` (0 = the control rate) | Get_Encoder_Estimates | `pos_turns`, `vel_turns_s`, `encoder_time_s` | the observation (leg angles and rates), freshness (stale / lost) |
//! | cyclic | same | Get_Iq | `iq_measured_a`, `iq_setpoint_a`, `iq_time_s` | the observation's torques (τ = Iq·Kt·N, the reactive laws), copper loss and the thermal estimate |
//! | slow | `can.slow_feedback_rate_hz` | Heartbeat | `axis_state`, `axis_error`, `heartbeat_time_s` | freshness (lost after `can.drive_timeout_ms`), arming, axis-error failsafe |
//! | slow | same | Get_Temperature | `motor_temp_c`, `fet_temp_c` | the thermal estimate (measured winding temperature), over-temperature failsafe |
//! | slow | same | Get_Bus_Voltage_Current | `bus_voltage_v`, `bus_current_a` | telemetry (electrical power, bus voltage) |
//! | slow | same | Get_Torques | `torque_target_nm`, `torque_estimate_nm` | nothing in the loop: kept for status and tools (the torque the laws use comes from Iq) |
//!
//! Only what the loop uses every cycle travels at the loop rate: the encoder (the legs' state)
//! and Iq (the torques of the reactive stand and walk). Get_Torques repeats the same Iq sample
//! scaled by Kt, so at the loop rate it was a third of the feedback for nothing; at the slow
//! rate the default robot (6 axes, 200 Hz, 1 Mbit/s) goes from 68.7 % to 53.0 % worst case. On a
//! real ODrive the rates are the axis's `*_msg_rate_ms` settings (odrivetool): encoder and Iq at
//! the feedback period, heartbeat, temperature, bus voltage and torques at the slow period.
//!
//! Event traffic (set-up, arm, Get_Error on change) is rare and not part of the steady load.

use super::error::DriveError;
use super::frame::CanFrame;
use hexd_core::config::Config;

/// Refuse to start above this fraction of the bitrate.
pub const LOAD_LIMIT: f64 = 0.80;
/// Warn above this fraction.
pub const LOAD_WARN: f64 = 0.60;

/// Frames per axis per cycle in each traffic class (see the module table).
const CONTROL_FRAMES: f64 = 1.0;
/// Get_Encoder_Estimates, Get_Iq.
const CYCLIC_FRAMES: f64 = 2.0;
/// Heartbeat, Get_Temperature, Get_Bus_Voltage_Current, Get_Torques.
const SLOW_FRAMES: f64 = 4.0;
/// Every CANSimple frame in the budget carries 8 bytes.
const FRAME_BYTES: usize = 8;

/// The figure for one bus, with what it was computed from.
#[derive(Debug, Clone, PartialEq)]
pub struct BusBudget {
    /// The bus name (`legs[k].bus`, e.g. `can0`).
    pub bus: String,
    /// Axes on this bus.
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

fn budget_for(cfg: &Config, bus: &str, axes: usize) -> BusBudget {
    let control = cfg.control.rate_hz;
    let feedback = cfg.can.effective_feedback_rate_hz(control);
    let slow = cfg.can.slow_feedback_rate_hz;
    let frame_bits = CanFrame::worst_case_bits(FRAME_BYTES);
    let frames_per_s =
        axes as f64 * (CONTROL_FRAMES * control + CYCLIC_FRAMES * feedback + SLOW_FRAMES * slow);
    let bits_per_s = frames_per_s * frame_bits as f64;
    BusBudget {
        bus: bus.to_string(),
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

/// The worst-case load of every bus of `cfg` (no judgement), in the order of
/// [`Config::buses`].
pub fn bus_budgets(cfg: &Config) -> Vec<BusBudget> {
    cfg.buses()
        .iter()
        .map(|b| budget_for(cfg, &b.name, b.legs.len()))
        .collect()
}

/// The most loaded bus of `cfg` (the only one on a single-bus robot).
pub fn bus_budget(cfg: &Config) -> BusBudget {
    bus_budgets(cfg)
        .into_iter()
        .max_by(|a, b| a.load.total_cmp(&b.load))
        .unwrap_or_else(|| budget_for(cfg, &cfg.default_bus_name(), 0))
}

/// The highest control rate at which `axes` axes stay within [`LOAD_LIMIT`] of one bus.
fn max_rate_for(cfg: &Config, axes: usize) -> f64 {
    let frame_bits = CanFrame::worst_case_bits(FRAME_BYTES) as f64;
    let axes = axes as f64;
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

/// The highest control rate whose worst-case load stays within [`LOAD_LIMIT`] on every bus,
/// Hz (the most crowded bus decides). When the cyclic feedback follows the control rate
/// (`can.feedback_rate_hz = 0`) it scales too. 0 if even the rate-independent traffic does not
/// fit.
pub fn max_control_rate_hz(cfg: &Config) -> f64 {
    let most = cfg.buses().iter().map(|b| b.legs.len()).max().unwrap_or(0);
    max_rate_for(cfg, most)
}

/// [`bus_budgets`], refused when any bus is above 80 % (with its name and figure in the
/// error), warned per bus above 60 %.
pub fn check_budget(cfg: &Config) -> Result<Vec<BusBudget>, DriveError> {
    let all = bus_budgets(cfg);
    for b in &all {
        if b.load.is_nan() || b.load > LOAD_LIMIT {
            return Err(DriveError::BusOverload {
                bus: b.bus.clone(),
                axes: b.axes,
                load_pct: b.load * 100.0,
                limit_pct: LOAD_LIMIT * 100.0,
                bitrate: b.bitrate,
                control_rate_hz: b.control_rate_hz,
                feedback_rate_hz: b.feedback_rate_hz,
                slow_rate_hz: b.slow_rate_hz,
                max_control_rate_hz: max_rate_for(cfg, b.axes),
            });
        }
    }
    for b in &all {
        if b.load > LOAD_WARN {
            tracing::warn!(
                "CAN bus {} ({} axes) worst-case load {:.1} % of {} bit/s (above {:.0} %: little \
                 headroom for retransmissions; highest control rate within {:.0} %: {:.0} Hz)",
                b.bus,
                b.axes,
                b.load * 100.0,
                b.bitrate,
                LOAD_WARN * 100.0,
                LOAD_LIMIT * 100.0,
                max_rate_for(cfg, b.axes)
            );
        } else {
            tracing::info!(
                "CAN bus {} ({} axes) worst-case load {:.1} % of {} bit/s",
                b.bus,
                b.axes,
                b.load * 100.0,
                b.bitrate
            );
        }
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default robot with legs 3..6 (the right side) on a second bus.
    fn two_buses(rate_hz: f64) -> Config {
        let mut cfg = Config::default();
        cfg.control.rate_hz = rate_hz;
        for leg in &mut cfg.legs[3..] {
            leg.bus = Some("can1".into());
        }
        cfg
    }

    #[test]
    fn default_config_at_200_hz_by_hand() {
        let cfg = Config::default();
        assert_eq!(cfg.control.rate_hz, 200.0);
        let all = bus_budgets(&cfg);
        assert_eq!(all.len(), 1);
        let b = bus_budget(&cfg);
        assert_eq!(all[0], b);
        assert_eq!(b.bus, "can0");
        assert_eq!(b.axes, 6);
        // 8-byte frame: 34 + 64 = 98 stuffable bits → 24 stuff bits; + 13 fixed + 3 IFS = 138.
        assert_eq!(b.frame_bits, 138);
        // Per axis: 1×200 (Set_Input_Pos) + 2×200 (encoder, Iq) + 4×10 (heartbeat,
        // temperature, bus voltage, torques) = 640 frames/s; × 6 axes × 138 bits = 529 920 bit/s.
        assert_eq!(b.bits_per_s, 529_920.0);
        assert!((b.load - 0.52992).abs() < 1e-12);
        // Below the warning level (≤ 60 %, no start-up warning).
        assert!(b.load <= LOAD_WARN);
        assert!(check_budget(&cfg).is_ok());
    }

    #[test]
    fn max_rate_by_hand() {
        let cfg = Config::default();
        // 0.8 × 1e6 / (6 × 138) = 966.18…; minus 40 slow frames; / 3 frames per Hz = 308.73 Hz.
        let r = max_control_rate_hz(&cfg);
        assert!((r - (800_000.0 / 828.0 - 40.0) / 3.0).abs() < 1e-9, "{r}");
        assert!((r - 308.727).abs() < 1e-3, "{r}");
        // At that rate the load is exactly the limit.
        let mut at = cfg.clone();
        at.control.rate_hz = r;
        assert!((bus_budget(&at).load - LOAD_LIMIT).abs() < 1e-12);
    }

    #[test]
    fn fixed_feedback_rate_only_scales_the_commands() {
        let mut cfg = Config::default();
        cfg.can.feedback_rate_hz = 100.0;
        // Per axis: 1×200 + 2×100 + 4×10 = 440 frames/s → 6 × 440 × 138 = 364 320 bit/s.
        assert_eq!(bus_budget(&cfg).bits_per_s, 364_320.0);
        // 966.18 − 200 − 40 = 726.18 Hz of Set_Input_Pos.
        let r = max_control_rate_hz(&cfg);
        assert!((r - (800_000.0 / 828.0 - 240.0)).abs() < 1e-9, "{r}");
    }

    #[test]
    fn two_buses_carry_three_axes_each_and_400_hz_fits_under_the_warning_line() {
        let cfg = two_buses(400.0);
        let all = bus_budgets(&cfg);
        assert_eq!(
            all.iter()
                .map(|b| (b.bus.as_str(), b.axes))
                .collect::<Vec<_>>(),
            vec![("can0", 3), ("can1", 3)]
        );
        for b in &all {
            // Per axis 1×400 + 2×400 + 4×10 = 1240 frames/s; × 3 × 138 = 513 360 bit/s.
            assert_eq!(b.bits_per_s, 513_360.0, "{}", b.bus);
            assert!(b.load <= LOAD_WARN, "{}: {}", b.bus, b.load);
        }
        assert!(check_budget(&cfg).is_ok());
        // 0.8e6 / (3 × 138) = 1932.37 − 40 → / 3 = 630.79 Hz.
        let r = max_control_rate_hz(&cfg);
        assert!((r - (800_000.0 / 414.0 - 40.0) / 3.0).abs() < 1e-9, "{r}");
        // The same 400 Hz on one bus does not fit.
        let mut one = cfg.clone();
        for leg in &mut one.legs {
            leg.bus = None;
        }
        assert!(check_budget(&one).is_err());
    }

    #[test]
    fn an_unbalanced_split_is_judged_by_its_crowded_bus() {
        let mut cfg = two_buses(400.0);
        cfg.legs[3].bus = None; // can0: legs 0..4, can1: legs 4, 5
        let all = bus_budgets(&cfg);
        assert_eq!(all[0].axes, 4);
        assert_eq!(all[1].axes, 2);
        assert_eq!(bus_budget(&cfg).bus, "can0");
        assert_eq!(max_control_rate_hz(&cfg), max_rate_for(&cfg, 4));
        cfg.control.rate_hz = 700.0;
        match check_budget(&cfg) {
            Err(e @ DriveError::BusOverload { .. }) => {
                let text = e.to_string();
                assert!(text.contains("bus can0 (4 axes)"), "{text}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn overload_is_refused_with_the_figure() {
        let mut cfg = Config::default();
        cfg.control.rate_hz = 400.0;
        // 6 × 138 × (1200 + 40) = 1 026 720 bit/s = 102.7 %.
        match check_budget(&cfg) {
            Err(e @ DriveError::BusOverload { load_pct, .. }) => {
                assert!((load_pct - 102.672).abs() < 1e-9, "{load_pct}");
                let text = e.to_string();
                assert!(text.contains("102.7 %"), "{text}");
                assert!(text.contains("309 Hz"), "{text}");
                assert!(text.contains("can0"), "{text}");
            }
            other => panic!("{other:?}"),
        }
        let mut slow_bus = Config::default();
        slow_bus.can.bitrate = 500_000;
        assert!(check_budget(&slow_bus).is_err());
        assert_eq!(
            max_control_rate_hz(&Config {
                can: hexd_core::config::CanConfig {
                    bitrate: 10_000,
                    ..Default::default()
                },
                ..Default::default()
            }),
            0.0
        );
    }
}
