//! Test doubles for the master's tests: small experiments and a stand-in worker that computes
//! components from the genotype and placement seed alone (no physics), so results are
//! deterministic and fast.

#![allow(dead_code)]

use std::path::Path;
use std::time::Duration;

use kinevo_master::{Run, RunOptions, RunningMaster};
use kinevo_proto::v1::{self as pb, work_queue_client::WorkQueueClient};
use kinevo_sim::Experiment;
use tonic::transport::Channel;

/// A pure-mode grasp experiment with `parents` parents and `generations` generations.
pub fn experiment(parents: usize, generations: u32) -> Experiment {
    Experiment::from_toml_str(&format!(
        "name = \"stand-in\"\nseed = 42\n[task]\nkind = \"grasp\"\n\
         [evolution]\nmode = \"pure\"\nparents = {parents}\ngenerations = {generations}\n\
         [evolution.trials]\ninitial = 2\nincrement = 2\nthresholds = [0.55, 0.6]\n\
         [fitness]\nformula = \"0.5*dist + 0.3*touch + 0.2*grasp - 0.05*force\"\n"
    ))
    .unwrap()
}

pub fn options(lease: Duration) -> RunOptions {
    RunOptions {
        lease,
        keep_checkpoints: 3,
        // The lease tests hold jobs on purpose; hedging is tested on its own.
        hedging: false,
        teacher: None,
        ..RunOptions::default()
    }
}

pub async fn start(experiment: Experiment, dir: &Path, lease: Duration) -> RunningMaster {
    let run = Run::create(experiment, None, dir, options(lease)).unwrap();
    RunningMaster::start(run, "127.0.0.1:0".parse().unwrap())
        .await
        .unwrap()
}

pub async fn client(master: &RunningMaster) -> WorkQueueClient<Channel> {
    WorkQueueClient::connect(master.url()).await.unwrap()
}

pub async fn channel(master: &RunningMaster) -> Channel {
    Channel::from_shared(master.url())
        .unwrap()
        .connect()
        .await
        .unwrap()
}

pub fn identity(id: &str) -> Option<pb::WorkerIdentity> {
    Some(pb::WorkerIdentity {
        worker_id: id.to_owned(),
        build: "test".to_owned(),
    })
}

/// The stand-in worker's "simulation": every component a fixed function of genes and seed.
pub fn stand_in_components(genes: &[u8], placement_seed: u64) -> Vec<f64> {
    let sum: u64 = genes.iter().map(|&g| u64::from(g)).sum();
    let mean = sum as f64 / (255.0 * genes.len().max(1) as f64);
    let first = f64::from(genes.first().copied().unwrap_or(0)) / 255.0;
    let noise = (placement_seed % 1000) as f64 / 1000.0;
    vec![
        mean,
        first,
        noise,
        1.0 - noise,
        (mean * first + noise) / 2.0,
        if first > 0.5 { 1.0 } else { 0.0 },
        mean * noise,
        noise * noise,
        1.0 - mean,
    ]
}

pub fn results_for(job: &pb::Job) -> Vec<pb::TrialResult> {
    job.trials
        .iter()
        .map(|t| pb::TrialResult {
            index: t.index,
            components: stand_in_components(&job.genes, t.placement_seed),
            failed: false,
            failure: String::new(),
        })
        .collect()
}

/// The stand-in worker's report of `job`.
pub fn report_for(id: &str, hash: &str, job: &pb::Job) -> pb::ReportRequest {
    pb::ReportRequest {
        worker: identity(id),
        experiment_hash: hash.to_owned(),
        job_id: job.job_id,
        trials: results_for(job),
        elapsed_s: 0.0,
    }
}

/// One lease of a single job by worker `id`.
pub async fn lease(
    client: &mut WorkQueueClient<Channel>,
    id: &str,
    hash: &str,
) -> pb::LeaseResponse {
    client
        .lease(pb::LeaseRequest {
            worker: identity(id),
            experiment_hash: hash.to_owned(),
            max_jobs: 1,
        })
        .await
        .unwrap()
        .into_inner()
}

pub async fn hash(client: &mut WorkQueueClient<Channel>) -> String {
    client
        .get_experiment(pb::GetExperimentRequest {
            worker: identity("t"),
        })
        .await
        .unwrap()
        .into_inner()
        .experiment_hash
}

/// Leases and reports until the master says stop (or the connection drops); returns the number
/// of jobs it reported.
pub async fn stand_in_worker(url: String, id: String) -> usize {
    let Ok(mut client) = WorkQueueClient::connect(url).await else {
        return 0;
    };
    let Ok(reply) = client
        .get_experiment(pb::GetExperimentRequest {
            worker: identity(&id),
        })
        .await
    else {
        return 0;
    };
    let hash = reply.into_inner().experiment_hash;
    let mut done = 0;
    loop {
        let lease = client
            .lease(pb::LeaseRequest {
                worker: identity(&id),
                experiment_hash: hash.clone(),
                max_jobs: 1,
            })
            .await;
        let Ok(lease) = lease else { return done };
        match lease.into_inner().outcome {
            Some(pb::lease_response::Outcome::Job(job)) => {
                let report = pb::ReportRequest {
                    worker: identity(&id),
                    experiment_hash: hash.clone(),
                    job_id: job.job_id,
                    trials: results_for(&job),
                    elapsed_s: 0.0,
                };
                if client.report(report).await.is_err() {
                    return done;
                }
                done += 1;
            }
            Some(pb::lease_response::Outcome::Wait(w)) => {
                tokio::time::sleep(Duration::from_millis(w.retry_after_ms)).await;
            }
            Some(pb::lease_response::Outcome::Stop(_) | pb::lease_response::Outcome::Batch(_))
            | None => return done,
        }
    }
}
