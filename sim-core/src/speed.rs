//! How fast trials simulate (`kinevo bench sim`): random networks on one thread, per task.

use std::time::Instant;

use rand::{RngExt, SeedableRng};

use crate::experiment::{Experiment, ExperimentError};
use crate::network::{Network, NetworkShape};
use crate::trial::run_trial_observed;

/// What `trials` trials of one task measured.
#[derive(Clone, Debug, PartialEq)]
pub struct Speed {
    pub trials: usize,
    pub steps: u64,
    pub seconds: f64,
    /// Why each abandoned trial failed.
    pub failures: Vec<String>,
}

impl Speed {
    pub fn us_per_step(&self) -> f64 {
        self.seconds * 1e6 / self.steps.max(1) as f64
    }

    pub fn ms_per_trial(&self) -> f64 {
        self.seconds * 1e3 / self.trials.max(1) as f64
    }
}

/// The function whose instructions `kinevo bench sim --count` counts: callgrind collects only
/// while it runs (`--toggle-collect`), so the process's start-up and the report are left out.
pub const COUNTED_FUNCTION: &str = "kinevo_sim::speed::simulate_trials";

/// `trials` trials of `task` (`reach`, `grasp` or `move`) with networks of random genes (the
/// same ones on every call), on this thread.
pub fn measure(task: &str, trials: usize) -> Result<Speed, ExperimentError> {
    let experiment = Experiment::from_toml_str(&format!(
        "name = \"bench-sim\"\n[task]\nkind = \"{task}\"\n[evolution]\nmode = \"pure\"\n\
         [fitness]\nformula = \"dist\"\n"
    ))?;
    let started = Instant::now();
    let (steps, failures) = simulate_trials(&experiment, trials);
    Ok(Speed {
        trials,
        steps,
        seconds: started.elapsed().as_secs_f64(),
        failures,
    })
}

/// The measured work: `trials` trials, each with a fresh random network and placement; the
/// control steps simulated and why any trial failed. Never inlined, so that callgrind can find
/// it by name ([`COUNTED_FUNCTION`]).
#[inline(never)]
fn simulate_trials(experiment: &Experiment, trials: usize) -> (u64, Vec<String>) {
    let shape = NetworkShape::of(experiment);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (mut steps, mut failures) = (0u64, Vec::new());
    for _ in 0..trials {
        let genes: Vec<u8> = (0..shape.genetic_weights()).map(|_| rng.random()).collect();
        let mut network = Network::from_genes(shape, vec![], &genes)
            .expect("a pure network has no kinesthetic weights");
        let outcome = run_trial_observed(experiment, &mut network, rng.random(), |_| steps += 1);
        failures.extend(outcome.failure);
    }
    (steps, failures)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// callgrind finds the counted function by this name: a rename must rename it too.
    #[test]
    fn the_counted_function_is_named_as_callgrind_will_see_it() {
        assert_eq!(
            std::any::type_name_of_val(&simulate_trials),
            COUNTED_FUNCTION
        );
    }
}
