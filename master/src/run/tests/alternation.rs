//! Teaching phases between generations (`[evolution] alternate`), with a test double for the
//! simulation side's teacher.

use super::*;

/// Reports every job of the current generation with every component at `value`.
fn finish_generation(run: &mut Run, hash: &str, value: f64, now: Instant) {
    let jobs = match run.lease("w", hash, 64, now).unwrap().0 {
        LeaseGrant::Jobs(jobs) => jobs,
        other => panic!("expected jobs, got {other:?}"),
    };
    for j in jobs {
        run.report("w", hash, j.job_id, trials(&j, value), now)
            .unwrap();
    }
}

#[test]
fn a_teaching_phase_makes_workers_wait_then_changes_only_the_kinesthetic_weights_and_the_hash() {
    use kinevo_sim::NetworkShape;
    use kinevo_sim::reteaching::{Reteaching, SubTask};
    use kinevo_sim::teaching::{TEACHING_FORMAT, TeachingFile};

    let dir = tempfile::tempdir().unwrap();
    let e = Experiment::from_toml_str(
        "name = \"alternating\"\nseed = 7\n[task]\nkind = \"grasp\"\n\
         [evolution]\nmode = \"combined\"\nparents = 2\ngenerations = 3\nalternate = { every = 1 }\n\
         [evolution.trials]\ninitial = 2\nthresholds = []\n\
         [fitness]\nformula = \"0.5*dist + 0.5*touch\"\n",
    )
    .unwrap();
    let shape = NetworkShape::of(&e);
    let initial = vec![0.25; shape.kinesthetic_weights()];
    let teaching = TeachingFile {
        format: TEACHING_FORMAT,
        experiment: e.name.clone(),
        shape,
        kinesthetic_weights: initial.clone(),
        mse_per_iteration: vec![],
        jacobian_shape: [0, 0],
        dataset_pairs: 0,
        dagger_rounds: vec![],
        kept_round: None,
    };
    // A test double for the simulation side's teacher: it waits for the test's word, then adds 1
    // to every weight in force.
    let (go, wait) = std::sync::mpsc::channel::<()>();
    let wait = std::sync::Mutex::new(wait);
    let test_teacher = Teacher(std::sync::Arc::new(move |r: &TeachingRequest| {
        // Until the test's word, or until the test is over (then it simply finishes).
        let _ = wait.lock().map(|w| w.recv());
        let in_force = r
            .earlier
            .last()
            .map_or(&r.initial, |p| &p.kinesthetic_weights);
        Ok(Reteaching {
            generation: r.generation,
            genes: r.genes.clone(),
            watched: vec![0.5; Component::COUNT],
            watched_trials: 8,
            watched_held: 0,
            subtask: SubTask::Lift,
            demonstrations: 3,
            tried: 5,
            pairs: 1234,
            mse_before: 0.02,
            mse_after: 0.01,
            kinesthetic_weights: in_force.iter().map(|w| w + 1.0).collect(),
        })
    }));
    let options = RunOptions {
        lease: LEASE,
        keep_checkpoints: 3,
        hedging: false,
        teacher: Some(test_teacher),
        ..RunOptions::default()
    };
    let mut run = Run::create(
        e.clone(),
        Some(teaching.clone()),
        dir.path(),
        options.clone(),
    )
    .unwrap();
    let first = run.definition().clone();
    let t0 = Instant::now();
    finish_generation(&mut run, &first.hash, 0.5, t0);
    let genotypes: Vec<_> = run
        .candidates()
        .iter()
        .map(|c| c.genotype.clone())
        .collect();

    // Generation 1 waits for the phase.
    for _ in 0..3 {
        assert!(matches!(
            run.lease("w", &first.hash, 8, t0).unwrap().0,
            LeaseGrant::Wait(_)
        ));
    }
    go.send(()).unwrap();
    while run
        .teaching_in_flight()
        .is_some_and(|t| !t.handle.is_finished())
    {
        std::thread::sleep(Duration::from_millis(5));
    }
    // The old experiment is refused; the new one has the new weights and nothing else changed.
    assert!(matches!(
        run.lease("w", &first.hash, 8, t0),
        Err(RunError::StaleExperiment { .. })
    ));
    let second = run.definition().clone();
    assert_ne!(second.hash, first.hash);
    assert_eq!(second.toml, first.toml);
    assert_eq!(
        second.kinesthetic_weights,
        initial.iter().map(|w| w + 1.0).collect::<Vec<_>>()
    );
    let now: Vec<_> = run
        .candidates()
        .iter()
        .map(|c| c.genotype.clone())
        .collect();
    assert_eq!(now, genotypes, "the population is the one evolution made");
    assert_eq!(run.teaching_phases().len(), 1);

    // The history line of generation 1 records the phase; the phase file holds its weights.
    finish_generation(&mut run, &second.hash, 0.5, t0);
    run.flush().unwrap();
    let lines: Vec<GenerationRecord> = std::fs::read_to_string(dir.path().join("history.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(lines[0].teaching.is_none());
    let record = lines[1]
        .teaching
        .as_ref()
        .expect("the phase is in the history");
    assert_eq!(
        (record.subtask.as_str(), record.demonstrations, record.tried),
        ("lift", 3, 5)
    );
    assert_eq!(
        weights_at(dir.path(), 1, initial.clone()).unwrap(),
        second.kinesthetic_weights
    );
    assert_eq!(weights_at(dir.path(), 0, initial.clone()).unwrap(), initial);

    // A resume before generation 2's phase has run starts it again, from the checkpoint's phases.
    drop(run);
    let (resumed, _) = Run::resume(e, Some(teaching), dir.path(), options).unwrap();
    assert_eq!(resumed.teaching_phases().len(), 1);
    assert!(
        resumed.teaching_in_flight().is_some(),
        "the phase before generation 2 is under way again"
    );
    assert_eq!(resumed.definition().hash, second.hash);
    drop(go);
}
