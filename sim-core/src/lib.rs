//! Everything that happens inside one trial of kinevo, synchronous and deterministic.
//!
//! Today this crate holds the plain-data half that every other crate shares: the experiment
//! schema ([`experiment`]), the fitness component list ([`components`]), the network shape
//! derived from an experiment ([`network`]), how trial placements are seeded ([`placement`])
//! and the teaching file format ([`teaching`]). None of these modules touch the physics engine,
//! so the master can size genotypes and check formulas without linking a simulator.
//!
//! sim-core knows nothing of tokio, gRPC or protobuf.

pub mod components;
pub mod demonstration;
pub mod experiment;
pub mod fitness;
pub mod kinematics;
pub mod network;
pub mod placement;
pub mod scene;
pub mod sensors;
pub mod teaching;
pub mod training;
pub mod trial;

pub use components::{Component, FitnessComponents};
pub use experiment::{Experiment, ExperimentError};
pub use network::NetworkShape;
