//! What the walks' tilt guard sees, measured whether it is on or not: the body's attitude from
//! the IMU, its low-passed rates and the guard's fraction of its limit
//! ([`hexd_core::behavior::tilt_guard::judge`], with the run's `walk.tilt_*` keys).
//!
//! Thresholds want a margin between two distributions: the peaks the guard must leave alone
//! (flat ground, Table IV's step) and the attitudes that come before a tip-over. A run that the
//! guard does not act on shows where its thresholds would have fired; a tip-over shows how long
//! before it each fraction was first passed ([`TiltProbe::lead_s`]).

use std::collections::VecDeque;

use hexd_control::control::api::Snapshot;
use hexd_core::behavior::tilt_guard::{RateFilter, judge};
use hexd_core::config::WalkConfig;
use hexd_core::model::attitude::{ImuFreshness, ImuSample};
use serde::Serialize;

/// How much history the probe keeps to look back from a tip-over, s.
const LOOK_BACK_S: f64 = 5.0;

/// The fractions [`TiltProbe::lead_s`] reports the lead time of.
pub const LEAD_FRACTIONS: [f64; 5] = [0.4, 0.5, 0.6, 0.7, 0.8];

/// Peaks over a run (fresh IMU samples only).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct TiltPeaks {
    pub max_abs_pitch_deg: f64,
    pub max_abs_roll_deg: f64,
    /// Low-passed as the guard uses them.
    pub max_abs_pitch_rate_deg_s: f64,
    pub max_abs_roll_rate_deg_s: f64,
    /// The guard's fraction of its limit (pitch and roll extrapolated with their rates).
    pub max_fraction: f64,
    /// Its 99.9th percentile.
    pub p999_fraction: f64,
}

/// The probe of one run.
#[derive(Debug, Clone)]
pub struct TiltProbe {
    cfg: WalkConfig,
    rates: RateFilter,
    peaks: TiltPeaks,
    /// Histogram of the fraction in steps of 0.005, up to 2.
    hist: Vec<u64>,
    /// (time, fraction) over the last [`LOOK_BACK_S`].
    recent: VecDeque<(f64, f64)>,
}

const BIN: f64 = 0.005;

impl TiltProbe {
    pub fn new(cfg: &WalkConfig) -> TiltProbe {
        TiltProbe {
            cfg: cfg.clone(),
            rates: RateFilter::default(),
            peaks: TiltPeaks::default(),
            hist: vec![0; (2.0 / BIN) as usize + 1],
            recent: VecDeque::new(),
        }
    }

    /// One control cycle's snapshot at time `t_s`, `dt_s` after the last.
    pub fn record(&mut self, snap: &Snapshot, t_s: f64, dt_s: f64) {
        let fresh = snap.imu.freshness == ImuFreshness::Fresh;
        let Some(a) = snap.attitude.filter(|_| fresh) else {
            self.rates.reset();
            return;
        };
        let raw = ImuSample::from_euler(
            [a.roll_rad, a.pitch_rad, a.yaw_rad],
            [snap.imu.roll_rate_rad_s, snap.imu.pitch_rate_rad_s, 0.0],
        );
        let b = self.rates.update(&raw, dt_s);
        let f = judge(&self.cfg, &b).fraction;
        let p = &mut self.peaks;
        p.max_abs_pitch_deg = p.max_abs_pitch_deg.max(b.pitch_rad.abs().to_degrees());
        p.max_abs_roll_deg = p.max_abs_roll_deg.max(b.roll_rad.abs().to_degrees());
        p.max_abs_pitch_rate_deg_s = p
            .max_abs_pitch_rate_deg_s
            .max(b.pitch_rate_rad_s.abs().to_degrees());
        p.max_abs_roll_rate_deg_s = p
            .max_abs_roll_rate_deg_s
            .max(b.roll_rate_rad_s.abs().to_degrees());
        if f.is_finite() {
            p.max_fraction = p.max_fraction.max(f);
            let bin = ((f / BIN) as usize).min(self.hist.len() - 1);
            self.hist[bin] += 1;
            self.recent.push_back((t_s, f));
            while self
                .recent
                .front()
                .is_some_and(|&(t, _)| t < t_s - LOOK_BACK_S)
            {
                self.recent.pop_front();
            }
        }
    }

    /// The run's peaks.
    pub fn peaks(&self) -> TiltPeaks {
        let n: u64 = self.hist.iter().sum();
        let mut seen = 0u64;
        let mut p999 = 0.0;
        for (i, c) in self.hist.iter().enumerate() {
            seen += c;
            if n > 0 && seen as f64 >= 0.999 * n as f64 {
                p999 = (i as f64 + 1.0) * BIN;
                break;
            }
        }
        TiltPeaks {
            p999_fraction: p999,
            ..self.peaks
        }
    }

    /// Looking back from now (a tip-over): for each of [`LEAD_FRACTIONS`], how long ago the
    /// fraction last rose through it (within the last [`LOOK_BACK_S`]), s.
    pub fn lead_s(&self, now_s: f64) -> Vec<(f64, Option<f64>)> {
        LEAD_FRACTIONS
            .iter()
            .map(|&level| {
                // The start of the last run above `level` that reaches to the end.
                let mut start = None;
                for &(t, f) in &self.recent {
                    if f >= level {
                        start.get_or_insert(t);
                    } else {
                        start = None;
                    }
                }
                (level, start.map(|t| now_s - t))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexd_control::control::api::Attitude;

    fn snap(pitch: f64, rate: f64) -> Snapshot {
        let mut s = Snapshot::initial(&hexd_core::config::Config::default());
        s.attitude = Some(Attitude {
            roll_rad: 0.0,
            pitch_rad: pitch,
            yaw_rad: 0.0,
        });
        s.imu.freshness = ImuFreshness::Fresh;
        s.imu.pitch_rate_rad_s = rate;
        s
    }

    #[test]
    fn peaks_and_lead_of_a_body_pitching_up() {
        let cfg = WalkConfig::default();
        let mut p = TiltProbe::new(&cfg);
        let dt = 0.005;
        // Level for 1 s, then nose up at a steady 0.5 rad/s for 1 s.
        for i in 0..200 {
            p.record(&snap(0.0, 0.0), i as f64 * dt, dt);
        }
        for i in 0..200 {
            let t = i as f64 * dt;
            p.record(&snap(0.5 * t, 0.5), 1.0 + t, dt);
        }
        let k = p.peaks();
        assert!((k.max_abs_pitch_deg - (0.5f64 * 0.995).to_degrees()).abs() < 1e-6);
        assert!(k.max_abs_pitch_rate_deg_s > 28.0 && k.max_abs_pitch_rate_deg_s < 28.7);
        assert!(k.max_fraction > 0.45 && k.max_fraction < 0.48, "{k:?}");
        assert!(k.p999_fraction <= k.max_fraction + BIN);
        let lead = p.lead_s(2.0);
        assert_eq!(lead[0].0, 0.4);
        let l = lead[0].1.expect("passed 0.4");
        assert!(l > 0.0 && l < 0.3, "{lead:?}");
        assert_eq!(lead[2].1, None, "never at 0.6");
        // A stale IMU is not measured.
        let mut stale = snap(1.0, 0.0);
        stale.imu.freshness = ImuFreshness::Stale;
        p.record(&stale, 2.1, dt);
        assert_eq!(p.peaks().max_abs_pitch_deg, k.max_abs_pitch_deg);
    }
}
