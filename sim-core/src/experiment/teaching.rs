//! `[fitness]` and `[teaching]`: how a trial is scored, and kinesthetic teaching with its
//! DAgger rounds.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::defaults;
use super::task::{TaskConfig, TaskKind};

/// How the master scores a trial from its components.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitnessConfig {
    /// An arithmetic expression over component names, as written in the thesis, e.g.
    /// `0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ`.
    pub formula: String,
}

/// Kinesthetic teaching (docs/algorithm.md#kinesthetic-teaching): the demonstrations and the
/// Levenberg–Marquardt fit. Every `None` takes its task's default (reach 4 × 300 steps, τ 50; grasp
/// 10 × 320, τ 50; move 16 × 370, τ 40).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeachingConfig {
    /// The teaching file written by `kinevo teach`, relative to the experiment file. A combined
    /// run without one is taught first and keeps the result in its run directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// Demonstration trials.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub demonstrations: Option<u32>,
    /// Steps per demonstration. Default: the task's `steps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<u32>,
    /// Anticipation τ: inputs at t are mapped to the posture at t + τ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anticipation: Option<u32>,
    /// The teacher's push on the palm, newtons (`k` of `f = k·(b − p)/|b − p|`). Default 4.
    #[serde(default = "defaults::teacher_force")]
    pub force: f64,
    /// Add `[0, 1, 0]·sin(π t / 40)` to the push (thesis eq. 4.1), for varied trajectories.
    #[serde(default)]
    pub wave: bool,
    /// Levenberg–Marquardt stops after this many iterations ... Default 100: a cap, not the
    /// usual stop — the grasp fit reaches the tolerance in 40–80 (the thesis' Fig. 4.9 runs its
    /// fit to convergence too).
    #[serde(default = "defaults::lm_iterations")]
    pub max_iterations: usize,
    /// ... or once the mean squared error is below this. Default 1e-4.
    #[serde(default = "defaults::lm_tolerance")]
    pub tolerance: f64,
    /// Rounds of teacher labels on the network's own states after the first fit (DAgger; not in
    /// the thesis): see [`DaggerConfig`]. Absent: the thesis' teaching, demonstrations only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dagger: Option<DaggerConfig>,
    /// How the kinesthetic weights are fitted: `"levenberg-marquardt"` (the thesis, default) or
    /// `"adam"` (not in the thesis; settings in `[teaching.adam]`). LM's cost grows with the
    /// square of the weights, so a kinesthetic group much wider than the thesis' 8 units is fitted
    /// by Adam.
    #[serde(default, skip_serializing_if = "Fitter::is_thesis")]
    pub fitter: Fitter,
    /// `[teaching.adam]`: the first-order fit's settings, used with `fitter = "adam"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adam: Option<AdamConfig>,
}

/// `[teaching] fitter`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fitter {
    /// Levenberg–Marquardt with the analytic Jacobian (thesis §2.3.4).
    #[default]
    LevenbergMarquardt,
    /// Mini-batch Adam (Kingma & Ba, ICLR 2015).
    Adam,
}

impl Fitter {
    fn is_thesis(&self) -> bool {
        *self == Fitter::LevenbergMarquardt
    }
}

/// `[teaching.adam]`: mini-batch Adam with a cosine-decayed step size
/// ([`crate::training::adam`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdamConfig {
    /// Passes over the demonstrations' pairs in the first fit.
    #[serde(default = "defaults::adam_epochs")]
    pub epochs: usize,
    /// Passes over all pairs so far in each DAgger round's re-fit.
    #[serde(default = "defaults::adam_round_epochs")]
    pub round_epochs: usize,
    /// Pairs per gradient step.
    #[serde(default = "defaults::adam_batch")]
    pub batch: usize,
    /// The first step size; it falls along a cosine to a hundredth of this by the fit's end.
    #[serde(default = "defaults::adam_learning_rate")]
    pub learning_rate: f64,
    /// How the outputs' squared errors are weighted in the loss (not in the thesis when
    /// `"spread"`; see [`OutputWeights`]). Default `"equal"`. Left out of the canonical text when
    /// equal, so the content hash of every experiment without it is what it was before it
    /// existed.
    #[serde(default, skip_serializing_if = "OutputWeights::is_equal")]
    pub output_weights: OutputWeights,
}

/// `[teaching.adam] output_weights`: the weight of each output's squared error in the fit's loss.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputWeights {
    /// Every output alike: the thesis' least squares, as Levenberg–Marquardt fits it.
    #[default]
    Equal,
    /// Each output's squared error divided by its labels' variance over the pairs fitted (its
    /// spread at least 1 % of the output's range), the weights scaled to a mean of 1: the fit
    /// as if every output's targets were standardised, as its inputs are. The finger command's
    /// labels jump between open and closed (variance about 0.24) while an arm joint's move a few
    /// per cent of its range (variances 10⁻³–10⁻²), so with equal weights the finger's misses at
    /// its switches are most of the loss (on a taught move network's fresh labels, 2·10⁻² against
    /// about 10⁻⁴ per arm joint) and the shared hidden units are spent on them, not on the
    /// centimetre of palm position that loses the ball.
    Spread,
}

impl OutputWeights {
    fn is_equal(&self) -> bool {
        *self == OutputWeights::Equal
    }
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            epochs: defaults::adam_epochs(),
            round_epochs: defaults::adam_round_epochs(),
            batch: defaults::adam_batch(),
            learning_rate: defaults::adam_learning_rate(),
            output_weights: OutputWeights::Equal,
        }
    }
}

/// `[teaching.dagger]`: the taught network drives the robot on fresh placements, and at the
/// states it reaches the teacher is asked what it would do — a copy of the world is taken there,
/// the teacher takes the arm in the copy and pushes it for τ steps from where it is, and the
/// posture it reaches is the label of the network's inputs in that state (Ross, Gordon & Bagnell
/// 2011, "DAgger"). The labels of every round join the demonstrations and Levenberg–Marquardt
/// re-fits the kinesthetic weights from those in force. The demonstrations show the teacher's
/// states only; the network, a few millimetres off, leaves them in closed loop and has never seen
/// a label where it goes (covariate shift): DAgger labels exactly those states, with the
/// teacher's answer, never the network's own motion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaggerConfig {
    /// Rounds of rollouts, labels and re-fit (1 to 20).
    pub rounds: u32,
    /// Rollouts of the network per round, each on a fresh placement of its own seed stream.
    #[serde(default = "defaults::dagger_rollouts")]
    pub rollouts: u32,
    /// A state is labelled every this many steps of a rollout (the teacher runs τ steps for each).
    #[serde(default = "defaults::dagger_label_every")]
    pub label_every: u32,
    /// Levenberg–Marquardt iterations per round's re-fit.
    #[serde(default = "defaults::dagger_iterations")]
    pub iterations: usize,
    /// Steps the teacher pushes the arm in the copy of the world before its posture is read as
    /// the label. Default: the teaching's anticipation τ, the thesis' label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon: Option<u32>,
    /// Label the demonstrations' own states with this teacher too, in place of the thesis'
    /// pairs (the posture τ steps on), so that the fit hears one teacher. Default false.
    #[serde(default)]
    pub relabel_demonstrations: bool,
    /// The teacher's push while labelling, as a multiple of `teaching.force`. Default 1.
    #[serde(default = "defaults::dagger_push")]
    pub push: f64,
    /// Steps ahead of the labelled state at which the teacher's finger command is read (0: the
    /// command it gives at once; at most τ, which is the thesis' label). The fingers close in
    /// about 10 steps, so a finger label τ = 50 steps ahead closes the hand before the palm is on
    /// the ball.
    /// Default: 10, or the horizon when it is shorter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finger_anticipation: Option<u32>,
    /// Which round's network teaching keeps (not in DAgger's paper, which keeps the last or the
    /// best on validation): `"last"` (default), or `"best"` — the round whose network held the
    /// ball on most of the `score_placements` fresh placements it is scored on after each re-fit
    /// (then the highest mean `grasp`, then the
    /// later round), as robomimic reports the best checkpoint by rollouts. Those placements are a
    /// seed stream of their own, apart from the held-out ones `kinevo evaluate` scores on. The
    /// rounds' rollouts use each round's latest network either way.
    #[serde(default, skip_serializing_if = "DaggerKeep::is_last")]
    pub keep: DaggerKeep,
    /// Fresh placements each round's re-fitted network is scored on, the score `keep = "best"`
    /// chooses by. Default 20, the count before this option existed; on 20 a round's held count
    /// is ±2 balls of chance, and the best of 16 such rounds is as often a lucky one as a good
    /// one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score_placements: Option<u32>,
    /// The teacher's labels of the grip's states (the rollouts', and the demonstrations' with
    /// `relabel_demonstrations`) enter the fit this many times (default 1). A grip's state:
    /// before the table goes, the ball still on it (no more than 1 cm above its resting height)
    /// and the palm within 3 cm of its surface — the approach's last centimetres, the
    /// closing and the first pull. A taught network's error is about 1 % of each joint's range
    /// everywhere, which near the ball is as large as the move the label asks for; there the
    /// grip is made or lost (EXPERIMENTS.md, "kinevo's move").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grip_weight: Option<u32>,
    /// Noise in the rollouts (not in DAgger's paper; DART's, Laskey et al., CoRL 2017, where it
    /// is put into the demonstrator's actions): each of the network's 9 arm outputs is moved by a
    /// uniform offset in [−a, a] of its joint's range, drawn anew every `horizon` steps from the
    /// rollout's own seed, so the arm drifts as a network a centimetre off does and the teacher
    /// labels the states around the network's path, not only those on it. The labels are the
    /// teacher's as ever; the rounds' scores and every trial of evolution run without noise.
    /// Absent (default): no noise. A taught network's error is about 1 % of each joint's range
    /// (EXPERIMENTS.md, "kinevo's move"), and one evolutionary step of that size costs it two
    /// thirds of its balls: it has never been shown how to come back. In (0, 0.2].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rollout_noise: Option<f64>,
}

/// `[teaching.dagger] keep`: which round's network teaching ends with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DaggerKeep {
    /// The last round's, as DAgger runs.
    #[default]
    Last,
    /// The round whose network did best in closed loop after its re-fit.
    Best,
}

impl DaggerKeep {
    fn is_last(&self) -> bool {
        *self == DaggerKeep::Last
    }
}

impl Default for TeachingConfig {
    fn default() -> Self {
        TeachingConfig {
            file: None,
            demonstrations: None,
            steps: None,
            anticipation: None,
            force: defaults::teacher_force(),
            wave: false,
            max_iterations: defaults::lm_iterations(),
            tolerance: defaults::lm_tolerance(),
            dagger: None,
            fitter: Fitter::LevenbergMarquardt,
            adam: None,
        }
    }
}

impl DaggerConfig {
    /// Steps the teacher runs in the copy: `horizon`, by default the teaching's anticipation τ.
    pub fn horizon(&self, teaching: &TeachingConfig, kind: TaskKind) -> u32 {
        self.horizon.unwrap_or_else(|| teaching.anticipation(kind))
    }

    /// Steps on at which the teacher's finger command is read: by default 10, at most the horizon.
    pub fn finger_anticipation(&self, horizon: u32) -> u32 {
        self.finger_anticipation.unwrap_or(10).min(horizon)
    }

    /// Times a grip state's label enters the fit (`grip_weight` or its default, 1).
    pub fn grip_weight(&self) -> u32 {
        self.grip_weight.unwrap_or(1)
    }

    /// Fresh placements each round is scored on (`score_placements` or its default).
    pub fn score_placements(&self) -> u32 {
        self.score_placements
            .unwrap_or(defaults::DAGGER_SCORE_PLACEMENTS)
    }
}

impl TeachingConfig {
    pub fn demonstrations(&self, kind: TaskKind) -> u32 {
        self.demonstrations
            .unwrap_or(kind.defaults().demonstrations)
    }

    /// Steps per demonstration: by default those of a trial of the task.
    pub fn steps(&self, task: &TaskConfig) -> u32 {
        self.steps.unwrap_or_else(|| task.steps())
    }

    pub fn anticipation(&self, kind: TaskKind) -> u32 {
        self.anticipation.unwrap_or(kind.defaults().anticipation)
    }
}
