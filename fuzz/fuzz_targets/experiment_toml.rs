//! The experiment loader: any text gives an experiment or an error, and an accepted experiment
//! reads back unchanged from the TOML the run directory stores.
#![no_main]

use kinevo_sim::Experiment;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(experiment) = Experiment::from_toml_str(text) {
        let again = Experiment::from_toml_str(&experiment.to_toml()).expect("a stored experiment reads back");
        assert_eq!(again, experiment);
        let _ = kinevo_master::evolution::Evolution::new(&experiment);
    }
});
