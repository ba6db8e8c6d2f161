//! One run of an experiment: the evolution, the current generation's job board, the run
//! directory (resolved experiment, teaching file, history, checkpoints) and the figures shown to
//! users. Plain synchronous Rust with the clock passed in: the gRPC services convert and call.
//!
//! Finishing a generation is a transaction: the next state is computed aside, the history line
//! and the checkpoint are written, and only then does the run move on. If the disk refuses, the
//! run stays at the finished generation (its results kept in memory) and tries again on the next
//! call, so no work is lost and no file is half-written.

use std::collections::{HashMap, VecDeque};
use std::fs::{self, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use kinevo_sim::experiment::Mode;
use kinevo_sim::teaching::TeachingFile;
use kinevo_sim::{Component, Experiment, FitnessComponents, NetworkShape};

use crate::checkpoint::{Checkpoint, CheckpointStore, FinishedJob, write_atomically};
use crate::error::RunError;
use crate::evolution::{Candidate, Evolution, TrialOutcome, TrialSpec};
use crate::formula::FitnessFormula;
use crate::history::{GenerationRecord, GenerationTiming};
use crate::jobs::{JobBoard, JobId, Leased, RenewRefused, Reported};
use crate::telemetry;

/// Operational settings of a run: they change nothing of its results.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// How long a worker may hold a job before it goes back to the queue.
    pub lease: Duration,
    /// Checkpoints kept in `checkpoints/`.
    pub keep_checkpoints: usize,
}

/// How long a worker may hold a job by default (`kinevo master --lease-secs`): a grasp job of 16
/// trials takes about 6 s on one core, so 2 minutes leaves room for a slow or busy machine.
pub const DEFAULT_LEASE: Duration = Duration::from_secs(120);

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            lease: DEFAULT_LEASE,
            keep_checkpoints: 3,
        }
    }
}

/// The experiment as workers receive it.
#[derive(Clone, Debug, PartialEq)]
pub struct ExperimentDefinition {
    pub hash: String,
    pub toml: String,
    pub kinesthetic_weights: Vec<f64>,
}

/// A job handed to a worker.
#[derive(Clone, Debug, PartialEq)]
pub struct JobSpec {
    pub job_id: JobId,
    pub generation: u32,
    pub candidate: u32,
    pub genes: Vec<u8>,
    pub trials: Vec<TrialSpec>,
    pub lease: Duration,
}

/// The answer to a lease request.
#[derive(Clone, Debug, PartialEq)]
pub enum LeaseGrant {
    Job(JobSpec),
    Wait(Duration),
    Stop(String),
}

/// One trial's results as a worker reports them.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportedTrial {
    pub index: u32,
    pub components: Vec<f64>,
    pub failure: Option<String>,
}

/// What a report did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReportOutcome {
    Accepted,
    Duplicate,
    /// The job belongs to a generation already finished.
    Stale,
}

/// A finished generation with its wall time.
#[derive(Clone, Debug, PartialEq)]
pub struct GenerationSummary {
    pub record: GenerationRecord,
    pub wall_time_s: f64,
}

/// What `GetStatus` shows.
#[derive(Clone, Debug, PartialEq)]
pub struct RunStatus {
    pub run_name: String,
    pub experiment_hash: String,
    pub generation: u32,
    pub generations: u32,
    pub trials_per_individual: u32,
    pub last: Option<(f64, f64, f64)>,
    pub evaluations_per_second: f64,
    pub connected_workers: usize,
    pub finished: bool,
    pub jobs: (usize, usize, usize),
    /// Why the last finished generation could not be stored, until it is.
    pub storage_error: Option<String>,
}

/// One candidate of a finished generation, for `GetIndividual`.
#[derive(Clone, Debug, PartialEq)]
pub struct IndividualView {
    pub generation: u32,
    pub candidate: u32,
    pub id: u64,
    pub parent: Option<u64>,
    pub origin: &'static str,
    pub genes: Vec<u8>,
    pub fitness: f64,
    pub selected: bool,
    pub trials: Vec<(Vec<f64>, bool)>,
}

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

/// The files of a run.
#[derive(Debug)]
struct RunDirectory {
    root: PathBuf,
    checkpoints: CheckpointStore,
    /// Bytes of `history.jsonl` that belong to committed generations.
    history_bytes: u64,
    /// The file `history.jsonl` was when the run opened it (device, inode): a file deleted and
    /// recreated, or replaced, under the run is not the run's history.
    history_file: Option<(u64, u64)>,
    /// `RUN_DIR/lock`, held exclusively for the life of the run: two masters writing one
    /// history would interleave and truncate each other's lines. The OS releases it when the
    /// process ends, however it ends.
    _lock: fs::File,
}

const EXPERIMENT_FILE: &str = "experiment.toml";
const TEACHING_FILE: &str = "teaching.json";
const HISTORY_FILE: &str = "history.jsonl";
const TIMING_FILE: &str = "timing.jsonl";
const CHECKPOINT_DIR: &str = "checkpoints";
const LOCK_FILE: &str = "lock";
/// The longest worker id the master accepts (a host name and a pid fit many times over).
pub const MAX_WORKER_ID_BYTES: usize = 256;

/// Takes `dir/lock` (the directory must exist) and writes who holds it; refuses with the holder's
/// pid and host when another process has it.
fn lock_run_directory(dir: &Path) -> Result<fs::File, RunError> {
    let path = dir.join(LOCK_FILE);
    // Created, then held through a read-only descriptor: a file open for writing would keep the
    // file system from being remounted read-only (and flock needs no write access).
    OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(RunDirectory::io(&path))?;
    let file = fs::File::open(&path).map_err(RunDirectory::io(&path))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(fs::TryLockError::WouldBlock) => {
            let holder = fs::read_to_string(&path).unwrap_or_default();
            let holder = if holder.trim().is_empty() {
                "a process that has not said who it is".to_owned()
            } else {
                holder.trim().to_owned()
            };
            return Err(RunError::Locked {
                dir: dir.to_owned(),
                holder,
            });
        }
        Err(fs::TryLockError::Error(source)) => return Err(RunError::Io { path, source }),
    }
    let host = fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "an unnamed host".to_owned());
    let who = format!("pid {} on {host}\n", std::process::id());
    fs::write(&path, who).map_err(RunDirectory::io(&path))?;
    Ok(file)
}

impl RunDirectory {
    fn history_path(&self) -> PathBuf {
        self.root.join(HISTORY_FILE)
    }

    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
        move |source| RunError::Io {
            path: path.to_owned(),
            source,
        }
    }

    /// The identity (device, inode) of the file at `path`.
    fn identity(path: &Path) -> Result<(u64, u64), RunError> {
        use std::os::unix::fs::MetadataExt;
        let m = fs::metadata(path).map_err(Self::io(path))?;
        Ok((m.dev(), m.ino()))
    }

    /// Appends one line after the committed bytes, cutting off whatever a failed attempt left.
    /// The file must still be the one the run wrote (`expected`, when given) and hold at least
    /// the committed bytes: a file deleted, replaced or cut short under the run is a storage
    /// error, never a place to write (extending a fresh file to `committed` would fill it with
    /// NUL bytes).
    fn append(
        path: &Path,
        committed: u64,
        line: &str,
        expected: Option<(u64, u64)>,
    ) -> Result<(), RunError> {
        use std::os::unix::fs::MetadataExt;
        let changed = |what| RunError::ChangedUnderTheRun {
            path: path.to_owned(),
            what,
        };
        let mut file = match OpenOptions::new().write(true).open(path) {
            Ok(file) => file,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(changed("was deleted"));
            }
            Err(e) => return Err(Self::io(path)(e)),
        };
        let meta = file.metadata().map_err(Self::io(path))?;
        if expected.is_some_and(|id| id != (meta.dev(), meta.ino())) {
            return Err(changed("was replaced by another file"));
        }
        if meta.len() < committed {
            return Err(changed("was cut short"));
        }
        file.set_len(committed).map_err(Self::io(path))?;
        use std::io::Seek;
        file.seek(std::io::SeekFrom::End(0))
            .map_err(Self::io(path))?;
        file.write_all(line.as_bytes()).map_err(Self::io(path))?;
        file.sync_all().map_err(Self::io(path))
    }
}

/// A run in progress.
#[derive(Debug)]
pub struct Run {
    experiment: Experiment,
    definition: ExperimentDefinition,
    formula: FitnessFormula,
    genes: usize,
    evolution: Evolution,
    board: JobBoard,
    dir: RunDirectory,
    options: RunOptions,
    history: Vec<GenerationRecord>,
    timings: Vec<f64>,
    timing_bytes: u64,
    generation_started: Option<Instant>,
    workers: HashMap<String, Instant>,
    /// Size of `workers` after it was last pruned.
    workers_after_pruning: usize,
    evaluations: VecDeque<Instant>,
    first_evaluation: Option<Instant>,
    /// The last failure to commit a finished generation, shown until a commit succeeds.
    commit_error: Option<String>,
}

/// Checks an experiment the way the master needs it: formula names and the teaching file.
pub fn check_experiment(experiment: &Experiment) -> Result<FitnessFormula, RunError> {
    FitnessFormula::parse(&experiment.fitness.formula).map_err(|source| RunError::Formula {
        name: experiment.name.clone(),
        source,
    })
}

/// The kinesthetic weights a combined experiment uses: its teaching file, resolved against the
/// folder of the experiment file. Empty in pure mode.
pub fn load_teaching(
    experiment: &Experiment,
    experiment_dir: &Path,
) -> Result<Option<TeachingFile>, RunError> {
    if experiment.evolution.mode == Mode::Pure {
        return Ok(None);
    }
    let Some(file) = &experiment.teaching.file else {
        return Err(RunError::NoTeachingFile {
            name: experiment.name.clone(),
        });
    };
    let path = experiment_dir.join(file);
    Ok(Some(TeachingFile::load(
        &path,
        &NetworkShape::of(experiment),
    )?))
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
        let store = CheckpointStore::new(dir.join(CHECKPOINT_DIR), options.keep_checkpoints);
        if !store.list()?.is_empty() {
            return Err(RunError::AlreadyStarted {
                dir: dir.to_owned(),
            });
        }
        fs::create_dir_all(dir).map_err(RunDirectory::io(dir))?;
        let lock = lock_run_directory(dir)?;
        // A master that started in the meantime and already checkpointed owns the directory.
        if !store.list()?.is_empty() {
            return Err(RunError::AlreadyStarted {
                dir: dir.to_owned(),
            });
        }
        let experiment_path = dir.join(EXPERIMENT_FILE);
        write_atomically(
            &dir.join(".experiment.toml.tmp"),
            &experiment_path,
            experiment.to_toml().as_bytes(),
        )
        .map_err(RunDirectory::io(&experiment_path))?;
        if let Some(t) = &teaching {
            let path = dir.join(TEACHING_FILE);
            let text = serde_json::to_string_pretty(t).expect("teaching files serialise");
            write_atomically(&dir.join(".teaching.json.tmp"), &path, text.as_bytes())
                .map_err(RunDirectory::io(&path))?;
        }
        for name in [HISTORY_FILE, TIMING_FILE] {
            let path = dir.join(name);
            fs::write(&path, b"").map_err(RunDirectory::io(&path))?;
        }
        let evolution = Evolution::new(&experiment);
        let run = Self::assemble(
            experiment,
            teaching,
            formula,
            evolution,
            store,
            lock,
            dir,
            options,
            Vec::new(),
            Vec::new(),
        );
        run.dir.checkpoints.write(&run.checkpoint())?;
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
        let store = CheckpointStore::new(dir.join(CHECKPOINT_DIR), options.keep_checkpoints);
        if store.list()?.is_empty() {
            return Err(RunError::NothingToResume {
                dir: dir.to_owned(),
            });
        }
        // Before reading anything: the holder may be writing.
        let lock = lock_run_directory(dir)?;
        let Some(restored) = store.newest_valid()? else {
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
        let (history, history_bytes) =
            read_history(&dir.join(HISTORY_FILE), ck.history_len as usize).map_err(damaged)?;
        let timings = read_timings(&dir.join(TIMING_FILE), ck.history_len as usize);
        let evolution = Evolution::restore(&experiment, state);
        let report = ResumeReport {
            checkpoint: restored.path.clone(),
            generation: state.generation,
            jobs_done: ck.finished_jobs.len(),
            skipped: restored.skipped.iter().map(ToString::to_string).collect(),
        };
        let mut run = Self::assemble(
            experiment, teaching, formula, evolution, store, lock, dir, options, history, timings,
        );
        let trials = run.evolution.trials_per_individual() as usize;
        for job in &ck.finished_jobs {
            let outcomes = job.outcomes();
            match outcomes {
                Some(o) if (job.candidate as usize) < run.board.len() && o.len() == trials => {
                    run.board.restore(job.candidate, o);
                }
                _ => {
                    return Err(damaged(format!(
                        "checkpoint {} holds a finished job that does not fit the generation",
                        restored.path.display()
                    )));
                }
            }
        }
        // Cut both files back to exactly the committed generations: a crash between the history
        // line and the checkpoint leaves one line too many. The committed bytes stay as written.
        let path = run.dir.history_path();
        truncate_synced(&path, history_bytes).map_err(RunDirectory::io(&path))?;
        run.dir.history_bytes = history_bytes;
        let timing: String = run.timing_lines();
        let path = dir.join(TIMING_FILE);
        write_atomically(&dir.join(".timing.jsonl.tmp"), &path, timing.as_bytes())
            .map_err(RunDirectory::io(&path))?;
        run.timing_bytes = timing.len() as u64;
        Ok((run, report))
    }

    #[allow(clippy::too_many_arguments)]
    fn assemble(
        experiment: Experiment,
        teaching: Option<TeachingFile>,
        formula: FitnessFormula,
        evolution: Evolution,
        checkpoints: CheckpointStore,
        lock: fs::File,
        dir: &Path,
        options: RunOptions,
        history: Vec<GenerationRecord>,
        timings: Vec<f64>,
    ) -> Run {
        let kinesthetic_weights = teaching.map(|t| t.kinesthetic_weights).unwrap_or_default();
        let definition = ExperimentDefinition {
            hash: experiment.content_hash(&kinesthetic_weights),
            toml: experiment.to_toml(),
            kinesthetic_weights,
        };
        let board = JobBoard::new(
            evolution.generation(),
            evolution.candidates().len(),
            options.lease,
        );
        let genes = NetworkShape::of(&experiment).genetic_weights();
        Run {
            experiment,
            definition,
            formula,
            genes,
            evolution,
            board,
            dir: RunDirectory {
                root: dir.to_owned(),
                checkpoints,
                history_bytes: 0,
                history_file: RunDirectory::identity(&dir.join(HISTORY_FILE)).ok(),
                _lock: lock,
            },
            options,
            history,
            timings,
            timing_bytes: 0,
            generation_started: None,
            workers: HashMap::new(),
            workers_after_pruning: 0,
            evaluations: VecDeque::new(),
            first_evaluation: None,
            commit_error: None,
        }
    }

    /// The current state, with the jobs of this generation reported so far.
    fn checkpoint(&self) -> Checkpoint {
        let finished_jobs = self
            .board
            .finished()
            .into_iter()
            .map(|(candidate, outcomes)| FinishedJob::of(candidate, outcomes))
            .collect();
        Checkpoint {
            experiment_hash: self.definition.hash.clone(),
            history_len: self.evolution.generation(),
            evolution: self.evolution.state(),
            finished_jobs,
        }
    }

    /// Writes a checkpoint of the state now, keeping the jobs of the current generation that are
    /// already reported (for a shutdown: jobs in flight are simply handed out again on resume).
    /// Returns the file and how many of the generation's jobs it holds.
    pub fn checkpoint_now(&mut self) -> Result<(PathBuf, usize, usize), RunError> {
        if self.board.is_complete() && !self.is_finished() {
            // A generation that could not be stored before: this is its last chance.
            self.commit(Instant::now());
        }
        if let Some(e) = &self.commit_error {
            return Err(RunError::Damaged {
                dir: self.dir.root.clone(),
                message: e.clone(),
            });
        }
        let checkpoint = self.checkpoint();
        let path = self.dir.checkpoints.write(&checkpoint)?;
        Ok((path, checkpoint.finished_jobs.len(), self.board.len()))
    }

    fn timing_lines(&self) -> String {
        self.timings
            .iter()
            .enumerate()
            .map(|(g, &t)| {
                let mut line = serde_json::to_string(&GenerationTiming {
                    generation: g as u32,
                    wall_time_s: t,
                })
                .expect("timings serialise");
                line.push('\n');
                line
            })
            .collect()
    }

    pub fn experiment(&self) -> &Experiment {
        &self.experiment
    }

    pub fn definition(&self) -> &ExperimentDefinition {
        &self.definition
    }

    pub fn formula(&self) -> &FitnessFormula {
        &self.formula
    }

    pub fn run_dir(&self) -> &Path {
        &self.dir.root
    }

    /// Genes per genotype.
    pub fn genes(&self) -> usize {
        self.genes
    }

    pub fn is_finished(&self) -> bool {
        self.evolution.is_finished()
    }

    /// The generation being evaluated.
    pub fn generation(&self) -> u32 {
        self.evolution.generation()
    }

    /// The candidates of the generation being evaluated, parents first.
    pub fn candidates(&self) -> &[Candidate] {
        self.evolution.candidates()
    }

    /// Finished generations.
    pub fn history(&self) -> &[GenerationRecord] {
        &self.history
    }

    /// Why the last finished generation could not be committed, while that lasts.
    pub fn commit_error(&self) -> Option<&str> {
        self.commit_error.as_deref()
    }

    fn check_hash(&self, hash: &str) -> Result<(), RunError> {
        if hash != self.definition.hash {
            return Err(RunError::StaleExperiment {
                worker: if hash.is_empty() {
                    "(none)".into()
                } else {
                    hash.to_owned()
                },
                master: self.definition.hash.clone(),
            });
        }
        Ok(())
    }

    /// Notes that `worker` called now. Ids are bounded, and workers silent for a lease period
    /// are forgotten (amortised: whenever the table has doubled since it was last pruned), so
    /// distinct ids cannot grow the master's memory without bound.
    fn saw_worker(&mut self, worker: &str, now: Instant) -> Result<(), RunError> {
        if worker.len() > MAX_WORKER_ID_BYTES {
            return Err(RunError::WorkerIdTooLong {
                len: worker.len(),
                max: MAX_WORKER_ID_BYTES,
            });
        }
        if let Some(seen) = self.workers.get_mut(worker) {
            *seen = now;
            return Ok(());
        }
        self.workers.insert(worker.to_owned(), now);
        if self.workers.len() >= 2 * self.workers_after_pruning.max(32) {
            let lease = self.options.lease;
            self.workers
                .retain(|_, seen| now.duration_since(*seen) <= lease);
            self.workers_after_pruning = self.workers.len();
        }
        Ok(())
    }

    /// Workers the master currently remembers (for tests of its memory bound).
    pub fn remembered_workers(&self) -> usize {
        self.workers.len()
    }

    /// Hands out the next job, or says to wait or stop.
    pub fn lease(
        &mut self,
        worker: &str,
        experiment_hash: &str,
        now: Instant,
    ) -> Result<LeaseGrant, RunError> {
        self.check_hash(experiment_hash)?;
        self.saw_worker(worker, now)?;
        if self.board.is_complete() && !self.is_finished() {
            // A generation whose commit failed earlier: try again before anything else.
            self.commit(now);
        }
        if self.is_finished() {
            return Ok(LeaseGrant::Stop(format!(
                "run finished: {} generations",
                self.evolution.generations()
            )));
        }
        match self.board.lease(worker, now) {
            Leased::Job { candidate, lease } => {
                self.generation_started.get_or_insert(now);
                let generation = self.evolution.generation();
                Ok(LeaseGrant::Job(JobSpec {
                    job_id: JobId::new(generation, candidate),
                    generation,
                    candidate,
                    genes: self.evolution.candidates()[candidate as usize]
                        .genotype
                        .0
                        .clone(),
                    trials: self.evolution.trials(),
                    lease,
                }))
            }
            Leased::Wait(d) => Ok(LeaseGrant::Wait(d)),
            // Complete but not committed: the disk refused; come back later.
            Leased::Drained => Ok(LeaseGrant::Wait(Duration::from_secs(1))),
        }
    }

    /// Records a job's results. Returns the generation record when this report finished (and
    /// committed) a generation.
    pub fn report(
        &mut self,
        worker: &str,
        experiment_hash: &str,
        job: JobId,
        trials: Vec<ReportedTrial>,
        now: Instant,
    ) -> Result<(ReportOutcome, Option<GenerationSummary>), RunError> {
        self.check_hash(experiment_hash)?;
        self.saw_worker(worker, now)?;
        let current = self.evolution.generation();
        if job.generation() < current {
            telemetry::report("stale");
            return Ok((ReportOutcome::Stale, None));
        }
        if job.generation() > current
            || job.candidate() as usize >= self.board.len()
            || self.is_finished()
        {
            telemetry::report("refused");
            return Err(RunError::UnknownJob(job));
        }
        if !self.board.was_leased(job.candidate()) {
            telemetry::report("refused");
            return Err(RunError::NeverLeased { job });
        }
        let outcomes = self
            .validate(job, trials)
            .inspect_err(|_| telemetry::report("refused"))?;
        let trials = outcomes.len();
        let held = self.board.lease_age(job.candidate(), now);
        match self.board.report(job.candidate(), outcomes) {
            Reported::Duplicate => {
                telemetry::report("duplicate");
                Ok((ReportOutcome::Duplicate, None))
            }
            Reported::Accepted => {
                telemetry::report("accepted");
                telemetry::evaluation(trials, held);
                self.first_evaluation.get_or_insert(now);
                self.evaluations.push_back(now);
                while self
                    .evaluations
                    .front()
                    .is_some_and(|t| now.duration_since(*t) > RATE_WINDOW)
                {
                    self.evaluations.pop_front();
                }
                let finished = if self.board.is_complete() {
                    self.commit(now)
                } else {
                    None
                };
                Ok((ReportOutcome::Accepted, finished))
            }
        }
    }

    fn validate(
        &self,
        job: JobId,
        mut trials: Vec<ReportedTrial>,
    ) -> Result<Vec<TrialOutcome>, RunError> {
        let expected = self.evolution.trials_per_individual();
        trials.sort_by_key(|t| t.index);
        if trials.len() != expected as usize
            || trials
                .iter()
                .enumerate()
                .any(|(i, t)| t.index as usize != i)
        {
            return Err(RunError::WrongTrials {
                job,
                expected,
                got: format!("{:?}", trials.iter().map(|t| t.index).collect::<Vec<_>>()),
            });
        }
        trials
            .into_iter()
            .map(|t| {
                let components = FitnessComponents::from_slice(&t.components).ok_or(
                    RunError::WrongComponentCount {
                        job,
                        trial: t.index,
                        expected: Component::COUNT,
                        got: t.components.len(),
                    },
                )?;
                if let Some(c) = Component::ALL
                    .into_iter()
                    .find(|&c| !components.get(c).is_finite())
                {
                    return Err(RunError::NonFinite {
                        job,
                        trial: t.index,
                        component: c.name(),
                        value: components.get(c),
                    });
                }
                if let Some(c) = Component::ALL
                    .into_iter()
                    .find(|&c| !c.admits(components.get(c)))
                {
                    return Err(RunError::OutOfRange {
                        job,
                        trial: t.index,
                        component: c.name(),
                        value: components.get(c),
                        max: Component::MAX,
                    });
                }
                Ok(TrialOutcome {
                    components,
                    failure: t.failure,
                })
            })
            .collect()
    }

    /// Extends a lease.
    pub fn renew(
        &mut self,
        worker: &str,
        experiment_hash: &str,
        job: JobId,
        now: Instant,
    ) -> Result<Duration, RunError> {
        self.check_hash(experiment_hash)?;
        self.saw_worker(worker, now)?;
        if job.generation() != self.evolution.generation()
            || job.candidate() as usize >= self.board.len()
        {
            return Err(RunError::UnknownJob(job));
        }
        self.board
            .renew(job.candidate(), worker, now)
            .map_err(|refused| match refused {
                RenewRefused::Done => RunError::AlreadyReported { job },
                RenewRefused::NeverLeased => RunError::NeverLeased { job },
                RenewRefused::HeldByOther(holder) => RunError::LeaseLost { job, holder },
            })
    }

    /// Commits the complete board: history line, checkpoint, next generation. On a storage
    /// error the run stays where it is and the error is kept for status and logs.
    fn commit(&mut self, now: Instant) -> Option<GenerationSummary> {
        let outcomes = self.board.outcomes()?;
        let mut next = self.evolution.clone();
        let record = next.advance(&self.formula, &outcomes);
        let line = record.to_line();
        let checkpoint = Checkpoint {
            experiment_hash: self.definition.hash.clone(),
            history_len: next.generation(),
            evolution: next.state(),
            finished_jobs: Vec::new(),
        };
        let written = RunDirectory::append(
            &self.dir.history_path(),
            self.dir.history_bytes,
            &line,
            self.dir.history_file,
        )
        .and_then(|()| {
            self.dir
                .checkpoints
                .write(&checkpoint)
                .map_err(RunError::from)
        });
        if let Err(e) = written {
            let message = format!(
                "cannot save generation {}: {e:#}; the run waits at this generation and retries",
                record.generation
            );
            tracing::error!("{message}");
            telemetry::commit_failed();
            self.commit_error = Some(message);
            return None;
        }
        self.commit_error = None;
        self.dir.history_bytes += line.len() as u64;
        let wall_time_s = self
            .generation_started
            .take()
            .map_or(0.0, |t| now.duration_since(t).as_secs_f64());
        self.timings.push(wall_time_s);
        let timing = serde_json::to_string(&GenerationTiming {
            generation: record.generation,
            wall_time_s,
        })
        .expect("timings serialise")
            + "\n";
        // Timings are informative only: losing one costs no result.
        match RunDirectory::append(
            &self.dir.root.join(TIMING_FILE),
            self.timing_bytes,
            &timing,
            None,
        ) {
            Ok(()) => self.timing_bytes += timing.len() as u64,
            Err(e) => tracing::warn!(error = %e, "cannot append to timing.jsonl"),
        }
        self.evolution = next;
        self.board = JobBoard::new(
            self.evolution.generation(),
            self.evolution.candidates().len(),
            self.options.lease,
        );
        self.history.push(record.clone());
        Some(GenerationSummary {
            record,
            wall_time_s,
        })
    }

    /// The run at a glance.
    pub fn status(&mut self, now: Instant) -> RunStatus {
        self.board.reclaim_expired(now);
        let connected = self
            .workers
            .values()
            .filter(|&&seen| now.duration_since(seen) <= self.options.lease)
            .count();
        let window = self.first_evaluation.map_or(RATE_WINDOW, |first| {
            now.duration_since(first).min(RATE_WINDOW)
        });
        let recent = self
            .evaluations
            .iter()
            .filter(|t| now.duration_since(**t) <= RATE_WINDOW)
            .count();
        let rate = if window.is_zero() {
            0.0
        } else {
            recent as f64 / window.as_secs_f64()
        };
        RunStatus {
            run_name: self.experiment.name.clone(),
            experiment_hash: self.definition.hash.clone(),
            generation: self.evolution.generation(),
            generations: self.evolution.generations(),
            trials_per_individual: self.evolution.trials_per_individual(),
            last: self
                .history
                .last()
                .map(|r| (r.best_fitness, r.mean_fitness, r.worst_fitness)),
            evaluations_per_second: rate,
            connected_workers: connected,
            finished: self.is_finished(),
            jobs: self.board.counts(),
            storage_error: self.commit_error.clone(),
        }
    }

    /// Finished generations `from..=to` (to the last one when `to` is `None`).
    pub fn generations(
        &self,
        from: u32,
        to: Option<u32>,
    ) -> Result<Vec<GenerationSummary>, RunError> {
        let finished = self.history.len() as u32;
        if from >= finished {
            return Err(RunError::UnknownGeneration {
                generation: from,
                finished,
            });
        }
        let to = to.unwrap_or(finished - 1).min(finished - 1);
        Ok((from..=to)
            .map(|g| GenerationSummary {
                record: self.history[g as usize].clone(),
                wall_time_s: self.timings.get(g as usize).copied().unwrap_or(0.0),
            })
            .collect())
    }

    /// A candidate of a finished generation; the best one when `candidate` is `None`.
    pub fn individual(
        &self,
        generation: u32,
        candidate: Option<u32>,
    ) -> Result<IndividualView, RunError> {
        let record = self
            .history
            .get(generation as usize)
            .ok_or(RunError::UnknownGeneration {
                generation,
                finished: self.history.len() as u32,
            })?;
        let index = match candidate {
            Some(c) => c as usize,
            None => crate::selection::select_survivors(
                &record
                    .individuals
                    .iter()
                    .map(|i| i.fitness)
                    .collect::<Vec<_>>(),
                1,
            )[0],
        };
        let ind = record
            .individuals
            .get(index)
            .ok_or(RunError::UnknownCandidate {
                generation,
                candidate: index as u32,
                count: record.individuals.len(),
            })?;
        Ok(IndividualView {
            generation,
            candidate: ind.candidate,
            id: ind.id,
            parent: ind.parent,
            origin: ind.origin.name(),
            genes: hex::decode(&ind.genes).unwrap_or_default(),
            fitness: ind.fitness,
            selected: ind.selected,
            trials: ind
                .trials
                .iter()
                .map(|t| (t.components.clone(), t.failure.is_some()))
                .collect(),
        })
    }
}

/// Evaluations per second are counted over this window.
const RATE_WINDOW: Duration = Duration::from_secs(60);

/// The first `generations` records of a history file and the bytes they take.
fn read_history(path: &Path, generations: usize) -> Result<(Vec<GenerationRecord>, u64), String> {
    let file = fs::File::open(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let mut reader = BufReader::new(file);
    let mut records = Vec::with_capacity(generations);
    let mut bytes = 0u64;
    let mut line = String::new();
    for i in 0..generations {
        line.clear();
        let n = reader
            .read_line(&mut line)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        if n == 0 || !line.ends_with('\n') {
            break;
        }
        bytes += n as u64;
        let record: GenerationRecord = serde_json::from_str(&line)
            .map_err(|e| format!("{} line {}: {e}", path.display(), i + 1))?;
        if record.generation as usize != i {
            return Err(format!(
                "{} line {} holds generation {}",
                path.display(),
                i + 1,
                record.generation
            ));
        }
        records.push(record);
    }
    if records.len() < generations {
        return Err(format!(
            "{} holds {} generations but the checkpoint follows from {generations}",
            path.display(),
            records.len()
        ));
    }
    Ok((records, bytes))
}

fn truncate_synced(path: &Path, len: u64) -> std::io::Result<()> {
    let file = OpenOptions::new().write(true).open(path)?;
    file.set_len(len)?;
    file.sync_all()
}

fn read_timings(path: &Path, generations: usize) -> Vec<f64> {
    let mut timings = vec![0.0; generations];
    if let Ok(file) = fs::File::open(path) {
        for line in BufReader::new(file).lines().map_while(Result::ok) {
            if let Ok(t) = serde_json::from_str::<GenerationTiming>(&line)
                && (t.generation as usize) < generations
            {
                timings[t.generation as usize] = t.wall_time_s;
            }
        }
    }
    timings
}

/// The history of the run in `dir`.
pub fn history_path(dir: &Path) -> PathBuf {
    dir.join(HISTORY_FILE)
}

/// Whether the run in `dir` has started: it has written a checkpoint (its first is written as it
/// is created), so it can be resumed.
pub fn has_started(dir: &Path) -> bool {
    CheckpointStore::new(dir.join(CHECKPOINT_DIR), 1)
        .list()
        .is_ok_and(|list| !list.is_empty())
}

/// Each finished generation's wall time in seconds, as `timing.jsonl` in `dir` holds them (0 for
/// a generation it lacks).
pub fn stored_timings(dir: &Path, generations: usize) -> Vec<f64> {
    read_timings(&dir.join(TIMING_FILE), generations)
}

/// Reads the resolved experiment stored in a run directory.
pub fn stored_experiment(dir: &Path) -> Result<Experiment, RunError> {
    Ok(Experiment::load(&dir.join(EXPERIMENT_FILE))?)
}

/// Reads the teaching file copied into a run directory, if the run has one.
pub fn stored_teaching(
    dir: &Path,
    experiment: &Experiment,
) -> Result<Option<TeachingFile>, RunError> {
    let path = dir.join(TEACHING_FILE);
    if experiment.evolution.mode == Mode::Pure || !path.exists() {
        return Ok(None);
    }
    Ok(Some(TeachingFile::load(
        &path,
        &NetworkShape::of(experiment),
    )?))
}
