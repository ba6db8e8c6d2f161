//! Names this build by what determines its bits: the crate version, the commit it was built
//! from (`.dirty` when tracked files differed from it), the target and the profile —
//! `KINEVO_BUILD`, which `kinevo --version` prints and a worker presents to its master; and links
//! the CPU check of a build for x86-64-v3 (`src/cpu_check.c`).

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    // A new commit moves HEAD's ref; staging a change rewrites the index.
    if let Some(dir) = git(&["rev-parse", "--git-dir"]) {
        println!("cargo:rerun-if-changed={dir}/HEAD");
        println!("cargo:rerun-if-changed={dir}/index");
        if let Some(head) = git(&["symbolic-ref", "-q", "HEAD"]) {
            println!("cargo:rerun-if-changed={dir}/{head}");
        }
    }
    let commit = match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(c) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{c}.dirty") } else { c }
        }
        // A source tarball: no commit to name.
        None => "unknown-commit".to_owned(),
    };
    let version = std::env::var("CARGO_PKG_VERSION").unwrap_or_default();
    let target = std::env::var("TARGET").unwrap_or_default();
    let profile = std::env::var("PROFILE").unwrap_or_default();
    println!("cargo:rustc-env=KINEVO_BUILD={version}+{commit} {target} {profile}");
    cpu_check();
}

/// A build that may use AVX2 (x86-64-v3, `.cargo/config.toml`) links `src/cpu_check.c`, compiled
/// for plain x86-64: a constructor that names the missing extensions on an older CPU before any
/// of kinevo's code runs. Whole-archive, because nothing refers to it by name.
fn cpu_check() {
    println!("cargo:rerun-if-changed=src/cpu_check.c");
    let arch = std::env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    let features = std::env::var("CARGO_CFG_TARGET_FEATURE").unwrap_or_default();
    if arch != "x86_64" || !features.split(',').any(|f| f == "avx2") {
        return;
    }
    cc::Build::new()
        .file("src/cpu_check.c")
        // Last, so that it wins over any -march inherited from the rustflags.
        .flag("-march=x86-64")
        .cargo_metadata(false)
        .compile("kinevo_cpu_check");
    let out = std::env::var("OUT_DIR").unwrap_or_default();
    println!("cargo:rustc-link-search=native={out}");
    println!("cargo:rustc-link-lib=static:+whole-archive=kinevo_cpu_check");
}
