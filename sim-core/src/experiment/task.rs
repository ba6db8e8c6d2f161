//! `[task]`: which of the thesis' tasks a trial runs, its length and table windows.

use serde::{Deserialize, Serialize};

use super::defaults;

/// Which of the thesis' tasks a trial runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskKind {
    /// Bring the palm to the ball (thesis §4.5).
    Reach,
    /// Reach, close the fingers and hold the ball when the table vanishes (§4.6).
    Grasp,
    /// Grasp, carry the ball to the move goal (`scene.move_goal`) and lay it down (§4.7).
    Move,
}

/// Trial timing; every `None` takes the default of its task, filled in by [`Experiment::resolve`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    pub kind: TaskKind,
    /// Control steps (0.01 s each) per trial. Default: reach 300, grasp 320, move 370.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<u32>,
    /// Grasp: the table is off for this many final steps to test the hold. Default 20.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table_off_steps: Option<u32>,
    /// Move: the step at which the table goes off. Default 200.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table_off_at: Option<u32>,
    /// Move: the step at which the table comes back. Default 220.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table_on_at: Option<u32>,
    /// `grasp_succ` needs the ball within this distance of the palm, in metres. Default 0.08.
    #[serde(default = "defaults::grasp_success_distance")]
    pub grasp_success_distance: f64,
    /// Move: when `grasp` stops accumulating and `move` starts integrating. `table_on` (default,
    /// eq. 4.12 as revised in §4.7.3): `grasp` until the table goes off, `move` from its return;
    /// `lift` (eq. 4.13, §4.7.4): both switch at the first step the ball is lifted.
    #[serde(default = "defaults::move_starts")]
    pub move_starts: MoveStart,
    /// `move_starts = "lift"`: the ball counts as lifted once its centre is this far above its
    /// resting height, in metres (the thesis' "certain – very small – amount"). Default 0.01.
    #[serde(default = "defaults::lift_height")]
    pub lift_height: f64,
}

/// When the move task stops rewarding the grasp and starts rewarding the ball's way to the goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MoveStart {
    /// At the table windows: `grasp` until the table goes off, `move` from its return.
    TableOn,
    /// At the first step the ball is lifted above its resting height (eq. 4.13).
    Lift,
}

/// What a task brings where an experiment leaves it unsaid (thesis §4.4–§4.7): the one table
/// of task defaults, read by the trial, by [`Experiment::resolve`] and by teaching.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TaskDefaults {
    /// Control steps per trial (and per demonstration).
    pub steps: u32,
    /// Grasp: the table is off for this many final steps to test the hold.
    pub table_off_steps: Option<u32>,
    /// Move: the step at which the table goes off, and the one at which it comes back.
    pub table_off_between: Option<(u32, u32)>,
    /// Demonstrations of kinesthetic teaching.
    pub demonstrations: u32,
    /// Anticipation τ of teaching.
    pub anticipation: u32,
}

impl TaskKind {
    /// This task's defaults.
    pub const fn defaults(self) -> TaskDefaults {
        match self {
            TaskKind::Reach => TaskDefaults {
                steps: 300,
                table_off_steps: None,
                table_off_between: None,
                demonstrations: 4,
                anticipation: 50,
            },
            TaskKind::Grasp => TaskDefaults {
                steps: 320,
                table_off_steps: Some(20),
                table_off_between: None,
                demonstrations: 10,
                anticipation: 50,
            },
            TaskKind::Move => TaskDefaults {
                steps: 370,
                table_off_steps: None,
                table_off_between: Some((200, 220)),
                demonstrations: 16,
                anticipation: 40,
            },
        }
    }
}

impl TaskConfig {
    /// Control steps per trial.
    pub fn steps(&self) -> u32 {
        self.steps.unwrap_or(self.kind.defaults().steps)
    }

    /// The table-off window of a run of `steps` control steps, `(off_at, on_at)`: the table goes
    /// off before step `off_at` and comes back before step `on_at`. Reach: never off. Grasp: off
    /// for the last `table_off_steps`, never back. Move: `table_off_at` and `table_on_at`.
    pub fn table_window(&self, steps: u32) -> (u32, u32) {
        match self.kind {
            TaskKind::Reach => (steps, steps),
            TaskKind::Grasp => (
                steps
                    - self
                        .table_off_steps
                        .or(self.kind.defaults().table_off_steps)
                        .unwrap_or(0)
                        .min(steps),
                steps,
            ),
            TaskKind::Move => {
                let (off, on) = self
                    .kind
                    .defaults()
                    .table_off_between
                    .unwrap_or((steps, steps));
                (
                    self.table_off_at.unwrap_or(off),
                    self.table_on_at.unwrap_or(on),
                )
            }
        }
    }
}
