//! The presets of `experiments/`, built into the binary so `--experiment NAME` works anywhere.

use std::path::{Path, PathBuf};

use anyhow::Context;
use kinevo_sim::Experiment;

/// (name, TOML) of every preset.
pub const PRESETS: &[(&str, &str)] = &[
    ("reach-taught", include_str!("../../experiments/reach-taught.toml")),
    ("grasp-pure", include_str!("../../experiments/grasp-pure.toml")),
    ("grasp-combined", include_str!("../../experiments/grasp-combined.toml")),
    ("grasp-combined-small", include_str!("../../experiments/grasp-combined-small.toml")),
    ("grasp-combined-force", include_str!("../../experiments/grasp-combined-force.toml")),
    ("move-combined", include_str!("../../experiments/move-combined.toml")),
    ("move-combined-mixed", include_str!("../../experiments/move-combined-mixed.toml")),
];

/// An experiment named by a file path or a preset name, and the folder its relative paths
/// (the teaching file) are resolved against.
pub fn resolve(name_or_file: &str) -> anyhow::Result<(Experiment, PathBuf)> {
    let path = Path::new(name_or_file);
    if path.exists() {
        let experiment = Experiment::load(path)?;
        let dir = path.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        return Ok((experiment, dir));
    }
    match PRESETS.iter().find(|(name, _)| *name == name_or_file) {
        Some((name, text)) => {
            let origin = PathBuf::from(format!("experiments/{name}.toml (built in)"));
            let experiment = Experiment::from_toml(text, &origin).context("a built-in preset is invalid")?;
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
