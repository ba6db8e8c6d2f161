//! Many trials at once: the thread pool that both the worker (a lease's jobs) and the analysis
//! of a finished run (held-out placements) simulate with, and the one rule for `demo_dist`.
//!
//! Every trial runs on a fresh copy of its network, so which thread ran it, and how many threads
//! there were, change nothing: results come back in task order.

use crate::components::Component;
use crate::experiment::Experiment;
use crate::network::Network;
use crate::trial::{TrialOutcome, run_trial};

/// One trial to run: which of the batch's networks, on which placement seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrialTask {
    pub network: usize,
    pub placement_seed: u64,
}

/// Runs `tasks` on up to `threads` threads, each trial on a copy of `networks[task.network]`.
/// The outcomes come in task order; `None` where the thread that ran it panicked.
pub fn run_trials(
    experiment: &Experiment,
    networks: &[Network],
    tasks: &[TrialTask],
    threads: usize,
) -> Vec<Option<TrialOutcome>> {
    run_trials_with(experiment, networks, tasks, threads, run_trial)
}

/// [`run_trials`] with every trial run by `trial` (experiment, a copy of its network, placement
/// seed): a trial that reports more than its outcome, as [`crate::trial::run_trial_to_end`] does.
pub fn run_trials_with<T: Send>(
    experiment: &Experiment,
    networks: &[Network],
    tasks: &[TrialTask],
    threads: usize,
    trial: impl Fn(&Experiment, &mut Network, u64) -> T + Sync,
) -> Vec<Option<T>> {
    let threads = threads.min(tasks.len()).max(1);
    let mut outcomes: Vec<Option<T>> = (0..tasks.len()).map(|_| None).collect();
    let trial = &trial;
    std::thread::scope(|scope| {
        // Round-robin shares: thread k runs tasks k, k + threads, …
        let shares: Vec<_> = (0..threads)
            .map(|k| {
                scope.spawn(move || {
                    tasks
                        .iter()
                        .enumerate()
                        .skip(k)
                        .step_by(threads)
                        .map(|(i, task)| {
                            let mut network = networks[task.network].clone();
                            (i, trial(experiment, &mut network, task.placement_seed))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for share in shares {
            if let Ok(done) = share.join() {
                for (i, outcome) in done {
                    outcomes[i] = Some(outcome);
                }
            }
        }
    });
    outcomes
}

/// Records a network's `demo_dist` in a trial's components: only in a trial that did not fail,
/// which scores 0 in every component. `demo_dist` depends on the network alone, so it is measured
/// once per network ([`crate::demo_distance::TaughtReference::demo_dist`]) and set in each trial.
pub fn set_demo_dist(outcome: &mut TrialOutcome, demo_dist: Option<f64>) {
    if let (Some(d), None) = (demo_dist, &outcome.failure) {
        outcome.components.set(Component::DemoDist, d);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::tests::minimal;
    use crate::network::NetworkShape;

    fn zero_network(e: &Experiment) -> Network {
        let shape = NetworkShape::of(e);
        Network::new(
            shape,
            vec![0.0; shape.kinesthetic_weights()],
            vec![0.0; shape.genetic_weights()],
        )
        .unwrap()
    }

    #[test]
    fn results_come_in_task_order_whatever_the_thread_count() {
        let mut e = minimal("reach", "combined");
        e.task.steps = Some(20);
        let networks = vec![zero_network(&e)];
        let tasks: Vec<TrialTask> = [3u64, 1, 4, 1, 5]
            .iter()
            .map(|&placement_seed| TrialTask {
                network: 0,
                placement_seed,
            })
            .collect();
        let one = run_trials(&e, &networks, &tasks, 1);
        let three = run_trials(&e, &networks, &tasks, 3);
        assert_eq!(one.len(), 5);
        for (a, b) in one.iter().zip(&three) {
            let (a, b) = (a.as_ref().unwrap(), b.as_ref().unwrap());
            assert!(a.same_bits(b));
        }
        // The same seed twice gives the same trial; different seeds, different ones.
        assert!(one[1].as_ref().unwrap().same_bits(one[3].as_ref().unwrap()));
        assert!(!one[0].as_ref().unwrap().same_bits(one[1].as_ref().unwrap()));
    }

    #[test]
    fn demo_dist_is_set_only_in_a_trial_that_did_not_fail() {
        let mut ok = TrialOutcome {
            components: Default::default(),
            failure: None,
        };
        let mut failed = TrialOutcome {
            components: Default::default(),
            failure: Some("step 3: NaN".into()),
        };
        set_demo_dist(&mut ok, Some(0.25));
        set_demo_dist(&mut failed, Some(0.25));
        assert_eq!(ok.components.get(Component::DemoDist), 0.25);
        assert_eq!(failed.components.get(Component::DemoDist), 0.0);
    }
}
