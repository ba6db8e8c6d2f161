//! The `kinevo.v1` protocol: the `WorkQueue` service that workers call and the `Monitor`
//! service that users call, generated from `kinevo/v1/*.proto` by tonic and prost.
//!
//! Besides the wire types, [`auth`]: the shared token, as both sides present and check it.
//! Converting wire types to domain types is the master's and the worker's business.

pub mod auth;

/// The response metadata key naming which of the master's refusals a status is, where a
/// worker must act on it (the message is for people and may change).
pub const ERROR_KIND_KEY: &str = "kinevo-error";
/// `ERROR_KIND_KEY`'s value when the worker holds another experiment than the master runs: it
/// fetches the experiment again (`GetExperiment`).
pub const STALE_EXPERIMENT: &str = "stale-experiment";
/// `ERROR_KIND_KEY`'s value when the worker runs another build than the master insists on: its
/// results could differ in the last bit, so it stops.
pub const OTHER_BUILD: &str = "other-build";

/// The generated `kinevo.v1` package.
#[allow(missing_debug_implementations, clippy::all)]
pub mod v1 {
    tonic::include_proto!("kinevo.v1");
}

/// The encoded file descriptor set of `kinevo.v1`, for gRPC server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("kinevo_descriptor");
