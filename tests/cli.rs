//! The `kinevo` binary as a user meets it: real processes, real files, real ports on loopback.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn kinevo() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_kinevo"));
    // A user's mistake must read as one line even with backtraces switched on.
    c.env("RUST_BACKTRACE", "1").stdin(Stdio::null());
    c
}

const GOOD: &str = "name = \"cli\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"pure\"\nparents = 2\n\
                    generations = 2\n[fitness]\nformula = \"0.5*dist + 0.5*grasp\"\n";

fn master_with(experiment: &str) -> (Output, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, experiment).unwrap();
    let out = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    (out, dir)
}

fn assert_one_clear_line(out: &Output, mentions: &str) {
    assert!(!out.status.success(), "must fail");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line, got: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    assert!(
        lines[0].contains(mentions),
        "should mention {mentions:?}: {stderr}"
    );
    assert!(
        !stderr.contains("panicked") && !stderr.contains("backtrace"),
        "{stderr}"
    );
}

#[test]
fn a_bad_experiment_file_stops_the_master_with_one_clear_line() {
    let unknown_field = GOOD.replace("parents = 2", "parents = 2\npopulation = 40");
    let (out, dir) = master_with(&unknown_field);
    assert_one_clear_line(&out, "population");
    assert!(
        !dir.path().join("run/checkpoints").exists(),
        "nothing written for a bad file"
    );

    let bad_formula = GOOD.replace("0.5*grasp", "0.5*grsap");
    assert_one_clear_line(&master_with(&bad_formula).0, "grsap");

    let negative = GOOD.replace("[fitness]", "[evolution.trials]\ninitial = -4\n[fitness]");
    assert_one_clear_line(&master_with(&negative).0, "initial = -4");

    let zero = GOOD.replace("[fitness]", "[evolution.trials]\ninitial = 0\n[fitness]");
    assert_one_clear_line(&master_with(&zero).0, "evolution.trials.initial");
}

/// Neither a new run nor a resume: one line that names both ways, and a started run directory
/// is left as it is (it used to be resumed silently).
#[test]
fn a_master_given_no_experiment_and_no_resume_says_what_to_give() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let started = kinevo()
        .args(["run", "--workers", "1", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    assert!(started.status.success(), "{started:?}");
    let history = std::fs::read(dir.path().join("run/history.jsonl")).unwrap();
    for run_dir in [dir.path().join("empty"), dir.path().join("run")] {
        let out = kinevo()
            .args(["master", "--listen", "127.0.0.1:0", "--run-dir"])
            .arg(&run_dir)
            .output()
            .unwrap();
        assert_one_clear_line(
            &out,
            "give --experiment NAME|FILE for a new run, or --resume",
        );
    }
    assert_eq!(
        std::fs::read(dir.path().join("run/history.jsonl")).unwrap(),
        history
    );
}

/// A formula that is infinite or NaN where its components are 0 or 1 would put a non-finite
/// fitness in the history, which JSON cannot hold: refused before anything is written.
#[test]
fn a_formula_that_is_not_a_finite_number_is_refused_at_start() {
    for (formula, at) in [
        ("dist/(touch-touch)", "dist = 0, touch = 0"),
        ("1/0", "any components"),
        ("1e308*1e308*dist", "dist = 0"),
    ] {
        let (out, dir) = master_with(&GOOD.replace("0.5*dist + 0.5*grasp", formula));
        assert_one_clear_line(&out, at);
        assert!(
            !dir.path().join("run/history.jsonl").exists(),
            "{formula}: nothing written"
        );
    }
}

/// Task lengths are checked with the task's defaults filled in (its table window), so what the
/// master accepts every worker accepts too.
#[test]
fn a_task_too_short_for_its_table_window_is_refused_at_start() {
    let short_grasp = GOOD.replace("kind = \"grasp\"", "kind = \"grasp\"\nsteps = 5");
    assert_one_clear_line(&master_with(&short_grasp).0, "task.steps");
    let short_move = GOOD.replace("kind = \"grasp\"", "kind = \"move\"\nsteps = 100");
    assert_one_clear_line(&master_with(&short_move).0, "task.steps");
}

#[test]
fn a_missing_experiment_file_is_named() {
    let out = kinevo()
        .args([
            "master",
            "--experiment",
            "/nonexistent/e.toml",
            "--run-dir",
            "/tmp/kinevo-none",
        ])
        .output()
        .unwrap();
    assert_one_clear_line(&out, "/nonexistent/e.toml");
}

/// The lease is one figure: the library's default is the one both commands show and use.
#[test]
fn the_default_lease_is_the_same_for_the_library_kinevo_master_and_kinevo_run() {
    let lease = kinevo_master::run::DEFAULT_LEASE.as_secs();
    assert_eq!(lease, 120);
    assert_eq!(kinevo_master::RunOptions::default().lease.as_secs(), lease);
    for command in ["master", "run"] {
        let out = kinevo().args([command, "--help"]).output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout);
        let line = help
            .lines()
            .skip_while(|l| !l.contains("--lease-secs"))
            .take(3)
            .collect::<String>();
        assert!(
            line.contains(&format!("[default: {lease}]")),
            "kinevo {command} --help: {help}"
        );
    }
}

/// `/metrics` asks for no token even when the master does (README, "Metrics"): a scraper gets
/// the counters, and nothing else is served there.
#[test]
fn metrics_are_served_without_the_token_a_master_asks_workers_for() {
    use std::io::{Read, Write};
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let token = dir.path().join("token");
    std::fs::write(&token, "a-long-shared-secret-of-the-cluster\n").unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut master = kinevo()
        .args([
            "master",
            "--listen",
            "127.0.0.1:0",
            "--metrics",
            &format!("127.0.0.1:{port}"),
            "--token-file",
        ])
        .arg(&token)
        .arg("--experiment")
        .arg(&file)
        .arg("--run-dir")
        .arg(dir.path().join("run"))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_file(&dir.path().join("run/master.addr"));
    let get = |path: &str| {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            if let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", port)) {
                write!(
                    s,
                    "GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n"
                )
                .unwrap();
                let mut reply = String::new();
                let _ = s.read_to_string(&mut reply);
                // The endpoint may answer before the run's first figures are recorded.
                if reply.contains("kinevo_") || Instant::now() >= deadline {
                    return reply;
                }
            }
            assert!(
                Instant::now() < deadline,
                "no metrics endpoint on port {port}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    let reply = get("/metrics");
    let _ = master.kill();
    let _ = master.wait();
    assert!(reply.starts_with("HTTP/1.1 200"), "{reply}");
    assert!(reply.contains("kinevo_generation"), "{reply}");
    assert!(!reply.contains("a-long-shared-secret"), "{reply}");
}

fn wait_for_file(path: &Path) -> String {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Ok(text) = std::fs::read_to_string(path)
            && text.ends_with('\n')
        {
            return text.trim().to_owned();
        }
        assert!(
            Instant::now() < deadline,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn master_serves_until_sigterm_then_refuses_a_fresh_start_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let master = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let addr = wait_for_file(&run_dir.join("master.addr"));
    assert!(addr.starts_with("127.0.0.1:"), "{addr}");
    assert!(run_dir.join("experiment.toml").exists());
    assert!(run_dir.join("checkpoints/checkpoint-000000.kvck").exists());

    let kill = Command::new("kill")
        .args(["-TERM", &master.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = master.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "SIGTERM is a clean stop: {}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Starting again over the same run would lose it: refused, with the way out named.
    let again = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .output()
        .unwrap();
    assert_one_clear_line(&again, "--resume");

    // --resume without --experiment takes the run directory's own copy.
    std::fs::remove_file(run_dir.join("master.addr")).unwrap();
    let mut resumed = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--resume", "--run-dir"])
        .arg(&run_dir)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_file(&run_dir.join("master.addr"));
    Command::new("kill")
        .args(["-TERM", &resumed.id().to_string()])
        .status()
        .unwrap();
    let status = resumed.wait().unwrap();
    let mut log = String::new();
    std::io::Read::read_to_string(resumed.stderr.as_mut().unwrap(), &mut log).unwrap();
    assert!(status.success(), "{log}");
    assert!(log.contains("resuming at generation 0"), "{log}");
}

#[test]
fn teach_prints_the_thesis_jacobian_shapes_and_writes_a_teaching_file() {
    let dir = tempfile::tempdir().unwrap();
    for (preset, shape) in [
        ("reach-taught", "10800 × 265"),
        ("grasp-combined-small", "32000 × 274"),
    ] {
        let out_file = dir.path().join(format!("{preset}.json"));
        let out = kinevo()
            .args(["teach", "--evaluate", "0", "--experiment", preset, "--out"])
            .arg(&out_file)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{preset}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            stdout.contains(&format!("Jacobian {shape}")),
            "{preset}: {stdout}"
        );
        let file: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out_file).unwrap()).unwrap();
        let weights = file["kinesthetic_weights"].as_array().unwrap().len();
        assert_eq!(format!("{} × {weights}", file["jacobian_shape"][0]), shape);
        let mse: Vec<f64> = file["mse_per_iteration"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(
            mse.last().unwrap() < &(mse[0] / 10.0),
            "{preset}: LM lowered the error tenfold: {mse:?}"
        );
    }
}

/// `kinevo teach` says how the teacher fared and how the taught network does alone: one line
/// each with every component a trial measures, how many touched and how many held the ball.
#[test]
fn teach_reports_the_demonstrations_and_the_taught_network_on_fresh_placements() {
    let dir = tempfile::tempdir().unwrap();
    let out = kinevo()
        .args([
            "teach",
            "--evaluate",
            "3",
            "--experiment",
            "grasp-combined-small",
            "--out",
        ])
        .arg(dir.path().join("grasp.json"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = |start: &str| {
        stdout
            .lines()
            .find(|l| l.starts_with(start))
            .unwrap_or_else(|| panic!("no {start:?} line: {stdout}"))
    };
    let demonstrations = line("demonstrations (10 fitted; ");
    assert!(
        demonstrations.ends_with("held 10/10"),
        "only demonstrations that held the ball are fitted: {demonstrations}"
    );
    for l in [
        demonstrations,
        line("taught network, 3 fresh placements: "),
        line("zero-weight network, 3 fresh placements: "),
    ] {
        for name in kinevo_sim::Component::ALL
            .into_iter()
            .filter(|c| c.measured_in_trial())
            .map(|c| c.name())
            .chain(["touched", "held"])
        {
            assert!(l.contains(&format!("{name} ")), "{name} in {l}");
        }
    }
}

/// `--seed` replaces the experiment's seed; DAgger teaching prints one closed-loop line per
/// round; `--replay-html` pages the taught network's fresh placements beside the demonstrations.
#[test]
fn teach_takes_a_seed_reports_every_dagger_round_and_pages_the_taught_network() {
    let dir = tempfile::tempdir().unwrap();
    let experiment = dir.path().join("dagger.toml");
    std::fs::write(
        &experiment,
        "name = \"cli-dagger\"\nseed = 4\n[task]\nkind = \"grasp\"\n\
         [teaching]\ndemonstrations = 2\nmax_iterations = 3\n\
         [teaching.dagger]\nrounds = 2\nrollouts = 2\nlabel_every = 40\niterations = 2\n\
         [network]\nfinger_input = true\n\
         [evolution]\nmode = \"combined\"\ninit = \"zero\"\n\
         [fitness]\nformula = \"grasp\"\n",
    )
    .unwrap();
    let teach = |seed: Option<&str>, out: &str, pages: bool| {
        let mut cmd = kinevo();
        cmd.args(["teach", "--evaluate", "2", "-e"])
            .arg(&experiment)
            .arg("-o")
            .arg(dir.path().join(out));
        if let Some(seed) = seed {
            cmd.args(["--seed", seed]);
        }
        if pages {
            cmd.arg("--replay-html").arg(dir.path().join("pages"));
        }
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let stdout = teach(None, "own.json", true);
    for round in ["DAgger round 1/2: ", "DAgger round 2/2: "] {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(round))
            .unwrap_or_else(|| panic!("no {round:?} line: {stdout}"));
        assert!(
            line.contains("states labelled by the teacher")
                && line.contains("the network alone on 20 fresh placements: touched ")
                && line.contains(", held "),
            "{line}"
        );
    }
    let page = dir.path().join("pages/cli-dagger-taught.html");
    assert!(
        std::fs::metadata(&page).unwrap().len() > 100_000,
        "a page with its renderer"
    );
    let read = |f: &str| std::fs::read(dir.path().join(f)).unwrap();
    teach(Some("4"), "same.json", false);
    assert_eq!(
        read("own.json"),
        read("same.json"),
        "--seed 4 is the file's own seed"
    );
    teach(Some("5"), "other.json", false);
    assert_ne!(
        read("own.json"),
        read("other.json"),
        "another seed, other demonstrations"
    );
}

#[test]
fn output_into_a_closed_pipe_stops_quietly() {
    // `kinevo … | head -1`: the reader goes away after one line.
    let mut child = kinevo()
        .args([
            "bench",
            "sim",
            "--trials",
            "1",
            "--tasks",
            "reach,reach,reach",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn a_missing_token_file_or_tls_key_is_one_clear_line_and_leaves_no_run_directory() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let master = |extra: &[&str]| {
        kinevo()
            .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
            .arg(&file)
            .arg("--run-dir")
            .arg(&run_dir)
            .args(extra)
            .output()
            .unwrap()
    };
    let out = master(&["--token-file", "/nonexistent/token"]);
    assert_one_clear_line(&out, "cannot read the token file /nonexistent/token");
    let out = master(&[
        "--tls-cert",
        "/nonexistent/cert.pem",
        "--tls-key",
        "/nonexistent/key.pem",
    ]);
    assert_one_clear_line(
        &out,
        "cannot read the TLS certificate /nonexistent/cert.pem",
    );
    assert!(!run_dir.exists(), "nothing was started");

    let worker = kinevo()
        .args([
            "worker",
            "--master",
            "https://127.0.0.1:1",
            "--give-up-after",
            "1",
        ])
        .output()
        .unwrap();
    assert_one_clear_line(&worker, "--tls-ca");
}

/// Two masters on one run directory would both write its history: the second `--resume` is
/// refused with one line naming the first one's pid, and the first goes on untouched.
#[test]
fn a_second_master_on_a_run_directory_in_use_is_refused_naming_the_holder() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let master = |resume: bool| {
        let mut c = kinevo();
        c.args(["master", "--listen", "127.0.0.1:0", "--run-dir"])
            .arg(&run_dir);
        if resume {
            c.arg("--resume");
        } else {
            c.arg("--experiment").arg(&file);
        }
        c
    };
    let first = master(false).stderr(Stdio::null()).spawn().unwrap();
    wait_for_file(&run_dir.join("master.addr"));
    Command::new("kill")
        .args(["-TERM", &first.id().to_string()])
        .status()
        .unwrap();
    assert!(first.wait_with_output().unwrap().status.success());
    std::fs::remove_file(run_dir.join("master.addr")).unwrap();

    let mut holder = master(true).stderr(Stdio::null()).spawn().unwrap();
    wait_for_file(&run_dir.join("master.addr"));
    let checkpoints = std::fs::read_dir(run_dir.join("checkpoints"))
        .unwrap()
        .count();
    let mut second = master(true)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while second.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = second.kill();
            panic!("a second master started on a run directory in use");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let second = second.wait_with_output().unwrap();
    assert_one_clear_line(
        &second,
        &format!("in use by another master (pid {} on ", holder.id()),
    );
    assert_eq!(
        std::fs::read_dir(run_dir.join("checkpoints"))
            .unwrap()
            .count(),
        checkpoints,
        "the second wrote nothing"
    );
    assert!(
        holder.try_wait().unwrap().is_none(),
        "the holder keeps running"
    );
    Command::new("kill")
        .args(["-TERM", &holder.id().to_string()])
        .status()
        .unwrap();
    assert!(holder.wait().unwrap().success());
}

/// CPU seconds a process has used (Linux: /proc/PID/stat, in clock ticks of 1/100 s).
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let fields: Vec<&str> = stat
        .rsplit_once(") ")
        .unwrap()
        .1
        .split_whitespace()
        .collect();
    (fields[11].parse::<f64>().unwrap() + fields[12].parse::<f64>().unwrap()) / 100.0
}

/// `kinevo master` under `ulimit -n 64`, closing silent connections after 1 s, with `extra`
/// flags.
fn master_under_64_descriptors(file: &Path, run_dir: &Path, extra: &str) -> std::process::Child {
    let command = format!(
        "ulimit -n 64 && exec {} master --listen 127.0.0.1:0 {extra} --handshake-timeout-secs 1 \
         --experiment {} --run-dir {}",
        env!("CARGO_BIN_EXE_kinevo"),
        file.display(),
        run_dir.display()
    );
    Command::new("sh")
        .args(["-c", &command])
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Idle TCP connections cannot exhaust a master: with `ulimit -n 64` and 100 connections that
/// never speak, it neither spins (it used to burn a full core on EMFILE) nor stops answering,
/// because silent connections are closed and accept errors back off.
#[test]
fn idle_connections_beyond_the_descriptor_limit_neither_spin_nor_block_the_master() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let mut master = master_under_64_descriptors(&file, &run_dir, "");
    let addr = wait_for_file(&run_dir.join("master.addr"));
    let idle: Vec<std::net::TcpStream> = (0..100)
        .filter_map(|_| std::net::TcpStream::connect(&addr).ok())
        .collect();
    assert!(
        idle.len() >= 64,
        "the backlog takes the connections: {}",
        idle.len()
    );

    let before = cpu_seconds(master.id());
    std::thread::sleep(Duration::from_secs(2));
    let used = cpu_seconds(master.id()) - before;
    assert!(
        used < 0.5,
        "the master used {used:.2} s of CPU in 2 s with idle connections"
    );

    let stats = kinevo()
        .args(["stats", "--master", &format!("http://{addr}")])
        .output()
        .unwrap();
    assert!(
        stats.status.success(),
        "{}",
        String::from_utf8_lossy(&stats.stderr)
    );
    drop(idle);
    Command::new("kill")
        .args(["-TERM", &master.id().to_string()])
        .status()
        .unwrap();
    assert!(master.wait().unwrap().success());
}

/// A CA, and a server certificate it signed for localhost and 127.0.0.1: (CA, cert, key) PEM.
fn certificates() -> (String, String, String) {
    use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};
    let ca_key = KeyPair::generate().unwrap();
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca = ca_params.self_signed(&ca_key).unwrap();
    let issuer = Issuer::new(ca_params, &ca_key);
    let key = KeyPair::generate().unwrap();
    let params =
        CertificateParams::new(vec!["localhost".to_owned(), "127.0.0.1".to_owned()]).unwrap();
    let cert = params.signed_by(&key, &issuer).unwrap();
    (ca.pem(), cert.pem(), key.serialize_pem())
}

/// A worker set up wrongly for a TLS master gives up with one line that says what to change,
/// where it used to say "reached the master" and then only "transport error".
#[test]
fn tls_mistakes_of_a_worker_are_one_line_naming_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let (ca, cert, key) = certificates();
    let (other_ca, _, _) = certificates();
    for (name, pem) in [
        ("ca.pem", &ca),
        ("cert.pem", &cert),
        ("key.pem", &key),
        ("other-ca.pem", &other_ca),
    ] {
        std::fs::write(dir.path().join(name), pem).unwrap();
    }
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let mut master = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .arg("--tls-cert")
        .arg(dir.path().join("cert.pem"))
        .arg("--tls-key")
        .arg(dir.path().join("key.pem"))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let addr = wait_for_file(&run_dir.join("master.addr"));
    let ca_file = dir.path().join("ca.pem").display().to_string();
    let other_ca_file = dir.path().join("other-ca.pem").display().to_string();
    let cases: [(Vec<String>, &str); 3] = [
        (
            vec!["--master".into(), format!("http://{addr}")],
            "use an https:// address and --tls-ca",
        ),
        (
            vec![
                "--master".into(),
                format!("https://{addr}"),
                "--tls-ca".into(),
                ca_file,
                "--tls-domain".into(),
                "wrong.example".into(),
            ],
            "pass --tls-domain with a name it is issued for",
        ),
        (
            vec![
                "--master".into(),
                format!("https://{addr}"),
                "--tls-ca".into(),
                other_ca_file,
            ],
            "not signed by the --tls-ca given",
        ),
    ];
    for (args, fix) in cases {
        let out = kinevo()
            .env("RUST_LOG", "error")
            .args(["worker", "--threads", "1", "--give-up-after", "2"])
            .args(&args)
            .output()
            .unwrap();
        assert_one_clear_line(&out, fix);
    }
    Command::new("kill")
        .args(["-TERM", &master.id().to_string()])
        .status()
        .unwrap();
    assert!(master.wait().unwrap().success());
}

#[test]
fn zero_threads_workers_or_jobs_a_lease_are_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let at = run_dir.to_str().unwrap();
    for args in [
        vec!["run", "--run-dir", at, "--workers", "0"],
        vec![
            "sweep",
            "-e",
            "grasp-pure",
            "--seeds",
            "1",
            "--run-dir",
            at,
            "--workers",
            "0",
        ],
        vec!["worker", "--master", "http://127.0.0.1:1", "--threads", "0"],
        vec!["worker", "--master", "http://127.0.0.1:1", "--batch", "0"],
        vec!["evaluate", "--run-dir", at, "--threads", "0"],
    ] {
        let out = kinevo().args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        let first = stderr.lines().next().unwrap_or_default();
        assert!(
            first.starts_with("error: invalid value '0'") && first.contains("at least 1"),
            "{args:?}: {stderr}"
        );
        assert!(!run_dir.exists(), "{args:?} made a run directory");
    }
}

#[test]
fn a_worker_given_an_address_that_is_not_a_url_stops_with_one_line() {
    for master in ["notaurl", "head-node:50051"] {
        let out = kinevo()
            .args(["worker", "--master", master, "--give-up-after", "5"])
            .output()
            .unwrap();
        assert_one_clear_line(&out, "invalid master address");
    }
}

/// The metrics port holds the gRPC port's limits, from a share of the same descriptors: 100
/// idle connections to it under `ulimit -n 64` used to take every descriptor (gRPC clients then
/// timed out and the master spun); now they wait or are closed, the master stays idle, workers
/// and monitors are still served, and a scrape is answered once they are gone.
#[test]
fn idle_connections_to_the_metrics_port_leave_the_grpc_port_served() {
    use std::io::{Read, Write};
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut master =
        master_under_64_descriptors(&file, &run_dir, &format!("--metrics 127.0.0.1:{port}"));
    let addr = wait_for_file(&run_dir.join("master.addr"));
    let idle: Vec<std::net::TcpStream> = (0..100)
        .filter_map(|_| std::net::TcpStream::connect(("127.0.0.1", port)).ok())
        .collect();
    assert!(idle.len() >= 64, "{} connections", idle.len());

    let before = cpu_seconds(master.id());
    std::thread::sleep(Duration::from_secs(2));
    let used = cpu_seconds(master.id()) - before;
    assert!(used < 0.5, "the master used {used:.2} s of CPU in 2 s");
    let stats = kinevo()
        .args(["stats", "--master", &format!("http://{addr}")])
        .output()
        .unwrap();
    assert!(
        stats.status.success(),
        "{}",
        String::from_utf8_lossy(&stats.stderr)
    );

    drop(idle);
    let deadline = Instant::now() + Duration::from_secs(30);
    let reply = loop {
        let mut reply = String::new();
        if let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", port)) {
            let _ = write!(s, "GET /metrics HTTP/1.1\r\nHost: localhost\r\n\r\n");
            let _ = s.read_to_string(&mut reply);
        }
        if reply.contains("kinevo_generation") || Instant::now() >= deadline {
            break reply;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    Command::new("kill")
        .args(["-TERM", &master.id().to_string()])
        .status()
        .unwrap();
    assert!(master.wait().unwrap().success());
    assert!(reply.starts_with("HTTP/1.1 200 OK"), "{reply}");
}

/// SIGTERM while the disk refuses the stop's checkpoint loses nothing — the last good
/// checkpoint is kept and a resume redoes the jobs since it — so it exits 0, as the README
/// promises for a stop that loses nothing, and says so (it used to exit 1).
#[test]
fn sigterm_when_the_stop_checkpoint_cannot_be_written_exits_0_saying_what_resume_redoes() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let master = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_file(&run_dir.join("master.addr"));
    // The checkpoint folder becomes a plain file: every checkpoint write fails.
    let kept = dir.path().join("checkpoints.kept");
    std::fs::rename(run_dir.join("checkpoints"), &kept).unwrap();
    std::fs::write(run_dir.join("checkpoints"), b"").unwrap();
    Command::new("kill")
        .args(["-TERM", &master.id().to_string()])
        .status()
        .unwrap();
    let out = master.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("cannot write a checkpoint on stop") && log.contains("last good checkpoint"),
        "{log}"
    );
}

/// The same bits on every node: replaying with glibc's CPU-specific maths masked (as glibc
/// behaves on a CPU without AVX2 and FMA) writes the same trajectory bytes and components as
/// the record, for a reach, a grasp and a move trial. kinevo's own `exp`, `sin`, ... are
/// `libm`'s (sim-core's `float` module); with the C library's they differed in the last place.
#[test]
fn a_replay_with_the_cpus_maths_masked_equals_the_record_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    for (kind, formula) in [
        ("reach", "0.5*dist + 0.5*touch"),
        ("grasp", "0.5*dist + 0.5*grasp"),
        ("move", "0.5*dist + 0.5*move"),
    ] {
        let file = dir.path().join(format!("{kind}.toml"));
        std::fs::write(
            &file,
            format!(
                "name = \"mask-{kind}\"\n[task]\nkind = \"{kind}\"\n[evolution]\nmode = \"pure\"\n\
                 parents = 2\ngenerations = 1\n[evolution.trials]\ninitial = 2\n\
                 [fitness]\nformula = \"{formula}\"\n"
            ),
        )
        .unwrap();
        let run_dir = dir.path().join(kind);
        let run = kinevo()
            .args(["run", "--workers", "1", "-e"])
            .arg(&file)
            .arg("--run-dir")
            .arg(&run_dir)
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let replay = |out: &str, masked: bool| {
            let mut c = kinevo();
            if masked {
                c.env("GLIBC_TUNABLES", "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX");
            }
            let o = c
                .args(["replay", "--run-dir"])
                .arg(&run_dir)
                .arg("--out-dir")
                .arg(dir.path().join(out))
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&o.stdout).into_owned();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            assert_eq!(
                text.matches("equal to the recorded components bit for bit")
                    .count(),
                2,
                "{kind}, masked {masked}: {text}"
            );
        };
        replay(&format!("{kind}-plain"), false);
        replay(&format!("{kind}-masked"), true);
        for t in 0..2 {
            let csv = |out: &str| {
                let folder = dir.path().join(out);
                let name = std::fs::read_dir(&folder)
                    .unwrap()
                    .filter_map(|e| e.ok()?.file_name().into_string().ok())
                    .find(|n| n.ends_with(&format!("-t{t}.csv")))
                    .unwrap();
                std::fs::read(folder.join(name)).unwrap()
            };
            assert!(
                csv(&format!("{kind}-plain")) == csv(&format!("{kind}-masked")),
                "{kind} trial {t}: the trajectory bytes differ under the mask"
            );
        }
    }
}

/// `kinevo --version` names what determines the bits: version, commit, target, profile — the
/// build a worker presents and a master insists on.
#[test]
fn the_version_names_the_commit_target_and_profile() {
    let out = kinevo().arg("--version").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let words: Vec<&str> = text.split_whitespace().collect();
    assert_eq!(words.len(), 4, "{text}");
    assert_eq!(words[0], "kinevo");
    let (version, commit) = words[1].split_once('+').expect("version+commit");
    assert_eq!(version, env!("CARGO_PKG_VERSION"));
    let hex = commit.trim_end_matches(".dirty");
    assert!(
        hex == "unknown-commit" || (hex.len() == 12 && hex.chars().all(|c| c.is_ascii_hexdigit())),
        "{text}"
    );
    assert!(words[2].contains("linux"), "{text}");
    assert!(["debug", "release"].contains(&words[3]), "{text}");
}
