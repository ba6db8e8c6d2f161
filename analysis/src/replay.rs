//! One recorded trial of an individual, simulated again step by step: its trajectory (a CSV row
//! per step, the palm's and the ball's paths) and whether its components equal the recorded
//! ones bit for bit, as determinism says they must.

use std::fmt::Write as _;

use kinevo_sim::Experiment;
use kinevo_sim::batch::set_demo_dist;
use kinevo_sim::sensors::TOUCH_INPUTS;
use kinevo_sim::trial::{StepView, TrialOutcome, run_trial_observed};

use crate::individual::Candidate;

/// A trial's paths in the robot's root frame (metres): the palm, and the ball.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrialPaths {
    pub palm: Vec<[f64; 3]>,
    pub ball: Vec<[f64; 3]>,
}

/// What a replayed trial gave.
#[derive(Clone, Debug)]
pub struct ReplayedTrial {
    pub outcome: TrialOutcome,
    /// The per-step trajectory, [`csv_header`] first.
    pub csv: String,
    pub paths: TrialPaths,
    /// Whether every component equals the recorded one bit for bit.
    pub matches_record: bool,
}

/// Trial `trial` of `candidate`'s generation, again; `demo_dist` (the network's, when the
/// formula uses it: [`crate::evaluation::demo_dist_of`]) is set as the worker set it, and
/// `observe` sees every step (to record a replay page).
pub fn replay_trial(
    experiment: &Experiment,
    candidate: &Candidate,
    trial: u32,
    demo_dist: Option<f64>,
    mut observe: impl FnMut(&StepView<'_>),
) -> anyhow::Result<ReplayedTrial> {
    let seeds = &candidate.record.placement_seeds;
    anyhow::ensure!(
        (trial as usize) < seeds.len(),
        "generation {} has trials 0..{}",
        candidate.generation,
        seeds.len()
    );
    let shape = *candidate.network.shape();
    let mut network = candidate.network.clone();
    let mut csv = csv_header(shape.phase_units);
    let mut paths = TrialPaths::default();
    let mut outcome = run_trial_observed(experiment, &mut network, seeds[trial as usize], |v| {
        observe(v);
        let s = v.scene;
        let (p, b) = (s.palm_position(), s.ball_position());
        paths.palm.push([p.x, p.y, p.z]);
        paths.ball.push([b.x, b.y, b.z]);
        let _ = write!(
            csv,
            "{},{},{},{},{},{},{}",
            v.step, p.x, p.y, p.z, b.x, b.y, b.z
        );
        for joint in [s.elbow_position(), s.wrist_position()] {
            let _ = write!(csv, ",{},{},{}", joint.x, joint.y, joint.z);
        }
        for tip in s.fingertip_positions() {
            let _ = write!(csv, ",{},{},{}", tip.x, tip.y, tip.z);
        }
        for q in s.arm_angles() {
            let _ = write!(csv, ",{q}");
        }
        let _ = write!(csv, ",{}", s.finger_closure());
        for t in &v.inputs[TOUCH_INPUTS] {
            let _ = write!(csv, ",{t}");
        }
        for p in &v.outputs[shape.control_outputs()..] {
            let _ = write!(csv, ",{p}");
        }
        csv.push('\n');
    });
    set_demo_dist(&mut outcome, demo_dist);
    let recorded = &candidate.individual().trials[trial as usize].components;
    let matches_record = outcome.components.as_slice().len() == recorded.len()
        && outcome
            .components
            .as_slice()
            .iter()
            .zip(recorded)
            .all(|(a, b)| a.to_bits() == b.to_bits());
    Ok(ReplayedTrial {
        outcome,
        csv,
        paths,
        matches_record,
    })
}

/// The trajectory CSV's columns: [`CSV_HEADER`], then one per recurrent phase unit (`phase_1`,
/// …): the network's phase outputs at the step, fed back at the next.
pub fn csv_header(phase_units: usize) -> String {
    let mut header = CSV_HEADER.trim_end().to_owned();
    for u in 1..=phase_units {
        let _ = write!(header, ",phase_{u}");
    }
    header.push('\n');
    header
}

const CSV_HEADER: &str = "step,palm_x,palm_y,palm_z,ball_x,ball_y,ball_z,\
elbow_x,elbow_y,elbow_z,wrist_x,wrist_y,wrist_z,\
index_x,index_y,index_z,middle_x,middle_y,middle_z,ring_x,ring_y,ring_z,little_x,little_y,little_z,thumb_x,thumb_y,thumb_z,\
torso_pitch,torso_yaw,shoulder_pitch,shoulder_roll,shoulder_yaw,elbow,wrist_prosup,wrist_pitch,wrist_yaw,finger_closure,\
touch_palm_1,touch_palm_2,touch_palm_3,touch_palm_4,touch_index,touch_middle,touch_ring,touch_little,touch_thumb\n";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_csv_header_names_every_column_once_and_one_per_phase_unit() {
        let plain = csv_header(0);
        let phased = csv_header(2);
        assert!(plain.ends_with("touch_thumb\n"));
        assert!(phased.ends_with("touch_thumb,phase_1,phase_2\n"));
        let columns: Vec<&str> = plain.trim_end().split(',').collect();
        let unique: std::collections::BTreeSet<&str> = columns.iter().copied().collect();
        assert_eq!(columns.len(), unique.len());
        // step, palm, ball, elbow, wrist, five fingertips, 9 joints, the closure, 9 touch.
        assert_eq!(columns.len(), 1 + 3 * 9 + 9 + 1 + 9);
    }
}
