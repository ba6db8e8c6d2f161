//! A network scored on held-out placements: placements no generation of the run ever used
//! ([`held_out_placement_seed`]), so the figure says how the behaviour generalises.

use std::path::Path;

use kinevo_master::formula::{FitnessFormula, individual_fitness};
use kinevo_master::run_dir::stored_experiment;
use kinevo_sim::batch::{TrialTask, run_trials_with, set_demo_dist};
use kinevo_sim::demo_distance::TaughtReference;
use kinevo_sim::experiment::TaskKind;
use kinevo_sim::network::Network;
use kinevo_sim::placement::held_out_placement_seed;
use kinevo_sim::trial::{TrialEnd, TrialOutcome, placement, run_trial_to_end};
use kinevo_sim::{Component, Experiment};

use crate::individual::{Pick, network};

/// Mean and sample standard deviation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    pub mean: f64,
    pub sd: f64,
}

impl Spread {
    /// NaN for no values; sd 0 for one.
    pub fn of(values: &[f64]) -> Spread {
        let n = values.len() as f64;
        if values.is_empty() {
            return Spread {
                mean: f64::NAN,
                sd: f64::NAN,
            };
        }
        let mean = values.iter().sum::<f64>() / n;
        let sd = if values.len() < 2 {
            0.0
        } else {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        Spread { mean, sd }
    }

    pub fn to_json(self) -> serde_json::Value {
        serde_json::json!({ "mean": self.mean, "sd": self.sd })
    }
}

/// What an evaluation measured.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// Which network, in words.
    pub individual: String,
    pub placements: u32,
    pub components: Vec<(String, Spread)>,
    pub fitness: Spread,
    /// Trials that ended with the ball held (`grasp_succ`).
    pub held: usize,
    /// Trials the simulation abandoned (they score 0).
    pub failed: usize,
    /// Move tasks: trials whose ball ended resting on the table within
    /// [`kinevo_sim::trial::PLACED_DISTANCE`] of the goal (`None` for the other tasks, which have no goal).
    pub placed: Option<usize>,
    /// Every trial: where the ball started and what it measured.
    pub trials: Vec<([f64; 2], TrialOutcome)>,
    /// Every trial's end, in the order of `trials`: where the ball was after its last step and
    /// whether it was set down at the goal.
    pub ends: Vec<TrialEnd>,
}

impl Evaluation {
    /// The summary `kinevo evaluate --json` prints.
    pub fn to_json(&self, run_dir: &Path) -> serde_json::Value {
        let components: serde_json::Map<String, serde_json::Value> = self
            .components
            .iter()
            .map(|(n, s)| (n.clone(), s.to_json()))
            .collect();
        serde_json::json!({
            "run_dir": run_dir,
            "individual": self.individual,
            "placements": self.placements,
            "components": components,
            "fitness": self.fitness.to_json(),
            "held": self.held,
            "placed": self.placed,
            "failed": self.failed,
        })
    }

    /// Every trial: its placement, components, failure, where the ball ended and (move tasks)
    /// whether it was placed (`--per-trial`).
    pub fn trials_json(&self) -> serde_json::Value {
        self.trials
            .iter()
            .enumerate()
            .map(|(k, (at, o))| {
                let components: serde_json::Map<String, serde_json::Value> = Component::ALL
                    .iter()
                    .map(|c| (c.name().to_owned(), o.components.get(*c).into()))
                    .collect();
                let mut trial = serde_json::json!({ "placement": at, "components": components, "failure": o.failure });
                if let Some(end) = self.ends.get(k) {
                    trial["ball_end"] = serde_json::json!([end.ball.x, end.ball.y, end.ball.z]);
                    if self.placed.is_some() {
                        trial["placed"] = end.placed.into();
                    }
                }
                trial
            })
            .collect()
    }

    /// The fraction of trials that ended with the ball held.
    pub fn held_fraction(&self) -> f64 {
        self.held as f64 / f64::from(self.placements.max(1))
    }

    /// Move tasks: the fraction of trials that ended with the ball set down at the goal.
    pub fn placed_fraction(&self) -> Option<f64> {
        self.placed
            .map(|p| p as f64 / f64::from(self.placements.max(1)))
    }
}

/// Scores the network `pick` names, of `generation` (default: the last), on `placements`
/// held-out placements with `threads` threads. The result depends on neither the thread count
/// nor the order the trials finish in.
pub fn evaluate_run(
    run_dir: &Path,
    generation: Option<u32>,
    pick: Pick,
    placements: u32,
    threads: usize,
) -> anyhow::Result<Evaluation> {
    let experiment = stored_experiment(run_dir)?;
    let formula = kinevo_master::run::check_experiment(&experiment)?;
    let (network, individual) = network(run_dir, &experiment, generation, pick)?;
    let seeds: Vec<u64> = (0..placements)
        .map(|k| held_out_placement_seed(experiment.seed, k))
        .collect();
    let demo_dist = demo_dist_of(&experiment, &network)?;
    let tasks: Vec<TrialTask> = seeds
        .iter()
        .map(|&placement_seed| TrialTask {
            network: 0,
            placement_seed,
        })
        .collect();
    let ended = run_trials_with(
        &experiment,
        std::slice::from_ref(&network),
        &tasks,
        threads,
        run_trial_to_end,
    )
    .into_iter()
    .map(|o| {
        let (mut o, end) = o.ok_or_else(|| anyhow::anyhow!("a simulation thread panicked"))?;
        set_demo_dist(&mut o, demo_dist);
        Ok((o, end))
    })
    .collect::<anyhow::Result<Vec<_>>>()?;
    let placed = ended.iter().filter(|(_, end)| end.placed).count();
    let (outcomes, ends): (Vec<TrialOutcome>, Vec<TrialEnd>) = ended.into_iter().unzip();
    let mut e = summarise(&formula, individual, placements, &outcomes);
    e.placed = (experiment.task.kind == TaskKind::Move).then_some(placed);
    e.ends = ends;
    e.trials = seeds
        .iter()
        .map(|&s| placement(&experiment.scene, s))
        .zip(outcomes)
        .collect();
    Ok(e)
}

/// Mean ± sd of every component and of the fitness, and the trials held and failed.
pub fn summarise(
    formula: &FitnessFormula,
    individual: String,
    placements: u32,
    outcomes: &[TrialOutcome],
) -> Evaluation {
    let components = Component::ALL
        .iter()
        .map(|&c| {
            let values: Vec<f64> = outcomes.iter().map(|o| o.components.get(c)).collect();
            (c.name().to_owned(), Spread::of(&values))
        })
        .collect();
    let fitness: Vec<f64> = outcomes
        .iter()
        .map(|o| individual_fitness(formula, std::slice::from_ref(o)))
        .collect();
    Evaluation {
        individual,
        placements,
        components,
        fitness: Spread::of(&fitness),
        held: outcomes
            .iter()
            .filter(|o| o.failure.is_none() && o.components.get(Component::GraspSucc) >= 0.5)
            .count(),
        failed: outcomes.iter().filter(|o| o.failure.is_some()).count(),
        placed: None,
        trials: Vec::new(),
        ends: Vec::new(),
    }
}

/// `network`'s `demo_dist` when the experiment's formula uses it (as workers measure it: they
/// report 0 otherwise), for replays and evaluations to score trials as the run did.
pub fn demo_dist_of(experiment: &Experiment, network: &Network) -> anyhow::Result<Option<f64>> {
    let formula = kinevo_master::run::check_experiment(experiment)?;
    if !formula.components().contains(&Component::DemoDist) {
        return Ok(None);
    }
    let reference = TaughtReference::of_experiment(experiment, network.kinesthetic())?;
    Ok(Some(reference.demo_dist(&mut network.clone())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_the_mean_and_the_sample_deviation() {
        let s = Spread::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.mean, 2.5);
        assert!((s.sd - 1.290_994_448_735_805_6).abs() < 1e-12);
        assert_eq!(Spread::of(&[0.7]).sd, 0.0);
        assert!(Spread::of(&[]).mean.is_nan());
    }

    #[test]
    fn a_trial_is_held_only_if_it_did_not_fail_and_grasp_succ_is_set() {
        let formula = FitnessFormula::parse("grasp_succ").unwrap();
        let trial = |succ: f64, failure: Option<&str>| {
            let mut o = TrialOutcome {
                components: Default::default(),
                failure: failure.map(str::to_owned),
            };
            o.components.set(Component::GraspSucc, succ);
            o
        };
        let e = summarise(
            &formula,
            "test".into(),
            3,
            &[trial(1.0, None), trial(0.0, None), trial(1.0, Some("NaN"))],
        );
        assert_eq!((e.held, e.failed), (1, 1));
        assert!((e.held_fraction() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(e.components.len(), Component::COUNT);
    }
}
