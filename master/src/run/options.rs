//! How a run is operated: settings that change nothing of its results.

use std::time::Duration;

use super::Teacher;

/// Operational settings of a run: they change nothing of its results.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// How long a worker may hold a job before it goes back to the queue.
    pub lease: Duration,
    /// Checkpoints kept in `checkpoints/`.
    pub keep_checkpoints: usize,
    /// Whether an idle worker is given a second copy of a straggler's job at the end of a
    /// generation (the first result wins; the second is compared with it bit for bit).
    pub hedging: bool,
    /// Runs the teaching phases of an alternating experiment (`[evolution] alternate`).
    pub teacher: Option<Teacher>,
    /// The build running the run, as `kinevo --version` names it: recorded in the run directory
    /// (`builds.txt`), and a resume by another build is refused unless `allow_mixed_builds`.
    /// `None` records and checks nothing.
    pub build: Option<String>,
    /// Resume a run last run by another build, with a warning, instead of refusing it.
    pub allow_mixed_builds: bool,
}

/// How long a worker may hold a job by default (`kinevo master --lease-secs`): a grasp job of 16
/// trials takes about 6 s on one core, so 2 minutes leaves room for a slow or busy machine.
pub const DEFAULT_LEASE: Duration = Duration::from_secs(120);

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            lease: DEFAULT_LEASE,
            keep_checkpoints: 3,
            hedging: true,
            teacher: None,
            build: None,
            allow_mixed_builds: false,
        }
    }
}
