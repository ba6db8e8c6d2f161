//! Prometheus metrics of a master: the one list of series it exports, and the calls that feed
//! them. Events (leases, reports, expiries) are counted where they happen, through the `metrics`
//! facade, which costs nothing while no exporter is installed; the run's gauges (generation,
//! fitness, connected workers) are set from the run's status once a second (`launch::serve_metrics`).
//! Nothing here knows the run: the counters are called from below, the gauges fed from above.

use std::net::SocketAddr;
use std::time::Duration;

use metrics::{counter, describe_counter, describe_gauge, describe_histogram, gauge, histogram};
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

pub const EVALUATIONS: &str = "kinevo_evaluations_total";
pub const TRIALS: &str = "kinevo_trials_total";
pub const EVALUATIONS_SHARED: &str = "kinevo_evaluations_shared_total";
pub const JOBS_LEASED: &str = "kinevo_jobs_leased_total";
pub const JOBS_EXPIRED: &str = "kinevo_jobs_expired_total";
pub const JOBS_REQUEUED: &str = "kinevo_jobs_requeued_total";
pub const JOBS_HEDGED: &str = "kinevo_jobs_hedged_total";
pub const RESULT_MISMATCHES: &str = "kinevo_result_mismatches_total";
pub const WORKERS_LOST: &str = "kinevo_workers_lost_total";
pub const REPORTS: &str = "kinevo_reports_total";
pub const COMMIT_FAILURES: &str = "kinevo_commit_failures_total";
pub const NON_FINITE_SCORES: &str = "kinevo_non_finite_scores_total";
pub const GENERATION: &str = "kinevo_generation";
pub const GENERATIONS: &str = "kinevo_generations";
pub const TRIALS_PER_INDIVIDUAL: &str = "kinevo_trials_per_individual";
pub const CONNECTED_WORKERS: &str = "kinevo_connected_workers";
pub const BEST_FITNESS: &str = "kinevo_best_fitness";
pub const MEAN_FITNESS: &str = "kinevo_mean_fitness";
pub const EVALUATIONS_PER_SECOND: &str = "kinevo_evaluations_per_second";
pub const EVALUATION_SECONDS: &str = "kinevo_evaluation_seconds";
pub const SIMULATION_SECONDS: &str = "kinevo_simulation_seconds";

/// Evaluation latency buckets, in seconds: a trial takes tens of milliseconds, a job of 64
/// trials on a busy worker tens of seconds.
const EVALUATION_BUCKETS: [f64; 12] = [
    0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 25.0, 60.0, 120.0, 300.0,
];

/// Why metrics cannot be served.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("cannot serve metrics on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("cannot record metrics: {0}")]
    Recorder(#[from] metrics_exporter_prometheus::BuildError),
}

/// Installs the Prometheus recorder (once per process: the runs of a sweep, one after another,
/// share it, and its counters then count over the sweep) and describes every series. The
/// scrape endpoint is the master's own (`service::metrics_endpoint`), so that it holds the same
/// connection limits as the gRPC port.
pub(crate) fn install_recorder() -> Result<PrometheusHandle, MetricsError> {
    static INSTALLED: std::sync::Mutex<Option<PrometheusHandle>> = std::sync::Mutex::new(None);
    let mut installed = INSTALLED.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(handle) = installed.as_ref() {
        return Ok(handle.clone());
    }
    let handle = PrometheusBuilder::new()
        .set_buckets_for_metric(
            Matcher::Full(EVALUATION_SECONDS.into()),
            &EVALUATION_BUCKETS,
        )
        .and_then(|b| {
            b.set_buckets_for_metric(
                Matcher::Full(SIMULATION_SECONDS.into()),
                &EVALUATION_BUCKETS,
            )
        })
        .and_then(PrometheusBuilder::install_recorder)?;
    *installed = Some(handle.clone());
    describe();
    Ok(handle)
}

fn describe() {
    describe_counter!(EVALUATIONS, "Individuals evaluated (accepted reports)");
    describe_counter!(TRIALS, "Trials simulated in accepted reports");
    describe_counter!(
        EVALUATIONS_SHARED,
        "Individuals given the results of an earlier candidate with the same genes in the same generation, not simulated again"
    );
    describe_counter!(JOBS_LEASED, "Jobs handed to workers");
    describe_counter!(
        JOBS_EXPIRED,
        "Leases that ran out before their job was reported"
    );
    describe_counter!(JOBS_REQUEUED, "Leases of a job that had been leased before");
    describe_counter!(
        JOBS_HEDGED,
        "Second copies of a straggler's job handed to an idle worker"
    );
    describe_counter!(
        RESULT_MISMATCHES,
        "Second results of a job that differed bit for bit from the first (a broken node or another build)"
    );
    describe_counter!(
        WORKERS_LOST,
        "Worker sessions that ended without a goodbye (crash, kill, lost node)"
    );
    describe_counter!(
        REPORTS,
        "Reports received, by outcome (accepted, duplicate, stale, refused)"
    );
    describe_counter!(
        COMMIT_FAILURES,
        "Generations the run directory refused to store"
    );
    describe_counter!(
        NON_FINITE_SCORES,
        "Trials the fitness formula gave no finite number for (scored 0)"
    );
    describe_gauge!(GENERATION, "Generation being evaluated (0-based)");
    describe_gauge!(GENERATIONS, "Generations the run will do");
    describe_gauge!(
        TRIALS_PER_INDIVIDUAL,
        "Trials per individual at the current threshold"
    );
    describe_gauge!(
        CONNECTED_WORKERS,
        "Workers heard from within one lease period"
    );
    describe_gauge!(BEST_FITNESS, "Best fitness of the last finished generation");
    describe_gauge!(MEAN_FITNESS, "Mean fitness of the last finished generation");
    describe_gauge!(
        EVALUATIONS_PER_SECOND,
        "Evaluations per second over the last minute"
    );
    describe_histogram!(
        EVALUATION_SECONDS,
        "Seconds from a job's lease to its accepted report"
    );
    describe_histogram!(
        SIMULATION_SECONDS,
        "Seconds a worker says it simulated an accepted job (its elapsed_s)"
    );
}

/// The run's gauges at one moment.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RunGauges {
    pub generation: u32,
    pub generations: u32,
    pub trials_per_individual: u32,
    pub connected_workers: usize,
    pub evaluations_per_second: f64,
    /// Best and mean fitness of the last finished generation, once there is one.
    pub last: Option<(f64, f64)>,
}

pub(crate) fn set_run_gauges(g: RunGauges) {
    gauge!(GENERATION).set(f64::from(g.generation));
    gauge!(GENERATIONS).set(f64::from(g.generations));
    gauge!(TRIALS_PER_INDIVIDUAL).set(f64::from(g.trials_per_individual));
    gauge!(CONNECTED_WORKERS).set(g.connected_workers as f64);
    gauge!(EVALUATIONS_PER_SECOND).set(g.evaluations_per_second);
    if let Some((best, mean)) = g.last {
        gauge!(BEST_FITNESS).set(best);
        gauge!(MEAN_FITNESS).set(mean);
    }
}

pub(crate) fn job_leased(requeued: bool) {
    counter!(JOBS_LEASED).increment(1);
    if requeued {
        counter!(JOBS_REQUEUED).increment(1);
    }
}

pub(crate) fn job_hedged() {
    counter!(JOBS_HEDGED).increment(1);
}

pub(crate) fn result_mismatch() {
    counter!(RESULT_MISMATCHES).increment(1);
}

pub(crate) fn worker_lost() {
    counter!(WORKERS_LOST).increment(1);
}

pub(crate) fn leases_expired(n: u64) {
    counter!(JOBS_EXPIRED).increment(n);
}

pub(crate) fn report(outcome: &'static str) {
    counter!(REPORTS, "outcome" => outcome).increment(1);
}

pub(crate) fn evaluation(trials: usize, since_lease: Option<Duration>) {
    counter!(EVALUATIONS).increment(1);
    counter!(TRIALS).increment(trials as u64);
    if let Some(d) = since_lease {
        histogram!(EVALUATION_SECONDS).record(d.as_secs_f64());
    }
}

/// `twins` candidates took an accepted report's results (the same genes, the same placements).
pub(crate) fn evaluations_shared(twins: usize) {
    if twins > 0 {
        counter!(EVALUATIONS_SHARED).increment(twins as u64);
    }
}

pub(crate) fn simulated(seconds: f64) {
    if seconds.is_finite() && seconds >= 0.0 {
        histogram!(SIMULATION_SECONDS).record(seconds);
    }
}

pub(crate) fn commit_failed() {
    counter!(COMMIT_FAILURES).increment(1);
}

pub(crate) fn non_finite_scores(trials: usize) {
    counter!(NON_FINITE_SCORES).increment(trials as u64);
}
