//! Lost and slow workers, through the real gRPC service with stand-in workers: a worker whose
//! session ends gives its jobs back at once; an idle worker gets a copy of a straggler's job; a
//! second result that differs from the first is counted and never used.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::time::{Duration, Instant};

use kinevo_master::{Run, RunOptions, RunningMaster};
use kinevo_proto::v1::{self as pb, monitor_client::MonitorClient};
use support::*;
use tokio_stream::wrappers::ReceiverStream;

/// Long enough that no lease runs out during a test: whatever comes back early came back by
/// the session or by hedging.
const LEASE: Duration = Duration::from_secs(600);

async fn start_hedging(dir: &std::path::Path, parents: usize, generations: u32) -> RunningMaster {
    let options = RunOptions {
        hedging: true,
        ..options(LEASE)
    };
    let run = Run::create(experiment(parents, generations), None, dir, options).unwrap();
    RunningMaster::start(run, "127.0.0.1:0".parse().unwrap())
        .await
        .unwrap()
}

async fn lease_one(
    client: &mut kinevo_proto::v1::work_queue_client::WorkQueueClient<tonic::transport::Channel>,
    id: &str,
    hash: &str,
) -> pb::Job {
    match lease(client, id, hash).await.outcome {
        Some(pb::lease_response::Outcome::Job(job)) => job,
        other => panic!("{id} expected a job, got {other:?}"),
    }
}

/// A worker's session, opened with its hello and registered: the sender of its messages, the
/// master's events and the worker's own connection.
async fn open_session(
    master: &RunningMaster,
    id: &str,
) -> (
    tokio::sync::mpsc::Sender<pb::SessionMessage>,
    tonic::Streaming<pb::SessionEvent>,
    kinevo_proto::v1::work_queue_client::WorkQueueClient<tonic::transport::Channel>,
) {
    let (session, messages) = tokio::sync::mpsc::channel(2);
    session
        .send(pb::SessionMessage {
            kind: Some(pb::session_message::Kind::Hello(identity(id).unwrap())),
        })
        .await
        .unwrap();
    let mut worker = support::client(master).await;
    let mut events = worker
        .session(ReceiverStream::new(messages))
        .await
        .unwrap()
        .into_inner();
    assert!(events.message().await.unwrap().unwrap().registered);
    (session, events, worker)
}

/// The history of an undisturbed run of the same experiment by one stand-in worker.
async fn reference(parents: usize, generations: u32) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(parents, generations), dir.path(), LEASE).await;
    stand_in_worker(master.url(), "alone".into()).await;
    master.handle.finished().await;
    master.stop().await.unwrap();
    std::fs::read(dir.path().join("history.jsonl")).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_whose_session_ends_without_goodbye_has_its_job_handed_out_again_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(1, 1), dir.path(), LEASE).await;
    let mut client = client(&master).await;
    let hash = hash(&mut client).await;

    // The victim opens its session, takes a job, and vanishes without a goodbye.
    let (session, events, mut victim) = open_session(&master, "victim").await;
    let held = lease_one(&mut victim, "victim", &hash).await;
    let other = lease_one(&mut client, "heir", &hash).await;
    assert_ne!(held.job_id, other.job_id);
    let lost = Instant::now();
    drop((session, events, victim));

    // With the only other job held too, the heir's next lease can only be the victim's job.
    let again = tokio::time::timeout(
        Duration::from_secs(5),
        lease_one(&mut client, "heir", &hash),
    )
    .await
    .expect("the victim's job came back within 5 s, long before its 600 s lease");
    assert_eq!(again.job_id, held.job_id);
    assert!(lost.elapsed() < Duration::from_secs(5));
    master.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goodbye_is_a_departure_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(1, 1), dir.path(), LEASE).await;
    let mut client = client(&master).await;
    let hash = hash(&mut client).await;
    let (session, _events, mut tidy) = open_session(&master, "tidy").await;
    let job = lease_one(&mut tidy, "tidy", &hash).await;
    tidy.report(report_for("tidy", &hash, &job)).await.unwrap();
    session
        .send(pb::SessionMessage {
            kind: Some(pb::session_message::Kind::Goodbye(pb::Goodbye {
                reason: "done".into(),
            })),
        })
        .await
        .unwrap();
    drop(session);
    // The rest of the run by another worker; the departed one's report stands.
    stand_in_worker(master.url(), "rest".into()).await;
    master.handle.finished().await;
    master.stop().await.unwrap();
    assert_eq!(
        std::fs::read(dir.path().join("history.jsonl")).unwrap(),
        reference(1, 1).await
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_must_open_with_hello() {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(1, 1), dir.path(), LEASE).await;
    let mut client = client(&master).await;
    let (session, messages) = tokio::sync::mpsc::channel(1);
    session
        .send(pb::SessionMessage {
            kind: Some(pb::session_message::Kind::Goodbye(pb::Goodbye::default())),
        })
        .await
        .unwrap();
    let err = client
        .session(ReceiverStream::new(messages))
        .await
        .unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument, "{err:?}");
    assert!(err.message().contains("hello"), "{}", err.message());
    master.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hedged_copies_finish_generations_whose_holder_stalls_and_change_no_history() {
    let dir = tempfile::tempdir().unwrap();
    let master = start_hedging(dir.path(), 3, 3).await;
    let mut stalled = client(&master).await;
    let hash = hash(&mut stalled).await;
    // Holds one job of the first generation for ever (its lease is 600 s).
    let held = lease_one(&mut stalled, "stalled", &hash).await;
    let finished = tokio::time::timeout(Duration::from_secs(60), async {
        stand_in_worker(master.url(), "healthy".into()).await;
        master.handle.finished().await;
    })
    .await;
    assert!(finished.is_ok(), "the run waited for the stalled worker");
    // The stalled worker wakes up and reports: too late, and changing nothing.
    let late = stalled
        .report(report_for("stalled", &hash, &held))
        .await
        .unwrap()
        .into_inner();
    assert_ne!(late.outcome, pb::ReportOutcome::Accepted as i32);
    master.stop().await.unwrap();
    assert_eq!(
        std::fs::read(dir.path().join("history.jsonl")).unwrap(),
        reference(3, 3).await
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_result_that_differs_is_counted_as_a_mismatch_and_never_used() {
    let dir = tempfile::tempdir().unwrap();
    let master = start_hedging(dir.path(), 2, 1).await;
    let mut c = client(&master).await;
    let hash = hash(&mut c).await;
    // Four jobs: two done at once, one held by a slow honest worker, one kept open so the
    // generation is still running when the corrupt copy arrives.
    let (first, second) = (
        lease_one(&mut c, "quick", &hash).await,
        lease_one(&mut c, "quick", &hash).await,
    );
    let slow = lease_one(&mut c, "slow", &hash).await;
    let open = lease_one(&mut c, "keeper", &hash).await;
    for job in [&first, &second] {
        c.report(report_for("quick", &hash, job)).await.unwrap();
    }
    // The corrupting test double asks while nothing waits: once the slow job is held past
    // the hedging age, it gets a copy of it (the oldest held job).
    let copy = lease_one(&mut c, "corrupt", &hash).await;
    assert_eq!(copy.job_id, slow.job_id, "the straggler's job was hedged");
    let honest = c
        .report(report_for("slow", &hash, &slow))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(honest.outcome, pb::ReportOutcome::Accepted as i32);
    let mut corrupted = report_for("corrupt", &hash, &copy);
    corrupted.trials[0].components[0] = 1.0 - corrupted.trials[0].components[0];
    let outcome = c.report(corrupted).await.unwrap().into_inner();
    assert_eq!(outcome.outcome, pb::ReportOutcome::Duplicate as i32);

    let mut monitor = MonitorClient::new(channel(&master).await);
    let status = monitor
        .get_status(pb::GetStatusRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(status.result_mismatches, 1);

    c.report(report_for("keeper", &hash, &open)).await.unwrap();
    master.handle.finished().await;
    master.stop().await.unwrap();
    assert_eq!(
        std::fs::read(dir.path().join("history.jsonl")).unwrap(),
        reference(2, 1).await,
        "the corrupted copy changed the history"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_batched_lease_hands_out_at_most_what_waits_and_a_batch_report_records_each_job() {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(3, 1), dir.path(), LEASE).await;
    let mut c = client(&master).await;
    let hash = hash(&mut c).await;
    let lease = |max_jobs| pb::LeaseRequest {
        worker: identity("batcher"),
        experiment_hash: hash.clone(),
        max_jobs,
    };
    let Some(pb::lease_response::Outcome::Batch(first)) =
        c.lease(lease(4)).await.unwrap().into_inner().outcome
    else {
        panic!("a batch was asked for")
    };
    assert_eq!(first.jobs.len(), 4);
    let Some(pb::lease_response::Outcome::Batch(rest)) =
        c.lease(lease(16)).await.unwrap().into_inner().outcome
    else {
        panic!("a batch was asked for")
    };
    assert_eq!(
        rest.jobs.len(),
        2,
        "six jobs in the generation, four already out"
    );

    // A batch with one bad report is refused whole.
    let mut bad: Vec<pb::JobReport> = first
        .jobs
        .iter()
        .map(|j| pb::JobReport {
            job_id: j.job_id,
            trials: results_for(j),
            elapsed_s: 0.0,
        })
        .collect();
    bad[1].trials[0].components.pop();
    let err = c
        .report_batch(pb::ReportBatchRequest {
            worker: identity("batcher"),
            experiment_hash: hash.clone(),
            reports: bad.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument, "{err:?}");
    bad[1].trials = results_for(&first.jobs[1]);
    let outcomes = c
        .report_batch(pb::ReportBatchRequest {
            worker: identity("batcher"),
            experiment_hash: hash.clone(),
            reports: bad.clone(),
        })
        .await
        .unwrap()
        .into_inner()
        .outcomes;
    assert_eq!(outcomes, vec![pb::ReportOutcome::Accepted as i32; 4]);
    let again = c
        .report_batch(pb::ReportBatchRequest {
            worker: identity("batcher"),
            experiment_hash: hash.clone(),
            reports: bad,
        })
        .await
        .unwrap()
        .into_inner()
        .outcomes;
    assert_eq!(again, vec![pb::ReportOutcome::Duplicate as i32; 4]);
    for job in &rest.jobs {
        c.report(report_for("batcher", &hash, job)).await.unwrap();
    }
    master.handle.finished().await;
    master.stop().await.unwrap();
    assert_eq!(
        std::fs::read(dir.path().join("history.jsonl")).unwrap(),
        reference(3, 1).await
    );
}
