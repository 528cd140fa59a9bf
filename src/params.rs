//! Tunable parameters: one table, served identically over MAVLink (PARAM_*) and HTTP (/params).
//!
//! Each parameter maps to one config field, has a validated range and a MAVLink-safe name
//! (≤ 16 characters). The control loop owns the live [`Config`]; links read values from the
//! snapshot and change them with `Command::SetParams`, which goes through [`apply`].

use crate::config::Config;

/// One tunable parameter's current value (this module's table, at its live value).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct ParamValue {
    /// MAVLink-compatible name, ≤ 16 characters, e.g. `RS_K_MEAN`.
    pub name: String,
    pub value: f64,
    pub min: f64,
    pub max: f64,
    pub unit: String,
    pub description: String,
}

/// One parameter: name, unit, range, description and how to read/write it in the config.
pub struct ParamSpec {
    pub name: &'static str,
    pub unit: &'static str,
    pub min: f64,
    pub max: f64,
    pub description: &'static str,
    pub get: fn(&Config) -> f64,
    pub set: fn(&mut Config, f64),
}

macro_rules! param {
    ($name:literal, $unit:literal, $min:expr, $max:expr, $desc:literal, $($field:ident).+) => {
        ParamSpec {
            name: $name,
            unit: $unit,
            min: $min,
            max: $max,
            description: $desc,
            get: |c: &Config| c.$($field).+ as f64,
            set: |c: &mut Config, v: f64| c.$($field).+ = v as _,
        }
    };
}

/// The parameter table, in the order PARAM_REQUEST_LIST sends it.
pub static PARAMS: &[ParamSpec] = &[
    param!(
        "RS_K_MEAN",
        "rad/s/Nm",
        0.0,
        10.0,
        "Reactive stand mean-torque gain (kappa_m)",
        reactive_stand.k_mean
    ),
    param!(
        "RS_K_DIFF",
        "rad/s/Nm",
        0.0,
        10.0,
        "Reactive stand difference-torque gain (kappa_d)",
        reactive_stand.k_diff
    ),
    param!(
        "RS_RATE_MAX",
        "rad/s",
        0.01,
        2.0,
        "Reactive stand per-leg rate limit (kappa_sigma)",
        reactive_stand.rate_max_rad_s
    ),
    param!(
        "RS_FILT_TAU",
        "s",
        0.001,
        1.0,
        "Reactive stand torque filter time constant",
        reactive_stand.filter_tau_s
    ),
    param!(
        "RS_CONV_TQ",
        "Nm",
        0.01,
        5.0,
        "Reactive stand convergence torque threshold",
        reactive_stand.converge_torque_nm
    ),
    param!(
        "RS_REENG_TQ",
        "Nm",
        0.02,
        10.0,
        "Reactive stand re-engagement torque threshold",
        reactive_stand.reengage_torque_nm
    ),
    param!(
        "RW_K_PHASE",
        "rad/s/Nm",
        0.0,
        5.0,
        "Reactive walk phase-offset gain (kappa_d, eq. 35)",
        reactive_walk.k_phase
    ),
    param!(
        "RW_MAX_OFS",
        "rad",
        0.0,
        1.0,
        "Reactive walk phase-offset bound",
        reactive_walk.max_offset_rad
    ),
    param!(
        "WALK_PERIOD",
        "s",
        0.3,
        5.0,
        "Buehler clock stride period at full speed (t_c)",
        walk.period_s
    ),
    param!(
        "WALK_DUTY",
        "",
        0.3,
        0.9,
        "Stance duty factor (d)",
        walk.duty
    ),
    param!(
        "WALK_SWEEP",
        "rad",
        0.1,
        1.5,
        "Stance sweep angle (phi_s)",
        walk.sweep_rad
    ),
    param!(
        "WALK_OFFSET",
        "rad",
        -0.5,
        0.5,
        "Stance centre offset (phi_0)",
        walk.offset_rad
    ),
    param!(
        "WALK_TURN_GAIN",
        "",
        0.0,
        1.0,
        "Sweep change per unit turn command",
        walk.turn_gain
    ),
    param!(
        "STAND_ANGLE",
        "rad",
        -0.5,
        0.5,
        "Open-loop stand leg angle",
        stand.angle_rad
    ),
    param!(
        "STAND_TIME",
        "s",
        0.2,
        10.0,
        "Open-loop stand duration",
        stand.duration_s
    ),
    param!(
        "FS_GCS_TIMEOUT",
        "s",
        0.5,
        600.0,
        "Ground-station heartbeat loss timeout while walking",
        mavlink.gcs_timeout_s
    ),
    param!(
        "TEMP_WARN_FRAC",
        "",
        0.1,
        0.99,
        "Over-temperature warning as a fraction of T_max",
        safety.temp_warn_fraction
    ),
    param!(
        "LEG_RATE_MAX",
        "rad/s",
        0.5,
        60.0,
        "Safety-stage limit on commanded leg speed",
        safety.max_leg_rate_rad_s
    ),
];

/// Look a parameter up by name (exact, case-sensitive as MAVLink is).
pub fn find(name: &str) -> Option<&'static ParamSpec> {
    PARAMS.iter().find(|p| p.name == name)
}

/// Current values of every parameter.
pub fn values(cfg: &Config) -> Vec<ParamValue> {
    PARAMS
        .iter()
        .map(|p| ParamValue {
            name: p.name.to_string(),
            value: (p.get)(cfg),
            min: p.min,
            max: p.max,
            unit: p.unit.to_string(),
            description: p.description.to_string(),
        })
        .collect()
}

/// Errors of a parameter change.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("unknown parameter {0}")]
    Unknown(String),
    #[error("{name} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        name: String,
        value: f64,
        min: f64,
        max: f64,
    },
    #[error("{0}")]
    Inconsistent(String),
}

/// Apply a set of changes to a copy of `cfg`: all or nothing. Each value must be finite and in
/// range, and the result must still pass [`Config::validate`] (e.g. re-engage > converge).
pub fn apply(cfg: &Config, changes: &[(String, f64)]) -> Result<Config, ParamError> {
    let mut next = cfg.clone();
    for (name, value) in changes {
        let spec = find(name).ok_or_else(|| ParamError::Unknown(name.clone()))?;
        if !value.is_finite() || *value < spec.min || *value > spec.max {
            return Err(ParamError::OutOfRange {
                name: name.clone(),
                value: *value,
                min: spec.min,
                max: spec.max,
            });
        }
        (spec.set)(&mut next, *value);
    }
    next.validate().map_err(|e| {
        ParamError::Inconsistent(
            e.issues()
                .iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join("; "),
        )
    })?;
    Ok(next)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_fit_mavlink() {
        let mut seen = std::collections::HashSet::new();
        for p in PARAMS {
            assert!(p.name.len() <= 16, "{}", p.name);
            assert!(seen.insert(p.name), "duplicate {}", p.name);
            assert!(p.min < p.max);
        }
    }

    #[test]
    fn defaults_are_in_range() {
        let cfg = Config::default();
        for v in values(&cfg) {
            assert!(
                v.value >= v.min && v.value <= v.max,
                "{} = {}",
                v.name,
                v.value
            );
        }
    }

    #[test]
    fn set_in_range_and_refuse_out_of_range() {
        let cfg = Config::default();
        let next = apply(&cfg, &[("RS_K_MEAN".into(), 1.5)]).unwrap();
        assert_eq!(next.reactive_stand.k_mean, 1.5);
        assert!(matches!(
            apply(&cfg, &[("RS_K_MEAN".into(), 11.0)]),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            apply(&cfg, &[("RS_K_MEAN".into(), f64::NAN)]),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            apply(&cfg, &[("NOPE".into(), 1.0)]),
            Err(ParamError::Unknown(_))
        ));
    }

    #[test]
    fn all_or_nothing_and_consistency() {
        let cfg = Config::default();
        // Re-engage threshold below the convergence threshold is inconsistent.
        let r = apply(
            &cfg,
            &[("RS_K_MEAN".into(), 2.0), ("RS_REENG_TQ".into(), 0.05)],
        );
        assert!(matches!(r, Err(ParamError::Inconsistent(_))), "{r:?}");
    }
}
