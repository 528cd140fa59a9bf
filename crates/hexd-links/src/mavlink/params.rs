//! The MAVLink parameter protocol over `hexd_core::params` (pure).
//!
//! Values come from `snapshot.params` (what the loop runs with); changes go to the supervisor as
//! `Command::SetParams`, which validates them with `hexd_core::params::apply`. Every value is sent as
//! REAL32.

use ::mavlink::dialects::ardupilotmega::{MavMessage, MavParamType, PARAM_VALUE_DATA};
use ::mavlink::types::CharArray;
use hexd_control::control::api::ParamValue;

/// A parameter name from a 16-byte, NUL-padded (not necessarily terminated) field.
pub fn name_from_wire(id: &CharArray<16>) -> Option<String> {
    id.to_str()
        .ok()
        .map(|s| s.trim_end_matches('\0').to_string())
}

/// The value a ground station meant: REAL32 carries about 7 digits, so `0.9_f32` is
/// 0.89999998 as f64. Taking the shortest decimal that round-trips the f32 gives back 0.9, so a
/// range edge such as WALK_DUTY ≤ 0.9 is settable. ±inf and NaN stay what they are, so that the
/// refusal names the value that was sent (±inf used to be reported as "NaN").
pub fn value_from_wire(v: f32) -> f64 {
    if !v.is_finite() {
        return f64::from(v);
    }
    format!("{v}").parse::<f64>().unwrap_or(f64::from(v))
}

/// Index of a parameter by name.
pub fn index_of(params: &[ParamValue], name: &str) -> Option<usize> {
    params.iter().position(|p| p.name == name)
}

/// PARAM_VALUE for entry `index` with `value` (the current one, or a new one just accepted).
pub fn param_value_with(params: &[ParamValue], index: usize, value: f64) -> Option<MavMessage> {
    let p = params.get(index)?;
    Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: value as f32,
        param_count: params.len().min(u16::MAX as usize) as u16,
        param_index: index.min(u16::MAX as usize) as u16,
        param_id: p.name.as_str().into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }))
}

/// PARAM_VALUE for entry `index` with its current value.
pub fn param_value(params: &[ParamValue], index: usize) -> Option<MavMessage> {
    let v = params.get(index)?.value;
    param_value_with(params, index, v)
}

/// PARAM_REQUEST_READ: by index when `param_index >= 0`, else by name.
pub fn lookup(params: &[ParamValue], param_index: i16, name: &str) -> Option<usize> {
    if param_index >= 0 {
        let i = param_index as usize;
        (i < params.len()).then_some(i)
    } else {
        index_of(params, name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexd_core::config::Config;

    #[test]
    fn every_parameter_is_documented() {
        let doc = include_str!("../../../../api/mavlink.md");
        for p in hexd_core::params::PARAMS {
            assert!(
                doc.contains(&format!("| `{}` |", p.name)),
                "{} missing",
                p.name
            );
        }
    }

    #[test]
    fn list_read_and_wire_values() {
        let params = hexd_core::params::values(&Config::default());
        let n = params.len();
        for i in 0..n {
            let Some(MavMessage::PARAM_VALUE(v)) = param_value(&params, i) else {
                panic!()
            };
            assert_eq!(v.param_index as usize, i);
            assert_eq!(v.param_count as usize, n);
            assert_eq!(v.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
            assert_eq!(name_from_wire(&v.param_id).unwrap(), params[i].name);
            assert_eq!(v.param_value, params[i].value as f32);
        }
        assert!(param_value(&params, n).is_none());
        let fs = index_of(&params, "FS_GCS_TIMEOUT").unwrap();
        assert_eq!(lookup(&params, -1, "FS_GCS_TIMEOUT"), Some(fs));
        assert_eq!(lookup(&params, fs as i16, "ignored"), Some(fs));
        assert_eq!(lookup(&params, -1, "NOPE"), None);
        assert_eq!(lookup(&params, n as i16, ""), None);
        // A 16-character name fills the field without a terminator.
        let full: CharArray<16> = "ABCDEFGHIJKLMNOP".into();
        assert_eq!(name_from_wire(&full).unwrap(), "ABCDEFGHIJKLMNOP");
        assert_eq!(value_from_wire(0.9), 0.9);
        assert_eq!(value_from_wire(2.0), 2.0);
        assert!(value_from_wire(f32::NAN).is_nan());
        assert_eq!(value_from_wire(f32::INFINITY), f64::INFINITY);
        assert_eq!(value_from_wire(f32::NEG_INFINITY), f64::NEG_INFINITY);
        let Some(MavMessage::PARAM_VALUE(v)) = param_value_with(&params, fs, 2.0) else {
            panic!()
        };
        assert_eq!(v.param_value, 2.0);
    }
}
