//! `kinevo replay`: re-run one individual of one generation, deterministically, and write its
//! trajectory; its components must equal the recorded ones bit for bit.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use kinevo_analysis::Pick;
use kinevo_analysis::evaluation::demo_dist_of;
use kinevo_analysis::individual::candidate;
use kinevo_analysis::replay::replay_trial;
use kinevo_master::run_dir::stored_experiment;
use kinevo_sim::Component;
use kinevo_sim::network::ARM_OUTPUTS;

use crate::figures::draw_paths;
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
    let pick = match args.individual.parse()? {
        Pick::Taught | Pick::Zero => anyhow::bail!(
            "--individual {:?}: a replay plays a recorded candidate: use best or a candidate index",
            args.individual
        ),
        pick => pick,
    };
    let candidate = candidate(&args.run_dir, &experiment, args.generation, pick)?;
    let (generation, index) = (candidate.generation, candidate.index);
    let individual = candidate.individual();
    let shape = *candidate.network.shape();
    let out_dir = args.out_dir.unwrap_or_else(|| args.run_dir.join("replay"));
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let trials: Vec<u32> = match args.trial {
        Some(k) => vec![k],
        None => (0..candidate.record.placement_seeds.len() as u32).collect(),
    };
    say!(
        "generation {generation}, candidate {index} (id {}, {}), recorded fitness {:.6}",
        individual.id,
        individual.origin.name(),
        individual.fitness
    );
    let mut all_match = true;
    let mut page = Replay::new(
        format!(
            "{}: generation {generation}, candidate {index} (fitness {:.4})",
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
        Some(k) => format!("g{generation}-c{index}-t{k}.html"),
        None => format!("g{generation}-c{index}.html"),
    });
    let demo_dist = demo_dist_of(&experiment, &candidate.network)?;
    for k in trials.iter().copied() {
        let mut recorder = None;
        let replayed = replay_trial(&experiment, &candidate, k, demo_dist, |v| {
            if args.html {
                // The closure command (0 for reaching, which has none), then the phase units.
                extra.clear();
                extra.push(v.outputs.get(ARM_OUTPUTS).copied().unwrap_or(0.0));
                extra.extend_from_slice(&v.outputs[shape.control_outputs()..]);
                recorder
                    .get_or_insert_with(|| Recorder::new(v.scene, &series))
                    .record(v.scene, v.inputs, &extra);
            }
        })?;
        let path = out_dir.join(format!("g{generation}-c{index}-t{k}.csv"));
        std::fs::write(&path, &replayed.csv)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let plot = out_dir.join(format!(
            "g{generation}-c{index}-t{k}-palm.{}",
            args.plot_format
        ));
        let title = format!("generation {generation}, candidate {index}, trial {k}: palm path");
        draw_paths(&replayed.paths, &title, &plot)?;
        all_match &= replayed.matches_record;
        let values: Vec<String> = Component::ALL
            .iter()
            .map(|c| format!("{c} {:.4}", replayed.outcome.components.get(*c)))
            .collect();
        say!(
            "trial {k}: {} — {}",
            values.join(", "),
            if replayed.matches_record {
                "equal to the recorded components bit for bit"
            } else {
                "DIFFERENT from the recorded components"
            }
        );
        say!("  trajectory: {}", path.display());
        say!("  palm path:  {}", plot.display());
        if let Some(recorder) = recorder {
            page.push(recorder.finish(format!("trial {k}"), &replayed.outcome.components));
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
