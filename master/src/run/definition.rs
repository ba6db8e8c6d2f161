//! The experiment as workers receive it (`GetExperiment`), with the kinesthetic weights in force.

use kinevo_sim::Experiment;

use crate::formula::FitnessFormula;

/// The experiment as workers receive it.
#[derive(Clone, Debug, PartialEq)]
pub struct ExperimentDefinition {
    pub hash: String,
    pub toml: String,
    pub kinesthetic_weights: Vec<f64>,
    /// The components the formula uses.
    pub formula_components: Vec<kinevo_sim::Component>,
}

impl ExperimentDefinition {
    /// What workers receive of `experiment` with these kinesthetic weights in force.
    pub fn of(
        experiment: &Experiment,
        kinesthetic_weights: Vec<f64>,
        formula: &FitnessFormula,
    ) -> Self {
        ExperimentDefinition {
            hash: experiment.content_hash(&kinesthetic_weights),
            toml: experiment.to_toml(),
            kinesthetic_weights,
            formula_components: formula.components(),
        }
    }
}
