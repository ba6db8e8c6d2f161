//! The stateless kinevo worker: lease a job from the master, run its trials in parallel on
//! blocking threads with sim-core, report the raw fitness components, repeat. It keeps nothing
//! the master needs — only a cache of experiment definitions keyed by their hash — so a worker
//! can be killed, replaced or added at any time without changing a run's results.
//!
//! When the master is away (not started yet, restarting after a crash), the worker reconnects
//! with capped exponential backoff and says so at most once a minute.

// The worker's configuration, its summary, and why it stops with an error.
mod config;
// The session loop's decisions on the master's answers: reconnect, fetch again, carry on, stop.
mod decisions;
// The experiment as the worker runs it, and the cache of them by hash.
mod definition;
// Why the master cannot be reached, on one line, with the fix for a TLS set-up gone wrong.
mod hints;
// While the master is away: backoff, complaints, giving up.
mod reconnect;
// Renewing the leases of the jobs in hand while they run.
mod renewal;
// The session with the master: `run_worker`'s loop and its rounds.
mod session;
// The jobs' trials on the worker's threads, as trial results.
mod simulate;

pub use config::{WorkerConfig, WorkerError, WorkerSummary};
pub use session::{FINISH_GRACE, run_worker};
