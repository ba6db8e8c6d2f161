//! Hostile and broken clients: each gets the right status code or is cut off, the master keeps
//! serving, and the history ends byte-identical to an undisturbed run.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::time::Duration;

use kinevo_master::{Run, RunningMaster, ServiceConfig};
use kinevo_proto::v1::{self as pb, monitor_client::MonitorClient};
use support::*;
use tokio_stream::StreamExt;
use tonic::Code;

const PARENTS: usize = 3;
const GENERATIONS: u32 = 120;
/// Short, so that a lease that is never reported comes back quickly.
const LEASE: Duration = Duration::from_millis(300);

fn config() -> ServiceConfig {
    ServiceConfig {
        stalled_stream: Duration::from_millis(500),
        shutdown_grace: Duration::from_secs(1),
        ..ServiceConfig::default()
    }
}

async fn start_master(dir: &std::path::Path) -> RunningMaster {
    let run = Run::create(experiment(PARENTS, GENERATIONS), None, dir, options(LEASE)).unwrap();
    RunningMaster::start_with(run, "127.0.0.1:0".parse().unwrap(), config())
        .await
        .unwrap()
}

async fn run_to_end(master: RunningMaster) -> Vec<u8> {
    let dir = master.handle.lock().run_dir().to_owned();
    let worker = tokio::spawn(stand_in_worker(master.url(), "honest".into()));
    master.handle.finished().await;
    worker.await.unwrap();
    master.stop().await.unwrap();
    std::fs::read(dir.join("history.jsonl")).unwrap()
}

fn the_job(reply: pb::LeaseResponse) -> pb::Job {
    match reply.outcome {
        Some(pb::lease_response::Outcome::Job(job)) => job,
        other => panic!("expected a job, got {other:?}"),
    }
}

// One thread: the master's clock is paused and advanced past the abandoned lease, not waited for.
#[tokio::test]
async fn abuse_is_refused_or_cut_off_and_the_history_stays_exact() {
    let clean = tempfile::tempdir().unwrap();
    let expected = run_to_end(start_master(clean.path()).await).await;

    let dir = tempfile::tempdir().unwrap();
    let master = start_master(dir.path()).await;
    let mut c = client(&master).await;
    let hash = hash(&mut c).await;
    let lease = |id: &'static str| pb::LeaseRequest {
        worker: identity(id),
        experiment_hash: hash.clone(),
        max_jobs: 1,
    };

    // Idle connections that never speak HTTP/2 hold nothing up.
    let mut idle = Vec::new();
    for _ in 0..200 {
        idle.push(tokio::net::TcpStream::connect(master.addr).await.unwrap());
    }

    // A watcher that opens the stream and never reads.
    // A small flow-control window, so that its buffers fill after a few generations.
    let channel = tonic::transport::Endpoint::from_shared(master.url())
        .unwrap()
        .initial_stream_window_size(Some(16 * 1024))
        .initial_connection_window_size(Some(16 * 1024))
        .connect()
        .await
        .unwrap();
    let mut stalled = MonitorClient::new(channel);
    let mut stalled_stream = stalled
        .watch_generations(pb::WatchGenerationsRequest { from: 0 })
        .await
        .unwrap()
        .into_inner();

    // A report for a job nobody was given, and a renewal of one.
    let never = pb::ReportRequest {
        worker: identity("forger"),
        experiment_hash: hash.clone(),
        job_id: 1,
        trials: vec![],
        elapsed_s: 0.0,
    };
    let err = c.report(never).await.unwrap_err();
    assert_eq!(err.code(), Code::FailedPrecondition, "{err}");
    assert!(err.message().contains("never leased"), "{}", err.message());
    let err = c
        .renew(pb::RenewRequest {
            worker: identity("forger"),
            job_id: 2,
            experiment_hash: hash.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::FailedPrecondition, "{err}");

    // NaN and out-of-range components are refused, not averaged.
    let job = the_job(c.lease(lease("sloppy")).await.unwrap().into_inner());
    for (trial, component, value, what) in [
        (0, 0, f64::NAN, "not a finite number"),
        (1, 4, 1.5, "outside its range"),
        (0, 7, -0.25, "outside its range"),
        (1, 2, f64::INFINITY, "not a finite number"),
    ] {
        let mut bad = report_for("sloppy", &hash, &job);
        bad.trials[trial].components[component] = value;
        let err = c.report(bad).await.unwrap_err();
        assert_eq!(err.code(), Code::InvalidArgument, "{value}: {err}");
        assert!(err.message().contains(what), "{}", err.message());
    }

    // An oversized report is refused before it is decoded; the connection keeps working.
    let mut huge = report_for("sloppy", &hash, &job);
    huge.trials[0].components = vec![0.5; 200_000];
    let err = c.report(huge).await.unwrap_err();
    assert_eq!(err.code(), Code::OutOfRange, "{err}");
    assert!(err.message().contains("too large"), "{}", err.message());

    // The honest report of that job, twice: accepted, then a harmless duplicate.
    let first = c
        .report(report_for("sloppy", &hash, &job))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(first.outcome, pb::ReportOutcome::Accepted as i32);
    let again = c
        .report(report_for("sloppy", &hash, &job))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again.outcome, pb::ReportOutcome::Duplicate as i32);

    // A worker that leases and never reports: its job comes back after the lease.
    let abandoned = the_job(c.lease(lease("vanishing")).await.unwrap().into_inner());
    tokio::time::pause();
    tokio::time::advance(LEASE * 2).await;
    tokio::time::resume();
    // It went to the back of the queue: the rescuer finishes the generation and meets it.
    let mut rescued = false;
    for _ in 0..2 * PARENTS {
        let job = match c
            .lease(lease("rescuer"))
            .await
            .unwrap()
            .into_inner()
            .outcome
        {
            Some(pb::lease_response::Outcome::Job(job)) => job,
            _ => break,
        };
        rescued |= job.job_id == abandoned.job_id;
        c.report(report_for("rescuer", &hash, &job)).await.unwrap();
    }
    assert!(rescued, "the abandoned job is handed out again");

    // Through all of it the master served: an honest worker finishes the run.
    let history = run_to_end(master).await;
    assert!(
        history == expected,
        "the history differs from an undisturbed run"
    );

    // The stalled watcher was cut off: it gets what was buffered, then the stream ends.
    let received = tokio::time::timeout(Duration::from_secs(10), async {
        let mut n = 0;
        while let Some(Ok(_)) = stalled_stream.next().await {
            n += 1;
        }
        n
    })
    .await
    .expect("the stalled stream ends instead of hanging");
    assert!(
        received < GENERATIONS,
        "a watcher that never read got all {received} generations"
    );
    drop(idle);
}

/// Worker identities cannot exhaust the master: ids are bounded, a renewal must name the
/// experiment like a lease does, and workers silent for a lease period are forgotten.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn worker_identities_are_bounded_checked_and_forgotten() {
    let dir = tempfile::tempdir().unwrap();
    let master = start_master(dir.path()).await;
    let mut c = client(&master).await;
    let hash = hash(&mut c).await;

    let huge = "w".repeat(100 << 10);
    let err = c
        .lease(pb::LeaseRequest {
            worker: identity(&huge),
            experiment_hash: hash.clone(),
            max_jobs: 1,
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument, "{err}");
    assert!(err.message().contains("too long"), "{}", err.message());
    let err = c
        .renew(pb::RenewRequest {
            worker: identity(&huge),
            job_id: 1,
            experiment_hash: hash.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument, "{err}");
    assert_eq!(
        master.handle.lock().remembered_workers(),
        0,
        "a refused id is not remembered"
    );

    let err = c
        .renew(pb::RenewRequest {
            worker: identity("w"),
            job_id: 1,
            experiment_hash: "another".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::FailedPrecondition, "{err}");

    // 300 distinct ids now, then new ones after a lease period: the old ones are forgotten.
    {
        let t0 = std::time::Instant::now();
        let mut run = master.handle.lock();
        for i in 0..300 {
            run.lease(&format!("w{i}"), &hash, 1, t0).unwrap();
        }
        assert_eq!(run.remembered_workers(), 300);
        let later = t0 + 2 * LEASE;
        for i in 0..300 {
            run.lease(&format!("late{i}"), &hash, 1, later).unwrap();
        }
        assert!(
            run.remembered_workers() < 400,
            "{} remembered",
            run.remembered_workers()
        );
    }
    master.stop().await.unwrap();
}

/// A report is not tied to the lessee (README, "The master"): the components of a job do not
/// depend on who simulated it, so the first report is taken from whoever sends it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_report_from_a_worker_other_than_the_lessee_is_accepted_once() {
    let dir = tempfile::tempdir().unwrap();
    let master = start_master(dir.path()).await;
    let mut c = client(&master).await;
    let hash = hash(&mut c).await;
    let job = the_job(
        c.lease(pb::LeaseRequest {
            worker: identity("lessee"),
            experiment_hash: hash.clone(),
            max_jobs: 1,
        })
        .await
        .unwrap()
        .into_inner(),
    );
    let reply = c
        .report(report_for("another", &hash, &job))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(reply.outcome, pb::ReportOutcome::Accepted as i32);
    let again = c
        .report(report_for("lessee", &hash, &job))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again.outcome, pb::ReportOutcome::Duplicate as i32);
    master.stop().await.unwrap();
}

/// Session streams that never say hello are closed at the hello deadline, and no more than
/// `max_sessions` are held at once: 8,000 silent sessions used to be kept for ever (the master
/// grew from 23 to 116 MiB). A worker that does say hello is then served as before.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_sessions_are_closed_at_the_hello_deadline_and_capped() {
    let dir = tempfile::tempdir().unwrap();
    let run = Run::create(experiment(PARENTS, 2), None, dir.path(), options(LEASE)).unwrap();
    let config = ServiceConfig {
        hello_deadline: Duration::from_millis(500),
        max_sessions: 4,
        ..config()
    };
    let master = RunningMaster::start_with(run, "127.0.0.1:0".parse().unwrap(), config)
        .await
        .unwrap();
    // Each silent session keeps its sender, so the stream stays open without a message.
    let mut senders = Vec::new();
    let mut silent = Vec::new();
    for _ in 0..4 {
        let (tx, rx) = tokio::sync::mpsc::channel::<pb::SessionMessage>(1);
        senders.push(tx);
        let mut c = client(&master).await;
        silent.push(tokio::spawn(async move {
            c.session(tokio_stream::wrappers::ReceiverStream::new(rx))
                .await
                .map(|_| ())
        }));
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let (_tx, rx) = tokio::sync::mpsc::channel::<pb::SessionMessage>(1);
    let refused = client(&master)
        .await
        .session(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::ResourceExhausted, "{refused:?}");
    for s in silent {
        let err = s.await.unwrap().unwrap_err();
        assert_eq!(err.code(), Code::DeadlineExceeded, "{err:?}");
    }
    // The slots are free again: a worker that says hello is registered.
    let hello = pb::SessionMessage {
        kind: Some(pb::session_message::Kind::Hello(
            identity("polite").unwrap(),
        )),
    };
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    tx.send(hello).await.unwrap();
    let mut events = client(&master)
        .await
        .session(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    assert!(events.next().await.unwrap().unwrap().registered);
    drop(senders);
    drop(tx);
    master.stop().await.unwrap();
}
