//! Typed configuration: one TOML file is the one place a user tunes the robot.
//!
//! Every struct denies unknown fields so a typo fails at start-up instead of silently using a
//! default, and [`Config::validate`] checks ranges and consistency, naming the key path and the
//! reason for every problem it finds (all of them, not just the first).
//!
//! Defaults are the X-RHex-like values of `config/xrhex.toml`; a file may omit any section.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

#[macro_use]
mod declare;
mod generate;
mod interface;
mod keys;
#[cfg(test)]
mod tests;
mod validate;

pub use declare::{KeyDoc, LiveKey, NumericKey, SectionDoc, ShowNumber, fmt_f64};
pub use generate::{default_toml, key_table_markdown};
pub use interface::*;
pub use keys::*;
pub use validate::{numeric_key, range_text};

/// Number of legs (and hip motors). RHex-class robots have exactly six.
pub const LEG_COUNT: usize = 6;

/// One problem with the configuration: where it is and why it is wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigIssue {
    /// Key path, e.g. `legs[3].node_id`.
    pub path: String,
    /// Human-readable reason, e.g. `duplicate of legs[1]`.
    pub reason: String,
}

impl fmt::Display for ConfigIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path, self.reason)
    }
}

/// Errors of the config layer.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// The TOML did not parse or did not match the schema (unknown key, wrong type).
    #[error("{path}: {reason}")]
    Parse { path: String, reason: String },
    /// The file parsed but some values are out of range or inconsistent.
    #[error("invalid configuration:\n{}", .0.iter().map(|i| format!("  {i}")).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<ConfigIssue>),
}

impl ConfigError {
    /// All issues as `path: reason` lines (one for a parse error).
    pub fn issues(&self) -> Vec<ConfigIssue> {
        match self {
            ConfigError::Io { path, source } => vec![ConfigIssue {
                path: path.clone(),
                reason: source.to_string(),
            }],
            ConfigError::Parse { path, reason } => vec![ConfigIssue {
                path: path.clone(),
                reason: reason.clone(),
            }],
            ConfigError::Invalid(v) => v.clone(),
        }
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub robot: RobotConfig,
    /// Exactly six legs in the order of ARCHITECTURE.md §3 (0 left-front … 5 right-rear).
    pub legs: Vec<LegConfig>,
    pub motor: MotorConfig,
    pub can: CanConfig,
    pub drive: DriveConfig,
    pub control: ControlConfig,
    pub sit: SitConfig,
    pub stand: StandConfig,
    pub reactive_stand: ReactiveStandConfig,
    pub walk: WalkConfig,
    pub reactive_walk: ReactiveWalkConfig,
    pub safety: SafetyConfig,
    pub http: HttpConfig,
    pub mavlink: MavlinkConfig,
    pub record: RecordConfig,
    pub sim: SimConfig,
    pub imu: ImuConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            robot: RobotConfig::default(),
            legs: default_legs(),
            motor: MotorConfig::default(),
            can: CanConfig::default(),
            drive: DriveConfig::default(),
            control: ControlConfig::default(),
            sit: SitConfig::default(),
            stand: StandConfig::default(),
            reactive_stand: ReactiveStandConfig::default(),
            walk: WalkConfig::default(),
            reactive_walk: ReactiveWalkConfig::default(),
            safety: SafetyConfig::default(),
            http: HttpConfig::default(),
            mavlink: MavlinkConfig::default(),
            record: RecordConfig::default(),
            sim: SimConfig::default(),
            imu: ImuConfig::default(),
        }
    }
}

/// A configuration that passed [`Config::validate`]: the constructors that rely on the checks
/// (the controller, the drive layer, the simulator, the app) take this, so a config is
/// validated once where it enters — a file, the command line, a parameter change — and never
/// again below. It reads as a [`Config`] (`Deref`); changing it means going back to a
/// [`Config`] and through [`ValidConfig::new`] again.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidConfig(Config);

impl ValidConfig {
    /// Validate `cfg`; every problem is named by its key path.
    pub fn new(cfg: Config) -> Result<ValidConfig, ConfigError> {
        cfg.validate()?;
        Ok(ValidConfig(cfg))
    }

    /// The same configuration on the built-in simulator (`serve --sim`): `can.interface` is
    /// the one key it changes, and `sim` is always a valid interface, so the result is valid
    /// without a second check.
    pub fn on_sim(mut self) -> ValidConfig {
        self.0.can.interface = "sim".into();
        self
    }

    /// The plain configuration, to change and validate again.
    pub fn into_inner(self) -> Config {
        self.0
    }
}

impl std::ops::Deref for ValidConfig {
    type Target = Config;
    fn deref(&self) -> &Config {
        &self.0
    }
}

impl PartialEq<Config> for ValidConfig {
    fn eq(&self, other: &Config) -> bool {
        self.0 == *other
    }
}

impl Default for ValidConfig {
    /// The defaults are valid (`default_is_valid_and_round_trips` checks it).
    fn default() -> Self {
        ValidConfig(Config::default())
    }
}

impl Config {
    /// Parse TOML text (schema errors name the key path) without validating it: for a caller
    /// that changes it (command-line overrides) before [`ValidConfig::new`].
    pub fn parse_toml(text: &str) -> Result<Config, ConfigError> {
        let de = toml::Deserializer::parse(text).map_err(|e| ConfigError::Parse {
            path: "<file>".into(),
            reason: toml_reason(text, &e),
        })?;
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            ConfigError::Parse {
                path: if path == "." { "<file>".into() } else { path },
                reason: toml_reason(text, &e.into_inner()),
            }
        })?;
        Ok(cfg)
    }

    /// Parse TOML text and validate it.
    pub fn from_toml_str(text: &str) -> Result<ValidConfig, ConfigError> {
        ValidConfig::new(Config::parse_toml(text)?)
    }

    /// Read and parse a file without validating it (see [`Config::parse_toml`]).
    pub fn read(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Config::parse_toml(&text)
    }

    /// Read, parse and validate a file.
    pub fn load(path: &Path) -> Result<ValidConfig, ConfigError> {
        ValidConfig::new(Config::read(path)?)
    }

    /// The resolved configuration as TOML (what `check-config` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot render: {e}\n"))
    }

    /// Control period, s.
    pub fn control_dt_s(&self) -> f64 {
        1.0 / self.control.rate_hz
    }
}

/// MAV_TYPE names accepted for `mavlink.vehicle_type`.
pub const MAV_TYPES: [&str; 4] = ["GROUND_ROVER", "GENERIC", "SURFACE_BOAT", "QUADROTOR"];

/// The reason of a TOML error in one line, e.g. "unknown field `bogus_key`, expected one of
/// `rate_hz`, … (line 109, column 1)" (its `Display` starts with the location and puts the
/// reason after a source excerpt).
fn toml_reason(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().split_whitespace().collect::<Vec<_>>().join(" ");
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!("{message} (line {line}, column {column})")
        }
        None => message,
    }
}
