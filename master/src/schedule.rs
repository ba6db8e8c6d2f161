//! The trial schedule: how many trials (ball placements) each individual gets per generation.

use kinevo_sim::experiment::TrialScheduleConfig;
use serde::{Deserialize, Serialize};

/// Thresholds → trial counts. The level only rises.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialSchedule {
    initial: u32,
    increment: u32,
    thresholds: Vec<f64>,
    /// How many thresholds have been passed.
    level: usize,
}

impl TrialSchedule {
    pub fn new(config: &TrialScheduleConfig) -> Self {
        TrialSchedule {
            initial: config.initial,
            increment: config.increment,
            thresholds: config.thresholds.clone(),
            level: 0,
        }
    }

    /// Trials per individual in the coming generation.
    pub fn trials(&self) -> u32 {
        self.initial + self.increment * self.level as u32
    }

    /// Thresholds passed so far (restored from a checkpoint with [`TrialSchedule::with_level`]).
    pub fn level(&self) -> usize {
        self.level
    }

    pub fn with_level(mut self, level: usize) -> Self {
        self.level = level.min(self.thresholds.len());
        self
    }

    /// Takes a finished generation's best fitness; returns true when the trial count rose.
    /// Each threshold passed maps to one more increment (0.5 → 8, 0.6 → 12, 0.7 → 16), so a
    /// generation that jumps past two thresholds raises the count by two steps at once.
    pub fn observe(&mut self, best_fitness: f64) -> bool {
        let passed = self
            .thresholds
            .iter()
            .filter(|&&t| best_fitness > t)
            .count();
        let rose = passed > self.level;
        self.level = self.level.max(passed);
        rose
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn climbs_four_eight_twelve_sixteen_and_never_down() {
        let mut s = TrialSchedule::new(&TrialScheduleConfig::default());
        let mut seen = vec![s.trials()];
        for best in [0.3, 0.55, 0.4, 0.65, 0.1, 0.75, 0.99, 0.0] {
            s.observe(best);
            seen.push(s.trials());
        }
        assert_eq!(seen, vec![4, 4, 8, 8, 12, 12, 16, 16, 16]);
    }

    #[test]
    fn a_jump_past_two_thresholds_takes_both_steps() {
        let mut s = TrialSchedule::new(&TrialScheduleConfig::default());
        assert!(s.observe(0.65));
        assert_eq!(s.trials(), 12);
    }

    #[test]
    fn a_threshold_must_be_passed_not_met() {
        let mut s = TrialSchedule::new(&TrialScheduleConfig::default());
        assert!(!s.observe(0.5));
        assert!(s.observe(0.5000001));
        assert_eq!(s.trials(), 8);
    }
}
