//! A run in one process: a master on a loopback port and its workers as tasks beside it — what
//! `kinevo run` is, and each seed of `kinevo sweep` — and what is printed when one ends.

use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use kinevo_master::history::GenerationRecord;
use kinevo_master::run_dir::{fitness_plot_path, stored_experiment};
use kinevo_master::{Run, RunningMaster};
use kinevo_sim::Component;

use super::start::{ServiceArgs, save_on_stop};
use super::terminate;
use crate::figures::draw_history;
use crate::output::say;

/// How a local run ended.
pub enum Ended {
    /// Every generation ran; the whole history.
    Finished { history: Vec<GenerationRecord> },
    /// A signal stopped it; a checkpoint was written (`code` says whether that worked).
    Stopped {
        signal: &'static str,
        generations: usize,
        code: ExitCode,
    },
}

/// Runs `run` to its end with `workers` worker threads on loopback, or until SIGINT/SIGTERM.
pub async fn run_locally(run: Run, workers: usize, service: &ServiceArgs) -> anyhow::Result<Ended> {
    let dir = run.run_dir().to_owned();
    let name = run.experiment().name.clone();
    let generations = run.experiment().evolution.generations;
    let master = RunningMaster::start(run, "127.0.0.1:0".parse().expect("a valid address"))
        .await
        .context("cannot open a loopback port for the local master")?;
    service.serve_metrics(&master.handle)?;
    tracing::info!(
        "{name}: {generations} generations, {workers} workers, run directory {}",
        dir.display()
    );

    let (stop_tx, _) = tokio::sync::broadcast::channel::<()>(1);
    let mut handles = Vec::new();
    for i in 0..workers {
        let config = kinevo_worker::WorkerConfig {
            master: master.url(),
            threads: 1,
            batch: 1,
            worker_id: format!("local-{i}"),
            give_up_after: Some(Duration::from_secs(30)),
            security: Default::default(),
            build: super::BUILD.to_owned(),
        };
        let mut stop = stop_tx.subscribe();
        handles.push(tokio::spawn(kinevo_worker::run_worker(
            config,
            async move {
                let _ = stop.recv().await;
            },
        )));
    }
    let progress = tokio::spawn(report_progress(master.handle.clone(), generations));
    let interrupted = tokio::select! {
        () = master.handle.finished() => None,
        signal = terminate() => Some(signal),
    };
    let _ = stop_tx.send(());
    for h in handles {
        match h.await {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => tracing::warn!("a worker stopped: {e}"),
            Err(e) => tracing::warn!("a worker task failed: {e}"),
        }
    }
    progress.abort();
    let _ = progress.await;
    let saved = interrupted.map(|signal| (signal, save_on_stop(&master.handle)));
    let history: Vec<GenerationRecord> = master
        .handle
        .lock()
        .history()
        .iter()
        .map(|r| (**r).clone())
        .collect();
    master.stop().await.context("gRPC server failed")?;
    Ok(match saved {
        Some((signal, code)) => Ended::Stopped {
            signal,
            generations: history.len(),
            code,
        },
        None => Ended::Finished { history },
    })
}

/// Outside a run's own stop handling (after it, or before the next seed of a sweep): a signal
/// ends the process at once, as it would before any handler was installed, instead of being
/// swallowed by the handler an earlier run left behind. `why` says what state that leaves.
/// Dropping the guard ends the watch.
pub fn stop_on_signal(why: String) -> AbortOnDrop {
    AbortOnDrop(tokio::spawn(async move {
        let signal = terminate().await;
        eprintln!("{signal}: stopping ({why})");
        std::process::exit(if signal == "SIGINT" { 130 } else { 143 });
    }))
}

pub struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// The last generation, its best individual and the fitness plot of a finished run.
pub fn summarise(name: &str, dir: &Path, history: &[GenerationRecord]) {
    let Some(last) = history.last() else { return };
    say!(
        "{name}: {} generations, best fitness {:.4} (mean {:.4})",
        history.len(),
        last.best_fitness,
        last.mean_fitness
    );
    if let Some((candidate, best)) = last.best_candidate() {
        // demo_dist only when the formula uses it: otherwise the workers did not measure it.
        let used = stored_experiment(dir)
            .ok()
            .and_then(|e| kinevo_master::run::check_experiment(&e).ok())
            .map(|f| f.components())
            .unwrap_or_default();
        let shown = |name: &str| {
            Component::from_name(name).is_none_or(|c| c.measured_in_trial() || used.contains(&c))
        };
        let means: Vec<String> = last
            .component_names
            .iter()
            .enumerate()
            .filter(|(_, c)| shown(c))
            .map(|(k, c)| format!("{c} {:.3}", best.mean_component(k)))
            .collect();
        // With lifetime fitness the best is the one selection ranked first, or with `best` or
        // `parent_fitness = "lower_bound"` the highest bound, which need not be the one with
        // the generation's best fitness: say what it was ranked by.
        let ranked = match (best.lifetime_fitness, best.lower_bound) {
            (Some(f), Some(b)) => {
                format!(", lifetime fitness {f:.4}, lower bound {b:.4} (what it was picked by)")
            }
            (Some(f), None) => format!(", lifetime fitness {f:.4}"),
            _ => String::new(),
        };
        say!(
            "best individual: generation {}, candidate {candidate} (id {}){ranked}",
            last.generation,
            best.id
        );
        say!("  mean components: {}", means.join(", "));
        say!(
            "  replay it with:  kinevo replay --run-dir {} --individual best",
            dir.display()
        );
    }
    let plot = fitness_plot_path(dir);
    match draw_history(history, &plot) {
        Ok(()) => say!("fitness plot: {}", plot.display()),
        Err(e) => tracing::warn!("{e:#}"),
    }
}

/// A finished generation's simulated evaluations per second: its twins cost nothing.
fn evaluations_per_second(record: &GenerationRecord, wall_time_s: f64) -> f64 {
    record.simulated() as f64 / wall_time_s.max(1e-9)
}

/// Progress: a bar on a terminal, and one log line per finished generation (for SLURM and
/// Kubernetes logs, where indicatif draws nothing).
async fn report_progress(handle: kinevo_master::MasterHandle, generations: u32) {
    use std::io::IsTerminal;
    let mut finished = handle.subscribe();
    let started = std::time::Instant::now();
    let mut first: Option<u32> = None;
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(u64::from(generations));
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} gen {pos}/{len} {msg} ETA {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    while let Ok(s) = finished.recv().await {
        if let Some(bar) = &bar {
            let r = &s.record;
            bar.set_position(u64::from(r.generation + 1));
            bar.set_message(format!(
                "best {:.3} mean {:.3} | {} trials | {:.1} eval/s",
                r.best_fitness,
                r.mean_fitness,
                r.trials_per_individual,
                evaluations_per_second(r, s.wall_time_s)
            ));
            continue;
        }
        let r = &s.record;
        let first = *first.get_or_insert(r.generation);
        let done = r.generation + 1 - first;
        let per_generation = started.elapsed().as_secs_f64() / f64::from(done);
        let left = f64::from(generations.saturating_sub(r.generation + 1)) * per_generation;
        let evaluations = evaluations_per_second(r, s.wall_time_s);
        tracing::info!(
            "generation {}/{generations}: best {:.4} mean {:.4} worst {:.4} | {} trials | {:.1} evaluations/s | ETA {:.0} s",
            r.generation + 1,
            r.best_fitness,
            r.mean_fitness,
            r.worst_fitness,
            r.trials_per_individual,
            evaluations,
            left
        );
    }
}
