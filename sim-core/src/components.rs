//! The fitness components a worker measures in every trial (docs/fitness.md#components, thesis
//! §4.6–4.7).
//!
//! This is the one list of component names: the worker fills it, the formula parser checks
//! names against it, the history stores values in its order and the plots label with it.

use serde::{Deserialize, Serialize};

/// One raw fitness component; the master combines them with the experiment's formula.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Component {
    /// `exp(-4·|b - p|²)`: how close the palm ended to the ball.
    Dist,
    /// `min(1, sqrt(p_c / 10))`, p_c the steps in which the palm touches the ball.
    Touch,
    /// Mean finger extension over the steps before the first palm touch.
    OpenFar,
    /// Mean finger closure over the steps from the one where p_c reaches 5.
    CloseNear,
    /// Grasp quality: fingertips on the ball, weighted by how centred the ball sits.
    Grasp,
    /// 1 when the ball is still held above the table after the table was switched off.
    GraspSucc,
    /// `exp(-4·|c - b|)`: how close the ball came to the move goal `c` (`scene.move_goal`).
    Move,
    /// Eq. 4.9's mean normal contact force of the robot on every object, `F̄/(F̄ + 100 N)`.
    Force,
    /// `exp(-k·MSE)` of the individual's outputs against the taught network's on the teaching
    /// inputs (thesis ch. 5; [`crate::demo_distance`]): 1 while evolution keeps to what was
    /// taught. The same in every trial of an individual; 0 in pure mode, where nothing was taught.
    DemoDist,
}

impl Component {
    /// Every component, in the order used on the wire, in the history and in checkpoints.
    pub const ALL: [Component; 9] = [
        Component::Dist,
        Component::Touch,
        Component::OpenFar,
        Component::CloseNear,
        Component::Grasp,
        Component::GraspSucc,
        Component::Move,
        Component::Force,
        Component::DemoDist,
    ];

    /// Number of components.
    pub const COUNT: usize = Self::ALL.len();

    /// The name used in fitness formulas and files.
    pub const fn name(self) -> &'static str {
        match self {
            Component::Dist => "dist",
            Component::Touch => "touch",
            Component::OpenFar => "open_far",
            Component::CloseNear => "close_near",
            Component::Grasp => "grasp",
            Component::GraspSucc => "grasp_succ",
            Component::Move => "move",
            Component::Force => "force",
            Component::DemoDist => "demo_dist",
        }
    }

    /// Position in [`Component::ALL`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The component with this formula name, if any.
    pub fn from_name(name: &str) -> Option<Component> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The largest value a trial can give any component: every one lies in [0, 1] (the thesis,
    /// §4.6.1: "the image of all the components is [0, 1]"). The master refuses a report outside.
    pub const MAX: f64 = 1.0;

    /// Whether `value` is one a trial can give (finite and within [0, [`Component::MAX`]]).
    pub fn admits(self, value: f64) -> bool {
        // Means of values in [0, 1] can round a hair past 1.
        const SLACK: f64 = 1e-9;
        value.is_finite() && (0.0..=Self::MAX + SLACK).contains(&value)
    }

    /// Whether a trial measures this component on its own. `demo_dist` depends on the genotype
    /// only and is measured by the worker beside the trials, when the formula uses it.
    pub const fn measured_in_trial(self) -> bool {
        !matches!(self, Component::DemoDist)
    }

    /// All names, in order.
    pub fn names() -> Vec<&'static str> {
        Self::ALL.iter().map(|c| c.name()).collect()
    }
}

impl std::fmt::Display for Component {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The values of every component for one trial, indexed by [`Component`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FitnessComponents(pub [f64; Component::COUNT]);

impl FitnessComponents {
    /// The value of one component.
    pub fn get(&self, c: Component) -> f64 {
        self.0[c.index()]
    }

    /// Sets the value of one component.
    pub fn set(&mut self, c: Component, value: f64) {
        self.0[c.index()] = value;
    }

    /// The values in [`Component::ALL`] order.
    pub fn as_slice(&self) -> &[f64] {
        &self.0
    }

    /// Builds from values in [`Component::ALL`] order; `None` if the length is wrong.
    pub fn from_slice(values: &[f64]) -> Option<Self> {
        <[f64; Component::COUNT]>::try_from(values).ok().map(Self)
    }

    /// Builds from values a file stored in [`Component::ALL`] order, written by this build or by
    /// an older one that measured fewer components (new ones are only ever appended): the missing
    /// ones read 0. `None` if there are more values than components.
    pub fn from_stored(values: &[f64]) -> Option<Self> {
        let mut c = Self::default();
        c.0.get_mut(..values.len())?.copy_from_slice(values);
        Some(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_indices_follow_order() {
        for (i, c) in Component::ALL.into_iter().enumerate() {
            assert_eq!(c.index(), i);
            assert_eq!(Component::from_name(c.name()), Some(c));
        }
        assert_eq!(Component::from_name("openFar"), None);
    }

    #[test]
    fn from_slice_rejects_wrong_length() {
        assert!(FitnessComponents::from_slice(&[0.0; 7]).is_none());
        let c = FitnessComponents::from_slice(&[1., 2., 3., 4., 5., 6., 7., 8., 9.]).unwrap();
        assert_eq!(c.get(Component::Move), 7.0);
    }

    #[test]
    fn stored_values_of_an_older_build_read_the_new_components_as_zero() {
        // Runs made before demo_dist existed stored 8 values.
        let old = [1., 2., 3., 4., 5., 6., 7., 8.];
        let c = FitnessComponents::from_stored(&old).unwrap();
        assert_eq!(c.get(Component::Force), 8.0);
        assert_eq!(c.get(Component::DemoDist), 0.0);
        assert!(FitnessComponents::from_stored(&[0.0; Component::COUNT + 1]).is_none());
    }
}
