//! The master's gRPC services on 127.0.0.1:0, called by a real tonic client standing in for a
//! worker.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::time::Duration;

use kinevo_proto::v1::{self as pb, monitor_client::MonitorClient};
use support::*;
use tonic::Code;

const LEASE: Duration = Duration::from_secs(30);

fn job(reply: pb::LeaseResponse) -> pb::Job {
    match reply.outcome {
        Some(pb::lease_response::Outcome::Job(job)) => job,
        other => panic!("expected a job, got {other:?}"),
    }
}

/// Moves the master's clock past every lease without waiting for it.
async fn past_the_lease() {
    tokio::time::pause();
    tokio::time::advance(LEASE + Duration::from_secs(1)).await;
    tokio::time::resume();
}

#[tokio::test]
async fn lease_report_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(2, 3), dir.path(), LEASE).await;
    let mut c = client(&master).await;
    let definition = c
        .get_experiment(pb::GetExperimentRequest {
            worker: identity("w"),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        definition.component_names.len(),
        kinevo_sim::Component::COUNT
    );
    assert!(definition.experiment_toml.contains("stand-in"));
    let hash = definition.experiment_hash;

    let j = job(lease(&mut c, "w", &hash).await);
    assert_eq!((j.generation, j.candidate), (0, 0));
    assert_eq!(j.trials.len(), 2);
    assert_eq!(
        j.genes.len(),
        23 * 8 + 9 * 10,
        "pure mode: every weight evolves"
    );
    assert_eq!(j.lease_ms, 30_000);
    let outcome = c
        .report(report_for("w", &hash, &j))
        .await
        .unwrap()
        .into_inner()
        .outcome;
    assert_eq!(outcome, pb::ReportOutcome::Accepted as i32);

    let mut m = MonitorClient::connect(master.url()).await.unwrap();
    let status = m
        .get_status(pb::GetStatusRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!((status.jobs_done, status.jobs_waiting), (1, 3));
    assert_eq!(status.connected_workers, 1);
    assert_eq!(status.run_name, "stand-in");

    // Finish generation 0: its record appears with every component's mean.
    for _ in 0..3 {
        let j = job(lease(&mut c, "w", &hash).await);
        c.report(report_for("w", &hash, &j)).await.unwrap();
    }
    let gens = m
        .list_generations(pb::ListGenerationsRequest { from: 0, to: None })
        .await
        .unwrap()
        .into_inner()
        .generations;
    assert_eq!(gens.len(), 1);
    assert_eq!(gens[0].component_means.len(), kinevo_sim::Component::COUNT);
    assert!(
        gens[0].best_fitness >= gens[0].mean_fitness
            && gens[0].mean_fitness >= gens[0].worst_fitness
    );
    let best = m
        .get_individual(pb::GetIndividualRequest {
            generation: 0,
            candidate: None,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(best.fitness, gens[0].best_fitness);
    assert_eq!(best.weights.len(), best.genes.len());
    let next = job(lease(&mut c, "w", &hash).await);
    assert_eq!(next.generation, 1);
    master.stop().await.unwrap();
}

#[tokio::test]
async fn an_expired_lease_is_requeued_and_its_late_report_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(1, 3), dir.path(), LEASE).await;
    let mut c = client(&master).await;
    let hash = hash(&mut c).await;

    let slow = job(lease(&mut c, "slow", &hash).await);
    let other = job(lease(&mut c, "fast", &hash).await);
    c.report(report_for("fast", &hash, &other)).await.unwrap();
    assert!(matches!(
        lease(&mut c, "fast", &hash).await.outcome,
        Some(pb::lease_response::Outcome::Wait(_))
    ));

    past_the_lease().await;
    let again = job(lease(&mut c, "fast", &hash).await);
    assert_eq!(
        again.job_id, slow.job_id,
        "the expired job is handed out again"
    );
    c.report(report_for("fast", &hash, &again)).await.unwrap();
    // The generation's files are written beside the run; wait for them.
    master.handle.lock().flush().unwrap();
    let history = std::fs::read(dir.path().join("history.jsonl")).unwrap();
    assert_eq!(history.iter().filter(|&&b| b == b'\n').count(), 1);

    let mut late = report_for("slow", &hash, &slow);
    // Even a late report with other numbers cannot change a finished generation.
    late.trials[0].components[0] = 0.999;
    let outcome = c.report(late).await.unwrap().into_inner().outcome;
    assert_eq!(outcome, pb::ReportOutcome::Stale as i32);
    assert_eq!(
        std::fs::read(dir.path().join("history.jsonl")).unwrap(),
        history
    );
    master.stop().await.unwrap();
}

#[tokio::test]
async fn a_duplicate_report_is_harmless() {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(2, 3), dir.path(), LEASE).await;
    let mut c = client(&master).await;
    let hash = hash(&mut c).await;
    let j = job(lease(&mut c, "w", &hash).await);
    c.report(report_for("w", &hash, &j)).await.unwrap();
    let mut again = report_for("w", &hash, &j);
    again.trials[0].components[0] = 0.5;
    let outcome = c.report(again).await.unwrap().into_inner().outcome;
    assert_eq!(outcome, pb::ReportOutcome::Duplicate as i32);
    let mut m = MonitorClient::connect(master.url()).await.unwrap();
    let status = m
        .get_status(pb::GetStatusRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(status.jobs_done, 1);
    master.stop().await.unwrap();
}

#[tokio::test]
async fn bad_reports_get_the_right_status_codes() {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(2, 3), dir.path(), LEASE).await;
    let mut c = client(&master).await;
    let hash = hash(&mut c).await;
    let j = job(lease(&mut c, "w", &hash).await);

    let mut short = report_for("w", &hash, &j);
    short.trials[1].components.pop();
    let err = c.report(short).await.unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument);
    assert!(
        err.message()
            .contains("expected 9 fitness components, got 8"),
        "{}",
        err.message()
    );

    let mut nan = report_for("w", &hash, &j);
    nan.trials[0].components[3] = f64::NAN;
    let err = c.report(nan).await.unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument);
    assert!(err.message().contains("close_near"), "{}", err.message());

    let mut missing = report_for("w", &hash, &j);
    missing.trials.pop();
    assert_eq!(
        c.report(missing).await.unwrap_err().code(),
        Code::InvalidArgument
    );

    let err = c
        .lease(pb::LeaseRequest {
            worker: identity("w"),
            experiment_hash: "0123abcd".into(),
            max_jobs: 1,
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::FailedPrecondition);
    assert!(
        err.message().contains("0123abcd") && err.message().contains(&hash),
        "{}",
        err.message()
    );
    let err = c.report(report_for("w", "0123abcd", &j)).await.unwrap_err();
    assert_eq!(err.code(), Code::FailedPrecondition);

    let mut unknown = report_for("w", &hash, &j);
    unknown.job_id = (7u64 << 32) | 1;
    assert_eq!(c.report(unknown).await.unwrap_err().code(), Code::NotFound);

    // Nothing of the above was recorded.
    let mut m = MonitorClient::connect(master.url()).await.unwrap();
    assert_eq!(
        m.get_status(pb::GetStatusRequest {})
            .await
            .unwrap()
            .into_inner()
            .jobs_done,
        0
    );
    master.stop().await.unwrap();
}

#[tokio::test]
async fn unknown_generation_is_not_found() {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(2, 3), dir.path(), LEASE).await;
    let mut m = MonitorClient::connect(master.url()).await.unwrap();
    let err = m
        .list_generations(pb::ListGenerationsRequest { from: 5, to: None })
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::NotFound);
    assert!(err.message().contains("generation 5"), "{}", err.message());
    let err = m
        .get_individual(pb::GetIndividualRequest {
            generation: 0,
            candidate: None,
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::NotFound);
    master.stop().await.unwrap();
}

#[tokio::test]
async fn health_answers_serving() {
    use tonic_health::pb::{
        HealthCheckRequest, health_check_response::ServingStatus, health_client::HealthClient,
    };
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(2, 3), dir.path(), LEASE).await;
    let mut h = HealthClient::new(channel(&master).await);
    for service in ["", "kinevo.v1.WorkQueue", "kinevo.v1.Monitor"] {
        let reply = h
            .check(HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(
            reply.status,
            ServingStatus::Serving as i32,
            "service {service:?}"
        );
    }
    master.stop().await.unwrap();
}

#[tokio::test]
async fn reflection_lists_the_kinevo_services_in_v1_and_v1alpha() {
    use tonic_reflection::pb::{v1, v1alpha};
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(2, 3), dir.path(), LEASE).await;

    let mut c = v1::server_reflection_client::ServerReflectionClient::new(channel(&master).await);
    let request = v1::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(v1::server_reflection_request::MessageRequest::ListServices(
            String::new(),
        )),
    };
    let mut stream = c
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .unwrap()
        .into_inner();
    let reply = stream.message().await.unwrap().unwrap();
    let Some(v1::server_reflection_response::MessageResponse::ListServicesResponse(list)) =
        reply.message_response
    else {
        panic!("no service list: {reply:?}");
    };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    for expected in [
        "kinevo.v1.WorkQueue",
        "kinevo.v1.Monitor",
        "grpc.health.v1.Health",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} missing from {names:?}"
        );
    }

    let mut c =
        v1alpha::server_reflection_client::ServerReflectionClient::new(channel(&master).await);
    let request = v1alpha::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(
            v1alpha::server_reflection_request::MessageRequest::ListServices(String::new()),
        ),
    };
    let mut stream = c
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .unwrap()
        .into_inner();
    let reply = stream.message().await.unwrap().unwrap();
    let Some(v1alpha::server_reflection_response::MessageResponse::ListServicesResponse(list)) =
        reply.message_response
    else {
        panic!("no service list: {reply:?}");
    };
    assert!(list.service.iter().any(|s| s.name == "kinevo.v1.Monitor"));
    master.stop().await.unwrap();
}

#[tokio::test]
async fn watch_generations_streams_each_finished_generation() {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(2, 4), dir.path(), LEASE).await;
    let mut m = MonitorClient::connect(master.url()).await.unwrap();
    let mut stream = m
        .watch_generations(pb::WatchGenerationsRequest { from: 0 })
        .await
        .unwrap()
        .into_inner();
    let worker = tokio::spawn(stand_in_worker(master.url(), "w".into()));
    let mut seen = Vec::new();
    while let Some(record) = stream.message().await.unwrap() {
        seen.push(record.generation);
        if record.generation == 3 {
            break;
        }
    }
    assert_eq!(seen, vec![0, 1, 2, 3]);
    assert_eq!(worker.await.unwrap(), 4 * 4);
    master.handle.finished().await;
    master.stop().await.unwrap();
}
