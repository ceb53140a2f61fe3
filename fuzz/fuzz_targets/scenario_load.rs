//! Scenario loader: parse, then resolve (which loads the model, runs the design with the
//! scenario's [design] options and reads every expression and dimension).
#![no_main]
use gpebo::simulation::{Scenario, ScenarioFile};
use libfuzzer_sys::fuzz_target;
use std::sync::Arc;

fuzz_target!(|data: &[u8]| {
    let Ok(src) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(file) = ScenarioFile::parse("fuzz.toml", Arc::new(src.to_string()), None) else {
        return;
    };
    // Only bundled models: a path that happens to exist on disk would make the run depend
    // on the machine's files.
    if std::path::Path::new(&file.model_ref).exists() {
        return;
    }
    let _ = Scenario::resolve(file);
});
