//! The kinevo evolution master: it holds the population, the trial-count schedule and the
//! elitist selection, hands jobs to workers over gRPC and keeps the run on disk. It never steps
//! physics: workers return raw fitness components and the master combines them.
//!
//! Where things are:
//! - [`genotype`]: genotypes and the gene → weight map;
//! - [`mutation`]: the mutation operators, on evolved genes only;
//! - [`selection`]: the elitist selection of survivors;
//! - [`schedule`]: the trial-count schedule;
//! - [`formula`]: the fitness formula over the workers' components;
//! - [`evolution`]: the generation loop, without jobs, leases or files;
//! - [`job_board`]: one generation's jobs, their leases and who reported them;
//! - [`job_messages`]: the jobs a lease hands out and the trials a report brings back, checked;
//! - [`run`]: everything tied together: one run and its lease → report → commit transaction;
//! - [`liveness`]: who has called lately and how fast evaluations come back;
//! - [`views`]: what the run shows (its status, generations, individuals);
//! - [`history`]: the history lines of finished generations;
//! - [`checkpoint`]: checkpoint files and their store;
//! - [`run_dir`]: the run directory, every file name in it, and reading runs back;
//! - [`error`]: what can go wrong in a run;
//! - [`handle`]: [`MasterHandle`], the run behind its lock as the services share it;
//! - [`service`]: the network face, the gRPC services;
//! - [`launch`]: starting a master: opening the run, serving it and its metrics;
//! - [`service_bench`]: the service loaded by many synthetic workers (`kinevo bench service`);
//! - [`telemetry`]: the Prometheus series.

pub mod checkpoint;
pub mod error;
pub mod evolution;
pub mod formula;
pub mod genotype;
pub mod handle;
pub mod history;
pub mod job_board;
pub mod job_messages;
pub mod launch;
pub mod liveness;
pub mod mutation;
pub mod run;
pub mod run_dir;
pub mod schedule;
pub mod selection;
pub mod service;
pub mod service_bench;
pub mod telemetry;
pub mod views;

pub use error::RunError;
pub use handle::MasterHandle;
pub use launch::{RunningMaster, Start, no_teaching, open_metrics, open_run, serve_metrics};
pub use run::{Run, RunOptions};
pub use service::{ServiceConfig, TlsIdentity, serve};
