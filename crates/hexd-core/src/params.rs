//! Tunable parameters: one table, served identically over MAVLink (PARAM_*) and HTTP (/params).
//!
//! Each parameter maps to one config field, has a validated range and a MAVLink-safe name
//! (≤ 16 characters). The control loop owns the live [`Config`]; links read values from the
//! snapshot and change them with `Command::SetParams`, which goes through [`apply`].

use crate::config::{Config, KeyDoc, LiveKey, NumericKey, ValidConfig, fmt_f64};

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

/// One parameter: a config key declared live (`live [index, "NAME"]` in
/// `crate::config::keys`). Its range, accessors, unit and description are the key's own: one
/// declaration, so a value the config file accepts is a value PARAM_SET and `PUT /params`
/// accept, and the reverse (before, `walk.duty` took 0.05–0.95 from the file but 0.3–0.9 live,
/// so `GET /params` could report a value outside its own range).
pub type ParamSpec = LiveKey;

impl LiveKey {
    /// The config key behind the parameter. Every live key is a numeric key (a unit test
    /// checks them all), so the fallback — an empty range nothing can be set to — is never taken.
    fn numeric_key(&self) -> &'static NumericKey {
        crate::config::numeric_key(self.key).unwrap_or(&NumericKey::NONE)
    }

    /// The key's declaration (doc and unit).
    fn key_doc(&self) -> Option<&'static KeyDoc> {
        let (section, name) = self.key.rsplit_once('.')?;
        crate::config::SECTIONS
            .iter()
            .find(|s| s.path == section)?
            .keys
            .iter()
            .find(|k| k.name == name)
    }

    /// Smallest accepted value (the config key's).
    pub fn min(&self) -> f64 {
        self.numeric_key().min
    }

    /// Largest accepted value (the config key's).
    pub fn max(&self) -> f64 {
        self.numeric_key().max
    }

    /// The live value in `cfg`.
    pub fn get(&self, cfg: &Config) -> f64 {
        (self.numeric_key().get)(cfg)
    }

    fn set(&self, cfg: &mut Config, v: f64) {
        (self.numeric_key().set)(cfg, v)
    }

    /// The key's unit (empty for a plain number or a fraction).
    pub fn unit(&self) -> &'static str {
        self.key_doc().map_or("", |k| k.unit)
    }

    /// The first sentence of the key's doc, and the key: `… (reactive_stand.k_mean)`.
    pub fn description(&self) -> String {
        let first = self
            .key_doc()
            .map(KeyDoc::first_sentence)
            .unwrap_or_default();
        format!("{first} ({})", self.key)
    }
}

/// The parameter table, in the order PARAM_REQUEST_LIST sends it (each key's declared index).
pub static PARAMS: &[ParamSpec] = crate::config::LIVE_KEYS;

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
            value: p.get(cfg),
            min: p.min(),
            max: p.max(),
            unit: p.unit().to_string(),
            description: p.description(),
        })
        .collect()
}

/// Errors of a parameter change.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("unknown parameter {0}")]
    Unknown(String),
    #[error("{name} = {} is outside [{}, {}]", fmt_f64(*value), fmt_f64(*min), fmt_f64(*max))]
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
pub fn apply(cfg: &Config, changes: &[(String, f64)]) -> Result<ValidConfig, ParamError> {
    let mut next = cfg.clone();
    for (name, value) in changes {
        let spec = find(name).ok_or_else(|| ParamError::Unknown(name.clone()))?;
        if !value.is_finite() || *value < spec.min() || *value > spec.max() {
            return Err(ParamError::OutOfRange {
                name: name.clone(),
                value: *value,
                min: spec.min(),
                max: spec.max(),
            });
        }
        spec.set(&mut next, *value);
    }
    ValidConfig::new(next).map_err(|e| {
        ParamError::Inconsistent(
            e.issues()
                .iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join("; "),
        )
    })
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
            assert!(p.min() < p.max());
        }
    }

    /// Every parameter is a config key: its range is the key's (one table, so `GET /params`
    /// never reports a value outside its own range), and setting it writes that key.
    #[test]
    fn every_parameter_is_a_config_key_with_its_range() {
        let cfg = Config::default();
        for p in PARAMS {
            let k = crate::config::numeric_key(p.key)
                .unwrap_or_else(|| panic!("{}: no config key {}", p.name, p.key));
            assert_eq!((p.min(), p.max()), (k.min, k.max), "{}", p.name);
            // The range's ends are accepted live, as they are from the file (unless another
            // key's consistency check objects: then the reason says so).
            for end in [k.min, k.max] {
                match apply(&cfg, &[(p.name.to_string(), end)]) {
                    Ok(next) => assert_eq!((k.get)(&next), end, "{} = {end}", p.name),
                    Err(ParamError::Inconsistent(why)) => assert!(!why.is_empty()),
                    Err(e) => panic!("{} = {end}: {e}", p.name),
                }
            }
        }
    }

    /// `api/mavlink.md`'s parameter table gives each parameter's range and config key as this
    /// table has them.
    #[test]
    fn the_mavlink_doc_lists_every_parameter_with_its_range() {
        let doc = include_str!("../../../api/mavlink.md");
        for p in PARAMS {
            let row = doc
                .lines()
                .find(|l| l.starts_with(&format!("| `{}` |", p.name)))
                .unwrap_or_else(|| panic!("{} is not in api/mavlink.md", p.name));
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            let range: Vec<f64> = cells[3]
                .split('…')
                .map(|x| x.trim().replace('−', "-").parse().expect("a number"))
                .collect();
            assert_eq!(range, vec![p.min(), p.max()], "{row}");
            assert!(row.contains(&format!("(`{}`)", p.key)), "{row}");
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
