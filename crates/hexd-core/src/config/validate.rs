//! Validation: what the range table ([`NUMERIC_KEYS`]) checks for every numeric key, and what
//! a range cannot say (relations between keys, addresses, names), next to each other.

use super::*;
use std::collections::HashMap;

#[derive(Default)]
struct Validator {
    issues: Vec<ConfigIssue>,
}

impl Validator {
    fn issue(&mut self, path: impl Into<String>, reason: impl Into<String>) {
        self.issues.push(ConfigIssue {
            path: path.into(),
            reason: reason.into(),
        });
    }
    fn finite(&mut self, path: &str, x: f64) -> bool {
        if x.is_finite() {
            true
        } else {
            self.issue(path, "must be a finite number");
            false
        }
    }
    fn range(&mut self, path: &str, x: f64, lo: f64, hi: f64, why: &str) {
        if self.finite(path, x) && !(lo..=hi).contains(&x) {
            self.issue(path, format!("{why}, found {}", fmt_f64(x)));
        }
    }
    fn finish(self) -> Result<(), ConfigError> {
        if self.issues.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::Invalid(self.issues))
        }
    }
}

impl Config {
    /// Check ranges and consistency; every problem is reported with its key path.
    ///
    /// Every numeric key's range is in one table, [`NUMERIC_KEYS`] (also what `/params` and
    /// PARAM_SET accept); what a range cannot say (relations between keys, addresses, names) each
    /// section checks below, and the relations between sections are here.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mut v = Validator::default();
        let r = &self.robot;
        r.validate(&mut v);
        validate_legs(&self.legs, r, &mut v);
        self.motor.validate(&mut v);
        self.can.validate(&mut v);
        self.reactive_stand.validate(&mut v);
        self.walk.validate(&mut v);
        self.http.validate(&mut v);
        self.mavlink.validate(&mut v);
        self.sim.validate(&mut v);
        self.imu.validate(&mut v);

        // Between sections.
        if self.stand.angle_rad.abs() > r.joint_limit_rad {
            v.issue("stand.angle_rad", "must lie within ±robot.joint_limit_rad");
        }
        if self.walk.offset_rad.abs() > r.joint_limit_rad {
            v.issue("walk.offset_rad", "must lie within ±robot.joint_limit_rad");
        }
        // Only the share law extends a stance; eq. 35 leaves the whole duty range usable.
        if self.reactive_walk.law == ReactiveWalkLaw::Share
            && self.walk.duty + self.reactive_walk.max_duty_extension > 0.9
        {
            v.issue(
                "reactive_walk.max_duty_extension",
                "walk.duty + reactive_walk.max_duty_extension must be ≤ 0.9 (a leg needs a tenth \
                 of the stride to recirculate)",
            );
        }
        // A shorter stance than the double support allows would leave a lone leg's side with
        // no leg on the ground at its ends.
        if self.reactive_walk.law == ReactiveWalkLaw::Share
            && self.reactive_walk.max_duty_shortening > 2.0 * self.walk.duty - 1.0 + 1e-9
        {
            v.issue(
                "reactive_walk.max_duty_shortening",
                "must be ≤ 2·walk.duty − 1 (the stride's double support: a shorter stance leaves \
                 a leg alone on its side of its tripod without a side-mate on the ground)",
            );
        }
        if self.walk.heat_slow_fraction >= self.safety.temp_warn_fraction {
            v.issue(
                "walk.heat_slow_fraction",
                "must be below safety.temp_warn_fraction (the walk slows before the warning)",
            );
        }
        if self.sim.watchdog_timeout_s > 0.0
            && 2.0 / self.control.rate_hz > self.sim.watchdog_timeout_s
        {
            v.issue(
                "control.rate_hz",
                format!(
                    "must be at least {} Hz: two control cycles must fit in the drive watchdog (sim.watchdog_timeout_s = {} s), else the axes trip WATCHDOG_TIMER_EXPIRED between two inputs",
                    2.0 / self.sim.watchdog_timeout_s,
                    self.sim.watchdog_timeout_s
                ),
            );
        }
        if self.can.feedback_rate_hz > 0.0
            && 2000.0 / self.can.feedback_rate_hz > self.can.drive_timeout_ms as f64
        {
            v.issue(
                "can.feedback_rate_hz",
                format!(
                    "must be 0 (the control rate) or at least {} Hz: two encoder messages must fit in can.drive_timeout_ms ({} ms), else every axis reads as lost (no feedback)",
                    2000.0 / self.can.drive_timeout_ms as f64,
                    self.can.drive_timeout_ms
                ),
            );
        }
        if self.sim.plant_rate_hz < self.control.rate_hz {
            v.issue(
                "sim.plant_rate_hz",
                format!(
                    "must be ≥ control.rate_hz ({} Hz): the plant steps at least once per cycle",
                    self.control.rate_hz
                ),
            );
        }

        check_ranges(self, &mut v);
        v.finish()
    }
}

impl RobotConfig {
    /// What the range table cannot say: the legs must reach past the belly.
    fn validate(&self, v: &mut Validator) {
        if self.body_height_m / 2.0 >= self.leg_length_m {
            v.issue(
                "robot.leg_length_m",
                "must exceed half the body height or the robot cannot stand",
            );
        }
    }
}

impl LegConfig {
    /// One leg on its own (`legs[i]`) and against the body; the ids and names are checked
    /// against each other in [`validate_legs`].
    fn validate(&self, i: usize, robot: &RobotConfig, v: &mut Validator) {
        if self.node_id > 62 {
            v.issue(
                format!("legs[{i}].node_id"),
                format!(
                    "{} is outside 0..=62 (63 is the broadcast id)",
                    self.node_id
                ),
            );
        }
        if self.name.is_empty() {
            v.issue(format!("legs[{i}].name"), "must not be empty");
        }
        if self.direction != 1 && self.direction != -1 {
            v.issue(
                format!("legs[{i}].direction"),
                format!("must be 1 or -1, found {}", self.direction),
            );
        }
        if let Some(bus) = &self.bus
            && let Err(reason) = check_bus_name(bus)
        {
            v.issue(format!("legs[{i}].bus"), reason);
        }
        v.finite(&format!("legs[{i}].hip_x_m"), self.hip_x_m);
        v.finite(&format!("legs[{i}].hip_y_m"), self.hip_y_m);
        if self.hip_x_m.abs() > robot.body_length_m / 2.0 {
            v.issue(
                format!("legs[{i}].hip_x_m"),
                "hip lies outside the body length",
            );
        }
    }
}

/// The `legs` array: six of them, each valid, on the side the leg order says, with distinct
/// node ids and names.
fn validate_legs(legs: &[LegConfig], robot: &RobotConfig, v: &mut Validator) {
    if legs.len() != LEG_COUNT {
        v.issue(
            "legs",
            format!("exactly {LEG_COUNT} legs required, found {}", legs.len()),
        );
    }
    let mut seen_ids: HashMap<u8, usize> = HashMap::new();
    let mut seen_names: HashMap<&str, usize> = HashMap::new();
    for (i, leg) in legs.iter().enumerate() {
        leg.validate(i, robot, v);
        if let Some(j) = seen_ids.insert(leg.node_id, i) {
            v.issue(
                format!("legs[{i}].node_id"),
                format!("duplicate of legs[{j}]"),
            );
            seen_ids.insert(leg.node_id, j);
        }
        if !leg.name.is_empty()
            && let Some(j) = seen_names.insert(leg.name.as_str(), i)
        {
            v.issue(format!("legs[{i}].name"), format!("duplicate of legs[{j}]"));
            seen_names.insert(leg.name.as_str(), j);
        }
        let expect_left = i < 3;
        if legs.len() == LEG_COUNT && (leg.hip_y_m > 0.0) != expect_left {
            v.issue(
                format!("legs[{i}].hip_y_m"),
                format!(
                    "leg {i} must be on the {} side (y {} 0) per the leg order",
                    if expect_left { "left" } else { "right" },
                    if expect_left { ">" } else { "<" }
                ),
            );
        }
    }
}

impl MotorConfig {
    /// The winding's limit must lie above the air it sheds heat to.
    fn validate(&self, v: &mut Validator) {
        if self.max_temp_c <= self.ambient_temp_c {
            v.issue("motor.max_temp_c", "must be above motor.ambient_temp_c");
        }
    }
}

impl CanConfig {
    /// The interface must parse; a drive may not be called lost between two of its heartbeats;
    /// the reconnect back-off must grow.
    fn validate(&self, v: &mut Validator) {
        if let Err(reason) = CanInterface::parse(&self.interface) {
            v.issue("can.interface", reason);
        }
        if self.slow_feedback_rate_hz > 0.0
            && self.drive_timeout_ms as f64 <= 1000.0 / self.slow_feedback_rate_hz
        {
            v.issue(
                "can.drive_timeout_ms",
                "must be longer than one heartbeat period (1000 / can.slow_feedback_rate_hz)",
            );
        }
        if self.reconnect_min_ms > self.reconnect_max_ms {
            v.issue(
                "can.reconnect_min_ms",
                "must be > 0 and ≤ can.reconnect_max_ms",
            );
        }
    }
}

impl ReactiveStandConfig {
    /// Re-engaging below the convergence threshold would chatter: the two need hysteresis.
    fn validate(&self, v: &mut Validator) {
        if self.reengage_torque_nm <= self.converge_torque_nm {
            v.issue(
                "reactive_stand.reengage_torque_nm",
                "must exceed reactive_stand.converge_torque_nm (hysteresis)",
            );
        }
    }
}

impl WalkConfig {
    /// The gait's relations; the slow-before-warning relation needs `safety`, so it is in
    /// [`Config::validate`].
    fn validate(&self, v: &mut Validator) {
        if self.max_period_s < self.period_s {
            v.issue("walk.max_period_s", "must be ≥ walk.period_s");
        }
        // The clock clamps the blend (`corner_fraction`) to min(duty, 1 − duty) itself, so a
        // duty set near its edges at run time (PARAM_SET, PATCH /params) does not collide.
        if self.yield_current_fraction >= self.stall_current_fraction {
            v.issue(
                "walk.yield_current_fraction",
                "must be below walk.stall_current_fraction (a yielding leg must leave the stall)",
            );
        }
    }
}

impl HttpConfig {
    /// The listen address, a token long enough to mean something, and an idle timeout that
    /// does not cut a slow request short.
    fn validate(&self, v: &mut Validator) {
        if self.listen.parse::<std::net::SocketAddr>().is_err() {
            v.issue("http.listen", "must be an IP:PORT socket address");
        }
        if let Some(t) = &self.token {
            if t.len() < 8 {
                v.issue("http.token", "must be at least 8 characters");
            }
            // The header's token is trimmed (RFC 6750 §2.1 allows no spaces in it): a token
            // with white space at an end, or of nothing else, could never be presented.
            if t.trim() != t || t.chars().any(char::is_control) {
                v.issue(
                    "http.token",
                    "must not start or end with white space nor hold control characters (the Authorization header's token is trimmed, so nobody could log in)",
                );
            }
        }
        if self.idle_timeout_ms <= self.request_timeout_ms {
            v.issue(
                "http.idle_timeout_ms",
                format!(
                    "must be longer than http.request_timeout_ms ({} ms): a request may take that long with no byte sent",
                    self.request_timeout_ms
                ),
            );
        }
    }
}

impl MavlinkConfig {
    /// Addresses, the vehicle type and the signing key's form.
    fn validate(&self, v: &mut Validator) {
        match self.listen.parse::<std::net::SocketAddr>() {
            Err(_) => v.issue("mavlink.listen", "must be an IP:PORT socket address"),
            Ok(a) if a.ip().is_multicast() => v.issue(
                "mavlink.listen",
                "must be a unicast address (or 0.0.0.0 / ::), not a multicast group: hexd answers from the address it listens on",
            ),
            Ok(std::net::SocketAddr::V4(a)) if a.ip().is_broadcast() => v.issue(
                "mavlink.listen",
                "must be a unicast address (or 0.0.0.0), not the broadcast address",
            ),
            Ok(_) => {}
        }
        for (i, p) in self.peers.iter().enumerate() {
            if p.parse::<std::net::SocketAddr>().is_err() {
                v.issue(
                    format!("mavlink.peers[{i}]"),
                    "must be an IP:PORT socket address",
                );
            }
        }
        if !MAV_TYPES.contains(&self.vehicle_type.as_str()) {
            v.issue(
                "mavlink.vehicle_type",
                format!("unknown MAV_TYPE, use one of {}", MAV_TYPES.join(", ")),
            );
        }
        if self.gcs_system_id == self.system_id {
            v.issue(
                "mavlink.gcs_system_id",
                format!(
                    "is hexd's own mavlink.system_id ({}): the ground station needs an id of its own",
                    self.system_id
                ),
            );
        }
        for (i, id) in self.extra_gcs_system_ids.iter().enumerate() {
            if *id == 0 || *id == self.system_id {
                v.issue(
                    format!("mavlink.extra_gcs_system_ids[{i}]"),
                    format!(
                        "{id} is not a ground station's id (0 is broadcast, {} is hexd's own)",
                        self.system_id
                    ),
                );
            }
        }
        if let Some(k) = &self.signing_key
            && (k.len() != 64 || !k.chars().all(|c| c.is_ascii_hexdigit()))
        {
            v.issue(
                "mavlink.signing_key",
                "must be 64 hex characters (32 bytes)",
            );
        } else if let Some(k) = &self.signing_key
            && k.chars().all(|c| c == '0')
        {
            v.issue(
                "mavlink.signing_key",
                "must not be all zeros (a key anyone can guess signs nothing)",
            );
        }
    }
}

impl SimConfig {
    /// The terrain spec and the centre-of-mass offset (a vector the range table does not
    /// hold); the plant rate against the control rate is in [`Config::validate`].
    fn validate(&self, v: &mut Validator) {
        if let Err(reason) = TerrainSpec::parse(&self.terrain) {
            v.issue("sim.terrain", reason);
        }
        for (i, c) in self.plant_variation.com_offset_m.iter().enumerate() {
            v.range(
                &format!("sim.plant_variation.com_offset_m[{i}]"),
                *c,
                -0.1,
                0.1,
                "must lie within ±0.1 m",
            );
        }
    }
}

impl ImuConfig {
    /// The source must parse; a sample goes stale before it is lost.
    fn validate(&self, v: &mut Validator) {
        if let Err(e) = crate::model::attitude::ImuSourceSpec::parse(&self.source) {
            v.issue("imu.source", e);
        }
        if self.lost_s <= self.stale_s {
            v.issue("imu.lost_s", "must be above imu.stale_s");
            v.issue("imu.stale_s", "must be below imu.lost_s");
        }
    }
}

/// The [`NUMERIC_KEYS`] entry of one key path (`walk.duty`), if it has one.
pub fn numeric_key(path: &str) -> Option<&'static NumericKey> {
    NUMERIC_KEYS.iter().find(|k| k.path == path)
}

/// The range of one key, as the config file's comments write it.
pub fn range_text(k: &NumericKey) -> String {
    range_note(k.min, k.max)
}

/// `[range MIN..=MAX]`, as the shipped file writes a range after a key's value.
pub(super) fn range_note(min: f64, max: f64) -> String {
    format!("[range {min}..={max}]")
}

/// Refuse every numeric key outside its [`NUMERIC_KEYS`] range, unless an earlier check already
/// named that key (one reason per key is clearer than two).
fn check_ranges(cfg: &Config, v: &mut Validator) {
    for k in NUMERIC_KEYS {
        let x = (k.get)(cfg);
        if v.issues.iter().any(|i| i.path == k.path) {
            continue;
        }
        if !x.is_finite() {
            v.issue(k.path, "must be a finite number");
        } else if !(k.min..=k.max).contains(&x) {
            v.issue(
                k.path,
                format!(
                    "must be in {}..={}, found {}",
                    fmt_f64(k.min),
                    fmt_f64(k.max),
                    (k.show)(cfg)
                ),
            );
        }
    }
}
