//! The config loader on arbitrary text: never panics; a configuration it accepts is written
//! back (`to_toml`, what `check-config` prints) as text it accepts again, unchanged.
#![no_main]

use hexd_core::config::Config;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Config::from_toml_str(text) {
        Ok(cfg) => {
            let again = cfg.to_toml();
            let back = Config::from_toml_str(&again)
                .unwrap_or_else(|e| panic!("resolved config refused: {e}\n{again}"));
            assert_eq!(back, cfg, "round trip changed the config:\n{again}");
        }
        Err(e) => {
            assert!(!e.issues().is_empty(), "an error without an issue");
            let _ = e.to_string();
        }
    }
});
