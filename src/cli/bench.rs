//! `kinevo bench`: throughput figures, measured here rather than in timed tests.

use std::process::ExitCode;

use anyhow::Context;
use kinevo_master::service_bench::{ServiceBench, measure};

use crate::output::say;

#[derive(Debug, clap::Subcommand)]
pub enum BenchCommand {
    /// Lease → report throughput of a master on loopback with many concurrent worker
    /// connections. The clients report synthetic components (no physics): this measures the
    /// service, not the simulation.
    Service(ServiceArgs),
    /// Simulation speed on one thread: µs per control step and ms per trial for reach, grasp and
    /// move, each with random networks, as `key=value` lines.
    Sim(SimArgs),
}

#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// Trials per task.
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Tasks to measure.
    #[arg(long, value_delimiter = ',', default_value = "reach,grasp,move")]
    pub tasks: Vec<String>,
    /// Also count the instructions per step: the same trials run again under valgrind's
    /// callgrind (about 50× slower), which counts what the CPU executes — a figure that does not
    /// move with the clock or the load, and compares across machines. Needs valgrind.
    #[arg(long)]
    pub count: bool,
}

#[derive(Debug, clap::Args)]
pub struct ServiceArgs {
    /// Concurrent worker connections, each doing lease → report in a loop.
    #[arg(long, default_value_t = 64)]
    pub clients: usize,
    /// Jobs to complete in all (rounded up to whole generations).
    #[arg(long, default_value_t = 40_000)]
    pub jobs: usize,
    /// Trials per job.
    #[arg(long, default_value_t = 4)]
    pub trials: u32,
    /// Jobs each client asks for in one lease and reports in one call (1: one job per call).
    #[arg(long, default_value_t = 1)]
    pub batch: u32,
    /// Do not hedge stragglers' jobs.
    #[arg(long)]
    pub no_hedging: bool,
}

pub async fn bench(command: BenchCommand) -> anyhow::Result<ExitCode> {
    match command {
        BenchCommand::Service(args) => service(args).await,
        BenchCommand::Sim(args) => tokio::task::spawn_blocking(move || sim(args))
            .await
            .context("the simulation benchmark panicked")?,
    }
}

fn sim(args: SimArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.trials > 0, "--trials must be at least 1");
    for task in &args.tasks {
        anyhow::ensure!(
            ["reach", "grasp", "move"].contains(&task.as_str()),
            "unknown task {task:?}: choose from reach, grasp, move"
        );
    }
    if args.count {
        // Before any trial runs: a missing valgrind should not cost the timed trials first.
        valgrind_present()?;
    }
    for task in &args.tasks {
        let speed = kinevo_sim::speed::measure(task, args.trials)?;
        for why in &speed.failures {
            eprintln!("task={task}: a trial failed: {why}");
        }
        let counted = if args.count {
            let count = count_instructions(task, args.trials)?;
            anyhow::ensure!(
                count.steps == speed.steps,
                "under callgrind the {task} trials simulated {} steps, not {}: the count is \
                 not of the same work",
                count.steps,
                speed.steps
            );
            format!(" instructions_per_step={}", count.per_step())
        } else {
            String::new()
        };
        say!(
            "task={task} trials={} steps={} us_per_step={:.1} ms_per_trial={:.2} failed={}{counted}",
            speed.trials,
            speed.steps,
            speed.us_per_step(),
            speed.ms_per_trial(),
            speed.failures.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// What callgrind counted in the trials of one task.
#[derive(Debug)]
struct InstructionCount {
    instructions: u64,
    steps: u64,
}

impl InstructionCount {
    fn per_step(&self) -> u64 {
        self.instructions / self.steps.max(1)
    }
}

/// `kinevo bench sim --count`: this binary runs the same `trials` trials of `task` again under
/// callgrind, collecting only inside the trial loop ([`kinevo_sim::speed::COUNTED_FUNCTION`]):
/// the process's start-up, the runtime and the report are not counted. Every instruction of the
/// loop is: network, sensors, physics, scoring, and each trial's scene build.
fn count_instructions(task: &str, trials: usize) -> anyhow::Result<InstructionCount> {
    let exe = std::env::current_exe().context("cannot find this program's own path")?;
    let dir = tempfile::tempdir().context("cannot make a temporary folder for callgrind")?;
    let profile = dir.path().join("callgrind.out");
    let out = std::process::Command::new("valgrind")
        .arg("--tool=callgrind")
        // valgrind's own report stays out of stderr, which then holds only kinevo's.
        .arg("--quiet")
        .arg(format!("--callgrind-out-file={}", profile.display()))
        .arg("--collect-atstart=no")
        .arg(format!(
            "--toggle-collect={}",
            kinevo_sim::speed::COUNTED_FUNCTION
        ))
        .arg(&exe)
        .args(["bench", "sim", "--tasks", task, "--trials"])
        .arg(trials.to_string())
        // The counted run logs nothing: what it would log is not what is being measured.
        .env_remove("RUST_LOG")
        .output()
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => missing_valgrind(),
            _ => anyhow::Error::new(e).context("cannot start valgrind"),
        })?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let why = stderr
            .lines()
            .rev()
            .find_map(|l| l.strip_prefix("error: "))
            .or_else(|| stderr.lines().rev().find(|l| !l.trim().is_empty()))
            .unwrap_or("no message");
        anyhow::bail!(
            "callgrind's run of the {task} trials failed ({}): {why}",
            out.status
        );
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let steps = stdout
        .split_whitespace()
        .find_map(|field| field.strip_prefix("steps="))
        .and_then(|n| n.parse().ok())
        .with_context(|| {
            format!(
                "callgrind's run of the {task} trials printed no steps= figure: {:?}",
                stdout.lines().next().unwrap_or("")
            )
        })?;
    let text = std::fs::read_to_string(&profile)
        .context("callgrind wrote no profile of the counted run")?;
    let instructions = callgrind_total(&text)
        .context("callgrind's profile of the counted run has no totals line")?;
    anyhow::ensure!(
        instructions > 0,
        "callgrind counted no instruction in {}: is this binary stripped of its symbols?",
        kinevo_sim::speed::COUNTED_FUNCTION
    );
    Ok(InstructionCount {
        instructions,
        steps,
    })
}

fn missing_valgrind() -> anyhow::Error {
    anyhow::anyhow!(
        "--count runs the trials under valgrind's callgrind, and valgrind is not installed: \
         install it (Debian: apt-get install valgrind) or leave out --count"
    )
}

/// Whether `valgrind` can be started at all.
fn valgrind_present() -> anyhow::Result<()> {
    match std::process::Command::new("valgrind")
        .arg("--version")
        .output()
    {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(missing_valgrind()),
        Err(e) => Err(anyhow::Error::new(e).context("cannot start valgrind")),
    }
}

/// The event total of a callgrind profile (its one event, `Ir`: instructions executed).
fn callgrind_total(profile: &str) -> Option<u64> {
    profile.lines().find_map(|line| {
        let rest = line
            .strip_prefix("totals:")
            .or_else(|| line.strip_prefix("summary:"))?;
        rest.split_whitespace().next()?.parse().ok()
    })
}

async fn service(args: ServiceArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        args.clients > 0 && args.jobs > 0 && args.trials > 0 && args.batch > 0,
        "--clients, --jobs, --trials and --batch must be at least 1"
    );
    let bench = ServiceBench {
        clients: args.clients,
        jobs: args.jobs,
        trials: args.trials,
        batch: args.batch,
        hedging: !args.no_hedging,
    };
    let dir = tempfile::tempdir().context("cannot make a temporary run directory")?;
    let t = measure(&bench, dir.path(), |line| eprintln!("{line}"))
        .await
        .map_err(|e| anyhow::anyhow!(e))?;
    say!("clients             {}", args.clients);
    say!("jobs per lease      {}", args.batch);
    say!(
        "jobs reported       {} (expected {})",
        t.jobs_reported,
        t.expected_jobs
    );
    say!(
        "second copies       {} (hedged stragglers; the first result counted)",
        t.second_copies
    );
    say!("generations         {}", t.generations);
    say!(
        "jobs in history     {}, each once with all {} trials: {}",
        t.jobs_in_history,
        args.trials,
        if t.history_whole { "yes" } else { "NO" }
    );
    say!("wall time           {:.2} s", t.wall_time.as_secs_f64());
    say!("jobs/s              {:.0}", t.jobs_per_second());
    say!(
        "lease latency p50   {:.3} ms",
        t.lease_latency_p50.as_secs_f64() * 1e3
    );
    say!(
        "lease latency p99   {:.3} ms",
        t.lease_latency_p99.as_secs_f64() * 1e3
    );
    Ok(if t.complete() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_total_of_a_callgrind_profile_is_its_totals_line() {
        let profile = "version: 1\ncreator: callgrind-3.19.0\nevents: Ir\nfn=(1) main\n5 12\n\
                       totals: 707882000\n";
        assert_eq!(callgrind_total(profile), Some(707_882_000));
        assert_eq!(callgrind_total("events: Ir\nsummary: 42\n"), Some(42));
        assert_eq!(callgrind_total("events: Ir\nfn=(1) main\n"), None);
    }
}
