//! The run directory: what a run keeps on disk and how it is read back. `experiment.toml` (the
//! resolved experiment), `teaching.json` (the kinesthetic weights), `history.jsonl` (one line
//! per committed generation), `timing.jsonl` (their wall times), `builds.txt` (the builds that
//! ran it), `checkpoints/` and `lock`;
//! `teaching-phases.jsonl` when teaching alternates with evolution, `master.addr` while a master
//! serves it, and `fitness.svg` once the CLI has drawn it. A sweep keeps one run directory per
//! seed, `seed-K`. Every such name is spelled here and only here.
//!
//! The history is only ever appended after its committed bytes, and only to the file the run
//! opened or one that holds exactly the bytes the run committed (a copy put back after the file
//! was deleted): a file deleted, replaced by other content or cut short under the run is a
//! storage error.

use std::fs::{self, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use kinevo_sim::experiment::Mode;
use kinevo_sim::teaching::TeachingFile;
use kinevo_sim::{Experiment, NetworkShape};

use sha2::{Digest, Sha256};

use crate::checkpoint::{CheckpointStore, write_atomically};
use crate::error::RunError;
use crate::history::{GenerationRecord, GenerationTiming, HistoryError, read_history};

/// The resolved experiment the run started from.
pub const EXPERIMENT_FILE: &str = "experiment.toml";
/// The copy of the teaching file (the kinesthetic weights) a combined run started from.
pub const TEACHING_FILE: &str = "teaching.json";
/// One JSON line per committed generation.
pub const HISTORY_FILE: &str = "history.jsonl";
/// Each committed generation's wall time, one JSON line each.
pub const TIMING_FILE: &str = "timing.jsonl";
/// The folder of the run's checkpoints.
pub const CHECKPOINT_DIR: &str = "checkpoints";
/// Held by the master running the run.
pub const LOCK_FILE: &str = "lock";
/// The file of every teaching phase's record with the weights it left, one JSON line each
/// (`[evolution] alternate`).
pub const TEACHING_PHASES_FILE: &str = "teaching-phases.jsonl";
/// The builds that ran the run (`kinevo --version`), one line each, oldest first: the first
/// started it, and one is added when a resume goes on with another (`--allow-mixed-builds`).
pub const BUILDS_FILE: &str = "builds.txt";
/// The first line of [`BUILDS_FILE`] in a run directory of a kinevo that recorded no build.
pub const UNKNOWN_BUILD: &str = "unknown (started before kinevo kept builds.txt)";
/// The address a serving master is bound to, for scripts and batch jobs.
pub const MASTER_ADDR_FILE: &str = "master.addr";
/// The fitness plot the CLI draws of a run by default (`kinevo plot`, `kinevo run`).
pub const FITNESS_PLOT_FILE: &str = "fitness.svg";
/// A sweep's run directories are named this, then the seed: `seed-K`.
pub const SWEEP_RUN_PREFIX: &str = "seed-";

/// The builds that ran the run in `dir` ([`BUILDS_FILE`]), oldest first; none for a run
/// directory of a kinevo that recorded none.
pub fn recorded_builds(dir: &Path) -> Result<Vec<String>, RunError> {
    let path = dir.join(BUILDS_FILE);
    match fs::read_to_string(&path) {
        Ok(text) => Ok(text
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .map(str::to_owned)
            .collect()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(io(&path)(e)),
    }
}

/// Writes `recorded` and then `build` as the run's [`BUILDS_FILE`], whole or not at all.
pub(crate) fn record_build(dir: &Path, recorded: &[String], build: &str) -> Result<(), RunError> {
    let text: String = recorded
        .iter()
        .map(String::as_str)
        .chain([build])
        .map(|b| format!("{b}\n"))
        .collect();
    let path = dir.join(BUILDS_FILE);
    write_atomically(&staging_path(dir, BUILDS_FILE), &path, text.as_bytes()).map_err(io(&path))
}

/// The history of the run in `dir`.
pub fn history_path(dir: &Path) -> PathBuf {
    dir.join(HISTORY_FILE)
}

/// The teaching phases of the run in `dir` ([`TEACHING_PHASES_FILE`]).
pub fn teaching_phases_path(dir: &Path) -> PathBuf {
    dir.join(TEACHING_PHASES_FILE)
}

/// Where the teaching phases of the run in `dir` are written whole before they are renamed to
/// [`teaching_phases_path`].
pub(crate) fn teaching_phases_staging_path(dir: &Path) -> PathBuf {
    dir.join(format!("{TEACHING_PHASES_FILE}.tmp"))
}

/// The bound address of the master serving the run in `dir` ([`MASTER_ADDR_FILE`]).
pub fn master_addr_path(dir: &Path) -> PathBuf {
    dir.join(MASTER_ADDR_FILE)
}

/// The default fitness plot of the run in `dir` ([`FITNESS_PLOT_FILE`]).
pub fn fitness_plot_path(dir: &Path) -> PathBuf {
    dir.join(FITNESS_PLOT_FILE)
}

/// The run directory of `seed` in a sweep's folder: `SWEEP/seed-K`.
pub fn sweep_run_dir(sweep: &Path, seed: u64) -> PathBuf {
    sweep.join(format!("{SWEEP_RUN_PREFIX}{seed}"))
}

/// The seed of a sweep's run directory named `name` (`seed-K`), if it is one.
pub fn sweep_run_seed(name: &str) -> Option<u64> {
    name.strip_prefix(SWEEP_RUN_PREFIX)?.parse().ok()
}

/// Where `name` in `dir` is written whole before it is renamed into place: `.NAME.tmp`.
fn staging_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!(".{name}.tmp"))
}

/// Whether the run in `dir` has started: it has written a checkpoint (its first is written as it
/// is created), so it can be resumed.
pub fn has_started(dir: &Path) -> bool {
    checkpoint_store(dir, 1)
        .list()
        .is_ok_and(|list| !list.is_empty())
}

/// Whether `dir` holds a run's files (its experiment is stored as the run is created), started
/// or not: what readers of finished and running runs look for.
pub fn holds_run(dir: &Path) -> bool {
    dir.join(EXPERIMENT_FILE).is_file()
}

/// Each finished generation's wall time in seconds, as `timing.jsonl` in `dir` holds them (0 for
/// a generation it lacks).
pub fn stored_timings(dir: &Path, generations: usize) -> Vec<f64> {
    let mut timings = vec![0.0; generations];
    if let Ok(file) = fs::File::open(dir.join(TIMING_FILE)) {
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

pub(crate) fn checkpoint_store(dir: &Path, keep: usize) -> CheckpointStore {
    CheckpointStore::new(dir.join(CHECKPOINT_DIR), keep)
}

/// The files of a run in progress.
#[derive(Debug)]
pub(crate) struct RunDirectory {
    pub(crate) root: PathBuf,
    pub(crate) checkpoints: CheckpointStore,
    /// Bytes of `history.jsonl` that belong to committed generations.
    history_bytes: u64,
    /// The file `history.jsonl` was when the run opened it (device, inode): a file deleted and
    /// recreated, or replaced, under the run is not the run's history.
    history_file: Option<(u64, u64)>,
    /// SHA-256 of the committed bytes of `history.jsonl`, running: a file put back in place of
    /// the run's own is taken if it holds exactly these bytes.
    history_digest: Sha256,
    /// Bytes of `timing.jsonl` written by this run.
    timing_bytes: u64,
    /// `RUN_DIR/lock`, held exclusively for the life of the run: two masters writing one
    /// history would interleave and truncate each other's lines. The OS releases it when the
    /// process ends, however it ends.
    _lock: fs::File,
}

impl RunDirectory {
    /// A new run directory for `experiment`: refused when it already holds a started run.
    pub(crate) fn create(
        dir: &Path,
        experiment: &Experiment,
        teaching: Option<&TeachingFile>,
        build: Option<&str>,
        keep_checkpoints: usize,
    ) -> Result<RunDirectory, RunError> {
        let checkpoints = checkpoint_store(dir, keep_checkpoints);
        let started = || RunError::AlreadyStarted {
            dir: dir.to_owned(),
        };
        if !checkpoints.list()?.is_empty() {
            return Err(started());
        }
        fs::create_dir_all(dir).map_err(io(dir))?;
        let lock = lock_run_directory(dir)?;
        // A master that started in the meantime and already checkpointed owns the directory.
        if !checkpoints.list()?.is_empty() {
            return Err(started());
        }
        let experiment_path = dir.join(EXPERIMENT_FILE);
        write_atomically(
            &staging_path(dir, EXPERIMENT_FILE),
            &experiment_path,
            experiment.to_toml().as_bytes(),
        )
        .map_err(io(&experiment_path))?;
        if let Some(t) = teaching {
            let path = dir.join(TEACHING_FILE);
            let text = serde_json::to_string_pretty(t).expect("teaching files serialise");
            write_atomically(&staging_path(dir, TEACHING_FILE), &path, text.as_bytes())
                .map_err(io(&path))?;
        }
        for name in [HISTORY_FILE, TIMING_FILE] {
            let path = dir.join(name);
            fs::write(&path, b"").map_err(io(&path))?;
        }
        if let Some(build) = build {
            record_build(dir, &[], build)?;
        }
        Ok(Self::assemble(dir, checkpoints, lock))
    }

    /// The run directory of a started run, locked before anything is read (the holder may be
    /// writing); refused when it holds no checkpoint.
    pub(crate) fn open(dir: &Path, keep_checkpoints: usize) -> Result<RunDirectory, RunError> {
        let checkpoints = checkpoint_store(dir, keep_checkpoints);
        if checkpoints.list()?.is_empty() {
            return Err(RunError::NothingToResume {
                dir: dir.to_owned(),
            });
        }
        let lock = lock_run_directory(dir)?;
        Ok(Self::assemble(dir, checkpoints, lock))
    }

    fn assemble(dir: &Path, checkpoints: CheckpointStore, lock: fs::File) -> RunDirectory {
        RunDirectory {
            root: dir.to_owned(),
            checkpoints,
            history_bytes: 0,
            history_file: identity(&dir.join(HISTORY_FILE)).ok(),
            history_digest: Sha256::new(),
            timing_bytes: 0,
            _lock: lock,
        }
    }

    /// The first `generations` generations of the history, and the history cut back to exactly
    /// them (a crash between the history line and the checkpoint leaves one line too many; the
    /// committed bytes stay as written).
    pub(crate) fn restore_history(
        &mut self,
        generations: usize,
    ) -> Result<Vec<GenerationRecord>, HistoryError> {
        let path = self.root.join(HISTORY_FILE);
        let (history, bytes) = read_history(&path, Some(generations))?;
        let cut = || -> std::io::Result<Sha256> {
            let file = OpenOptions::new().write(true).open(&path)?;
            file.set_len(bytes)?;
            file.sync_all()?;
            prefix_digest(&path, bytes)
        };
        self.history_digest = cut().map_err(|source| HistoryError::Read {
            path: path.clone(),
            source,
        })?;
        self.history_bytes = bytes;
        Ok(history)
    }

    /// Rewrites `timing.jsonl` with exactly these generations' wall times.
    pub(crate) fn rewrite_timings(&mut self, timings: &[f64]) -> Result<(), RunError> {
        let text: String = timings
            .iter()
            .enumerate()
            .map(|(g, &t)| timing_line(g as u32, t))
            .collect();
        let path = self.root.join(TIMING_FILE);
        write_atomically(
            &staging_path(&self.root, TIMING_FILE),
            &path,
            text.as_bytes(),
        )
        .map_err(io(&path))?;
        self.timing_bytes = text.len() as u64;
        Ok(())
    }

    /// Writes history lines ([`HistoryWriter::write`]); owned, so a thread can write a
    /// generation's files while the run goes on.
    pub(crate) fn history_writer(&self) -> HistoryWriter {
        HistoryWriter {
            path: self.root.join(HISTORY_FILE),
            committed: self.history_bytes,
            file: self.history_file.map(|identity| RunsFile {
                identity,
                digest: self.history_digest.clone().finalize().into(),
            }),
        }
    }

    /// The line a [`HistoryWriter`] wrote is part of the run now, in the file it wrote it to (a
    /// copy put back is the run's history from now on).
    pub(crate) fn history_committed(&mut self, line: &str) {
        self.history_bytes += line.len() as u64;
        self.history_digest.update(line.as_bytes());
        if let Ok(id) = identity(&self.root.join(HISTORY_FILE)) {
            self.history_file = Some(id);
        }
    }

    /// Appends a generation's wall time.
    pub(crate) fn append_timing(
        &mut self,
        generation: u32,
        wall_time_s: f64,
    ) -> Result<(), RunError> {
        let line = timing_line(generation, wall_time_s);
        // Not synced: a timing lost in a crash costs no result, and a sync is a disk round trip
        // per generation.
        append(
            &self.root.join(TIMING_FILE),
            self.timing_bytes,
            &line,
            None,
            false,
        )?;
        self.timing_bytes += line.len() as u64;
        Ok(())
    }
}

/// Writes the next history line after the committed ones ([`RunDirectory::history_writer`]).
#[derive(Clone, Debug)]
pub(crate) struct HistoryWriter {
    path: PathBuf,
    committed: u64,
    file: Option<RunsFile>,
}

/// The file a run writes: its identity (device, inode) when the run last wrote it, and the
/// SHA-256 of the bytes the run committed to it.
#[derive(Clone, Copy, Debug)]
struct RunsFile {
    identity: (u64, u64),
    digest: [u8; 32],
}

/// SHA-256 of the first `bytes` bytes of the file at `path`, as a running digest.
fn prefix_digest(path: &Path, bytes: u64) -> std::io::Result<Sha256> {
    use std::io::Read;
    let mut digest = Sha256::new();
    let mut file = fs::File::open(path)?.take(bytes);
    let mut buf = vec![0u8; 64 * 1024];
    loop {
        let n = file.read(&mut buf)?;
        if n == 0 {
            return Ok(digest);
        }
        digest.update(&buf[..n]);
    }
}

impl HistoryWriter {
    /// Writes a finished generation's history line after the committed ones, cutting whatever
    /// an earlier, failed commit left there. It counts as committed only once its checkpoint is
    /// stored too ([`RunDirectory::history_committed`]): a commit retried after the checkpoint failed
    /// then rewrites the same line in the same place instead of adding it twice.
    pub(crate) fn write(&self, line: &str) -> Result<(), RunError> {
        append(&self.path, self.committed, line, self.file, true)
    }
}

fn timing_line(generation: u32, wall_time_s: f64) -> String {
    serde_json::to_string(&GenerationTiming {
        generation,
        wall_time_s,
    })
    .expect("timings serialise")
        + "\n"
}

pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_owned(),
        source,
    }
}

/// The identity (device, inode) of the file at `path`.
fn identity(path: &Path) -> Result<(u64, u64), RunError> {
    use std::os::unix::fs::MetadataExt;
    let m = fs::metadata(path).map_err(io(path))?;
    Ok((m.dev(), m.ino()))
}

/// Appends one line after the committed bytes, cutting off whatever a failed attempt left.
/// The file must still be the one the run wrote (`expected`, when given) — or another that
/// starts with exactly the bytes the run committed, a copy put back — and hold at least the
/// committed bytes: a file deleted, replaced by other content or cut short under the run is a
/// storage error, never a place to write (extending a fresh file to `committed` would fill it
/// with NUL bytes).
fn append(
    path: &Path,
    committed: u64,
    line: &str,
    expected: Option<RunsFile>,
    durable: bool,
) -> Result<(), RunError> {
    use std::io::Seek;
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
        Err(e) => return Err(io(path)(e)),
    };
    let meta = file.metadata().map_err(io(path))?;
    if meta.len() < committed {
        return Err(changed("was cut short"));
    }
    if let Some(runs) = expected
        && runs.identity != (meta.dev(), meta.ino())
    {
        let digest: [u8; 32] = prefix_digest(path, committed)
            .map_err(io(path))?
            .finalize()
            .into();
        if digest != runs.digest {
            return Err(changed(
                "was replaced by a file whose first bytes are not the committed generations",
            ));
        }
    }
    file.set_len(committed).map_err(io(path))?;
    file.seek(std::io::SeekFrom::End(0)).map_err(io(path))?;
    file.write_all(line.as_bytes()).map_err(io(path))?;
    if durable {
        file.sync_all().map_err(io(path))?;
    }
    Ok(())
}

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
        .map_err(io(&path))?;
    let file = fs::File::open(&path).map_err(io(&path))?;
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
    fs::write(&path, who).map_err(io(&path))?;
    Ok(file)
}
