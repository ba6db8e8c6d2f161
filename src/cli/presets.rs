//! The presets of `experiments/`, built into the binary so `--experiment NAME` works anywhere.

use std::path::{Path, PathBuf};

use anyhow::Context;
use kinevo_sim::Experiment;

/// (name, TOML) of every preset.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "reach-taught",
        include_str!("../../experiments/reach-taught.toml"),
    ),
    (
        "grasp-pure",
        include_str!("../../experiments/grasp-pure.toml"),
    ),
    (
        "grasp-combined",
        include_str!("../../experiments/grasp-combined.toml"),
    ),
    (
        "grasp-combined-small",
        include_str!("../../experiments/grasp-combined-small.toml"),
    ),
    (
        "grasp-combined-force",
        include_str!("../../experiments/grasp-combined-force.toml"),
    ),
    (
        "move-combined",
        include_str!("../../experiments/move-combined.toml"),
    ),
    (
        "move-combined-mixed",
        include_str!("../../experiments/move-combined-mixed.toml"),
    ),
    (
        "move-recurrent",
        include_str!("../../experiments/move-recurrent.toml"),
    ),
    (
        "move-alternating",
        include_str!("../../experiments/move-alternating.toml"),
    ),
    (
        "grasp-demo-distance",
        include_str!("../../experiments/grasp-demo-distance.toml"),
    ),
    (
        "grasp-dagger",
        include_str!("../../experiments/grasp-dagger.toml"),
    ),
    (
        "grasp-dagger-adam",
        include_str!("../../experiments/grasp-dagger-adam.toml"),
    ),
    (
        "move-dagger-adam",
        include_str!("../../experiments/move-dagger-adam.toml"),
    ),
];

/// An experiment named by a file path or a preset name, and the folder its relative paths
/// (the teaching file) are resolved against.
pub fn resolve(name_or_file: &str) -> anyhow::Result<(Experiment, PathBuf)> {
    let path = Path::new(name_or_file);
    // A name that looks like a path is one: its read error says more than the list of presets.
    if path.exists()
        || name_or_file.contains(std::path::MAIN_SEPARATOR)
        || name_or_file.ends_with(".toml")
    {
        let experiment = Experiment::load(path)?;
        let dir = path
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        return Ok((experiment, dir));
    }
    match PRESETS.iter().find(|(name, _)| *name == name_or_file) {
        Some((name, text)) => {
            let origin = PathBuf::from(format!("experiments/{name}.toml (built in)"));
            let experiment =
                Experiment::from_toml(text, &origin).context("a built-in preset is invalid")?;
            Ok((experiment, PathBuf::from("experiments")))
        }
        None => {
            let known: Vec<&str> = PRESETS.iter().map(|(n, _)| *n).collect();
            anyhow::bail!(
                "no experiment file or preset named {name_or_file:?}; presets: {}",
                known.join(", ")
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_loads_validates_and_is_listed() {
        for (name, text) in PRESETS {
            let e = Experiment::from_toml(text, Path::new(name))
                .unwrap_or_else(|err| panic!("{name}: {err}"));
            assert_eq!(&e.name, name);
            kinevo_master::run::check_experiment(&e).unwrap_or_else(|err| panic!("{name}: {err}"));
        }
        let mut files: Vec<String> =
            std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/experiments"))
                .unwrap()
                .filter_map(|e| {
                    e.ok()?
                        .file_name()
                        .into_string()
                        .ok()?
                        .strip_suffix(".toml")
                        .map(str::to_owned)
                })
                .collect();
        files.sort();
        let mut listed: Vec<String> = PRESETS.iter().map(|(n, _)| n.to_string()).collect();
        listed.sort();
        assert_eq!(
            files, listed,
            "every file in experiments/ is a built-in preset"
        );
        assert_eq!(PRESETS.len(), 13);
    }

    #[test]
    fn an_unknown_name_lists_the_presets() {
        let err = resolve("grasp-impure").unwrap_err().to_string();
        assert!(
            err.contains("grasp-combined-small") && err.contains("reach-taught"),
            "{err}"
        );
    }
}
