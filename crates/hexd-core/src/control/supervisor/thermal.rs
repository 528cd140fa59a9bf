//! Thermal levels of the six windings, pure: temperatures → a level per winding (normal, warning,
//! critical, with hysteresis), the current derating factor, and the level changes the supervisor
//! reports as events. The supervisor adds what follows from them (the over-temperature
//! failsafe, refusals while hot).

use crate::config::{Config, LEG_COUNT};
use crate::control::api::Severity;

/// The over-temperature failsafe acts this far below T_max, K. The drives themselves disarm at
/// T_max (ODrive MOTOR_OVER_TEMP) and derate their current on the way there, so hexd must reach
/// its safe behavior while the axes still hold: at T_max itself it would race the drive's trip
/// and lose the robot into a fault.
pub const TEMP_CRITICAL_MARGIN_K: f64 = 5.0;

/// A temperature warning clears this far below its threshold, K (hysteresis).
pub const TEMP_HYSTERESIS_K: f64 = 2.0;

/// A winding's thermal level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum TempLevel {
    #[default]
    Normal,
    /// At or above `safety.temp_warn_fraction`·T_max: warn and derate.
    Warn,
    /// At or above T_max − [`TEMP_CRITICAL_MARGIN_K`]: the failsafe acts.
    Critical,
}

/// The thresholds of one configuration, °C.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    pub max_c: f64,
    pub warn_c: f64,
    pub critical_c: f64,
    /// `safety.temp_warn_fraction`, for the event text.
    pub warn_fraction: f64,
    /// The derating factor at the critical level (`safety.derate_min_fraction`).
    pub derate_min: f64,
}

impl Thresholds {
    pub fn new(cfg: &Config) -> Thresholds {
        let max_c = cfg.motor.max_temp_c;
        let warn_c = cfg.safety.temp_warn_fraction * max_c;
        Thresholds {
            max_c,
            warn_c,
            critical_c: (max_c - TEMP_CRITICAL_MARGIN_K).max(warn_c),
            warn_fraction: cfg.safety.temp_warn_fraction,
            derate_min: cfg.safety.derate_min_fraction,
        }
    }

    /// The level of a winding at `temp_c` that was at `old` (hysteresis on the way down).
    pub fn level(&self, old: TempLevel, temp_c: f64) -> TempLevel {
        if temp_c >= self.critical_c
            || (old == TempLevel::Critical && temp_c > self.critical_c - TEMP_HYSTERESIS_K)
        {
            TempLevel::Critical
        } else if temp_c >= self.warn_c
            || (old >= TempLevel::Warn && temp_c > self.warn_c - TEMP_HYSTERESIS_K)
        {
            TempLevel::Warn
        } else {
            TempLevel::Normal
        }
    }

    /// Derating factor of a winding at `temp_c` once it is at the warning level or above: 1 at
    /// the warning threshold, linearly down to `derate_min` at the critical one.
    pub fn derate(&self, temp_c: f64) -> f64 {
        let f = 1.0
            - (temp_c - self.warn_c).max(0.0) / (self.critical_c - self.warn_c).max(1e-9)
                * (1.0 - self.derate_min);
        f.clamp(self.derate_min, 1.0)
    }
}

/// One winding's level change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelChange {
    pub leg: usize,
    pub from: TempLevel,
    pub to: TempLevel,
    pub temp_c: f64,
}

/// The levels after one cycle, the derating factor (the hottest winding's), and the changes.
#[derive(Debug, Clone, PartialEq)]
pub struct Assessment {
    pub levels: [TempLevel; LEG_COUNT],
    pub derate: f64,
    /// Empty in a cycle without changes (no allocation then).
    pub changes: Vec<LevelChange>,
}

/// Assess the windings: a reading that is not finite keeps its winding's level.
pub fn assess(
    prev: &[TempLevel; LEG_COUNT],
    temps_c: &[f64; LEG_COUNT],
    th: &Thresholds,
) -> Assessment {
    let mut levels = *prev;
    let mut derate: f64 = 1.0;
    let mut changes = Vec::new();
    for k in 0..LEG_COUNT {
        let t = temps_c[k];
        if !t.is_finite() {
            continue;
        }
        let level = th.level(prev[k], t);
        if level >= TempLevel::Warn {
            derate = derate.min(th.derate(t));
        }
        if level != prev[k] {
            levels[k] = level;
            changes.push(LevelChange {
                leg: k,
                from: prev[k],
                to: level,
                temp_c: t,
            });
        }
    }
    Assessment {
        levels,
        derate,
        changes,
    }
}

/// The event a level change is reported with (`leg` is the leg's name), if any.
pub fn change_text(c: &LevelChange, leg: &str, th: &Thresholds) -> Option<(Severity, String)> {
    let t = c.temp_c;
    let (t_max, t_warn, t_crit) = (th.max_c, th.warn_c, th.critical_c);
    match (c.from, c.to) {
        (_, TempLevel::Critical) => Some((
            Severity::Critical,
            format!(
                "{leg} winding {t:.1} °C ≥ {t_crit:.0} °C (T_max {t_max:.0} °C − {TEMP_CRITICAL_MARGIN_K:.0} K)"
            ),
        )),
        (TempLevel::Normal, TempLevel::Warn) => Some((
            Severity::Warning,
            format!(
                "{leg} winding {t:.1} °C ≥ {t_warn:.0} °C ({:.0} % of T_max): derating",
                th.warn_fraction * 100.0
            ),
        )),
        (TempLevel::Critical, TempLevel::Warn) => Some((
            Severity::Info,
            format!("{leg} winding {t:.1} °C back below {t_crit:.0} °C (still derating)"),
        )),
        (_, TempLevel::Normal) => Some((
            Severity::Info,
            format!("{leg} winding {t:.1} °C: temperature normal again"),
        )),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn th() -> Thresholds {
        Thresholds::new(&Config::default())
    }

    #[test]
    fn levels_rise_with_temperature_and_fall_with_hysteresis() {
        let th = th();
        let n = TempLevel::Normal;
        assert_eq!(th.level(n, th.warn_c - 0.1), TempLevel::Normal);
        assert_eq!(th.level(n, th.warn_c), TempLevel::Warn);
        assert_eq!(th.level(n, th.critical_c), TempLevel::Critical);
        // Down: the level holds until TEMP_HYSTERESIS_K below its threshold.
        let c = TempLevel::Critical;
        assert_eq!(th.level(c, th.critical_c - 1.0), TempLevel::Critical);
        assert_eq!(
            th.level(c, th.critical_c - TEMP_HYSTERESIS_K),
            TempLevel::Warn
        );
        assert_eq!(th.level(TempLevel::Warn, th.warn_c - 1.0), TempLevel::Warn);
        assert_eq!(th.level(TempLevel::Warn, th.warn_c - TEMP_HYSTERESIS_K), n);
    }

    #[test]
    fn the_hottest_winding_sets_the_derating() {
        let th = th();
        let mut temps = [25.0; LEG_COUNT];
        let a = assess(&[TempLevel::Normal; LEG_COUNT], &temps, &th);
        assert_eq!(a.derate, 1.0);
        assert!(a.changes.is_empty());
        temps[2] = 0.5 * (th.warn_c + th.critical_c);
        temps[4] = th.critical_c + 1.0;
        temps[5] = f64::NAN;
        let a = assess(&[TempLevel::Normal; LEG_COUNT], &temps, &th);
        assert_eq!(a.levels[2], TempLevel::Warn);
        assert_eq!(a.levels[4], TempLevel::Critical);
        assert_eq!(
            a.levels[5],
            TempLevel::Normal,
            "a missing reading keeps its level"
        );
        assert!((a.derate - th.derate_min).abs() < 1e-12, "{}", a.derate);
        assert_eq!(a.changes.len(), 2);
        let mid = th.derate(temps[2]);
        assert!(mid > th.derate_min && mid < 1.0);
        let text = change_text(&a.changes[1], "leg 4", &th).map(|(s, _)| s);
        assert_eq!(text, Some(Severity::Critical));
    }
}
