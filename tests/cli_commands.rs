//! The commands' common ground: the default lease that `--help` shows, output into a closed
//! pipe, a replay with the CPU's maths masked equal to the record, and what `--version` names.
//!
//! The `kinevo` binary as a user meets it: real processes, real files, real ports on loopback.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::process::Stdio;

// Every command here runs as a user runs it, backtraces on: a mistake must still read as one line.
use support::kinevo_with_backtraces as kinevo;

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

/// `kinevo --version` names what determines the bits: version, commit, target (with the CPU level
/// the code was compiled for, `+x86-64-v3` by `.cargo/config.toml`), profile — the build a worker
/// presents and a master insists on.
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
    if cfg!(all(target_arch = "x86_64", target_feature = "avx2")) {
        // `+x86-64-v3`, or `+native-…` for a build for the machine's own CPU.
        assert!(words[2].contains("-linux-gnu+"), "{text}");
    }
    assert!(["debug", "release"].contains(&words[3]), "{text}");
}

/// `bench sim --count` prints, beside the µs, the instructions per step that callgrind counted in
/// the trials alone, and the figure is the machine's, not the moment's: the same trials counted
/// twice give the same count.
#[test]
fn bench_sim_count_reports_the_same_instructions_per_step_twice() {
    if !support::installed("valgrind", "valgrind") {
        return;
    }
    let count = || {
        let out = kinevo()
            .args([
                "bench", "sim", "--tasks", "reach", "--trials", "1", "--count",
            ])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "{stdout}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let field = |key: &str| -> u64 {
            stdout
                .split_whitespace()
                .find_map(|f| f.strip_prefix(key))
                .unwrap_or_else(|| panic!("no {key} in {stdout}"))
                .parse()
                .unwrap()
        };
        assert!(stdout.contains("us_per_step="), "{stdout}");
        (field("steps="), field("instructions_per_step="))
    };
    let (steps, first) = count();
    assert!(steps > 0);
    // A reach step is a whole arm, hand and ball in rapier: tens of thousands of instructions at
    // the least, and far fewer than a hundred million.
    assert!((10_000..100_000_000).contains(&first), "{first}");
    let (_, second) = count();
    let drift = first.abs_diff(second) as f64 / first as f64;
    assert!(drift < 0.01, "{first} then {second} instructions per step");
}

/// Without valgrind `--count` is one clear line naming what to install, not a panic.
#[test]
fn bench_sim_count_without_valgrind_says_what_to_install() {
    let out = kinevo()
        .args([
            "bench", "sim", "--tasks", "reach", "--trials", "1", "--count",
        ])
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    support::assert_one_clear_line(&out, "apt-get install valgrind");
}
