//! `kinevo report`: one or more sweeps (or single runs) side by side — the best and mean fitness
//! per generation as mean ± sd bands over seeds, and a table of when each sweep's best fitness
//! first passed each threshold, its final best and the held-out success of its last best.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use kinevo_master::history::read_history_file;
use kinevo_master::run_dir::{history_path, holds_run, stored_experiment, stored_timings};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::evaluate::{Evaluation, Pick, Spread, evaluate_run};
use super::plot::{COLOURS, ImageFormat, register_fonts};
use super::sweep::seed_dirs;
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

/// One seed's run, as the report needs it.
#[derive(Debug)]
pub struct SeedRun {
    pub seed: u64,
    pub dir: PathBuf,
    pub planned: u32,
    /// Per finished generation.
    pub best: Vec<f64>,
    pub mean: Vec<f64>,
    pub worst: Vec<f64>,
    pub trials: Vec<u32>,
    pub component_names: Vec<String>,
    pub component_means: Vec<Vec<f64>>,
    /// Generations (0-based) whose trial count was higher than the one before.
    pub rises: Vec<u32>,
    pub wall_time_s: f64,
    pub held_out: Option<Evaluation>,
    /// Teaching phases (`[evolution] alternate`): the generation each came before, and what it did.
    pub teaching: Vec<(u32, kinevo_master::history::TeachingRecord)>,
}

/// A sweep: the runs of one experiment over seeds.
#[derive(Debug)]
pub struct Sweep {
    pub label: String,
    pub experiment: String,
    pub runs: Vec<SeedRun>,
}

/// When a threshold was first passed, over a sweep's seeds.
#[derive(Debug, PartialEq)]
pub struct Passing {
    pub threshold: f64,
    /// Per seed: the number of generations until the best fitness was ≥ the threshold.
    pub generations: Vec<Option<u32>>,
}

impl Passing {
    /// The median over seeds, a seed that never passed counting as later than every other;
    /// `None` when at least half never passed.
    pub fn median(&self) -> Option<f64> {
        let mut g: Vec<f64> = self
            .generations
            .iter()
            .map(|g| g.map_or(f64::INFINITY, f64::from))
            .collect();
        g.sort_by(f64::total_cmp);
        let n = g.len();
        if n == 0 {
            return None;
        }
        let m = if n % 2 == 1 {
            g[n / 2]
        } else {
            (g[n / 2 - 1] + g[n / 2]) / 2.0
        };
        m.is_finite().then_some(m)
    }

    pub fn reached(&self) -> usize {
        self.generations.iter().flatten().count()
    }

    /// "23 (12–40)", "40 (12–40; 2/3 seeds)", "not reached (1/3 seeds did, at 6)" or
    /// "not reached".
    pub fn describe(&self) -> String {
        let reached: Vec<u32> = self.generations.iter().flatten().copied().collect();
        let (Some(lo), Some(hi)) = (reached.iter().min(), reached.iter().max()) else {
            return "not reached".to_owned();
        };
        let range = if lo == hi {
            format!("{lo}")
        } else {
            format!("{lo}–{hi}")
        };
        let (k, n) = (reached.len(), self.generations.len());
        match self.median() {
            None => format!("not reached ({k}/{n} seeds did, at {range})"),
            Some(median) if k < n => format!("{median} ({range}; {k}/{n} seeds)"),
            Some(median) => format!("{median} ({range})"),
        }
    }
}

impl Sweep {
    pub fn passing(&self, threshold: f64) -> Passing {
        Passing {
            threshold,
            generations: self
                .runs
                .iter()
                .map(|r| first_passing(&r.best, threshold))
                .collect(),
        }
    }

    pub fn final_best(&self) -> Spread {
        Spread::of(
            &self
                .runs
                .iter()
                .filter_map(|r| r.best.last().copied())
                .collect::<Vec<_>>(),
        )
    }

    fn held_out(&self) -> Option<(Spread, Spread, u32)> {
        let evaluations: Vec<&Evaluation> = self
            .runs
            .iter()
            .filter_map(|r| r.held_out.as_ref())
            .collect();
        let first = evaluations.first()?;
        let held: Vec<f64> = evaluations.iter().map(|e| e.held_fraction()).collect();
        let fitness: Vec<f64> = evaluations.iter().map(|e| e.fitness.mean).collect();
        Some((Spread::of(&held), Spread::of(&fitness), first.placements))
    }

    /// Mean ± sd over the seeds that reached each generation, of `value` per generation.
    fn band(&self, value: impl Fn(&SeedRun) -> &[f64]) -> Vec<Spread> {
        let longest = self.runs.iter().map(|r| value(r).len()).max().unwrap_or(0);
        (0..longest)
            .map(|g| {
                Spread::of(
                    &self
                        .runs
                        .iter()
                        .filter_map(|r| value(r).get(g).copied())
                        .collect::<Vec<_>>(),
                )
            })
            .collect()
    }
}

/// Generations (counted from 1) until `best` first reached `threshold`.
pub fn first_passing(best: &[f64], threshold: f64) -> Option<u32> {
    best.iter()
        .position(|&b| b >= threshold)
        .map(|g| g as u32 + 1)
}

pub fn run(args: ReportArgs) -> anyhow::Result<ExitCode> {
    let threads = args.threads.unwrap_or_else(super::default_threads);
    let mut sweeps = Vec::new();
    for dir in &args.dirs {
        sweeps.push(load_sweep(dir, args.placements, threads)?);
    }
    if let Some(out) = &args.out {
        draw_report(&sweeps, out)?;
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

/// A sweep folder (its `seed-K` runs) or a single run directory.
fn load_sweep(dir: &Path, placements: u32, threads: usize) -> anyhow::Result<Sweep> {
    let seeds = if holds_run(dir) {
        vec![(None, dir.to_owned())]
    } else {
        let seeds: Vec<(Option<u64>, PathBuf)> = seed_dirs(dir)?
            .into_iter()
            .map(|(s, d)| (Some(s), d))
            .collect();
        anyhow::ensure!(
            !seeds.is_empty(),
            "{} is neither a run directory nor a sweep (no seed-K folders in it)",
            dir.display()
        );
        seeds
    };
    let label = dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("run")
        .to_owned();
    let mut runs = Vec::new();
    let mut name = None::<String>;
    for (seed, run_dir) in seeds {
        if !holds_run(&run_dir) {
            // A seed still teaching, or a folder a job array made before its task began.
            tracing::warn!("{} has not started yet: left out", run_dir.display());
            continue;
        }
        let experiment = stored_experiment(&run_dir)?;
        if let Some(n) = &name {
            anyhow::ensure!(
                *n == experiment.name,
                "{} holds runs of {n} and of {}: one experiment per sweep",
                dir.display(),
                experiment.name
            );
        }
        name.get_or_insert_with(|| experiment.name.clone());
        let history = read_history_file(&history_path(&run_dir))?;
        let rises = history
            .windows(2)
            .filter(|w| w[1].trials_per_individual > w[0].trials_per_individual)
            .map(|w| w[1].generation)
            .collect();
        let held_out = if placements == 0
            || (history.is_empty()
                && experiment.evolution.mode != kinevo_sim::experiment::Mode::Taught)
        {
            None
        } else {
            Some(
                evaluate_run(&run_dir, None, Pick::Best, placements, threads)
                    .with_context(|| format!("evaluating {}", run_dir.display()))?,
            )
        };
        runs.push(SeedRun {
            seed: seed.unwrap_or(experiment.seed),
            planned: experiment.evolution.generations,
            best: history.iter().map(|r| r.best_fitness).collect(),
            mean: history.iter().map(|r| r.mean_fitness).collect(),
            worst: history.iter().map(|r| r.worst_fitness).collect(),
            trials: history.iter().map(|r| r.trials_per_individual).collect(),
            component_names: history
                .first()
                .map(|r| r.component_names.clone())
                .unwrap_or_default(),
            component_means: history.iter().map(|r| r.component_means.clone()).collect(),
            rises,
            wall_time_s: stored_timings(&run_dir, history.len()).iter().sum(),
            held_out,
            teaching: history
                .iter()
                .filter_map(|r| r.teaching.clone().map(|t| (r.generation, t)))
                .collect(),
            dir: run_dir,
        });
    }
    anyhow::ensure!(
        !runs.is_empty(),
        "no run in {} has started yet (none of its seed-K folders holds an experiment.toml)",
        dir.display()
    );
    Ok(Sweep {
        label,
        experiment: name.unwrap_or_default(),
        runs,
    })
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
        if let Some((held, fitness, placements)) = s.held_out() {
            say!(
                "  held-out ({placements} placements, last best of each seed): ball held {:.1} % ± {:.1}, fitness {:.3} ± {:.3}",
                100.0 * held.mean,
                100.0 * held.sd,
                fitness.mean,
                fitness.sd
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
            let held = s.held_out().map(|(held, fitness, placements)| {
                serde_json::json!({ "placements": placements, "held_fraction": held.to_json(), "fitness": fitness.to_json() })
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

fn draw_report(sweeps: &[Sweep], out: &Path) -> anyhow::Result<()> {
    let size = (1000, 800);
    let drawn = match ImageFormat::of(out)? {
        ImageFormat::Svg => draw(SVGBackend::new(out, size).into_drawing_area(), sweeps),
        ImageFormat::Png => draw(BitMapBackend::new(out, size).into_drawing_area(), sweeps),
    };
    drawn.map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", out.display()))
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    sweeps: &[Sweep],
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    register_fonts();
    root.fill(&WHITE)?;
    let longest = sweeps
        .iter()
        .flat_map(|s| s.runs.iter().map(|r| r.best.len()))
        .max()
        .unwrap_or(0) as u32;
    let x_max = longest.max(2) - 1;
    let finite = |v: f64| v.is_finite() && v.abs() <= 1e9;
    let (top, bottom) = root.split_vertically(400);
    for (area, title, value) in [
        (
            &top,
            "best fitness per generation: mean +/- sd over seeds (ticks: trial count rose)",
            (|r: &SeedRun| r.best.as_slice()) as fn(&SeedRun) -> &[f64],
        ),
        (
            &bottom,
            "mean fitness per generation: mean +/- sd over seeds",
            |r: &SeedRun| r.mean.as_slice(),
        ),
    ] {
        let bands: Vec<Vec<Spread>> = sweeps.iter().map(|s| s.band(value)).collect();
        let lo = bands
            .iter()
            .flatten()
            .map(|s| s.mean - s.sd)
            .filter(|v| finite(*v))
            .fold(0.0f64, f64::min);
        let hi = bands
            .iter()
            .flatten()
            .map(|s| s.mean + s.sd)
            .filter(|v| finite(*v))
            .fold(0.0f64, f64::max)
            .max(1e-3)
            * 1.05;
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0u32..x_max, lo..hi)?;
        chart
            .configure_mesh()
            .x_desc("generation")
            .y_desc("fitness")
            .draw()?;
        for (k, (sweep, band)) in sweeps.iter().zip(&bands).enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let points: Vec<(u32, Spread)> = band
                .iter()
                .enumerate()
                .map(|(g, s)| (g as u32, *s))
                .filter(|(_, s)| finite(s.mean) && finite(s.sd))
                .collect();
            let mut outline: Vec<(u32, f64)> =
                points.iter().map(|(g, s)| (*g, s.mean + s.sd)).collect();
            outline.extend(points.iter().rev().map(|(g, s)| (*g, s.mean - s.sd)));
            if outline.len() >= 3 {
                chart.draw_series(std::iter::once(Polygon::new(
                    outline,
                    colour.mix(0.2).filled(),
                )))?;
            }
            // The trial-count rises of every seed, as ticks along the bottom in the sweep's colour.
            for run in &sweep.runs {
                for &g in &run.rises {
                    chart.draw_series(LineSeries::new(
                        [(g, lo), (g, lo + (hi - lo) * 0.06)],
                        colour.stroke_width(2),
                    ))?;
                }
            }
            let label = format!("{} ({} seeds)", sweep.label, sweep.runs.len());
            chart
                .draw_series(LineSeries::new(
                    points.iter().map(|(g, s)| (*g, s.mean)),
                    colour.stroke_width(2),
                ))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn passing(generations: &[Option<u32>]) -> Passing {
        Passing {
            threshold: 0.5,
            generations: generations.to_vec(),
        }
    }

    #[test]
    fn a_threshold_is_passed_at_the_first_generation_reaching_it_counted_from_one() {
        assert_eq!(first_passing(&[0.1, 0.49, 0.5, 0.7, 0.2], 0.5), Some(3));
        assert_eq!(first_passing(&[0.8], 0.5), Some(1));
        assert_eq!(first_passing(&[0.1, 0.2], 0.5), None);
    }

    #[test]
    fn the_median_counts_seeds_that_never_passed_as_the_latest() {
        assert_eq!(
            passing(&[Some(30), Some(10), Some(20)]).median(),
            Some(20.0)
        );
        assert_eq!(passing(&[Some(30), None, Some(10)]).median(), Some(30.0));
        assert_eq!(passing(&[Some(30), None, None]).median(), None);
        assert_eq!(passing(&[Some(10), Some(20)]).median(), Some(15.0));
        assert_eq!(
            passing(&[Some(30), None, Some(10)]).describe(),
            "30 (10–30; 2/3 seeds)"
        );
        assert_eq!(passing(&[Some(3), Some(1), Some(2)]).describe(), "2 (1–3)");
        assert_eq!(passing(&[None, None]).describe(), "not reached");
        assert_eq!(
            passing(&[Some(6), None, None]).describe(),
            "not reached (1/3 seeds did, at 6)"
        );
        assert_eq!(passing(&[Some(4), Some(4)]).describe(), "4 (4)");
    }
}
