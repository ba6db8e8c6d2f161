//! A worker told to stop while it holds a job finishes the job, reports it, and stops leasing.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use std::time::{Duration, Instant};

use kinevo_master::{Run, RunOptions, RunningMaster};
use kinevo_sim::Experiment;
use kinevo_worker::{WorkerConfig, run_worker};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_stopped_mid_job_reports_that_job_and_leases_no_other() {
    let experiment = Experiment::from_toml_str(
        "name = \"shutdown\"\nseed = 3\n[task]\nkind = \"grasp\"\nsteps = 200\n[evolution]\nmode = \"pure\"\n\
         parents = 2\ngenerations = 5\n[evolution.trials]\ninitial = 4\nthresholds = []\n[fitness]\nformula = \"dist\"\n",
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let options = RunOptions {
        lease: Duration::from_secs(60),
        keep_checkpoints: 2,
        ..RunOptions::default()
    };
    let run = Run::create(experiment, None, dir.path(), options).unwrap();
    let master = RunningMaster::start(run, "127.0.0.1:0".parse().unwrap())
        .await
        .unwrap();
    let handle = master.handle.clone();
    let config = WorkerConfig {
        master: master.url(),
        threads: 1,
        batch: 1,
        worker_id: "leaving".into(),
        give_up_after: Some(Duration::from_secs(10)),
        security: Default::default(),
        build: "test".into(),
    };
    // The stop comes the moment the worker holds its first job.
    let stop = async move {
        loop {
            let leased = handle.lock().status(Instant::now()).jobs.leased;
            if leased > 0 {
                return;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    };
    let summary = run_worker(config, stop).await.unwrap();
    assert_eq!(summary.jobs, 1, "{summary:?}");
    assert!(
        summary.reason.contains("finished and reported"),
        "{summary:?}"
    );
    let status = master.handle.lock().status(Instant::now());
    let jobs = status.jobs;
    assert_eq!(
        (jobs.done, jobs.leased, jobs.waiting),
        (1, 0, 3),
        "the job was reported and no other leased"
    );
    master.stop().await.unwrap();
}
