//! Teaching phases of alternating teaching and evolution, and the correcting teacher.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use kinevo_sim::Experiment;
use kinevo_sim::components::{Component, FitnessComponents};
use kinevo_sim::experiment::TaskKind;
use kinevo_sim::reteaching::{SubTask, reteach};
use kinevo_sim::teaching::{demonstration_set, teach};

/// Grasping with the thesis' trial length, few demonstrations and few LM iterations.
const GRASP: &str = "name = \"alt\"\nseed = 3\n[task]\nkind = \"grasp\"\n\
                     [teaching]\ndemonstrations = 2\nmax_iterations = 5\n\
                     [evolution]\nmode = \"combined\"\ninit = \"zero\"\ngenerations = 10\n\
                     alternate = { every = 2, watch = 2, demonstrations = 2, iterations = 3 }\n\
                     [fitness]\nformula = \"grasp\"\n";

#[test]
fn a_teaching_phase_adds_demonstrations_and_changes_only_the_kinesthetic_weights() {
    let e = Experiment::from_toml_str(GRASP).unwrap();
    let taught = teach(&e, |_| {}).unwrap();
    let initial = taught.file.kinesthetic_weights;
    let base_pairs = demonstration_set(&e, |_| {}).unwrap().data.len();
    // The taught network itself (genes of weight ~0) is watched and corrected.
    let shape = kinevo_sim::NetworkShape::of(&e);
    let genes = vec![127u8; shape.genetic_weights()];
    let phase = reteach(&e, &initial, &[], 2, &genes).unwrap();

    assert_eq!(phase.generation, 2);
    assert_eq!(phase.genes, genes, "the watched genotype is kept as it was");
    assert_eq!(phase.watched_trials, 2);
    assert!(phase.demonstrations > 0, "{phase:?}");
    assert!(phase.tried >= phase.demonstrations);
    // Every added demonstration brings one pair per step.
    let steps = e.teaching.steps(&e.task) as usize;
    assert_eq!(
        phase.pairs,
        base_pairs + phase.demonstrations as usize * steps
    );
    assert_eq!(phase.kinesthetic_weights.len(), initial.len());
    assert_ne!(
        phase.kinesthetic_weights, initial,
        "the re-fit moved the weights"
    );
    assert!(phase.mse_after <= phase.mse_before);

    // Deterministic, and the next phase builds on this one.
    assert_eq!(reteach(&e, &initial, &[], 2, &genes).unwrap(), phase);
    let next = reteach(&e, &initial, std::slice::from_ref(&phase), 4, &genes).unwrap();
    assert_eq!(
        next.pairs,
        phase.pairs + next.demonstrations as usize * steps,
        "the corrections of the earlier phase stay in the training set"
    );
}

#[test]
fn an_experiment_that_does_not_alternate_has_no_teaching_phase() {
    let e = Experiment::from_toml_str(&GRASP.replace(
        "alternate = { every = 2, watch = 2, demonstrations = 2, iterations = 3 }\n",
        "",
    ))
    .unwrap();
    let err = reteach(&e, &[], &[], 2, &[]).unwrap_err();
    assert!(
        err.to_string().contains("no [evolution] alternate"),
        "{err}"
    );
}

fn components(values: &[(Component, f64)]) -> FitnessComponents {
    let mut c = FitnessComponents::default();
    for &(k, v) in values {
        c.set(k, v);
    }
    c
}

#[test]
fn the_sub_task_taught_is_the_first_most_watched_trials_fail() {
    let touched = components(&[(Component::Touch, 0.5)]);
    let grasped = components(&[(Component::Touch, 1.0), (Component::Grasp, 0.3)]);
    let held = components(&[
        (Component::Touch, 1.0),
        (Component::Grasp, 0.3),
        (Component::GraspSucc, 1.0),
        (Component::Move, 0.6),
    ]);
    let nothing = FitnessComponents::default();
    assert_eq!(
        SubTask::weakest(TaskKind::Move, &[nothing, nothing, touched]),
        SubTask::Reach
    );
    assert_eq!(
        SubTask::weakest(TaskKind::Move, &[touched, touched, grasped]),
        SubTask::Grasp
    );
    // Half of them lifting counts as lifting; none came to the goal.
    assert_eq!(
        SubTask::weakest(TaskKind::Move, &[grasped, held]),
        SubTask::PutDown
    );
    assert_eq!(
        SubTask::weakest(TaskKind::Move, &[grasped, grasped, held]),
        SubTask::Lift
    );
    // A task's last sub-task is taught when it does them all.
    assert_eq!(SubTask::weakest(TaskKind::Grasp, &[held]), SubTask::Lift);
    assert_eq!(
        SubTask::weakest(TaskKind::Reach, &[touched]),
        SubTask::Reach
    );
}
