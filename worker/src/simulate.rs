//! The trials of the jobs in hand, on the worker's threads ([`run_trials`], sim-core's pool),
//! while their leases are renewed.

use std::sync::Arc;

use kinevo_proto::v1 as pb;
use kinevo_sim::batch::{TrialTask, run_trials, set_demo_dist};
use kinevo_sim::network::Network;

use crate::config::{Client, WorkerConfig};
use crate::definition::Definition;
use crate::renewal::renewing;

/// Runs the jobs' trials on the worker's threads, renewing their leases while they run.
/// Results per job, in the jobs' order.
pub(crate) async fn simulate(
    client: &mut Client,
    config: &WorkerConfig,
    definition: Arc<Definition>,
    jobs: &[pb::Job],
) -> Vec<Vec<pb::TrialResult>> {
    let threads = config.threads.max(1);
    let work: Vec<JobTrials> = jobs
        .iter()
        .map(|job| {
            let seeds = job
                .trials
                .iter()
                .map(|t| (t.index, t.placement_seed))
                .collect();
            (job.genes.clone(), seeds)
        })
        .collect();
    let work = tokio::task::spawn_blocking(move || simulate_jobs(&definition, &work, threads));
    renewing(client, config, jobs, work)
        .await
        .unwrap_or_else(|panic| {
            // A panic inside the simulator is a bug; report every trial as failed rather than
            // losing the jobs.
            let why = format!("the simulator panicked: {panic}");
            jobs.iter()
                .map(|job| {
                    job.trials
                        .iter()
                        .map(|t| failed_trial(t.index, &why))
                        .collect()
                })
                .collect()
        })
}

/// One job as the simulation threads see it: its genes and its (trial index, placement seed)
/// pairs.
type JobTrials = (Vec<u8>, Vec<(u32, u64)>);

fn failed_trial(index: u32, why: &str) -> pb::TrialResult {
    pb::TrialResult {
        index,
        components: vec![0.0; kinevo_sim::Component::COUNT],
        failed: true,
        failure: why.to_owned(),
    }
}

/// The trials of several jobs (genes and (index, placement seed) pairs each) on `threads`
/// threads ([`run_trials`]); results per job in trial order.
fn simulate_jobs(
    definition: &Definition,
    jobs: &[JobTrials],
    threads: usize,
) -> Vec<Vec<pb::TrialResult>> {
    let built: Vec<Result<Network, String>> = jobs
        .iter()
        .map(|(genes, _)| {
            Network::from_genes(definition.shape, definition.kinesthetic.clone(), genes)
                .map_err(|e| e.to_string())
        })
        .collect();
    // The networks that could be built, and every trial of their jobs.
    let networks: Vec<Network> = built
        .iter()
        .filter_map(|n| n.as_ref().ok())
        .cloned()
        .collect();
    let mut tasks = Vec::new();
    let mut built_so_far = 0;
    for ((_, trials), network) in jobs.iter().zip(&built) {
        if network.is_ok() {
            tasks.extend(trials.iter().map(|&(_, placement_seed)| TrialTask {
                network: built_so_far,
                placement_seed,
            }));
            built_so_far += 1;
        }
    }
    let mut outcomes = run_trials(&definition.experiment, &networks, &tasks, threads).into_iter();
    jobs.iter()
        .zip(&built)
        .map(|((_, trials), network)| match network {
            Err(e) => trials
                .iter()
                .map(|&(index, _)| failed_trial(index, e))
                .collect(),
            Ok(network) => {
                // demo_dist depends on the genotype alone: one value per job, set in each trial.
                let demo_dist = definition
                    .taught
                    .as_ref()
                    .map(|taught| taught.demo_dist(&mut network.clone()));
                trials
                    .iter()
                    .map(|&(index, _)| match outcomes.next().flatten() {
                        Some(mut o) => {
                            set_demo_dist(&mut o, demo_dist);
                            pb::TrialResult {
                                index,
                                components: o.components.as_slice().to_vec(),
                                failed: o.failure.is_some(),
                                failure: o.failure.unwrap_or_default(),
                            }
                        }
                        None => failed_trial(index, "the simulation thread panicked"),
                    })
                    .collect()
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::definition::tests::reply;

    #[test]
    fn each_job_gets_its_trials_in_order_and_a_job_without_a_network_fails_them_all() {
        let definition = Definition::of(&reply("jobs", "h")).unwrap();
        let genes = vec![128u8; definition.shape.genetic_weights()];
        let jobs: Vec<JobTrials> = vec![
            (genes.clone(), vec![(3, 11), (4, 12)]),
            (vec![1, 2, 3], vec![(0, 13), (1, 14), (2, 15)]),
            (genes, vec![(0, 11), (9, 16)]),
        ];
        let one = simulate_jobs(&definition, &jobs, 1);
        let indices: Vec<Vec<u32>> = one
            .iter()
            .map(|job| job.iter().map(|t| t.index).collect())
            .collect();
        assert_eq!(indices, [vec![3, 4], vec![0, 1, 2], vec![0, 9]]);
        for trial in &one[1] {
            assert!(trial.failed, "{trial:?}");
            assert!(!trial.failure.is_empty());
            assert_eq!(trial.components, vec![0.0; kinevo_sim::Component::COUNT]);
        }
        for trial in one[0].iter().chain(&one[2]) {
            assert_eq!(trial.components.len(), kinevo_sim::Component::COUNT);
        }
        assert_eq!(
            (&one[0][0].components, one[0][0].failed),
            (&one[2][0].components, one[2][0].failed),
            "the same genes and placement seed, the same trial"
        );
        assert_eq!(
            simulate_jobs(&definition, &jobs, 3),
            one,
            "the threads change nothing"
        );
    }
}
