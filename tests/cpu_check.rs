//! A kinevo built for x86-64-v3 (`.cargo/config.toml`) on a CPU without AVX2: one line naming
//! what is missing and how to build for that CPU, exit status 1 — not a SIGILL with nothing said.
//! The old CPU is QEMU's user-mode emulator with its baseline x86-64 model (`qemu64`), and a
//! modern one (`max`) runs the same binary.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::process::Command;

use support::assert_one_clear_line;

/// `qemu-x86_64 -cpu MODEL kinevo --version`, or `None` where QEMU is not installed.
fn kinevo_on(model: &str) -> Option<std::process::Output> {
    if !support::installed("qemu-x86_64", "qemu-user") {
        return None;
    }
    Some(
        Command::new("qemu-x86_64")
            .args(["-cpu", model, env!("CARGO_BIN_EXE_kinevo"), "--version"])
            .output()
            .unwrap(),
    )
}

#[test]
fn on_a_cpu_without_avx2_kinevo_says_so_in_one_line() {
    if !cfg!(all(target_arch = "x86_64", target_feature = "avx2")) {
        eprintln!("skipped: this build is not for x86-64-v3, so it checks nothing");
        return;
    }
    let Some(old) = kinevo_on("qemu64") else {
        return;
    };
    assert_eq!(old.status.code(), Some(1), "{old:?}");
    assert_one_clear_line(&old, "built for x86-64-v3 CPUs and this CPU lacks ");
    for feature in ["avx, avx2, fma, bmi1, bmi2", "lzcnt, movbe"] {
        assert_one_clear_line(&old, feature);
    }
    assert_one_clear_line(
        &old,
        "RUSTFLAGS=\"-C target-cpu=native\" cargo build --release",
    );
    let new = kinevo_on("max").unwrap();
    assert!(new.status.success(), "{new:?}");
    assert!(String::from_utf8_lossy(&new.stdout).starts_with("kinevo "));
}
