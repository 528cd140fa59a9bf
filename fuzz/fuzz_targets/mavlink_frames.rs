//! The MAVLink input path on arbitrary frames, as the endpoint maps them: the raw frame reader;
//! the dialect parser on an arbitrary payload for each message hexd acts on; the command
//! decoding (COMMAND_LONG / COMMAND_INT, by the dialect or by hand for unknown enums), SET_MODE,
//! the parameter protocol (PARAM_REQUEST_READ, PARAM_SET applied to the config), MANUAL_CONTROL,
//! RC_CHANNELS_OVERRIDE and MAVLink FTP. Never panics; a parameter set that is accepted leaves
//! a valid configuration; walk commands stay within −1..1.
#![no_main]

use std::sync::OnceLock;

use hexd_core::config::Config;
use hexd_core::control::api::Command;
use hexd_links::mavlink::mapping::{
    self, Action, CommandFrame, SpeedRequest, decode_command, set_mode_action,
};
use hexd_links::mavlink::{ftp, params as wire};
use hexd_core::params::ParamValue;
use libfuzzer_sys::fuzz_target;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::ParserError;
use mavlink::{MavlinkReader, MavlinkVersion, Message};

/// The message ids the endpoint acts on (everything else is ignored).
const IDS: [u32; 8] = [76, 75, 11, 23, 20, 69, 70, 110];

fn config() -> &'static (Config, Vec<ParamValue>) {
    static CFG: OnceLock<(Config, Vec<ParamValue>)> = OnceLock::new();
    CFG.get_or_init(|| {
        let cfg = Config::default();
        let params = hexd_core::params::values(&cfg);
        (cfg, params)
    })
}

fn check_walk(c: &Command) {
    if let Command::Walk { speed, turn } = c {
        assert!((-1.0..=1.0).contains(speed), "speed {speed}");
        assert!((-1.0..=1.0).contains(turn), "turn {turn}");
    }
}

fn check_action(a: &Action) {
    match a {
        Action::Supervisor { command, .. } => check_walk(command),
        Action::ChangeSpeed(req) => {
            let f = mapping::speed_fraction(*req, 0.3);
            assert!((0.0..=1.0).contains(&f), "{req:?} → {f}");
            let (SpeedRequest::MetresPerSecond(v) | SpeedRequest::Percent(v)) = req;
            assert!(v.is_finite(), "{req:?}");
        }
        _ => {}
    }
}

fuzz_target!(|data: &[u8]| {
    // Whatever the bytes are, the frame reader skips or reads them.
    let mut reader = MavlinkReader::new(data);
    let mut n = 0;
    while let Ok(raw) = reader.read_any_raw_message::<MavMessage>() {
        let _ = MavMessage::parse(raw.version(), raw.message_id(), raw.payload());
        n += 1;
        if n > 64 {
            break;
        }
    }

    let Some((&sel, payload)) = data.split_first() else {
        return;
    };
    let id = IDS[usize::from(sel) % IDS.len()];
    let version = if sel & 0x80 != 0 {
        MavlinkVersion::V1
    } else {
        MavlinkVersion::V2
    };
    let (cfg, params) = config();
    match MavMessage::parse(version, id, payload) {
        Ok(MavMessage::COMMAND_LONG(d)) => {
            check_action(&decode_command(&CommandFrame::from_long(&d)))
        }
        Ok(MavMessage::COMMAND_INT(d)) => {
            check_action(&decode_command(&CommandFrame::from_int(&d)))
        }
        #[allow(deprecated)]
        Ok(MavMessage::SET_MODE(d)) => check_action(&set_mode_action(d.custom_mode)),
        Ok(MavMessage::PARAM_REQUEST_READ(d)) => {
            let name = wire::name_from_wire(&d.param_id).unwrap_or_default();
            if let Some(i) = wire::lookup(params, d.param_index, &name) {
                assert!(wire::param_value(params, i).is_some(), "index {i}");
            }
        }
        Ok(MavMessage::PARAM_SET(d)) => {
            let name = wire::name_from_wire(&d.param_id).unwrap_or_default();
            if wire::index_of(params, &name).is_some() {
                let value = wire::value_from_wire(d.param_value);
                if let Ok(next) = hexd_core::params::apply(cfg, &[(name.clone(), value)]) {
                    if let Err(e) = next.validate() {
                        panic!("PARAM_SET {name} = {value} accepted into an invalid config: {e}");
                    }
                }
            }
        }
        Ok(MavMessage::MANUAL_CONTROL(d)) => check_walk(&mapping::manual_control_walk(&d)),
        Ok(MavMessage::RC_CHANNELS_OVERRIDE(d)) => {
            if let Some(c) = mapping::rc_override_walk(&d, (0.25, -0.5)) {
                check_walk(&c);
            }
        }
        Ok(MavMessage::FILE_TRANSFER_PROTOCOL(d)) => {
            let mut server = ftp::Server::default();
            // The request twice: the second sees the state the first left.
            for _ in 0..2 {
                for reply in server.handle(&d.payload, params) {
                    assert!(
                        usize::from(reply[4]) <= reply.len() - 12,
                        "size byte {}",
                        reply[4]
                    );
                }
            }
        }
        Ok(_) => {}
        Err(ParserError::InvalidEnum { .. }) if matches!(id, 75 | 76) => {
            if let Some(f) = CommandFrame::from_raw(id, payload) {
                check_action(&decode_command(&f));
            }
        }
        Err(_) => {}
    }
});
