//! Opening a run: a new one in an empty directory, or a started one from its newest valid
//! checkpoint, which must belong to the same experiment and fit it, and be resumed by the build
//! that ran it last (or one the user allows).

use std::path::{Path, PathBuf};

use kinevo_sim::experiment::Mode;
use kinevo_sim::reteaching::Reteaching;
use kinevo_sim::teaching::TeachingFile;
use kinevo_sim::{Component, Experiment, NetworkShape};

use super::{ExperimentDefinition, Run, RunOptions};
use crate::error::RunError;
use crate::evolution::Evolution;
use crate::formula::FitnessFormula;
use crate::history::GenerationRecord;
use crate::liveness::{Throughput, Workers};
use crate::run_dir::{
    BUILDS_FILE, RunDirectory, UNKNOWN_BUILD, record_build, recorded_builds, stored_timings,
    teaching_phases_path,
};

/// What resume found.
#[derive(Clone, Debug)]
pub struct ResumeReport {
    pub checkpoint: PathBuf,
    pub generation: u32,
    /// Jobs of that generation already reported before the stop.
    pub jobs_done: usize,
    /// Newer checkpoint files that were corrupt or truncated, with the reason.
    pub skipped: Vec<String>,
}

/// Checks an experiment the way the master needs it: formula names and the teaching file.
pub fn check_experiment(experiment: &Experiment) -> Result<FitnessFormula, RunError> {
    let formula =
        FitnessFormula::parse(&experiment.fitness.formula).map_err(|source| RunError::Formula {
            name: experiment.name.clone(),
            source,
        })?;
    if experiment.evolution.mode == Mode::Pure
        && formula.components().contains(&Component::DemoDist)
    {
        return Err(RunError::NothingTaught {
            name: experiment.name.clone(),
        });
    }
    Ok(formula)
}

/// An alternating experiment needs a master that can run its teaching phases.
fn check_teacher(experiment: &Experiment, options: &RunOptions) -> Result<(), RunError> {
    if experiment.evolution.alternate.is_some() && options.teacher.is_none() {
        return Err(RunError::NoTeacher {
            name: experiment.name.clone(),
        });
    }
    Ok(())
}

/// What a resume does with the run directory's [`BUILDS_FILE`].
enum BuildRecord {
    /// Nothing: the resuming build ran the run last, the run has nothing left to simulate, or
    /// the options name no build.
    Keep,
    /// Append the resuming build to these, with a warning: another build, allowed by
    /// `--allow-mixed-builds`.
    Append(Vec<String>, String),
    /// Write the file first: a run directory of a kinevo that kept none.
    Start(String),
}

/// Whether `options.build` may resume the run in `dir`, whose checkpoint is `finished` or not:
/// refused, before any file is touched, when another build ran it last and mixing is not
/// allowed. A finished run simulates nothing more, so any build may open it (a sweep repeated
/// after a rebuild walks its finished seeds).
fn check_build(dir: &Path, options: &RunOptions, finished: bool) -> Result<BuildRecord, RunError> {
    let Some(build) = &options.build else {
        return Ok(BuildRecord::Keep);
    };
    if finished {
        return Ok(BuildRecord::Keep);
    }
    let recorded = recorded_builds(dir)?;
    match recorded.last() {
        None => Ok(BuildRecord::Start(build.clone())),
        Some(last) if last == build => Ok(BuildRecord::Keep),
        Some(last) if !options.allow_mixed_builds => Err(RunError::OtherBuild {
            dir: dir.to_owned(),
            recorded: last.clone(),
            build: build.clone(),
        }),
        Some(_) => Ok(BuildRecord::Append(recorded, build.clone())),
    }
}

/// Writes what [`check_build`] decided, once the resume is sure to go on.
fn record(dir: &Path, record: BuildRecord) -> Result<(), RunError> {
    match record {
        BuildRecord::Keep => Ok(()),
        BuildRecord::Append(recorded, build) => {
            tracing::warn!(
                "the run in {} was last run by kinevo {}; going on with kinevo {build} \
                 (--allow-mixed-builds, which also admits workers of other builds): its results \
                 from here on may differ in the last bit",
                dir.display(),
                recorded.last().map_or("", String::as_str),
            );
            record_build(dir, &recorded, &build)
        }
        BuildRecord::Start(build) => {
            tracing::warn!(
                "the run in {} records no build (it was started by a kinevo that kept no \
                 {BUILDS_FILE}); recording kinevo {build} as the one resuming it",
                dir.display()
            );
            record_build(dir, &[UNKNOWN_BUILD.to_owned()], &build)
        }
    }
}

impl Run {
    /// Starts a new run in `dir` (created if needed); refuses a directory that already holds one.
    pub fn create(
        experiment: Experiment,
        teaching: Option<TeachingFile>,
        dir: &Path,
        options: RunOptions,
    ) -> Result<Run, RunError> {
        let formula = check_experiment(&experiment)?;
        check_teacher(&experiment, &options)?;
        let dir = RunDirectory::create(
            dir,
            &experiment,
            teaching.as_ref(),
            options.build.as_deref(),
            options.keep_checkpoints,
        )?;
        let evolution = Evolution::new(&experiment);
        let run = Self::assemble(
            experiment,
            teaching,
            formula,
            evolution,
            dir,
            options,
            Vec::new(),
            Vec::new(),
            Vec::new(),
        );
        run.dir().checkpoints.write(&run.checkpoint())?;
        Ok(run)
    }

    /// Continues the run in `dir` from its newest valid checkpoint. `experiment` must be the one
    /// the run started with (by content hash).
    pub fn resume(
        experiment: Experiment,
        teaching: Option<TeachingFile>,
        dir: &Path,
        options: RunOptions,
    ) -> Result<(Run, ResumeReport), RunError> {
        let formula = check_experiment(&experiment)?;
        check_teacher(&experiment, &options)?;
        let mut files = RunDirectory::open(dir, options.keep_checkpoints)?;
        // The generations the history holds whole; a history that cannot be read at all is
        // reported below, by the checkpoint's own reading of it.
        let complete = crate::history::read_history(&crate::run_dir::history_path(dir), None)
            .ok()
            .map(|(records, _)| records.len());
        let Some(restored) = files.checkpoints.newest_valid_within(complete)? else {
            return Err(RunError::NothingToResume {
                dir: dir.to_owned(),
            });
        };
        let weights = teaching
            .as_ref()
            .map(|t| t.kinesthetic_weights.clone())
            .unwrap_or_default();
        let hash = experiment.content_hash(&weights);
        let ck = &restored.checkpoint;
        if ck.experiment_hash != hash {
            return Err(RunError::ExperimentMismatch {
                dir: dir.to_owned(),
                checkpoint: ck.experiment_hash.clone(),
                experiment: hash,
            });
        }
        let damaged = |message: String| RunError::Damaged {
            dir: dir.to_owned(),
            message,
        };
        let state = &ck.evolution;
        let genes = NetworkShape::of(&experiment).genetic_weights();
        if state.candidates.len() != 2 * experiment.evolution.parents
            || state.candidates.iter().any(|c| c.genotype.len() != genes)
            || state.generation != ck.history_len
        {
            return Err(damaged(format!(
                "checkpoint {} does not fit the experiment",
                restored.path.display()
            )));
        }
        let builds = check_build(
            dir,
            &options,
            state.generation >= experiment.evolution.generations,
        )?;
        let evolution = Evolution::restore(&experiment, state);
        // Every finished job must fit the generation before any file is touched.
        let trials = evolution.trials_per_individual() as usize;
        let mut finished = Vec::with_capacity(ck.finished_jobs.len());
        for job in &ck.finished_jobs {
            match job.outcomes() {
                Some(o)
                    if (job.candidate as usize) < evolution.candidates().len()
                        && o.len() == trials =>
                {
                    finished.push((job.candidate, o));
                }
                _ => {
                    return Err(damaged(format!(
                        "checkpoint {} holds a finished job that does not fit the generation",
                        restored.path.display()
                    )));
                }
            }
        }
        let history = files
            .restore_history(ck.history_len as usize)
            .map_err(|e| damaged(e.to_string()))?;
        let timings = stored_timings(dir, ck.history_len as usize);
        files.rewrite_timings(&timings)?;
        record(dir, builds)?;
        let report = ResumeReport {
            checkpoint: restored.path.clone(),
            generation: state.generation,
            jobs_done: ck.finished_jobs.len(),
            skipped: restored.skipped.iter().map(ToString::to_string).collect(),
        };
        let phases = ck.teaching_phases.clone();
        let mut run = Self::assemble(
            experiment, teaching, formula, evolution, files, options, history, timings, phases,
        );
        for (candidate, outcomes) in finished {
            run.board.restore(candidate, outcomes);
        }
        run.write_teaching_phases().map_err(|source| RunError::Io {
            path: teaching_phases_path(dir),
            source,
        })?;
        // A phase the run stopped in is run again (to the same weights).
        run.start_teaching_if_due();
        Ok((run, report))
    }

    #[allow(clippy::too_many_arguments)]
    fn assemble(
        experiment: Experiment,
        teaching: Option<TeachingFile>,
        formula: FitnessFormula,
        evolution: Evolution,
        dir: RunDirectory,
        options: RunOptions,
        history: Vec<GenerationRecord>,
        timings: Vec<f64>,
        teaching_phases: Vec<Reteaching>,
    ) -> Run {
        let initial_kinesthetic = teaching.map(|t| t.kinesthetic_weights).unwrap_or_default();
        let base_hash = experiment.content_hash(&initial_kinesthetic);
        let in_force = teaching_phases
            .last()
            .map_or(&initial_kinesthetic, |p| &p.kinesthetic_weights)
            .clone();
        let definition = ExperimentDefinition::of(&experiment, in_force, &formula);
        let board = super::board_for(&evolution, &options);
        Run {
            experiment,
            definition,
            formula,
            evolution,
            board,
            dir,
            workers: Workers::new(options.lease),
            options,
            history: history.into_iter().map(std::sync::Arc::new).collect(),
            timings,
            generation_started: None,
            throughput: Throughput::default(),
            commit_error: None,
            result_mismatches: 0,
            sessions: Default::default(),
            pending: None,
            base_hash,
            initial_kinesthetic,
            teaching_phases,
            teaching: None,
        }
    }
}
