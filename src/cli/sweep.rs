//! `kinevo sweep`: one experiment over several seeds, one run after another in `DIR/seed-K/`.
//! Running the same command again resumes the unfinished seeds and skips the finished ones, so
//! a sweep that was stopped (or killed) is continued by repeating it.

use std::path::PathBuf;
use std::process::ExitCode;

use kinevo_master::run_dir::{has_started, stored_experiment};

use kinevo_master::run_dir::sweep_run_dir;

use super::local::{Ended, run_locally, stop_on_signal, summarise};
use kinevo_master::Start;

use super::start::{Overrides, ServiceArgs, requested_experiment, start};
use crate::output::say;

#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// Experiment: a preset name (see experiments/) or a TOML file.
    #[arg(long, short = 'e')]
    pub experiment: String,
    /// Seeds, inclusive: `1..5`, `1-5`, `3` or a list such as `1,2,7`.
    #[arg(long, value_parser = parse_seeds)]
    pub seeds: Seeds,
    /// Generations of every seed's run (default: the experiment's).
    #[arg(long, short = 'g')]
    pub generations: Option<u32>,
    /// Worker threads simulating trials (default: every core).
    #[arg(long, short = 'w', value_parser = super::at_least_one)]
    pub workers: Option<usize>,
    /// The sweep's folder: one run directory `seed-K` per seed.
    #[arg(long)]
    pub run_dir: PathBuf,
    #[command(flatten)]
    pub service: ServiceArgs,
}

/// The seeds of a sweep, in the order given, each once.
#[derive(Clone, Debug, PartialEq)]
pub struct Seeds(pub Vec<u64>);

fn parse_seeds(text: &str) -> Result<Seeds, String> {
    let mut seeds = Vec::new();
    for part in text.split(',').map(str::trim) {
        let range = part.split_once("..").or_else(|| part.split_once('-'));
        let (first, last) = match range {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let number = |s: &str| {
            s.parse::<u64>()
                .map_err(|_| format!("{part:?} is not a seed or a range of seeds such as 1..5"))
        };
        let (first, last) = (number(first)?, number(last)?);
        if first > last {
            return Err(format!(
                "{part:?} is an empty range: write the smaller seed first"
            ));
        }
        if last - first >= 10_000 {
            return Err(format!("{part:?} holds more than 10,000 seeds"));
        }
        for seed in first..=last {
            if !seeds.contains(&seed) {
                seeds.push(seed);
            }
        }
    }
    Ok(Seeds(seeds))
}

pub async fn run(args: SweepArgs) -> anyhow::Result<ExitCode> {
    let options = args.service.options()?;
    let workers = args.workers.unwrap_or_else(super::default_threads);
    // Every seed's experiment is checked before the first one runs: a typo costs nothing.
    let mut planned = Vec::new();
    for &seed in &args.seeds.0 {
        let overrides = Overrides {
            generations: args.generations,
            seed: Some(seed),
        };
        let (experiment, experiment_dir) = requested_experiment(&args.experiment, &overrides)?;
        let dir = sweep_run_dir(&args.run_dir, seed);
        if has_started(&dir) {
            let stored = stored_experiment(&dir)?;
            if let Some(difference) = first_difference(&stored.to_toml(), &experiment.to_toml()) {
                anyhow::bail!(
                    "{} holds a run of another experiment ({difference}): give this sweep its own --run-dir",
                    dir.display()
                );
            }
        }
        planned.push((seed, experiment, experiment_dir, dir));
    }
    args.service.open_metrics()?;
    let total = planned.len();
    for (k, (seed, experiment, experiment_dir, dir)) in planned.into_iter().enumerate() {
        let name = experiment.name.clone();
        let generations = experiment.evolution.generations;
        // Teaching the next seed can take a while, and the run before it left a signal handler
        // behind: a signal meanwhile must still stop the sweep.
        let stop = stop_on_signal(format!(
            "before seed {seed} began evolving; continue the sweep with the same command"
        ));
        let run = if has_started(&dir) {
            let run = start(Start::Resume { experiment: None }, &dir, options.clone()).await?;
            if run.is_finished() {
                say!(
                    "seed {seed} ({}/{total}): finished earlier ({generations} generations), skipped",
                    k + 1
                );
                continue;
            }
            say!(
                "seed {seed} ({}/{total}): resuming {}",
                k + 1,
                dir.display()
            );
            run
        } else {
            say!(
                "seed {seed} ({}/{total}): starting {}",
                k + 1,
                dir.display()
            );
            let new = Start::New {
                experiment,
                dir: experiment_dir,
            };
            start(new, &dir, options.clone()).await?
        };
        drop(stop);
        match run_locally(run, workers, &args.service).await? {
            Ended::Stopped {
                signal,
                generations,
                code,
            } => {
                say!(
                    "{signal}: seed {seed} stopped after {generations} generations; continue the sweep with the same command"
                );
                return Ok(code);
            }
            Ended::Finished { history } => {
                let _stop = stop_on_signal(format!(
                    "seed {seed} had finished; continue the sweep with the same command"
                ));
                summarise(&format!("{name} seed {seed}"), &dir, &history);
            }
        }
    }
    say!(
        "sweep finished: {total} seeds in {}",
        args.run_dir.display()
    );
    say!(
        "  summarise it with: kinevo report {}",
        args.run_dir.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The first line in which two experiments' TOML texts differ, for the message.
fn first_difference(stored: &str, requested: &str) -> Option<String> {
    let mut a = stored.lines();
    let mut b = requested.lines();
    loop {
        match (a.next(), b.next()) {
            (None, None) => return None,
            (x, y) if x == y => {}
            (x, y) => {
                return Some(format!(
                    "it has `{}` where this sweep has `{}`",
                    x.unwrap_or("nothing"),
                    y.unwrap_or("nothing")
                ));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_ranges_and_lists_inclusive_each_once() {
        assert_eq!(parse_seeds("1..5").unwrap().0, vec![1, 2, 3, 4, 5]);
        assert_eq!(parse_seeds("1-3").unwrap().0, vec![1, 2, 3]);
        assert_eq!(parse_seeds("7").unwrap().0, vec![7]);
        assert_eq!(parse_seeds("1,2,7, 2..3").unwrap().0, vec![1, 2, 7, 3]);
        assert!(
            parse_seeds("5..1")
                .unwrap_err()
                .contains("smaller seed first")
        );
        assert!(parse_seeds("one").unwrap_err().contains("not a seed"));
    }

    #[test]
    fn the_first_differing_line_is_named() {
        assert_eq!(first_difference("a\nb\n", "a\nb\n"), None);
        assert_eq!(
            first_difference("a\nseed = 1\n", "a\nseed = 2\n").unwrap(),
            "it has `seed = 1` where this sweep has `seed = 2`"
        );
    }
}
