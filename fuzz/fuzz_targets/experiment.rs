//! Experiment TOML: parsing (without reading the scene file it may name) and planning
//! never panic.
#![no_main]

use lagrt::experiment::runner::plan;
use lagrt::experiment::spec::Experiment;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|s: &str| {
    if let Ok(e) = Experiment::parse_for_tables(s, "fuzz") {
        let jobs = plan(&e);
        assert!(jobs.len() >= e.meshes.len() * e.methods.len());
    }
});
