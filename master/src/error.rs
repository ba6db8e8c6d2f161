//! What can go wrong in a run. gRPC status codes are chosen for these in exactly one place,
//! `service::status`.

use std::path::PathBuf;

use kinevo_sim::ExperimentError;
use kinevo_sim::teaching::TeachingFileError;

use crate::checkpoint::CheckpointError;
use crate::formula::FormulaError;
use crate::job_board::JobId;

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Experiment(#[from] ExperimentError),
    #[error("experiment {name:?}: {source}")]
    Formula { name: String, source: FormulaError },
    #[error(transparent)]
    Teaching(#[from] TeachingFileError),
    #[error(
        "experiment {name:?} is in combined mode but names no teaching file: set [teaching] file \
         = \"...\" (made by `kinevo teach`)"
    )]
    NoTeachingFile { name: String },
    #[error(
        "experiment {name:?}: the formula uses demo_dist, the distance to the taught network, but \
         mode = \"pure\" teaches nothing: use mode = \"combined\" or drop the demo_dist term"
    )]
    NothingTaught { name: String },
    #[error(
        "experiment {name:?} alternates teaching and evolution, but this master was started \
         without a teacher: run it with `kinevo run`, `kinevo master` or `kinevo sweep`"
    )]
    NoTeacher { name: String },
    #[error("cannot teach {name:?}: {source}")]
    Taught {
        name: String,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error(
        "run directory {} already holds a run: pass --resume to continue it, or choose another --run-dir",
        dir.display()
    )]
    AlreadyStarted { dir: PathBuf },
    #[error("a worker id of {len} bytes is too long: at most {max}")]
    WorkerIdTooLong { len: usize, max: usize },
    #[error(
        "run directory {} is in use by another master ({holder}): stop that one first, or choose another --run-dir",
        dir.display()
    )]
    Locked { dir: PathBuf, holder: String },
    #[error("run directory {} holds no checkpoint to resume: start it without --resume", dir.display())]
    NothingToResume { dir: PathBuf },
    #[error(
        "the checkpoint in {} belongs to experiment {checkpoint}, but this experiment is {experiment}: \
         resume with the experiment the run started with (its copy is experiment.toml in the run directory)",
        dir.display()
    )]
    ExperimentMismatch {
        dir: PathBuf,
        checkpoint: String,
        experiment: String,
    },
    #[error(
        "the run in {} was last run by kinevo {recorded}, and this is kinevo {build}: another build may compute other bits, and the history would no longer be one build's; resume it with that build, or pass --allow-mixed-builds to go on with this one (builds.txt in the run directory lists every build that ran it)",
        dir.display()
    )]
    OtherBuild {
        dir: PathBuf,
        recorded: String,
        build: String,
    },
    #[error("run directory {}: {message}", dir.display())]
    Damaged { dir: PathBuf, message: String },
    #[error(
        "{} {what} while the run was writing it: the run stops saving generations until a copy of what it wrote is put back (the run goes on with it), or stop the master and resume from its checkpoints in a copy of the run directory",
        path.display()
    )]
    ChangedUnderTheRun { path: PathBuf, what: &'static str },
    #[error("checkpoint: {0}")]
    Checkpoint(#[from] CheckpointError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "worker has experiment {worker} but the master runs {master}: fetch the experiment again \
         (GetExperiment)"
    )]
    StaleExperiment { worker: String, master: String },
    #[error("no job {0} in this run")]
    UnknownJob(JobId),
    #[error("job {job}: expected results for trials 0..{expected}, got {got}")]
    WrongTrials {
        job: JobId,
        expected: u32,
        got: String,
    },
    #[error("job {job}, trial {trial}: expected {expected} fitness components, got {got}")]
    WrongComponentCount {
        job: JobId,
        trial: u32,
        expected: usize,
        got: usize,
    },
    #[error("job {job}, trial {trial}: component {component} is {value}, not a finite number")]
    NonFinite {
        job: JobId,
        trial: u32,
        component: &'static str,
        value: f64,
    },
    #[error(
        "job {job}, trial {trial}: component {component} is {value}, outside its range [0, {max}]"
    )]
    OutOfRange {
        job: JobId,
        trial: u32,
        component: &'static str,
        value: f64,
        max: f64,
    },
    #[error("job {job} was never leased by this master: lease a job before reporting it")]
    NeverLeased { job: JobId },
    #[error("generation {generation} has not finished (finished: {finished})")]
    UnknownGeneration { generation: u32, finished: u32 },
    #[error("generation {generation} has candidates 0..{count}, not {candidate}")]
    UnknownCandidate {
        generation: u32,
        candidate: u32,
        count: usize,
    },
    #[error("job {job} is leased to {holder} now: the lease expired; drop the job")]
    LeaseLost { job: JobId, holder: String },
    #[error("job {job} is already reported")]
    AlreadyReported { job: JobId },
}
