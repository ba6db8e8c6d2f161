//! The runs of one experiment over seeds (a sweep's `seed-K` folders, or one run directory) and
//! the statistics a report tabulates: generations until a threshold, final best, held-out shares.

use std::path::{Path, PathBuf};

use anyhow::Context;
use kinevo_master::history::read_history_file;
use kinevo_master::run_dir::{
    history_path, holds_run, stored_experiment, stored_timings, sweep_run_seed,
};

use crate::evaluation::{Evaluation, Spread, evaluate_run};
use crate::individual::Pick;

/// Every `seed-K` run directory in a sweep's folder, by seed.
pub fn seed_dirs(sweep: &Path) -> anyhow::Result<Vec<(u64, PathBuf)>> {
    let entries =
        std::fs::read_dir(sweep).with_context(|| format!("cannot read {}", sweep.display()))?;
    let mut dirs: Vec<(u64, PathBuf)> = entries
        .filter_map(|e| {
            let e = e.ok()?;
            let seed = sweep_run_seed(e.file_name().to_str()?)?;
            Some((seed, e.path()))
        })
        .collect();
    dirs.sort();
    Ok(dirs)
}

/// A sweep's held-out figures: each seed's last best on the same number of held-out placements,
/// mean ± sd over the seeds.
#[derive(Clone, Copy, Debug)]
pub struct HeldOut {
    /// The share of trials that ended with the ball held.
    pub held: Spread,
    /// Move tasks: the share that ended with the ball set down at the goal.
    pub placed: Option<Spread>,
    /// The mean held-out fitness.
    pub fitness: Spread,
    /// Placements each seed was scored on.
    pub placements: u32,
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

    /// The held-out shares held (and, for move tasks, placed) and the held-out fitness over
    /// seeds; `None` when no seed was evaluated.
    pub fn held_out(&self) -> Option<HeldOut> {
        let evaluations: Vec<&Evaluation> = self
            .runs
            .iter()
            .filter_map(|r| r.held_out.as_ref())
            .collect();
        let first = evaluations.first()?;
        let held: Vec<f64> = evaluations.iter().map(|e| e.held_fraction()).collect();
        let placed: Option<Vec<f64>> = evaluations.iter().map(|e| e.placed_fraction()).collect();
        let fitness: Vec<f64> = evaluations.iter().map(|e| e.fitness.mean).collect();
        Some(HeldOut {
            held: Spread::of(&held),
            placed: placed.map(|p| Spread::of(&p)),
            fitness: Spread::of(&fitness),
            placements: first.placements,
        })
    }

    /// Mean ± sd over the seeds that reached each generation, of `value` per generation.
    pub fn band(&self, value: impl Fn(&SeedRun) -> &[f64]) -> Vec<Spread> {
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

/// A sweep folder (its `seed-K` runs) or a single run directory, each run's last best
/// individual scored on `placements` held-out placements (none when 0).
pub fn load_sweep(dir: &Path, placements: u32, threads: usize) -> anyhow::Result<Sweep> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use kinevo_master::run_dir::sweep_run_dir;

    fn passing(generations: &[Option<u32>]) -> Passing {
        Passing {
            threshold: 0.5,
            generations: generations.to_vec(),
        }
    }

    #[test]
    fn a_sweeps_seed_folders_are_found_by_name_and_sorted_by_seed() {
        let sweep = tempfile::tempdir().unwrap();
        for name in ["seed-10", "seed-2", "seed-x", "notes"] {
            std::fs::create_dir(sweep.path().join(name)).unwrap();
        }
        let found = seed_dirs(sweep.path()).unwrap();
        assert_eq!(
            found,
            vec![
                (2, sweep_run_dir(sweep.path(), 2)),
                (10, sweep_run_dir(sweep.path(), 10))
            ]
        );
        assert!(
            load_sweep(sweep.path(), 0, 1)
                .unwrap_err()
                .to_string()
                .contains("has started yet")
        );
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
