//! The HTTP command bodies through the parser the handlers use (`ApiJson` → `parse_json`),
//! for every body type: never panics; a refusal is 400 (unreadable) or 422 (wrong value) with
//! a message; an accepted body, written back as JSON, is accepted again.
#![no_main]

use hexd_links::http::error::parse_json;
use hexd_links::http::routes::{
    ArmRequest, BehaviorRequest, CalibrateRequest, ParamChanges, WalkRequest,
};
use hexd_links::http::sim::SimFault;
use libfuzzer_sys::fuzz_target;
use serde::Serialize;
use serde::de::DeserializeOwned;

fn check<T: DeserializeOwned + Serialize>(body: &[u8]) {
    match parse_json::<T>(body) {
        Ok(v) => {
            let again = serde_json::to_vec(&v).expect("serializes");
            if let Err(e) = parse_json::<T>(&again) {
                panic!(
                    "accepted body re-serialized as {:?} is refused: {e}",
                    String::from_utf8_lossy(&again)
                );
            }
        }
        Err(e) => {
            assert!(
                matches!(e.status.as_u16(), 400 | 422),
                "status {} for {:?}",
                e.status,
                String::from_utf8_lossy(body)
            );
            assert!(!e.message.is_empty());
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, body)) = data.split_first() else {
        return;
    };
    match sel % 6 {
        0 => check::<BehaviorRequest>(body),
        1 => check::<ArmRequest>(body),
        2 => check::<WalkRequest>(body),
        3 => check::<CalibrateRequest>(body),
        4 => check::<ParamChanges>(body),
        _ => check::<SimFault>(body),
    }
});
