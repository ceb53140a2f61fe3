//! Model loader on arbitrary TOML text.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::sync::Arc;

fuzz_target!(|data: &[u8]| {
    let Ok(src) = std::str::from_utf8(data) else {
        return;
    };
    let _ = gpebo::model::parse_model("fuzz.toml", Arc::new(src.to_string()));
});
