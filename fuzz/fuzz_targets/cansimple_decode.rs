//! The CANSimple decoder on arbitrary frames: never panics; whatever it decodes encodes back
//! to a frame that decodes to the same node and command.
#![no_main]

use hexd_drive::drive::CanFrame;
use hexd_drive::drive::codec::{Message, decode, encode};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 2 {
        return;
    }
    let id = u16::from_le_bytes([data[0], data[1]]) & 0x7FF;
    let payload = &data[2..data.len().min(10)];
    let Some(frame) = CanFrame::from_raw(id, payload) else {
        return;
    };
    let Ok((node, msg)) = decode(&frame) else {
        return;
    };
    let cmd = msg.cmd_id();
    let _ = msg.is_feedback();
    if let Some(dlc) = Message::dlc_of(cmd) {
        assert!(dlc <= 8, "dlc {dlc} for command {cmd:#x}");
    }
    let again = encode(node, &msg);
    let (node2, msg2) = decode(&again).expect("an encoded message decodes");
    assert_eq!(node2, node);
    assert_eq!(msg2.cmd_id(), cmd);
});
