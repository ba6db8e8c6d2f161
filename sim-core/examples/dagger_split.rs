//! Which half of a taught grasp fails, the arm or the fingers? The taught network and the DAgger
//! teacher share the robot: with `arm` the network commands the 9 arm joints and the teacher's
//! label (asked every 4 steps, as `dagger_oracle` does) the fingers; with `fingers` the teacher
//! commands the arm and the network the fingers; with `network` the network commands both, as in
//! a trial. Args: EXPERIMENT TEACHING_FILE MODE [N] [SWITCH] (SWITCH: the network's finger output
//! as a switch, closed above this threshold).

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report
use kinevo_sim::dagger::teacher_label;
use kinevo_sim::kinematics::HOME_POSTURE;
use kinevo_sim::network::{ARM_OUTPUTS, Network, SENSOR_INPUTS, arm_set_points};
use kinevo_sim::phase::phase_code;
use kinevo_sim::scene::Scene;
use kinevo_sim::sensors::{Neck, sense};
use kinevo_sim::teaching::{Summary, TeachingFile, evaluation_seed};
use kinevo_sim::trial::{TaskScore, placement};
use kinevo_sim::{Experiment, NetworkShape};

fn main() {
    let mut args = std::env::args().skip(1);
    let e = Experiment::load(args.next().expect("experiment").as_ref()).unwrap();
    let shape = NetworkShape::of(&e);
    let file = TeachingFile::load(args.next().expect("teaching file").as_ref(), &shape).unwrap();
    let mode = args.next().expect("mode: arm, fingers or network");
    let n: u32 = args.next().map_or(20, |a| a.parse().unwrap());
    // The network's finger output as a switch: closed above this threshold, open below.
    let switch: Option<f64> = args.next().map(|a| a.parse().unwrap());
    let mut net = Network::new(
        shape,
        file.kinesthetic_weights,
        vec![0.0; shape.genetic_weights()],
    )
    .unwrap();
    let steps = e.task.steps();
    let mut summary = Summary::default();
    for i in 0..n {
        let seed = evaluation_seed(e.seed, i);
        let mut scene = Scene::new(&e.scene, &HOME_POSTURE, placement(&e.scene, seed));
        let mut score = TaskScore::new(&e, &scene, steps);
        let mut neck = Neck::default();
        let mut x = [0.0; SENSOR_INPUTS];
        let mut input = vec![0.0; shape.inputs];
        let fed_back = shape.robot_inputs();
        phase_code(shape.phase_units, 0, &mut input[fed_back..]);
        let mut y = vec![0.0; shape.outputs];
        let mut label = vec![0.0; ARM_OUTPUTS + 1];
        let mut contacts = scene.contacts();
        for t in 0..steps {
            sense(&scene, &mut neck, &contacts, &mut x);
            let now = kinevo_sim::network::clock(t, steps);
            shape.set_robot_inputs(&x, scene.commanded_closure(), now, &mut input);
            net.forward(&input, &mut y);
            if mode != "network" && t % 4 == 0 {
                label = teacher_label(&e, &scene, t, 30, 10, 1.0).unwrap_or(label);
            }
            let arm_from = if mode == "fingers" { &label } else { &y };
            let mut finger = if mode == "arm" {
                label[ARM_OUTPUTS]
            } else {
                y[ARM_OUTPUTS]
            };
            if let Some(threshold) = switch.filter(|_| mode != "arm") {
                finger = if finger > threshold { 1.0 } else { 0.0 };
            }
            let q = arm_set_points(None, arm_from, &scene.arm_angles());
            scene.set_arm_targets(&q);
            scene.set_finger_closure(finger);
            if !score.before_step(t, &mut scene) {
                break;
            }
            scene.step();
            if scene.explosion().is_some() {
                break;
            }
            contacts = scene.contacts();
            score.after_step(t, &scene, &contacts);
            let control = shape.control_outputs();
            input[fed_back..].copy_from_slice(&y[control..]);
        }
        summary.add(&score.finish(&scene));
    }
    println!("{mode}: {}", summary.line());
}
