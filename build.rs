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
    // The CPU the code was compiled for is part of the build: another level may compute other
    // bits (`x86_64-unknown-linux-gnu+x86-64-v3`; nothing added for the target's default CPU).
    let target_cpu = target_cpu();
    let cpu = match target_cpu.as_deref() {
        Some("native") => format!("+native-{:08x}", fnv1a(&target_features())),
        Some(cpu) => format!("+{cpu}"),
        None => String::new(),
    };
    println!("cargo:rerun-if-env-changed=CARGO_ENCODED_RUSTFLAGS");
    println!("cargo:rustc-env=KINEVO_BUILD={version}+{commit} {target}{cpu} {profile}");
    cpu_check(target_cpu.as_deref());
}

/// `-C target-cpu=…` of the rustflags cargo passes to rustc, if any (the last one wins).
fn target_cpu() -> Option<String> {
    let flags = std::env::var("CARGO_ENCODED_RUSTFLAGS").unwrap_or_default();
    let flags: Vec<&str> = flags.split('\x1f').collect();
    let mut cpu = None;
    for (i, flag) in flags.iter().enumerate() {
        let value = match flag.strip_prefix("-C") {
            Some("") => flags.get(i + 1).copied().unwrap_or_default(),
            Some(rest) => rest,
            None => continue,
        };
        if let Some(c) = value.strip_prefix("target-cpu=") {
            cpu = Some(c.to_owned());
        }
    }
    cpu
}

/// The target features the code is compiled with (`CARGO_CFG_TARGET_FEATURE`).
fn target_features() -> String {
    std::env::var("CARGO_CFG_TARGET_FEATURE").unwrap_or_default()
}

/// FNV-1a, 32 bits: a short stable name for a `native` build's feature set.
fn fnv1a(text: &str) -> u32 {
    text.bytes().fold(0x811c_9dc5, |h, b| {
        (h ^ u32::from(b)).wrapping_mul(0x0100_0193)
    })
}

/// The extensions beyond baseline x86-64 that `src/cpu_check.c` can test, as rustc names them
/// (`KINEVO_NEED_<name>`, a dot as `_`).
const CHECKED_FEATURES: [&str; 18] = [
    "sse3", "ssse3", "sse4.1", "sse4.2", "popcnt", "avx", "avx2", "fma", "bmi1", "bmi2", "f16c",
    "lzcnt", "movbe", "avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl",
];

/// A build whose code may use extensions beyond baseline x86-64 (x86-64-v3 by
/// `.cargo/config.toml`) links `src/cpu_check.c`: a constructor, compiled for baseline x86-64,
/// that names the extensions the CPU lacks before `main` runs. Whole-archive, because nothing
/// refers to it by name.
fn cpu_check(cpu: Option<&str>) {
    println!("cargo:rerun-if-changed=src/cpu_check.c");
    let arch = std::env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    let features = target_features();
    let enabled: Vec<&str> = features.split(',').collect();
    let needed: Vec<&str> = CHECKED_FEATURES
        .into_iter()
        .filter(|f| enabled.contains(f))
        .collect();
    if arch != "x86_64" || needed.is_empty() {
        return;
    }
    let built_for = match cpu {
        Some("native") | None => "the CPU it was built on".to_owned(),
        Some(cpu) => format!("{cpu} CPUs"),
    };
    let mut build = cc::Build::new();
    build
        .file("src/cpu_check.c")
        // The check must run on any x86-64; src/cpu_check.c refuses to compile otherwise.
        .flag("-march=x86-64")
        .define("KINEVO_BUILT_FOR", format!("\"{built_for}\"").as_str())
        .cargo_metadata(false);
    for feature in &needed {
        build.define(&format!("KINEVO_NEED_{}", feature.replace('.', "_")), None);
    }
    build.compile("kinevo_cpu_check");
    let out = std::env::var("OUT_DIR").unwrap_or_default();
    println!("cargo:rustc-link-search=native={out}");
    println!("cargo:rustc-link-lib=static:+whole-archive=kinevo_cpu_check");
}
