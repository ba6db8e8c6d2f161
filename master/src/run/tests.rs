//! The lease → report → commit transaction with the clock in the test's hand: every call gets
//! its `now`, so a lease runs out by moving `now` past it, never by sleeping.

use std::time::{Duration, Instant};

use kinevo_sim::{Component, Experiment};

use super::*;
use crate::error::RunError;
use crate::job_board::JobId;

mod alternation;

const LEASE: Duration = Duration::from_secs(30);

/// A pure-mode grasp experiment: `parents` parents (twice as many jobs per generation).
fn experiment(parents: usize, generations: u32) -> Experiment {
    Experiment::from_toml_str(&format!(
        "name = \"transaction\"\nseed = 7\n[task]\nkind = \"grasp\"\n\
         [evolution]\nmode = \"pure\"\nparents = {parents}\ngenerations = {generations}\n\
         [evolution.trials]\ninitial = 2\nincrement = 2\nthresholds = [0.55, 0.6]\n\
         [fitness]\nformula = \"0.5*dist + 0.5*touch\"\n"
    ))
    .unwrap()
}

fn new_run(dir: &Path, parents: usize, generations: u32) -> (Run, String) {
    let options = RunOptions {
        lease: LEASE,
        keep_checkpoints: 3,
        hedging: false,
        teacher: None,
        ..RunOptions::default()
    };
    let run = Run::create(experiment(parents, generations), None, dir, options).unwrap();
    let hash = run.definition().hash.clone();
    (run, hash)
}

fn job(grant: LeaseGrant) -> JobSpec {
    match grant {
        LeaseGrant::Jobs(mut jobs) if jobs.len() == 1 => jobs.remove(0),
        other => panic!("expected a job, got {other:?}"),
    }
}

/// Every trial of `job` with every component at `value`.
fn trials(job: &JobSpec, value: f64) -> Vec<ReportedTrial> {
    job.trials
        .iter()
        .map(|t| ReportedTrial {
            index: t.index,
            components: vec![value; Component::COUNT],
            failure: None,
        })
        .collect()
}

fn history_lines(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("history.jsonl"))
        .unwrap()
        .lines()
        .count()
}

#[test]
fn an_expired_lease_goes_back_to_the_queue_and_its_late_report_is_stale() {
    let dir = tempfile::tempdir().unwrap();
    let (mut run, hash) = new_run(dir.path(), 1, 3);
    let t0 = Instant::now();

    let slow = job(run.lease("slow", &hash, 1, t0).unwrap().0);
    let other = job(run.lease("fast", &hash, 1, t0).unwrap().0);
    let (outcome, finished) = run
        .report("fast", &hash, other.job_id, trials(&other, 0.5), t0)
        .unwrap();
    assert_eq!((outcome, finished), (ReportOutcome::Accepted, None));
    assert!(
        matches!(
            run.lease("fast", &hash, 1, t0 + LEASE / 2).unwrap().0,
            LeaseGrant::Wait(_)
        ),
        "the slow worker's lease still runs"
    );

    let later = t0 + LEASE + Duration::from_millis(1);
    let again = job(run.lease("fast", &hash, 1, later).unwrap().0);
    assert_eq!(
        again.job_id, slow.job_id,
        "the expired job is handed out again"
    );
    assert_eq!(again.genes, slow.genes);
    let (outcome, finished) = run
        .report("fast", &hash, again.job_id, trials(&again, 0.5), later)
        .unwrap();
    assert_eq!(outcome, ReportOutcome::Accepted);
    assert_eq!(finished.unwrap().record.generation, 0);
    run.flush().unwrap();
    assert_eq!(history_lines(dir.path()), 1);
    let history = std::fs::read(dir.path().join("history.jsonl")).unwrap();

    // Even a late report with other numbers cannot change a finished generation.
    let (outcome, finished) = run
        .report("slow", &hash, slow.job_id, trials(&slow, 0.99), later)
        .unwrap();
    assert_eq!((outcome, finished), (ReportOutcome::Stale, None));
    assert_eq!(
        std::fs::read(dir.path().join("history.jsonl")).unwrap(),
        history
    );
}

#[test]
fn a_renewed_lease_outlives_its_first_deadline() {
    let dir = tempfile::tempdir().unwrap();
    let (mut run, hash) = new_run(dir.path(), 1, 3);
    let t0 = Instant::now();
    let held = job(run.lease("w", &hash, 1, t0).unwrap().0);
    let renewed = run
        .renew("w", &hash, held.job_id, t0 + LEASE * 9 / 10)
        .unwrap();
    assert_eq!(renewed, LEASE);

    // Past the first deadline, but within the renewed one: the job is not handed out again.
    let past_first = t0 + LEASE * 3 / 2;
    let other = job(run.lease("other", &hash, 1, past_first).unwrap().0);
    assert_ne!(other.job_id, held.job_id);
    assert!(matches!(
        run.lease("other", &hash, 1, past_first).unwrap().0,
        LeaseGrant::Wait(_)
    ));
    let (outcome, _) = run
        .report("w", &hash, held.job_id, trials(&held, 0.5), past_first)
        .unwrap();
    assert_eq!(outcome, ReportOutcome::Accepted);
}

#[test]
fn renewal_is_refused_for_jobs_the_worker_does_not_hold() {
    let dir = tempfile::tempdir().unwrap();
    let (mut run, hash) = new_run(dir.path(), 2, 3);
    let t0 = Instant::now();
    let a = job(run.lease("a", &hash, 1, t0).unwrap().0);

    let err = run.renew("b", &hash, a.job_id, t0).unwrap_err();
    assert!(
        matches!(&err, RunError::LeaseLost { holder, .. } if holder == "a"),
        "{err}"
    );
    let never = JobId::new(0, 3);
    let err = run.renew("a", &hash, never, t0).unwrap_err();
    assert!(matches!(err, RunError::NeverLeased { .. }), "{err}");
    let err = run.renew("a", &hash, JobId::new(1, 0), t0).unwrap_err();
    assert!(matches!(err, RunError::UnknownJob(_)), "{err}");

    run.report("a", &hash, a.job_id, trials(&a, 0.5), t0)
        .unwrap();
    let err = run.renew("a", &hash, a.job_id, t0).unwrap_err();
    assert!(matches!(err, RunError::AlreadyReported { .. }), "{err}");
}

#[test]
fn a_report_for_a_job_never_leased_or_of_a_future_generation_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (mut run, hash) = new_run(dir.path(), 2, 3);
    let t0 = Instant::now();
    let a = job(run.lease("a", &hash, 1, t0).unwrap().0);

    let never = JobId::new(0, 3);
    let err = run
        .report("a", &hash, never, trials(&a, 0.5), t0)
        .unwrap_err();
    assert!(matches!(err, RunError::NeverLeased { .. }), "{err}");
    let future = JobId::new(1, a.candidate);
    let err = run
        .report("a", &hash, future, trials(&a, 0.5), t0)
        .unwrap_err();
    assert!(matches!(err, RunError::UnknownJob(_)), "{err}");
    let err = run.lease("a", "another experiment", 1, t0).unwrap_err();
    assert!(matches!(err, RunError::StaleExperiment { .. }), "{err}");
    assert_eq!(run.status(t0).jobs.done, 0, "nothing refused counted");
}

#[test]
fn reading_the_status_reclaims_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (mut run, hash) = new_run(dir.path(), 1, 3);
    let t0 = Instant::now();
    job(run.lease("w", &hash, 1, t0).unwrap().0);

    let expired = t0 + LEASE * 2;
    let status = run.status(expired);
    assert_eq!(
        (status.jobs.done, status.jobs.leased, status.jobs.waiting),
        (0, 0, 2),
        "a lease that ran out is shown as waiting"
    );
    assert_eq!(
        run.board().expired_leases(),
        0,
        "but it is not taken back by reading"
    );
    job(run.lease("w", &hash, 1, expired).unwrap().0);
    assert_eq!(
        run.board().expired_leases(),
        1,
        "the next lease takes it back"
    );
}

#[test]
fn a_complete_board_commits_one_generation_and_the_last_one_stops_the_workers() {
    let dir = tempfile::tempdir().unwrap();
    let (mut run, hash) = new_run(dir.path(), 1, 2);
    let mut now = Instant::now();
    for generation in 0..2 {
        assert_eq!(run.generation(), generation);
        for candidate in 0..2 {
            let j = job(run.lease("w", &hash, 1, now).unwrap().0);
            assert_eq!((j.generation, j.candidate), (generation, candidate));
            now += Duration::from_secs(1);
            let (_, finished) = run
                .report("w", &hash, j.job_id, trials(&j, 0.25), now)
                .unwrap();
            assert_eq!(
                finished.map(|f| f.record.generation),
                (candidate == 1).then_some(generation),
                "only the last job of a generation commits it"
            );
        }
        run.flush().unwrap();
        assert_eq!(history_lines(dir.path()), generation as usize + 1);
        assert_eq!(run.history().len(), generation as usize + 1);
    }
    assert!(run.is_finished());
    assert!(matches!(
        run.lease("w", &hash, 1, now).unwrap().0,
        LeaseGrant::Stop(reason) if reason.contains("2 generations")
    ));
    let err = run
        .report("w", &hash, JobId::new(2, 0), Vec::new(), now)
        .unwrap_err();
    assert!(matches!(err, RunError::UnknownJob(_)), "{err}");

    // What was committed is what a resume finds.
    drop(run);
    let (resumed, report) =
        Run::resume(experiment(1, 2), None, dir.path(), RunOptions::default()).unwrap();
    assert_eq!((report.generation, report.jobs_done), (2, 0));
    assert!(resumed.is_finished());
}

#[test]
fn a_generation_whose_checkpoint_failed_is_stored_once_the_disk_recovers_with_its_line_once() {
    let dir = tempfile::tempdir().unwrap();
    let (mut run, hash) = new_run(dir.path(), 1, 3);
    let now = Instant::now();
    let checkpoints = dir.path().join("checkpoints");
    let aside = dir.path().join("checkpoints-aside");
    let finish = |run: &mut Run| {
        let a = job(run.lease("w", &hash, 1, now).unwrap().0);
        let b = job(run.lease("w", &hash, 1, now).unwrap().0);
        run.report("w", &hash, a.job_id, trials(&a, 0.5), now)
            .unwrap();
        run.report("w", &hash, b.job_id, trials(&b, 0.5), now)
            .unwrap()
            .1
    };

    // The history can be written, the checkpoint cannot: its folder is a plain file.
    std::fs::rename(&checkpoints, &aside).unwrap();
    std::fs::write(&checkpoints, b"not a folder").unwrap();
    let finished = finish(&mut run);
    assert_eq!(
        finished.map(|f| f.record.generation),
        Some(0),
        "the next generation goes out while generation 0's files are written"
    );
    assert!(run.flush().is_err());
    assert!(run.status(now).storage_error.is_some());
    // One generation ahead of its files at most: generation 1 is evaluated, not committed.
    assert_eq!(finish(&mut run).map(|f| f.record.generation), None);
    assert_eq!(run.generation(), 1);
    assert!(matches!(
        run.lease("w", &hash, 1, now).unwrap(),
        (LeaseGrant::Wait(_), None)
    ));

    // The disk recovers: the next call stores generation 0, once, then commits generation 1.
    std::fs::remove_file(&checkpoints).unwrap();
    std::fs::rename(&aside, &checkpoints).unwrap();
    let (grant, finished) = run.lease("w", &hash, 1, now).unwrap();
    assert_eq!(finished.map(|f| f.record.generation), Some(1));
    assert_eq!(job(grant).generation, 2);
    run.flush().unwrap();
    assert_eq!(history_lines(dir.path()), 2);
    assert!(run.status(now).storage_error.is_none());
    drop(run);
    let (resumed, _) =
        Run::resume(experiment(1, 3), None, dir.path(), RunOptions::default()).unwrap();
    assert_eq!(resumed.history().len(), 2);
}

#[test]
fn a_lease_asking_for_every_job_gets_a_fair_share_of_the_generation() {
    let dir = tempfile::tempdir().unwrap();
    let (mut run, hash) = new_run(dir.path(), 4, 2); // 8 jobs a generation
    let t0 = Instant::now();
    let count = |grant: LeaseGrant| match grant {
        LeaseGrant::Jobs(jobs) => jobs.len(),
        other => panic!("expected jobs, got {other:?}"),
    };
    // Two workers connected: the greedy one gets half the generation, not all of it.
    job(run.lease("polite", &hash, 1, t0).unwrap().0);
    let greedy = count(run.lease("greedy", &hash, u32::MAX as usize, t0).unwrap().0);
    assert_eq!(greedy, 4);
    assert_eq!(count(run.lease("polite", &hash, 8, t0).unwrap().0), 3);
}

#[test]
fn a_worker_whose_last_session_closed_is_no_longer_connected() {
    let dir = tempfile::tempdir().unwrap();
    let (mut run, hash) = new_run(dir.path(), 2, 2);
    let t0 = Instant::now();
    for w in ["a", "b", "c"] {
        run.session_opened(w, t0).unwrap();
    }
    run.session_opened("a", t0).unwrap(); // a second session of the same worker
    job(run.lease("leases-only", &hash, 1, t0).unwrap().0);
    assert_eq!(run.status(t0).connected_workers, 4);
    run.session_closed("b", true);
    run.session_closed("c", false);
    run.session_closed("a", false);
    // "a" still has a session; "leases-only" called within the silence period.
    assert_eq!(run.status(t0).connected_workers, 2);
    run.session_closed("a", true);
    assert_eq!(run.status(t0).connected_workers, 1);
}

#[test]
fn a_generation_runs_each_genotype_once_and_gives_its_twins_the_same_trials() {
    use kinevo_sim::NetworkShape;
    use kinevo_sim::teaching::{TEACHING_FORMAT, TeachingFile};

    let dir = tempfile::tempdir().unwrap();
    // A zero start: the three initial parents share one genotype.
    let e = Experiment::from_toml_str(
        "name = \"twins\"\nseed = 7\n[task]\nkind = \"grasp\"\n\
         [evolution]\nmode = \"combined\"\ninit = \"zero\"\nmutation = \"small\"\nparents = 3\ngenerations = 2\n\
         [evolution.trials]\ninitial = 2\nthresholds = []\n\
         [fitness]\nformula = \"0.5*dist + 0.5*touch\"\n",
    )
    .unwrap();
    let shape = NetworkShape::of(&e);
    let teaching = TeachingFile {
        format: TEACHING_FORMAT,
        experiment: e.name.clone(),
        shape,
        kinesthetic_weights: vec![0.25; shape.kinesthetic_weights()],
        mse_per_iteration: vec![],
        jacobian_shape: [0, 0],
        dataset_pairs: 0,
        dagger_rounds: vec![],
        kept_round: None,
    };
    let options = RunOptions {
        lease: LEASE,
        keep_checkpoints: 3,
        hedging: false,
        teacher: None,
        ..RunOptions::default()
    };
    let mut run = Run::create(e, Some(teaching), dir.path(), options).unwrap();
    let hash = run.definition().hash.clone();
    let t0 = Instant::now();
    run.session_opened("w", t0).unwrap();
    run.session_opened("v", t0).unwrap();
    let lease = |run: &mut Run, worker: &str| match run.lease(worker, &hash, 64, t0).unwrap().0 {
        LeaseGrant::Jobs(jobs) => jobs,
        other => panic!("expected jobs, got {other:?}"),
    };
    // Six candidates, four genotypes: parent 0 and the three offspring go out, parents 1 and 2
    // (parent 0's genes) do not; each of the two workers gets its fair share of the four.
    let mut jobs = lease(&mut run, "w");
    assert_eq!(jobs.len(), 2);
    jobs.extend(lease(&mut run, "v"));
    let leased: Vec<u32> = jobs.iter().map(|j| j.candidate).collect();
    assert_eq!(leased, [0, 3, 4, 5]);
    assert!(matches!(
        run.lease("w", &hash, 64, t0).unwrap().0,
        LeaseGrant::Wait(_)
    ));
    assert_eq!(
        run.status(t0).jobs.waiting,
        0,
        "the twins wait on a leased job"
    );
    assert!(matches!(
        run.report("w", &hash, JobId::new(0, 1), trials(&jobs[0], 0.5), t0),
        Err(RunError::NeverLeased { .. })
    ));
    let mut committed = None;
    for (k, j) in jobs.iter().enumerate() {
        let value = 0.1 * f64::from(j.candidate + 1);
        let worker = if k < 2 { "w" } else { "v" };
        let (outcome, done) = run
            .report(worker, &hash, j.job_id, trials(j, value), t0)
            .unwrap();
        assert_eq!(outcome, ReportOutcome::Accepted);
        committed = committed.or(done);
    }
    let record = committed
        .expect("the four reports finish the generation")
        .record;
    let trials_of = |c: usize| &record.individuals[c].trials;
    assert_eq!(record.individuals.len(), 6);
    assert_eq!(trials_of(1), trials_of(0));
    assert_eq!(trials_of(2), trials_of(0));
    assert_eq!(trials_of(0)[0].components[0], 0.1);
    assert_eq!(trials_of(3)[0].components[0], 0.1 * 4.0);
}
