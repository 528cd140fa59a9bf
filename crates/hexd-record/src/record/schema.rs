//! The recording's topics and the JSON schema of each (the `jsonschema` encoding Foxglove
//! reads).

pub const TOPIC_OBSERVATION: &str = "/hexd/observation";
pub const TOPIC_TARGETS: &str = "/hexd/targets";
pub const TOPIC_TELEMETRY: &str = "/hexd/telemetry";
pub const TOPIC_COMMAND: &str = "/hexd/command";
pub const TOPIC_EVENTS: &str = "/hexd/events";
pub const TOPIC_CAN: &str = "/hexd/can";
pub const TOPIC_IMU: &str = "/hexd/imu";

/// (topic, schema name, JSON schema) of every channel, in channel-id order.
pub const CHANNELS: [(&str, &str, &str); 7] = [
    (TOPIC_OBSERVATION, "hexd.Observation", SCHEMA_OBSERVATION),
    (TOPIC_TARGETS, "hexd.Targets", SCHEMA_TARGETS),
    (TOPIC_TELEMETRY, "hexd.Telemetry", SCHEMA_TELEMETRY),
    (TOPIC_COMMAND, "hexd.Command", SCHEMA_COMMAND),
    (TOPIC_EVENTS, "foxglove.Log", SCHEMA_LOG),
    (TOPIC_CAN, "hexd.CanFrame", SCHEMA_CAN),
    (TOPIC_IMU, "hexd.Imu", SCHEMA_IMU),
];

const SCHEMA_IMU: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.Imu",
  "description": "The body attitude the control cycle had (imu.source), aviation convention: roll + right side down, pitch + nose up, yaw clockwise from above.",
  "type": "object",
  "properties": {
    "time_s": {"type": "number", "description": "control-loop time, s"},
    "source": {"type": "string", "description": "imu.source: none, sim or mavlink:…"},
    "freshness": {"type": "string", "enum": ["fresh", "stale", "lost"]},
    "age_s": {"type": ["number", "null"], "description": "age of the latest sample, s"},
    "roll_rad": {"type": ["number", "null"]},
    "pitch_rad": {"type": ["number", "null"]},
    "yaw_rad": {"type": ["number", "null"]},
    "roll_rate_rad_s": {"type": "number"},
    "pitch_rate_rad_s": {"type": "number"},
    "tilt_clock_factor": {"type": "number", "description": "the walks' tilt guard: clock factor (1 = not slowing)"}
  },
  "required": ["time_s", "source", "freshness", "roll_rate_rad_s", "pitch_rate_rad_s", "tilt_clock_factor"]
}"#;

const SCHEMA_OBSERVATION: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.Observation",
  "description": "What the control cycle measured, per leg (index 0 left-front … 5 right-rear).",
  "type": "object",
  "properties": {
    "time_s": {"type": "number", "description": "control-loop time, s"},
    "legs": {"type": "array", "minItems": 6, "maxItems": 6, "items": {
      "type": "object",
      "properties": {
        "index": {"type": "integer"},
        "angle_rad": {"type": "number", "description": "leg angle, 0 = straight down, + = toe forward, rad"},
        "velocity_rad_s": {"type": "number", "description": "leg angular velocity, rad/s"},
        "torque_nm": {"type": "number", "description": "hip torque from the measured Iq, N·m"},
        "current_a": {"type": "number", "description": "measured Iq, A"},
        "winding_temp_c": {"type": "number", "description": "winding temperature (drive reading or thermal model), °C"},
        "temp_source": {"type": "string", "description": "where winding_temp_c came from"},
        "online": {"type": "boolean", "description": "the axis answers on the bus"},
        "freshness": {"type": "string", "enum": ["fresh", "stale", "lost"]}
      },
      "required": ["index", "angle_rad", "velocity_rad_s", "torque_nm", "current_a", "winding_temp_c", "online", "freshness"]
    }}
  },
  "required": ["time_s", "legs"]
}"#;

const SCHEMA_TARGETS: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.Targets",
  "description": "What the control cycle sent to the drives (after the safety stage).",
  "type": "object",
  "properties": {
    "time_s": {"type": "number"},
    "state": {"type": "string", "enum": ["starting", "standby", "active", "fault"]},
    "behavior": {"type": "string"},
    "armed": {"type": "boolean"},
    "paused": {"type": "boolean"},
    "walk_speed": {"type": "number", "description": "walk speed command after ramping (the command the walk clock runs at now), -1..1"},
    "walk_turn": {"type": "number", "description": "turn command after ramping, -1..1"},
    "legs": {"type": "array", "minItems": 6, "maxItems": 6, "items": {
      "type": "object",
      "properties": {
        "index": {"type": "integer"},
        "angle_rad": {"type": "number", "description": "target leg angle, rad"},
        "velocity_rad_s": {"type": "number", "description": "velocity feed-forward, rad/s"}
      },
      "required": ["index", "angle_rad", "velocity_rad_s"]
    }}
  },
  "required": ["time_s", "state", "behavior", "armed", "legs"]
}"#;

const SCHEMA_TELEMETRY: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.Telemetry",
  "description": "Power and energy: copper loss is the paper's static cost Iq²·R per motor.",
  "type": "object",
  "properties": {
    "time_s": {"type": "number"},
    "copper_loss_w": {"type": "number", "description": "Σ Iq²·R, W"},
    "copper_loss_w_avg": {"type": "number", "description": "low-pass filtered copper loss, W"},
    "electrical_w": {"type": "number", "description": "bus power, W"},
    "bus_voltage_v": {"type": "number"},
    "bus_current_a": {"type": "number"},
    "energy_j": {"type": "number", "description": "electrical energy since start, J"},
    "copper_energy_j": {"type": "number", "description": "copper energy since start, J"},
    "cycle_time_us": {"type": "number", "description": "compute time of the previous control cycle, µs"},
    "legs": {"type": "array", "minItems": 6, "maxItems": 6, "items": {
      "type": "object",
      "properties": {
        "index": {"type": "integer"},
        "copper_loss_w": {"type": "number"},
        "copper_energy_j": {"type": "number"}
      },
      "required": ["index", "copper_loss_w", "copper_energy_j"]
    }}
  },
  "required": ["time_s", "copper_loss_w", "electrical_w", "energy_j", "copper_energy_j", "legs"]
}"#;

const SCHEMA_COMMAND: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.Command",
  "description": "An operator command as the control loop took it, with its answer.",
  "type": "object",
  "properties": {
    "time_s": {"type": "number"},
    "source": {"type": "string", "enum": ["http", "mavlink", "internal"]},
    "command": {"type": "string", "description": "set_behavior, arm, walk, pause, resume, set_params, gcs_link, gcs_lost, estop, calibrate"},
    "args": {"type": "object", "description": "the command's arguments"},
    "accepted": {"type": "boolean"},
    "refusal": {"type": ["string", "null"], "enum": ["denied", "temporarily_rejected", "invalid_value", "unavailable", null]},
    "reason": {"type": ["string", "null"], "description": "why it was refused"}
  },
  "required": ["time_s", "source", "command", "args", "accepted"]
}"#;

/// Foxglove's own `foxglove.Log` (https://docs.foxglove.dev/docs/visualization/message-schemas/log):
/// the Log panel lists these.
const SCHEMA_LOG: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "foxglove.Log",
  "description": "A log message",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "title": "time", "properties": {
      "sec": {"type": "integer", "minimum": 0},
      "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}
    }, "description": "Timestamp of log message"},
    "level": {"title": "foxglove.LogLevel", "type": "integer", "oneOf": [
      {"title": "UNKNOWN", "const": 0}, {"title": "DEBUG", "const": 1}, {"title": "INFO", "const": 2},
      {"title": "WARNING", "const": 3}, {"title": "ERROR", "const": 4}, {"title": "FATAL", "const": 5}
    ], "description": "Log level"},
    "message": {"type": "string", "description": "Log message"},
    "name": {"type": "string", "description": "Process or node name"},
    "file": {"type": "string", "description": "Filename"},
    "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"}
  }
}"#;

const SCHEMA_CAN: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "hexd.CanFrame",
  "description": "A raw CAN 2.0A data frame on the drive bus (ODrive CANSimple: id = node_id << 5 | cmd_id).",
  "type": "object",
  "properties": {
    "time_s": {"type": "number", "description": "the control cycle that sent or polled it, s"},
    "id": {"type": "integer", "minimum": 0, "maximum": 2047},
    "node_id": {"type": "integer", "minimum": 0, "maximum": 63},
    "cmd_id": {"type": "integer", "minimum": 0, "maximum": 31},
    "dlc": {"type": "integer", "minimum": 0, "maximum": 8},
    "data": {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255}, "maxItems": 8},
    "direction": {"type": "string", "enum": ["rx", "tx"]}
  },
  "required": ["time_s", "id", "dlc", "data", "direction"]
}"#;
