//! End to end, watching a running master: `kinevo stats --json --watch` follows it generation
//! by generation, and its `/metrics` endpoint, scraped mid-run, carries every series with
//! plausible values.
//!
//! Real `kinevo master` and `kinevo worker` processes on loopback, running a small experiment
//! (short trials, few generations) so the suite fits in minutes on 2 cores.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::path::PathBuf;
use std::process::{Child, Stdio};
use std::time::Duration;

use support::{
    Processes, json_lines, kinevo, master_addr, start_master, start_worker, wait_exit, wait_until,
    write_experiment,
};

#[test]
fn stats_json_follows_a_running_master_with_the_generation_advancing() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path());
    let run_dir = dir.path().join("run");
    let mut master = start_master(Some(&file), &run_dir, "127.0.0.1:0", false);
    let addr = master_addr(&run_dir);
    let once = kinevo()
        .args(["stats", "--json", "--master", &format!("http://{addr}")])
        .output()
        .unwrap();
    assert!(
        once.status.success(),
        "{}",
        String::from_utf8_lossy(&once.stderr)
    );
    let status = &json_lines(&once.stdout)[0];
    assert_eq!(status["run"], "e2e");
    assert_eq!(status["state"], "running");

    let watcher = kinevo()
        .args([
            "stats",
            "--json",
            "--watch",
            "--master",
            &format!("http://{addr}"),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let _workers = Processes(vec![start_worker(&addr)]);
    let out = watcher.wait_with_output().unwrap();
    assert!(out.status.success(), "the watch ends with the run");
    let generations: Vec<u64> = json_lines(&out.stdout)
        .iter()
        .map(|l| l["generation"].as_u64().unwrap())
        .collect();
    assert_eq!(generations, (0..6).collect::<Vec<_>>());
    assert!(wait_exit(&mut master, Duration::from_secs(60)).success());
}

/// `GET /metrics` over a plain socket: the exporter speaks HTTP/1.1 and closes on request.
fn scrape(addr: &str) -> Option<String> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(
        s,
        "GET /metrics HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut response = String::new();
    s.read_to_string(&mut response).ok()?;
    let (head, body) = response.split_once("\r\n\r\n")?;
    head.starts_with("HTTP/1.1 200").then(|| body.to_owned())
}

/// The value of an unlabelled series (or the first sample whose name and labels start so).
fn sample(text: &str, series: &str) -> Option<f64> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find(|l| {
            l.split(' ')
                .next()
                .is_some_and(|name| name == series || name.starts_with(&format!("{series}{{")))
        })?
        .rsplit(' ')
        .next()?
        .parse()
        .ok()
}

/// A `kinevo master` serving `/metrics` on a free port, and that port: the port is found by
/// binding and closing it, so another process may take it before the master binds it; the master
/// then exits saying so, and a new port (and run directory) is tried. Its log goes to a file
/// (returned last), so that any other early exit or a stall fails the test with the master's own
/// words.
fn start_master_with_metrics(
    dir: &std::path::Path,
    file: &std::path::Path,
) -> (Child, String, PathBuf, PathBuf) {
    for attempt in 0..3 {
        let run_dir = dir.join(format!("run-{attempt}"));
        let log_path = dir.join(format!("master-{attempt}.log"));
        let metrics = {
            let probe = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            probe.local_addr().unwrap().to_string()
        };
        let mut master = kinevo()
            .args([
                "master",
                "--listen",
                "127.0.0.1:0",
                "--linger-secs",
                "5",
                "--metrics",
                &metrics,
                "--experiment",
            ])
            .arg(file)
            .arg("--run-dir")
            .arg(&run_dir)
            .stderr(std::fs::File::create(&log_path).unwrap())
            .spawn()
            .unwrap();
        let up = wait_until(Duration::from_secs(60), || {
            if let Some(status) = master.try_wait().unwrap() {
                return Some(Err(status));
            }
            scrape(&metrics).map(|_| Ok(()))
        });
        match up {
            Ok(()) => return (master, metrics, run_dir, log_path),
            Err(status) => {
                let log = std::fs::read_to_string(&log_path).unwrap_or_default();
                assert!(
                    log.contains("--metrics"),
                    "the master exited ({status}) before serving /metrics:\n{log}"
                );
            }
        }
    }
    panic!("three free ports were taken before the master could bind them");
}

#[test]
fn the_metrics_endpoint_scraped_during_a_run_carries_every_series_with_plausible_values() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path());
    let (mut master, metrics, run_dir, log) = start_master_with_metrics(dir.path(), &file);
    let addr = master_addr(&run_dir);
    let _workers = Processes(vec![start_worker(&addr)]);
    // Mid-run: a few generations in, not yet finished.
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    let text = loop {
        let last = scrape(&metrics);
        if let Some(t) = last
            .as_ref()
            .filter(|t| sample(t, "kinevo_generation").is_some_and(|g| g >= 2.0))
        {
            break t.clone();
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no generation 2 within 120 s; last scrape:\n{last:?}\nthe master's log:\n{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    for series in [
        "kinevo_evaluations_total",
        "kinevo_trials_total",
        "kinevo_jobs_leased_total",
        "kinevo_reports_total",
        "kinevo_generation",
        "kinevo_generations",
        "kinevo_connected_workers",
        "kinevo_best_fitness",
        "kinevo_mean_fitness",
        "kinevo_evaluation_seconds_bucket",
        "kinevo_evaluation_seconds_count",
    ] {
        assert!(sample(&text, series).is_some(), "no {series} in\n{text}");
    }
    let value = |s| sample(&text, s).unwrap();
    // 6 candidates a generation (3 parents + 3 children), at least 2 generations done.
    assert!(value("kinevo_evaluations_total") >= 12.0, "{text}");
    assert!(value("kinevo_jobs_leased_total") >= value("kinevo_evaluations_total"));
    assert!(value("kinevo_trials_total") >= 2.0 * value("kinevo_evaluations_total"));
    assert_eq!(value("kinevo_generations"), 6.0);
    assert_eq!(value("kinevo_connected_workers"), 1.0);
    let (best, mean) = (value("kinevo_best_fitness"), value("kinevo_mean_fitness"));
    assert!(
        (0.0..=1.0).contains(&mean) && mean <= best && best <= 1.0,
        "best {best}, mean {mean}"
    );
    assert!(value("kinevo_evaluation_seconds_count") >= 12.0);
    assert!(
        text.contains("kinevo_reports_total{outcome=\"accepted\"}"),
        "{text}"
    );
    assert!(
        text.contains("# TYPE kinevo_evaluation_seconds histogram"),
        "{text}"
    );
    assert!(wait_exit(&mut master, Duration::from_secs(120)).success());
}
