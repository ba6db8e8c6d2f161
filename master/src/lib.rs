//! The kinevo evolution master: it holds the population, the trial-count schedule and the
//! elitist selection, hands jobs to workers over gRPC and keeps the run on disk. It never steps
//! physics: workers return raw fitness components and the master combines them.
//!
//! Where things are: genotypes and the gene → weight map in [`genotype`]; [`mutation`];
//! [`selection`]; the trial [`schedule`]; the fitness [`formula`]; the generation loop in
//! [`evolution`]; leases in [`jobs`]; files in [`history`] and [`checkpoint`]; everything tied
//! together in [`run`]; the network face in [`service`]; Prometheus series in [`telemetry`].

pub mod checkpoint;
pub mod error;
pub mod evolution;
pub mod formula;
pub mod genotype;
pub mod history;
pub mod jobs;
pub mod launch;
pub mod liveness;
pub mod mutation;
pub mod run;
pub mod run_dir;
pub mod schedule;
pub mod selection;
pub mod service;
pub mod telemetry;
pub mod views;
pub mod work;

pub use error::RunError;
pub use launch::{RunningMaster, Start, no_teaching, open_run, serve_metrics};
pub use run::{Run, RunOptions};
pub use service::{MasterHandle, ServiceConfig, TlsIdentity, serve};
