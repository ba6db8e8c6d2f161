//! Alternating teaching and evolution (`[evolution] alternate`): between two generations the run
//! hands a teaching phase to its [`Teacher`] on a thread of its own, tells workers to wait while
//! it runs, then puts the re-fitted kinesthetic weights in force. The experiment's hash covers the
//! weights, so every worker still holding the old ones is refused at its next call and fetches
//! the experiment again; no job runs with the weights of another phase.
//!
//! The phase is recorded in the checkpoint (which stays the run's own by its first hash), in
//! `teaching-phases.jsonl` (the weights, for `kinevo replay` and `kinevo evaluate`) and in the
//! history line of the generation after it. A master stopped during a phase runs it again on
//! resume; phases are deterministic, so this gives the same weights.

use std::sync::Arc;
use std::thread::JoinHandle;

use kinevo_sim::Experiment;
use kinevo_sim::reteaching::Reteaching;

use super::{ExperimentDefinition, Run};
use crate::history::TeachingRecord;
use crate::run_dir::{TEACHING_PHASES_FILE, teaching_phases_path, teaching_phases_staging_path};

/// A teaching phase, asked of the simulation side (the binary gives sim-core's
/// `kinevo_sim::reteaching::reteach`): the master never simulates.
pub type TeachFn = dyn Fn(&TeachingRequest) -> Result<Reteaching, String> + Send + Sync;

/// Who runs a run's teaching phases.
#[derive(Clone)]
pub struct Teacher(pub Arc<TeachFn>);

impl std::fmt::Debug for Teacher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Teacher")
    }
}

/// Everything a teaching phase depends on.
#[derive(Clone, Debug)]
pub struct TeachingRequest {
    pub experiment: Experiment,
    /// The kinesthetic weights of the run's first teaching.
    pub initial: Vec<f64>,
    /// The phases so far, oldest first.
    pub earlier: Vec<Reteaching>,
    /// The phase comes before this generation.
    pub generation: u32,
    /// The individual to watch: the best of the generation before.
    pub genes: Vec<u8>,
}

/// A phase under way.
#[derive(Debug)]
pub(crate) struct TeachingInFlight {
    generation: u32,
    pub(crate) handle: JoinHandle<Result<Reteaching, String>>,
}

impl Run {
    /// Whether a teaching phase comes before generation `g`: every `alternate.every`
    /// generations, never before the first nor after the last.
    fn teaching_due(&self, g: u32) -> bool {
        let ev = &self.experiment().evolution;
        ev.alternate
            .as_ref()
            .is_some_and(|a| g > 0 && g.is_multiple_of(a.every) && g < ev.generations)
    }

    /// Starts the phase before the current generation when one is due and not done yet.
    pub(super) fn start_teaching_if_due(&mut self) {
        let g = self.generation();
        if !self.teaching_due(g)
            || self.teaching.is_some()
            || self.teaching_phases.iter().any(|p| p.generation == g)
        {
            return;
        }
        let Some(teacher) = self.options().teacher.clone() else {
            tracing::error!(
                "a teaching phase is due before generation {g}, but this master has no teacher; \
                 evolution goes on with the weights in force"
            );
            return;
        };
        let Some(watched) = self
            .history()
            .get(g as usize - 1)
            .and_then(|r| r.best_candidate().map(|(_, i)| i.genes.clone()))
            .and_then(|hex| hex::decode(hex).ok())
        else {
            return;
        };
        let request = TeachingRequest {
            experiment: self.experiment().clone(),
            initial: self.initial_kinesthetic().to_vec(),
            earlier: self.teaching_phases.clone(),
            generation: g,
            genes: watched,
        };
        tracing::info!("teaching phase before generation {g}: watching the best individual");
        let spawned = std::thread::Builder::new()
            .name("kinevo-teaching".into())
            .spawn(move || (teacher.0)(&request));
        match spawned {
            Ok(handle) => {
                self.teaching = Some(TeachingInFlight {
                    generation: g,
                    handle,
                })
            }
            Err(e) => tracing::error!("cannot start the teaching phase before generation {g}: {e}"),
        }
    }

    /// Whether a teaching phase is still running; one that has finished is put in force first.
    pub(super) fn teaching_under_way(&mut self) -> bool {
        match &self.teaching {
            None => return false,
            Some(t) if !t.handle.is_finished() => return true,
            Some(_) => {}
        }
        let t = self.teaching.take().expect("checked above");
        let g = t.generation;
        match t.handle.join() {
            Ok(Ok(phase)) => self.install(phase),
            Ok(Err(e)) => tracing::error!(
                "the teaching phase before generation {g} failed: {e}; evolution goes on with the \
                 weights in force"
            ),
            Err(_) => tracing::error!(
                "the teaching phase before generation {g} panicked; evolution goes on with the \
                 weights in force"
            ),
        }
        false
    }

    /// Puts a finished phase's weights in force and stores it.
    fn install(&mut self, phase: Reteaching) {
        tracing::info!(
            "teaching phase before generation {}: {} failed first ({}/{} watched trials held the \
             ball); {} of {} corrected demonstrations added; MSE {:.3e} -> {:.3e} on {} pairs",
            phase.generation,
            phase.subtask,
            phase.watched_held,
            phase.watched_trials,
            phase.demonstrations,
            phase.tried,
            phase.mse_before,
            phase.mse_after,
            phase.pairs
        );
        self.definition = ExperimentDefinition::of(
            self.experiment(),
            phase.kinesthetic_weights.clone(),
            self.formula(),
        );
        self.teaching_phases.push(phase);
        if let Err(e) = self.write_teaching_phases() {
            tracing::warn!("cannot write {TEACHING_PHASES_FILE}: {e}");
        }
        // Without this checkpoint a resume runs the phase again (to the same weights).
        if self.flush().is_ok()
            && let Err(e) = self.dir().checkpoints.write(&self.checkpoint())
        {
            tracing::warn!("cannot checkpoint after the teaching phase: {e}");
        }
    }

    /// Rewrites `teaching-phases.jsonl` from the phases the run holds (on resume this drops any
    /// written after the checkpoint it resumed from).
    pub(super) fn write_teaching_phases(&self) -> std::io::Result<()> {
        let path = teaching_phases_path(self.run_dir());
        if self.teaching_phases.is_empty() {
            return match std::fs::remove_file(&path) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
                _ => Ok(()),
            };
        }
        let mut text = String::new();
        for phase in &self.teaching_phases {
            text += &serde_json::to_string(phase).expect("teaching phases serialise");
            text.push('\n');
        }
        let temporary = teaching_phases_staging_path(self.run_dir());
        std::fs::write(&temporary, text)?;
        std::fs::rename(&temporary, &path)
    }

    /// The history's view of the phase before generation `g`, if one ran.
    pub(super) fn teaching_record(&self, g: u32) -> Option<TeachingRecord> {
        let phase = self.teaching_phases.iter().find(|p| p.generation == g)?;
        let watched_id = self
            .history()
            .get(g.checked_sub(1)? as usize)
            .and_then(|r| r.best_candidate().map(|(_, i)| i.id))
            .unwrap_or_default();
        Some(TeachingRecord {
            subtask: phase.subtask.name().to_owned(),
            watched_id,
            watched_trials: phase.watched_trials,
            watched_held: phase.watched_held,
            watched_means: phase.watched.clone(),
            demonstrations: phase.demonstrations,
            tried: phase.tried,
            pairs: phase.pairs,
            mse_before: phase.mse_before,
            mse_after: phase.mse_after,
        })
    }
}

/// The kinesthetic weights in force at `generation` of a run: those of the last teaching phase
/// at or before it in `teaching-phases.jsonl`, else `initial`. For replays and evaluations.
pub fn weights_at(
    run_dir: &std::path::Path,
    generation: u32,
    initial: Vec<f64>,
) -> Result<Vec<f64>, String> {
    let path = teaching_phases_path(run_dir);
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(initial),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let mut weights = initial;
    for (n, line) in text.lines().enumerate() {
        let phase: Reteaching = serde_json::from_str(line)
            .map_err(|e| format!("{} line {}: {e}", path.display(), n + 1))?;
        if phase.generation <= generation {
            weights = phase.kinesthetic_weights;
        }
    }
    Ok(weights)
}
