//! `kinevo stats`: ask a running master how the run goes.

use crate::output::say;
use std::process::ExitCode;

use anyhow::Context;
use kinevo_proto::v1::{self as pb, monitor_client::MonitorClient};

#[derive(Debug, clap::Args)]
pub struct StatsArgs {
    /// The master, e.g. http://head-node:50051.
    #[arg(long, env = "KINEVO_MASTER", default_value = "http://127.0.0.1:50051")]
    pub master: String,
    /// Follow the run: one line per generation as it finishes, until the run ends.
    #[arg(long)]
    pub watch: bool,
    /// One JSON object per line, for scripts.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub security: super::security::ClientArgs,
}

pub async fn run(args: StatsArgs) -> anyhow::Result<ExitCode> {
    let security = args.security.security()?;
    let channel = security
        .endpoint(&args.master)?
        .connect()
        .await
        .with_context(|| format!("cannot reach the master at {}", args.master))?;
    let mut client = MonitorClient::with_interceptor(channel, security.interceptor());
    let refused = |s: tonic::Status| {
        anyhow::anyhow!("the master at {} refused: {}", args.master, s.message())
    };
    let status = client
        .get_status(pb::GetStatusRequest {})
        .await
        .map_err(refused)?
        .into_inner();
    if !args.watch {
        print_status(&status, args.json);
        return Ok(ExitCode::SUCCESS);
    }
    if !args.json {
        print_status(&status, false);
        say!(
            "{:>10} {:>7} {:>10} {:>10} {:>10} {:>9}",
            "generation",
            "trials",
            "best",
            "mean",
            "worst",
            "wall s"
        );
    }
    let mut stream = client
        .watch_generations(pb::WatchGenerationsRequest { from: 0 })
        .await
        .map_err(refused)?
        .into_inner();
    while let Some(record) = stream.message().await? {
        if args.json {
            let means: serde_json::Map<String, serde_json::Value> = record
                .component_means
                .iter()
                .map(|c| (c.name.clone(), c.mean.into()))
                .collect();
            let line = serde_json::json!({
                "generation": record.generation,
                "trials_per_individual": record.trials_per_individual,
                "best_fitness": record.best_fitness,
                "mean_fitness": record.mean_fitness,
                "worst_fitness": record.worst_fitness,
                "component_means": means,
                "mutation_rate": record.mutation_rate,
                "wall_time_s": record.wall_time_s,
                "failed_trials": record.failed_trials,
            });
            say!("{line}");
        } else {
            say!(
                "{:>10} {:>7} {:>10.4} {:>10.4} {:>10.4} {:>9.1}",
                record.generation,
                record.trials_per_individual,
                record.best_fitness,
                record.mean_fitness,
                record.worst_fitness,
                record.wall_time_s
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn print_status(s: &pb::GetStatusResponse, json: bool) {
    let state = if s.state == pb::RunState::Finished as i32 {
        "finished"
    } else {
        "running"
    };
    if json {
        let line = serde_json::json!({
            "run": s.run_name,
            "experiment_hash": s.experiment_hash,
            "state": state,
            "generation": s.generation,
            "generations": s.generations,
            "trials_per_individual": s.trials_per_individual,
            "best_fitness": s.best_fitness,
            "mean_fitness": s.mean_fitness,
            "worst_fitness": s.worst_fitness,
            "evaluations_per_second": s.evaluations_per_second,
            "connected_workers": s.connected_workers,
            "jobs": { "done": s.jobs_done, "leased": s.jobs_leased, "waiting": s.jobs_waiting },
            "storage_error": (!s.storage_error.is_empty()).then_some(&s.storage_error),
        });
        say!("{line}");
        return;
    }
    let f = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.4}"));
    say!("run            {} ({state})", s.run_name);
    say!("experiment     {}", s.experiment_hash);
    say!("generation     {} of {}", s.generation, s.generations);
    say!("trials         {} per individual", s.trials_per_individual);
    say!(
        "fitness        best {}  mean {}  worst {}",
        f(s.best_fitness),
        f(s.mean_fitness),
        f(s.worst_fitness)
    );
    say!(
        "throughput     {:.1} evaluations/s, {} workers",
        s.evaluations_per_second,
        s.connected_workers
    );
    say!(
        "jobs           {} done, {} leased, {} waiting",
        s.jobs_done,
        s.jobs_leased,
        s.jobs_waiting
    );
    if !s.storage_error.is_empty() {
        say!("STORAGE        {}", s.storage_error);
    }
}
