//! Every ablation experiment EXPERIMENTS.md names (experiments/teaching-ablation/,
//! experiments/evolution-ablation/) is a valid experiment: a researcher re-running a row gets the
//! run, not a parse error.

#![allow(clippy::unwrap_used)] // a test: a panic is its failure report
use kinevo_sim::Experiment;

#[test]
fn every_ablation_experiment_loads() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments");
    let mut loaded = 0;
    for folder in ["teaching-ablation", "evolution-ablation"] {
        for entry in std::fs::read_dir(root.join(folder)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                if let Err(e) = Experiment::load(&path) {
                    panic!("{}: {e}", path.display());
                }
                loaded += 1;
            }
        }
    }
    assert!(loaded >= 20, "only {loaded} ablation files found");
}
