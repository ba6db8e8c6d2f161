//! Everything that happens inside one trial of kinevo, synchronous and deterministic.
//!
//! The experiment schema ([`experiment`]), the fitness component list ([`components`]) and how
//! each is measured ([`fitness`]), the network and its shape ([`network`]), how trial
//! placements are seeded ([`placement`]), the simulated scene in rapier3d ([`scene`],
//! [`kinematics`], [`sensors`]), one trial ([`trial`]), and kinesthetic teaching: the teacher's
//! demonstrations ([`demonstration`]), Levenberg–Marquardt ([`training`]) and the teaching file
//! ([`teaching`]); the chapter-5 extensions: teaching phases between generations
//! ([`reteaching`]) and the distance to the taught network ([`demo_distance`]). The master uses
//! the plain-data half (schema, components, shape, placements) and never steps the physics.
//!
//! sim-core knows nothing of tokio, gRPC or protobuf.

pub mod batch;
pub mod components;
pub mod dagger;
pub mod demo_distance;
pub mod demonstration;
pub mod experiment;
pub mod fitness;
pub mod float;
pub mod kinematics;
pub mod network;
pub mod phase;
pub mod placement;
pub mod reteaching;
pub mod scene;
pub mod sensors;
pub mod speed;
pub mod teaching;
pub mod training;
pub mod trial;

pub use components::{Component, FitnessComponents};
pub use experiment::{Experiment, ExperimentError};
pub use network::NetworkShape;
