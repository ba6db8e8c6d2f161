//! The fitness-formula parser: any text gives a formula or an error; a formula evaluates and
//! re-parses to itself.
#![no_main]

use kinevo_master::formula::FitnessFormula;
use kinevo_sim::FitnessComponents;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(source) = std::str::from_utf8(data) else { return };
    if let Ok(formula) = FitnessFormula::parse(source) {
        let _ = formula.evaluate(&FitnessComponents([0.5; 8]));
        assert_eq!(FitnessFormula::parse(formula.source()).unwrap(), formula);
    }
});
