//! The handle every service and caller holds on a served run: the run behind its lock, and the
//! channels that tell watchers of finished generations, of the run's end, of new work and of
//! the server going down.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use tokio::sync::{broadcast, oneshot, watch};

use crate::run::Run;
use crate::views::GenerationSummary;

/// A cheap, clonable handle to the run, shared by every handler.
#[derive(Clone, Debug)]
pub struct MasterHandle {
    shared: Arc<Shared>,
}

#[derive(Debug)]
struct Shared {
    run: Mutex<Run>,
    generations: broadcast::Sender<GenerationSummary>,
    finished: watch::Sender<bool>,
    /// Set when the server is stopping: open streams end so shutdown does not wait on them.
    closing: watch::Sender<bool>,
    /// Bumped whenever jobs may have become available (a new generation, jobs of a lost worker
    /// back in the queue): a lease call that found nothing waits on it rather than sending its
    /// worker to sleep.
    work: watch::Sender<u64>,
    /// Never sent: dropped with the last handle, after `run` (fields drop in order), so its
    /// receiver learns that the run, and with it the run directory's lock, is let go.
    _released: oneshot::Sender<()>,
}

impl MasterHandle {
    pub fn new(run: Run) -> Self {
        Self::with_release_signal(run).0
    }

    /// [`MasterHandle::new`], with a receiver that resolves once the last clone of the handle
    /// is dropped and the run with it: a stopping server waits on it, so that the run
    /// directory is unlocked (and can be resumed) by the time `stop` returns.
    pub(crate) fn with_release_signal(run: Run) -> (Self, oneshot::Receiver<()>) {
        let finished = watch::Sender::new(run.is_finished());
        let (released, on_release) = oneshot::channel();
        let handle = MasterHandle {
            shared: Arc::new(Shared {
                run: Mutex::new(run),
                generations: broadcast::Sender::new(64),
                finished,
                closing: watch::Sender::new(false),
                work: watch::Sender::new(0),
                _released: released,
            }),
        };
        (handle, on_release)
    }

    /// Locks the run. Callers keep the guard for a plain synchronous call and drop it before
    /// any `.await`.
    pub fn lock(&self) -> MutexGuard<'_, Run> {
        match self.shared.run.lock() {
            Ok(run) => run,
            Err(poisoned) => {
                // A call panicked while it held the run: a bug, logged here once per panic. The
                // master then goes on serving the run as that call left it, rather than refusing
                // every later call (which would stop the run and lose the work in flight): the
                // run's state is still consistent, as every mutation is committed last. The
                // poison is cleared, so that a later panic is logged again.
                tracing::error!(
                    "a call panicked while holding the run; the master goes on with the run as \
                     that call left it"
                );
                self.shared.run.clear_poison();
                poisoned.into_inner()
            }
        }
    }

    /// Announces a generation a report finished to `WatchGenerations` and, when it was the
    /// last, that the run is over.
    pub(crate) fn announce(&self, finished: Option<GenerationSummary>) {
        if let Some(summary) = finished {
            self.more_work();
            // No subscribers is fine: nobody is watching.
            let _ = self.shared.generations.send(summary);
            if self.lock().is_finished() {
                self.shared.finished.send_replace(true);
            }
        }
    }

    /// Wakes the lease calls waiting for work.
    pub(crate) fn more_work(&self) {
        self.shared.work.send_modify(|n| *n = n.wrapping_add(1));
    }

    /// Changes when work may have become available since this call (see [`Self::more_work`]).
    pub(crate) fn work_watch(&self) -> watch::Receiver<u64> {
        self.shared.work.subscribe()
    }

    /// Finished generations from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<GenerationSummary> {
        self.shared.generations.subscribe()
    }

    /// Resolves once every generation of the run is finished.
    pub async fn finished(&self) {
        let mut rx = self.shared.finished.subscribe();
        // The sender lives in `self`, so this cannot fail while we wait.
        let _ = rx.wait_for(|done| *done).await;
    }

    /// Asks open streams to end: the server is going down.
    pub fn close(&self) {
        self.shared.closing.send_replace(true);
    }

    /// Resolves when the run has finished or the server is going down: nothing more to stream.
    pub async fn done_streaming(&self) {
        let mut closing = self.shared.closing.subscribe();
        tokio::select! {
            () = self.finished() => {}
            _ = closing.wait_for(|c| *c) => {}
        }
    }

    /// The clock every call of a worker or watcher is judged by: the runtime's, so a test can
    /// pause and advance it (`tokio::time::advance`) instead of sleeping past a lease.
    pub(crate) fn now() -> Instant {
        tokio::time::Instant::now().into_std()
    }
}
