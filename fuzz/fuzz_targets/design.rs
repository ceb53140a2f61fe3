//! Whole design stage on any model text that loads.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::sync::Arc;

fuzz_target!(|data: &[u8]| {
    let Ok(src) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(model) = gpebo::model::parse_model("fuzz.toml", Arc::new(src.to_string())) else {
        return;
    };
    let _ = gpebo::design::design(&model, &gpebo::immersion::Options::default());
});
