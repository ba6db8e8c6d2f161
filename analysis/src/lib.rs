//! Reading a finished (or running) kinevo run: what a researcher asks of a run directory after
//! the master wrote it. The CLI's `evaluate`, `replay` and `report` commands are thin wrappers
//! over these functions, and their `--json` outputs carry the same figures.
//!
//! - [`individual`]: name an individual of a run (the best, a candidate, the taught network, the
//!   zero network) and rebuild its network as the run used it.
//! - [`evaluation`]: score a network on held-out placements, mean ± sd of every component.
//! - [`sweep`]: the runs of one experiment over seeds, and the statistics a report tabulates
//!   (threshold generations, final best, held-out shares).
//! - [`replay`]: one trial of a recorded individual again, step by step, and its trajectory.
//! - [`rescore`]: a history scored again under another formula.
//!
//! Simulation itself is sim-core's ([`kinevo_sim::batch`] runs the trials); the run directory's
//! files are the master's ([`kinevo_master::run_dir`], [`kinevo_master::history`]).

pub mod evaluation;
pub mod individual;
pub mod replay;
pub mod rescore;
pub mod sweep;

pub use evaluation::{Evaluation, Spread, evaluate_run};
pub use individual::Pick;
