//! `kinevo replay`: re-run one individual of one generation, deterministically, and write its
//! trajectory; its components must equal the recorded ones bit for bit.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use kinevo_master::history::read_history_file;
use kinevo_master::run_dir::{history_path, stored_experiment, stored_teaching};
use kinevo_sim::network::{ARM_OUTPUTS, Network};
use kinevo_sim::sensors::TOUCH_INPUTS;
use kinevo_sim::trial::run_trial_observed;
use kinevo_sim::{Component, NetworkShape};

use crate::cli::plot::{TrialPaths, draw_paths};
use crate::output::say;
use crate::viewer::{Recorder, Replay};

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The run directory.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Generation (default: the last finished one).
    #[arg(long, short = 'g')]
    pub generation: Option<u32>,
    /// `best`, or a candidate index of the generation (parents first).
    #[arg(long, short = 'i', default_value = "best")]
    pub individual: String,
    /// Trial index (default: every trial of the generation).
    #[arg(long, short = 't')]
    pub trial: Option<u32>,
    /// Folder for the per-step CSV files and palm-path plots (default: RUN_DIR/replay).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Format of the 3-D palm-path plot: svg or png.
    #[arg(long, default_value = "svg", value_parser = ["svg", "png"])]
    pub plot_format: String,
    /// Also write a web page that animates the trials in 3-D (one self-contained HTML file, a
    /// selector for the trials).
    #[arg(long)]
    pub html: bool,
}

pub fn run(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    let experiment = stored_experiment(&args.run_dir)?;
    let teaching = stored_teaching(&args.run_dir, &experiment)?;
    let history = read_history_file(&history_path(&args.run_dir))?;
    let generation = match args.generation {
        Some(g) => g,
        None => history
            .len()
            .checked_sub(1)
            .context("the run has no finished generation yet")? as u32,
    };
    let record = history.get(generation as usize).with_context(|| {
        format!(
            "generation {generation} has not finished ({} have)",
            history.len()
        )
    })?;
    let candidate = if args.individual == "best" {
        record
            .best_candidate()
            .map(|(i, _)| i)
            .context("the generation has no candidates")?
    } else {
        let c: usize = args.individual.parse().with_context(|| {
            format!(
                "--individual {:?}: use best or a candidate index",
                args.individual
            )
        })?;
        anyhow::ensure!(
            c < record.individuals.len(),
            "generation {generation} has candidates 0..{}",
            record.individuals.len()
        );
        c
    };
    let individual = &record.individuals[candidate];
    let genes = hex::decode(&individual.genes).context("the history holds malformed genes")?;
    let shape = NetworkShape::of(&experiment);
    // An alternating run re-taught the kinesthetic group: the weights in force at `generation`.
    let kinesthetic = kinevo_master::run::weights_at(
        &args.run_dir,
        generation,
        teaching
            .map(|t| t.kinesthetic_weights)
            .unwrap_or_else(|| vec![0.0; shape.kinesthetic_weights()]),
    )
    .map_err(anyhow::Error::msg)?;
    let network = Network::from_genes(shape, kinesthetic, &genes)?;
    let out_dir = args.out_dir.unwrap_or_else(|| args.run_dir.join("replay"));
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let trials: Vec<u32> = match args.trial {
        Some(k) => {
            anyhow::ensure!(
                (k as usize) < record.placement_seeds.len(),
                "generation {generation} has trials 0..{}",
                record.placement_seeds.len()
            );
            vec![k]
        }
        None => (0..record.placement_seeds.len() as u32).collect(),
    };
    say!(
        "generation {generation}, candidate {candidate} (id {}, {}), recorded fitness {:.6}",
        individual.id,
        individual.origin.name(),
        individual.fitness
    );
    let mut all_match = true;
    let mut page = Replay::new(
        format!(
            "{}: generation {generation}, candidate {candidate} (fitness {:.4})",
            experiment.name, individual.fitness
        ),
        &experiment,
    );
    // The page's series beyond the scene's own: what the network commands the fingers, and its
    // phase units.
    let series: Vec<String> = std::iter::once("closure command".to_owned())
        .chain((1..=shape.phase_units).map(|u| format!("phase unit {u}")))
        .collect();
    let mut extra = Vec::with_capacity(series.len());
    let page_path = out_dir.join(match args.trial {
        Some(k) => format!("g{generation}-c{candidate}-t{k}.html"),
        None => format!("g{generation}-c{candidate}.html"),
    });
    let demo_dist = super::evaluate::demo_dist_of(&experiment, &network)?;
    for k in trials.iter().copied() {
        let mut net = network.clone();
        let mut csv = csv_header(shape.phase_units);
        let mut paths = TrialPaths::default();
        let mut recorder = None;
        let outcome = run_trial_observed(
            &experiment,
            &mut net,
            record.placement_seeds[k as usize],
            |v| {
                let s = v.scene;
                let phases = &v.outputs[shape.control_outputs()..];
                if args.html {
                    // The closure command (0 for reaching, which has none), then the phase units.
                    extra.clear();
                    extra.push(v.outputs.get(ARM_OUTPUTS).copied().unwrap_or(0.0));
                    extra.extend_from_slice(phases);
                    recorder
                        .get_or_insert_with(|| Recorder::new(s, &series))
                        .record(s, v.inputs, &extra);
                }
                let (p, b) = (s.palm_position(), s.ball_position());
                paths.palm.push([p.x, p.y, p.z].map(f64::from));
                paths.ball.push([b.x, b.y, b.z].map(f64::from));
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
                for p in phases {
                    let _ = write!(csv, ",{p}");
                }
                csv.push('\n');
            },
        );
        let mut outcome = outcome;
        super::evaluate::set_demo_dist(&mut outcome, demo_dist);
        let path = out_dir.join(format!("g{generation}-c{candidate}-t{k}.csv"));
        std::fs::write(&path, csv).with_context(|| format!("cannot write {}", path.display()))?;
        let plot = out_dir.join(format!(
            "g{generation}-c{candidate}-t{k}-palm.{}",
            args.plot_format
        ));
        let title = format!("generation {generation}, candidate {candidate}, trial {k}: palm path");
        draw_paths(&paths, &title, &plot)?;
        let recorded = &individual.trials[k as usize].components;
        let same = outcome
            .components
            .as_slice()
            .iter()
            .zip(recorded)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        all_match &= same;
        let values: Vec<String> = Component::ALL
            .iter()
            .map(|c| format!("{c} {:.4}", outcome.components.get(*c)))
            .collect();
        say!(
            "trial {k}: {} — {}",
            values.join(", "),
            if same {
                "equal to the recorded components bit for bit"
            } else {
                "DIFFERENT from the recorded components"
            }
        );
        say!("  trajectory: {}", path.display());
        say!("  palm path:  {}", plot.display());
        if let Some(recorder) = recorder {
            page.push(recorder.finish(format!("trial {k}"), &outcome.components));
        }
    }
    if args.html {
        page.write(&page_path)?;
        say!("replay page: {}", page_path.display());
    }
    Ok(if all_match {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// The CSV's columns: [`CSV_HEADER`], then one per recurrent phase unit (`phase_1`, …): the
/// network's phase outputs at the step, fed back at the next.
fn csv_header(phase_units: usize) -> String {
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
