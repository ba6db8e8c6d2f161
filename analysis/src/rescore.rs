//! A run's history scored again under another formula: every candidate's fitness from its
//! recorded components, and each generation's best, mean and worst under it.

use kinevo_master::formula::FitnessFormula;
use kinevo_master::history::GenerationRecord;

/// One generation under the other formula.
#[derive(Clone, Debug, PartialEq)]
pub struct Rescored {
    pub generation: u32,
    /// The best fitness the run recorded, under its own formula.
    pub recorded_best: f64,
    pub best: f64,
    pub mean: f64,
    pub worst: f64,
    /// Every candidate's fitness under the other formula, in candidate order.
    pub fitness: Vec<f64>,
}

/// Every generation of `history` under `formula`.
pub fn rescore(history: &[GenerationRecord], formula: &FitnessFormula) -> Vec<Rescored> {
    history
        .iter()
        .map(|record| {
            let fitness = record.rescore(formula);
            Rescored {
                generation: record.generation,
                recorded_best: record.best_fitness,
                best: fitness.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                worst: fitness.iter().copied().fold(f64::INFINITY, f64::min),
                mean: fitness.iter().sum::<f64>() / fitness.len().max(1) as f64,
                fitness,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_generation_without_candidates_has_no_best_and_a_mean_of_0() {
        let record = GenerationRecord {
            generation: 3,
            trials_per_individual: 4,
            placement_seeds: vec![],
            mutation_rate: 0.0,
            best_fitness: 0.5,
            mean_fitness: 0.2,
            worst_fitness: 0.1,
            component_names: vec!["dist".into()],
            component_means: vec![0.2],
            failed_trials: 0,
            teaching: None,
            individuals: vec![],
        };
        let formula = FitnessFormula::parse("dist").unwrap();
        let r = &rescore(&[record], &formula)[0];
        assert_eq!((r.generation, r.recorded_best), (3, 0.5));
        assert_eq!(r.best, f64::NEG_INFINITY);
        assert_eq!(r.mean, 0.0);
        assert!(r.fitness.is_empty());
    }
}
