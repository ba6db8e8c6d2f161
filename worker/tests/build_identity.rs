//! One build on every node: a master that insists on its build refuses a worker of another with
//! FAILED_PRECONDITION, and the worker stops with one line naming both builds (it used to be
//! warned about only, and a worker of another build could then change the history's bits).
//! With `allow_mixed_builds` the worker is taken and runs the experiment to its end.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use std::time::Duration;

use kinevo_master::{Run, RunOptions, RunningMaster, ServiceConfig};
use kinevo_sim::Experiment;
use kinevo_worker::{WorkerConfig, WorkerError, run_worker};

async fn master(allow_mixed_builds: bool) -> (RunningMaster, tempfile::TempDir) {
    let experiment = Experiment::from_toml_str(
        "name = \"builds\"\nseed = 3\n[task]\nkind = \"grasp\"\nsteps = 60\n[evolution]\nmode = \"pure\"\n\
         parents = 1\ngenerations = 1\n[evolution.trials]\ninitial = 1\nthresholds = []\n[fitness]\nformula = \"dist\"\n",
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run = Run::create(experiment, None, dir.path(), RunOptions::default()).unwrap();
    let config = ServiceConfig {
        build: Some("0.1.0+aaaaaaaaaaaa x86_64-unknown-linux-gnu release".into()),
        allow_mixed_builds,
        ..ServiceConfig::default()
    };
    let master = RunningMaster::start_with(run, "127.0.0.1:0".parse().unwrap(), config)
        .await
        .unwrap();
    (master, dir)
}

fn worker(master: &RunningMaster) -> WorkerConfig {
    WorkerConfig {
        master: master.url(),
        threads: 1,
        batch: 1,
        worker_id: "elsewhere".into(),
        give_up_after: Some(Duration::from_secs(20)),
        security: Default::default(),
        build: "0.1.0+bbbbbbbbbbbb x86_64-unknown-linux-gnu release".into(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_of_another_build_is_refused_naming_both_builds() {
    let (master, _dir) = master(false).await;
    let err = run_worker(worker(&master), std::future::pending())
        .await
        .unwrap_err();
    let message = err.to_string();
    assert!(matches!(err, WorkerError::Refused(_)), "{message}");
    assert!(
        message.contains("bbbbbbbbbbbb") && message.contains("aaaaaaaaaaaa"),
        "{message}"
    );
    assert!(message.contains("--allow-mixed-builds"), "{message}");
    assert!(!message.contains('\n'), "{message}");
    assert_eq!(
        master.handle.lock().generation(),
        0,
        "nothing was evaluated"
    );
    master.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_mixed_builds_allowed_the_worker_runs_the_experiment() {
    let (master, _dir) = master(true).await;
    let summary = run_worker(worker(&master), std::future::pending())
        .await
        .unwrap();
    assert!(summary.jobs >= 2, "{summary:?}");
    assert!(master.handle.lock().is_finished());
    master.stop().await.unwrap();
}
