//! The defaults that serde fills in for fields an experiment file leaves out.

use super::{Init, Mode, MutationKind};

pub fn dagger_rollouts() -> u32 {
    20
}
pub fn dagger_label_every() -> u32 {
    4
}
pub fn dagger_iterations() -> usize {
    30
}
/// Fresh placements each DAgger round is scored on: the count before `score_placements`
/// existed, so that every earlier experiment keeps its rounds.
pub const DAGGER_SCORE_PLACEMENTS: u32 = 20;
pub fn dagger_push() -> f64 {
    1.0
}
pub fn seed() -> u64 {
    1
}
pub fn grasp_success_distance() -> f64 {
    0.08
}
pub fn move_starts() -> super::MoveStart {
    super::MoveStart::TableOn
}
pub fn lift_height() -> f64 {
    0.01
}
pub fn kinesthetic_hidden() -> usize {
    8
}
pub fn genetic_hidden() -> usize {
    8
}
pub fn mode() -> Mode {
    Mode::Combined
}
pub fn init() -> Init {
    Init::Random
}
pub fn parents() -> usize {
    20
}
pub fn generations() -> u32 {
    100
}
pub fn mutation() -> MutationKind {
    MutationKind::Bitflip
}
pub fn mixed_bitflip_probability() -> f64 {
    0.5
}
pub fn bitflip_initial() -> f64 {
    0.5
}
pub fn bitflip_decay() -> f64 {
    0.99
}
pub fn bitflip_floor() -> f64 {
    0.025
}
pub fn teacher_force() -> f64 {
    4.0
}
pub fn image_gain() -> u32 {
    1
}
pub fn is_image_gain(gain: &u32) -> bool {
    *gain == image_gain()
}
pub fn alternate_watch() -> u32 {
    8
}
pub fn alternate_demonstrations() -> u32 {
    4
}
pub fn alternate_iterations() -> usize {
    20
}
pub fn lm_iterations() -> usize {
    100
}
pub fn lm_tolerance() -> f64 {
    1e-4
}
pub fn small_step() -> u8 {
    10
}
pub fn small_rate() -> f64 {
    1.0
}
pub fn is_small_rate(rate: &f64) -> bool {
    *rate == small_rate()
}
pub fn trials_initial() -> u32 {
    4
}
pub fn trials_increment() -> u32 {
    4
}
pub fn trials_thresholds() -> Vec<f64> {
    vec![0.5, 0.6, 0.7]
}
pub fn adam_epochs() -> usize {
    1000
}
pub fn adam_round_epochs() -> usize {
    100
}
pub fn adam_batch() -> usize {
    8
}
pub fn adam_learning_rate() -> f64 {
    1e-2
}
