//! The invisible teacher's demonstrations: they must show the task, or there is nothing to learn.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use kinevo_sim::demonstration::DEMONSTRATION_ATTEMPTS;
use kinevo_sim::demonstration::demonstrate;
use kinevo_sim::{Component, Experiment};

fn experiment(kind: &str) -> Experiment {
    Experiment::from_toml_str(&format!(
        "name = \"d\"\n[task]\nkind = \"{kind}\"\n[fitness]\nformula = \"dist\"\n"
    ))
    .unwrap()
}

#[test]
fn reach_demonstrations_bring_the_palm_onto_the_ball() {
    let e = experiment("reach");
    for i in 0..4 {
        let d = demonstrate(&e, i);
        assert_eq!(d.inputs.len(), 300);
        assert!(d.succeeded, "demonstration {i} touched the ball");
        assert!(
            d.postures
                .iter()
                .all(|p| p.len() == 9 && p.iter().all(|v| (0.0..=1.0).contains(v)))
        );
        // The touch inputs record the contact the network must learn from.
        assert!(
            d.inputs.iter().any(|x| x[13..17].contains(&1.0)),
            "palm touch recorded"
        );
    }
}

#[test]
fn grasp_demonstrations_close_the_fingers_and_lift_the_ball() {
    let e = experiment("grasp");
    let mut lifted = 0;
    for i in 0..4 {
        let d = demonstrate(&e, i);
        assert_eq!(d.inputs.len(), 320);
        let closure: Vec<f64> = d.postures.iter().map(|p| p[9]).collect();
        assert!(closure[0] < 0.2, "fingers start open");
        assert!(
            closure.iter().any(|&c| c > 0.5),
            "and close around the ball"
        );
        lifted += usize::from(d.succeeded);
    }
    assert!(
        lifted >= 3,
        "{lifted}/4 demonstrations held the ball when the table went"
    );
}

#[test]
fn move_demonstrations_run_their_whole_length_and_open_the_hand_at_the_end() {
    let e = experiment("move");
    let d = demonstrate(&e, 0);
    assert_eq!(d.inputs.len(), 370);
    assert!(d.postures.iter().all(|p| p.len() == 10));
    let closure: Vec<f64> = d.postures.iter().map(|p| p[9]).collect();
    let most = closure.iter().cloned().fold(0.0, f64::max);
    assert!(most > 0.5, "the hand closed: {most}");
    assert_eq!(*closure.last().unwrap(), 0.0, "and opened at the end");
}

/// The demonstrations `kinevo teach -e move-combined` fits (the first 16 that succeed) carry the
/// ball to the goal: scored as trials, their mean `move` is at least 0.85 (0.87 measured: the ball
/// is set down near step 280 of 370, and `move` counts from step 220, when the table is back).
#[test]
fn fitted_move_demonstrations_set_the_ball_down_at_the_goal() {
    let e = experiment("move");
    let (mut fitted, mut moved, mut tried) = (0, 0.0, 0);
    while fitted < 16 && tried < 16 * DEMONSTRATION_ATTEMPTS {
        let d = demonstrate(&e, tried);
        tried += 1;
        if d.succeeded {
            fitted += 1;
            moved += d.components.get(Component::Move);
        }
    }
    assert_eq!(fitted, 16, "16 of {tried} demonstrations succeeded");
    let mean = moved / 16.0;
    assert!(mean >= 0.85, "mean move {mean:.3}");
}
