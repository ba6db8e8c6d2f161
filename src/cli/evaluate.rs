//! `kinevo evaluate`: one individual of a run scored on placements evolution never saw (a seed
//! stream of their own), in parallel on every core. Evolution selects on its own placements, so
//! its recorded fitness is optimistic; this is the figure to compare runs and seeds by.

use std::path::PathBuf;
use std::process::ExitCode;

use kinevo_analysis::{Pick, evaluate_run};
use kinevo_sim::Component;

use crate::output::say;

#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// The run directory.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Generation (default: the last finished one).
    #[arg(long, short = 'g')]
    pub generation: Option<u32>,
    /// `best`, a candidate index of the generation (parents first), `taught` (the teaching
    /// file's network, genetic weights 0) or `zero` (every weight 0: the untaught network).
    #[arg(long, short = 'i', default_value = "best")]
    pub individual: String,
    /// Held-out placements to score on.
    #[arg(long, default_value_t = 50)]
    pub placements: u32,
    /// Threads simulating trials (default: every core).
    #[arg(long, short = 'w', value_parser = super::at_least_one)]
    pub threads: Option<usize>,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also every trial: its placement (x, y on the table, metres) and components.
    #[arg(long)]
    pub per_trial: bool,
}

pub fn run(args: EvaluateArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.placements > 0, "--placements must be at least 1");
    let pick: Pick = args.individual.parse()?;
    let threads = args.threads.unwrap_or_else(super::default_threads);
    let e = evaluate_run(
        &args.run_dir,
        args.generation,
        pick,
        args.placements,
        threads,
    )?;
    if args.json {
        let mut json = e.to_json(&args.run_dir);
        if args.per_trial {
            json["trials"] = e.trials_json();
        }
        say!(
            "{}",
            serde_json::to_string(&json).expect("evaluations serialise")
        );
        return Ok(ExitCode::SUCCESS);
    }
    say!("{}: {}", args.run_dir.display(), e.individual);
    say!(
        "{} held-out placements (never used in evolution), {threads} threads",
        e.placements
    );
    say!("{:<12} {:>8} {:>8}", "", "mean", "sd");
    for (name, s) in &e.components {
        say!("{name:<12} {:>8.4} {:>8.4}", s.mean, s.sd);
    }
    say!(
        "{:<12} {:>8.4} {:>8.4}",
        "fitness",
        e.fitness.mean,
        e.fitness.sd
    );
    say!(
        "held         {}/{} trials ended with the ball held (grasp_succ)",
        e.held,
        e.placements
    );
    if let Some(placed) = e.placed {
        say!(
            "placed       {}/{} trials ended with the ball resting on the table within {:.0} cm of the goal",
            placed,
            e.placements,
            100.0 * kinevo_sim::trial::PLACED_DISTANCE
        );
    }
    if e.failed > 0 {
        say!(
            "failed       {} trials were abandoned by the simulation (scored 0)",
            e.failed
        );
    }
    if args.per_trial {
        let names: Vec<&str> = Component::ALL.iter().map(|c| c.name()).collect();
        say!(
            "{:>5} {:>7} {:>7}{}",
            "trial",
            "x",
            "y",
            names
                .iter()
                .map(|n| format!(" {n:>10}"))
                .collect::<String>()
        );
        for (k, (at, o)) in e.trials.iter().enumerate() {
            let values: String = o
                .components
                .as_slice()
                .iter()
                .map(|v| format!(" {v:>10.4}"))
                .collect();
            say!(
                "{k:>5} {:>7.3} {:>7.3}{values}{}",
                at[0],
                at[1],
                o.failure
                    .as_deref()
                    .map_or(String::new(), |f| format!("  failed: {f}"))
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
