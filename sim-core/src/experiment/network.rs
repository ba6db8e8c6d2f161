//! `[network]`: the controller's size and the options on its inputs and outputs.

use serde::{Deserialize, Serialize};

use super::defaults;

/// Hidden-layer sizes; the inputs and outputs follow from the task ([`crate::NetworkShape`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    /// Hidden units fitted by kinesthetic teaching. Default 8 (thesis Fig. 4.4); unused in pure
    /// mode.
    #[serde(default = "defaults::kinesthetic_hidden")]
    pub kinesthetic_hidden: usize,
    /// Hidden units whose weights evolve. Default 8 (the pure experiment uses 14).
    #[serde(default = "defaults::genetic_hidden")]
    pub genetic_hidden: usize,
    /// Recurrent phase units (thesis ch. 5, Elman-style after Ito et al. 2006): this many extra
    /// outputs whose values at step t are fed back as extra inputs at t + 1, so the network can
    /// tell "before the grasp" from "after". Teaching supplies the demonstration's own phases as
    /// their targets and fed-back inputs (teacher forcing; [`crate::phase::phase_code`]).
    /// Default 0: the thesis' feed-forward network. Left out of the canonical text when 0, so
    /// the content hash of every experiment without them is what it was before they existed.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub phase_units: usize,
    /// Arm outputs as offsets (not in the thesis): absent, each arm output is the set-point as a
    /// posture in its joint's range (the thesis); with `r`, the set-point is the joint's encoder
    /// angle now plus `(y − 0.5)·2r` of the joint's range, and teaching's targets become the
    /// demonstrated change over τ steps. A posture output must reproduce the current posture
    /// from its 11 proprioceptive inputs to within millimetres of palm position before it can
    /// say where to go; an offset is 0.5 where the arm should stay, so the network's error is
    /// a share of the move instead of a share of the joint's range, and it cannot drift by
    /// copying the posture it reads (the "copycat" shortcut, Wen et al. 2020). Range (0, 1].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arm_offset: Option<f64>,
    /// An efference copy of the finger command as a 23rd input (not in the thesis): the closure
    /// the network (or the teacher) commanded in the step before. Without it, the end of closing
    /// and the start of lifting give nearly the same 22 inputs (no finger sensor; the same touch
    /// pattern), and the teacher's decisions that depend on whether the hand is closing — go on
    /// closing, or open it and centre the palm first — cannot be told apart from the inputs
    /// (thesis §4.7: "the discrimination of similar sensory inputs"). Default false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub finger_input: bool,
    /// A clock as one more input (not in the thesis): the trial's step over its length, 0 at
    /// the first step and nearly 1 at the last. The move task is timed — the table goes at step
    /// 200 and comes back at 220 — and a ball set down at the goal before the table is back
    /// rests in a loose grip and falls when it goes, so the same state asks for "hold it up"
    /// before step 220 and "set it down" after; nothing the robot senses tells the two apart.
    /// Default false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub clock_input: bool,
    /// How the 9 arm joints are scaled in the network's inputs and outputs (not in the thesis
    /// when `"demonstrated"`; see [`JointScale`]). Default `"range"`, the thesis' scaling.
    #[serde(default, skip_serializing_if = "JointScale::is_range")]
    pub joint_scale: JointScale,
    /// The gain on the two image inputs, the palm's offset from the ball in the image (not in
    /// the thesis when above 1): the network reads `0.5 + g·(x − 0.5)`, clamped to [0, 1]. At
    /// the thesis' scale a centimetre of palm offset at arm's length moves these inputs by about
    /// 0.01, the same as the 1–2 % error a fitted network makes on its outputs, so the one
    /// input that measures the grasp's error directly says almost nothing to the hidden units;
    /// with `g = 10` a centimetre is 0.1 and the inputs saturate beyond about 5 cm, where the
    /// direction is what matters. Default 1; 1 to 100.
    #[serde(
        default = "defaults::image_gain",
        skip_serializing_if = "defaults::is_image_gain"
    )]
    pub image_gain: u32,
}

/// `[network] joint_scale`: the interval of each arm joint that the network's proprioceptive
/// input and posture output span from 0 to 1.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointScale {
    /// The thesis: the joint's whole range.
    #[default]
    Range,
    /// Not in the thesis: the interval the teacher's demonstrations span, widened by a quarter
    /// of itself on each side (within the joint's range), set by teaching and kept with the
    /// taught weights ([`crate::network::demonstrated_joint_scale`]). A grasp uses 13–39 % of
    /// most joints' ranges, and a fitted network's error is a share of the interval its output
    /// spans: the taught networks miss their labels by 1.4–2.3 % of the joints' ranges, while
    /// the teacher used as a controller needs ≤ 0.5 % to hold the ball on 19 of 20 placements
    /// (EXPERIMENTS.md). Demonstration-range normalisation of observations and actions is what
    /// robomimic does for behaviour cloning (Mandlekar et al. 2021).
    Demonstrated,
}

impl JointScale {
    fn is_range(&self) -> bool {
        *self == JointScale::Range
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Default for NetworkConfig {
    fn default() -> Self {
        NetworkConfig {
            kinesthetic_hidden: defaults::kinesthetic_hidden(),
            genetic_hidden: defaults::genetic_hidden(),
            phase_units: 0,
            arm_offset: None,
            finger_input: false,
            clock_input: false,
            joint_scale: JointScale::Range,
            image_gain: defaults::image_gain(),
        }
    }
}
