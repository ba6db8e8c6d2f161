//! The deployment files: the Kubernetes manifests pass an offline schema check
//! (`kubernetes-validate --strict`, installed by `.ci/run`), the experiment in their ConfigMap is
//! the preset it claims to be, and the shell scripts parse.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;

use support::repo;

fn required() -> bool {
    std::env::var("KINEVO_CI").is_ok_and(|v| v == "1")
}

fn manifests() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo().join("deploy/k8s"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    files.sort();
    files
}

#[test]
fn the_kubernetes_manifests_pass_a_strict_offline_schema_check() {
    let files = manifests();
    let names: Vec<String> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "configmap.yaml",
            "master.yaml",
            "secret.yaml",
            "workers.yaml"
        ]
    );
    let out = match Command::new("kubernetes-validate")
        .arg("--strict")
        .args(&files)
        .output()
    {
        Ok(out) => out,
        Err(e) => {
            assert!(
                !required(),
                "kubernetes-validate is not installed: {e} (pip install kubernetes-validate)"
            );
            eprintln!(
                "skipped: kubernetes-validate is not installed (pip install kubernetes-validate)"
            );
            return;
        }
    };
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{report}");
    // Every resource was checked, not skipped for an unknown kind.
    for resource in [
        "configmap/kinevo-experiment",
        "service/kinevo-master",
        "statefulset/kinevo-master",
        "secret/kinevo-token",
        "deployment/kinevo-worker",
    ] {
        assert!(
            report.contains(&format!("passed for resource {resource}")),
            "{resource} not validated:\n{report}"
        );
    }
}

#[test]
fn the_configmap_carries_the_grasp_pure_preset() {
    let text = std::fs::read_to_string(repo().join("deploy/k8s/configmap.yaml")).unwrap();
    let body: String = text
        .split_once("experiment.toml: |\n")
        .unwrap()
        .1
        .lines()
        .map(|l| format!("{}\n", l.strip_prefix("    ").unwrap_or(l)))
        .collect();
    let preset = std::fs::read_to_string(repo().join("experiments/grasp-pure.toml")).unwrap();
    assert_eq!(
        body.trim_end(),
        preset.trim_end(),
        "deploy/k8s/configmap.yaml and experiments/grasp-pure.toml differ"
    );
}

fn bash_parses(script: &Path) {
    let out = Command::new("bash").arg("-n").arg(script).output().unwrap();
    assert!(
        out.status.success(),
        "{}: {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_batch_script_and_the_test_slurm_script_parse() {
    bash_parses(&repo().join("deploy/slurm/kinevo.sbatch"));
    bash_parses(&repo().join("deploy/slurm/sweep.sbatch"));
    bash_parses(&repo().join("experiments/reproduce.sh"));
    bash_parses(&repo().join("tests/slurm/local-slurm.sh"));
}
