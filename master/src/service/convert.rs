//! protobuf ↔ domain conversions.

use kinevo_proto::v1 as pb;

use crate::run::{JobSpec, ReportedTrial};
use crate::views::{GenerationSummary, IndividualView, RunStatus};

pub(super) fn generation_record(s: &GenerationSummary) -> pb::GenerationRecord {
    let r = &s.record;
    pb::GenerationRecord {
        generation: r.generation,
        trials_per_individual: r.trials_per_individual,
        best_fitness: r.best_fitness,
        mean_fitness: r.mean_fitness,
        worst_fitness: r.worst_fitness,
        component_means: r
            .component_names
            .iter()
            .zip(&r.component_means)
            .map(|(name, &mean)| pb::ComponentMean {
                name: name.clone(),
                mean,
            })
            .collect(),
        mutation_rate: r.mutation_rate,
        wall_time_s: s.wall_time_s,
        failed_trials: r.failed_trials,
        teaching: r.teaching.as_ref().map(|t| pb::TeachingPhase {
            subtask: t.subtask.clone(),
            watched_id: t.watched_id,
            watched_trials: t.watched_trials,
            watched_held: t.watched_held,
            demonstrations: t.demonstrations,
            tried: t.tried,
            pairs: t.pairs as u64,
            mse_before: t.mse_before,
            mse_after: t.mse_after,
        }),
    }
}

pub(super) fn status(s: RunStatus) -> pb::GetStatusResponse {
    let state = if s.finished {
        pb::RunState::Finished
    } else {
        pb::RunState::Running
    };
    pb::GetStatusResponse {
        run_name: s.run_name,
        experiment_hash: s.experiment_hash,
        generation: s.generation,
        generations: s.generations,
        trials_per_individual: s.trials_per_individual,
        best_fitness: s.last.map(|l| l.best),
        mean_fitness: s.last.map(|l| l.mean),
        worst_fitness: s.last.map(|l| l.worst),
        evaluations_per_second: s.evaluations_per_second,
        connected_workers: s.connected_workers as u32,
        state: state as i32,
        jobs_done: s.jobs.done as u32,
        jobs_leased: s.jobs.leased as u32,
        jobs_waiting: s.jobs.waiting as u32,
        storage_error: s.storage_error.unwrap_or_default(),
        result_mismatches: s.result_mismatches,
    }
}

pub(super) fn individual(v: IndividualView) -> pb::Individual {
    pb::Individual {
        generation: v.generation,
        candidate: v.candidate,
        id: v.id,
        parent: v.parent,
        mutation: v.origin.to_owned(),
        weights: v.weights,
        genes: v.genes,
        fitness: v.fitness,
        lifetime_fitness: v.lifetime_fitness,
        lower_bound: v.lower_bound,
        component_names: kinevo_sim::Component::names()
            .iter()
            .map(|n| n.to_string())
            .collect(),
        trials: v
            .trials
            .into_iter()
            .enumerate()
            .map(|(i, t)| pb::TrialComponents {
                index: i as u32,
                components: t.components,
                failed: t.failed,
            })
            .collect(),
        selected: v.selected,
    }
}

pub(super) fn reported_trials(trials: Vec<pb::TrialResult>) -> Vec<ReportedTrial> {
    trials
        .into_iter()
        .map(|t| ReportedTrial {
            index: t.index,
            components: t.components,
            failure: t.failed.then(|| {
                if t.failure.is_empty() {
                    "failed".to_owned()
                } else {
                    t.failure
                }
            }),
        })
        .collect()
}

pub(super) fn job(job: JobSpec, experiment_hash: &str) -> pb::Job {
    pb::Job {
        job_id: job.job_id.0,
        experiment_hash: experiment_hash.to_owned(),
        generation: job.generation,
        candidate: job.candidate,
        genes: job.genes,
        trials: job
            .trials
            .iter()
            .map(|t| pb::Trial {
                index: t.index,
                placement_seed: t.placement_seed,
            })
            .collect(),
        lease_ms: job.lease.as_millis() as u64,
    }
}
