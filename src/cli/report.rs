//! `kinevo report`: one or more sweeps (or single runs) side by side — the best and mean fitness
//! per generation as mean ± sd bands over seeds, and a table of when each sweep's best fitness
//! first passed each threshold, its final best and the held-out success of its last best.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use kinevo_analysis::evaluation::Spread;
use kinevo_analysis::sweep::{Sweep, load_sweep};

use crate::figures::draw_sweeps;
use crate::output::say;

#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// Sweep folders (holding seed-K run directories) or run directories.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// The figure, SVG or PNG by its extension (none when left out).
    #[arg(long, short = 'o')]
    pub out: Option<PathBuf>,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write the per-generation summary the figure is drawn from (one CSV row per sweep,
    /// seed and generation: trial count, best, mean and worst fitness, each component's mean).
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Also write the JSON object of `--json` to FILE, so that one pass (one held-out evaluation)
    /// gives both the table and the JSON.
    #[arg(long, value_name = "FILE")]
    pub json_file: Option<PathBuf>,
    /// Fitness thresholds whose first passing the table gives.
    #[arg(long, value_delimiter = ',', default_value = "0.5,0.6,0.7")]
    pub thresholds: Vec<f64>,
    /// Held-out placements on which each seed's last best individual is scored (0: none).
    #[arg(long, default_value_t = 50)]
    pub placements: u32,
    /// Threads simulating the held-out trials (default: every core).
    #[arg(long, short = 'w', value_parser = super::at_least_one)]
    pub threads: Option<usize>,
}

pub fn run(args: ReportArgs) -> anyhow::Result<ExitCode> {
    let threads = args.threads.unwrap_or_else(super::default_threads);
    let mut sweeps = Vec::new();
    for dir in &args.dirs {
        sweeps.push(load_sweep(dir, args.placements, threads)?);
    }
    if let Some(out) = &args.out {
        draw_sweeps(&sweeps, out)?;
    }
    if let Some(path) = &args.csv {
        std::fs::write(path, summary_csv(&sweeps))
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let json =
        || serde_json::to_string(&to_json(&sweeps, &args.thresholds)).expect("reports serialise");
    if let Some(path) = &args.json_file {
        std::fs::write(path, json() + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.json {
        say!("{}", json());
    } else {
        print_table(&sweeps, &args.thresholds);
        if let Some(out) = &args.out {
            say!("figure: {}", out.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn print_table(sweeps: &[Sweep], thresholds: &[f64]) {
    say!(
        "generations until the best fitness first reached each threshold: median (range over seeds)"
    );
    for s in sweeps {
        let generations: Vec<usize> = s.runs.iter().map(|r| r.best.len()).collect();
        let planned = s.runs.first().map_or(0, |r| r.planned);
        let wall = s.runs.iter().map(|r| r.wall_time_s).fold(0.0, |a, b| a + b);
        let (lo, hi) = (
            generations.iter().min().copied().unwrap_or(0),
            generations.iter().max().copied().unwrap_or(0),
        );
        let run = if lo == hi {
            format!("{lo}")
        } else {
            format!("{lo}–{hi}")
        };
        say!(
            "{} ({}): {} seeds, {run} of {planned} generations, {:.1} min of evolution",
            s.label,
            s.experiment,
            s.runs.len(),
            wall / 60.0
        );
        for t in thresholds.iter().filter(|_| hi > 0) {
            say!("  best ≥ {t}: {}", s.passing(*t).describe());
        }
        let f = s.final_best();
        if f.mean.is_finite() {
            say!("  final best fitness: {:.3} ± {:.3}", f.mean, f.sd);
        }
        if let Some(h) = s.held_out() {
            let placed = h.placed.map_or(String::new(), |p| {
                format!(
                    ", set down at the goal {:.1} % ± {:.1}",
                    100.0 * p.mean,
                    100.0 * p.sd
                )
            });
            say!(
                "  held-out ({} placements, last best of each seed): ball held {:.1} % ± {:.1}{placed}, fitness {:.3} ± {:.3}",
                h.placements,
                100.0 * h.held.mean,
                100.0 * h.held.sd,
                h.fitness.mean,
                h.fitness.sd
            );
        }
        for r in s.runs.iter().filter(|r| !r.teaching.is_empty()) {
            let phases: Vec<String> = r
                .teaching
                .iter()
                .map(|(g, t)| {
                    format!(
                        "before {g}: {} (+{}/{} demonstrations)",
                        t.subtask, t.demonstrations, t.tried
                    )
                })
                .collect();
            say!("  seed {} teaching phases: {}", r.seed, phases.join("; "));
        }
    }
}

/// The per-generation summary of every seed of every sweep, as CSV.
fn summary_csv(sweeps: &[Sweep]) -> String {
    use std::fmt::Write as _;
    let names = sweeps
        .iter()
        .flat_map(|s| &s.runs)
        .map(|r| &r.component_names)
        .find(|n| !n.is_empty())
        .cloned()
        .unwrap_or_default();
    let mut csv = format!(
        "sweep,experiment,seed,generation,trials,best,mean,worst,{}\n",
        names.join(",")
    );
    for s in sweeps {
        for r in &s.runs {
            for g in 0..r.best.len() {
                let _ = write!(
                    csv,
                    "{},{},{},{g},{},{},{},{}",
                    s.label, s.experiment, r.seed, r.trials[g], r.best[g], r.mean[g], r.worst[g]
                );
                for k in 0..names.len() {
                    let _ = write!(
                        csv,
                        ",{}",
                        r.component_means[g].get(k).copied().unwrap_or(f64::NAN)
                    );
                }
                csv.push('\n');
            }
        }
    }
    csv
}

fn to_json(sweeps: &[Sweep], thresholds: &[f64]) -> serde_json::Value {
    let sweeps: Vec<serde_json::Value> = sweeps
        .iter()
        .map(|s| {
            let passing: Vec<serde_json::Value> = thresholds
                .iter()
                .map(|&t| {
                    let p = s.passing(t);
                    serde_json::json!({
                        "threshold": t,
                        "generations": p.generations,
                        "median": p.median(),
                        "reached": p.reached(),
                    })
                })
                .collect();
            let seeds: Vec<serde_json::Value> = s
                .runs
                .iter()
                .map(|r| {
                    serde_json::json!({
                        "seed": r.seed,
                        "run_dir": r.dir,
                        "generations": r.best.len(),
                        "planned_generations": r.planned,
                        "wall_time_s": r.wall_time_s,
                        "final_best": r.best.last(),
                        "trial_rises": r.rises,
                        "held_out": r.held_out.as_ref().map(|e| e.to_json(&r.dir)),
                        "teaching_phases": r.teaching.iter().map(|(g, t)| serde_json::json!({
                            "before_generation": g,
                            "subtask": t.subtask,
                            "watched_held": t.watched_held,
                            "watched_trials": t.watched_trials,
                            "demonstrations": t.demonstrations,
                            "tried": t.tried,
                            "pairs": t.pairs,
                            "mse_before": t.mse_before,
                            "mse_after": t.mse_after,
                        })).collect::<Vec<_>>(),
                    })
                })
                .collect();
            let held = s.held_out().map(|h| {
                serde_json::json!({
                    "placements": h.placements,
                    "held_fraction": h.held.to_json(),
                    "placed_fraction": h.placed.map(Spread::to_json),
                    "fitness": h.fitness.to_json(),
                })
            });
            let f = s.final_best();
            serde_json::json!({
                "label": s.label,
                "experiment": s.experiment,
                "thresholds": passing,
                "final_best": f.mean.is_finite().then(|| f.to_json()),
                "held_out": held,
                "seeds": seeds,
            })
        })
        .collect();
    serde_json::json!({ "sweeps": sweeps })
}
