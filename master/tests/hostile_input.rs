//! Property tests (proptest) of the three parsers that read what users and disks hand the
//! master: the experiment TOML loader, the fitness-formula parser and the checkpoint decoder.
//! Whatever the input, they return a value or an error — never a panic — and what they accept
//! is usable. The suite runs a bounded number of cases; for a longer search:
//!
//!     PROPTEST_CASES=200000 cargo test --release -p kinevo-master --test hostile_input
//!
//! Coverage-guided fuzzing of the same three readers lives in `fuzz/` (cargo-fuzz).

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use std::path::Path;

use kinevo_master::checkpoint::Checkpoint;
use kinevo_master::evolution::Evolution;
use kinevo_master::formula::FitnessFormula;
use kinevo_sim::{Experiment, FitnessComponents, NetworkShape};
use proptest::prelude::*;

const PRESETS: [&str; 3] = [
    include_str!("../../experiments/grasp-combined-small.toml"),
    include_str!("../../experiments/move-combined-mixed.toml"),
    include_str!("../../experiments/reach-taught.toml"),
];

/// Lines a hostile or careless user might add to an experiment.
fn toml_fragment() -> impl Strategy<Value = String> {
    let key = prop::sample::select(vec![
        "parents",
        "generations",
        "steps",
        "seed",
        "initial",
        "increment",
        "thresholds",
        "formula",
        "genetic_hidden",
        "kinesthetic_hidden",
        "ball_mass",
        "areas",
        "table_x",
        "mode",
        "kind",
        "solver_iterations",
        "demonstrations",
        "anticipation",
        "decay",
        "unknown_key",
    ]);
    let value = prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("-0.0".to_owned()),
        Just("[]".to_owned()),
        Just("[1.0, 0.5]".to_owned()),
        Just("[[0.0, 1.0, 0.0, 1.0]]".to_owned()),
        "\"[a-z_*+() .0-9]{0,30}\"",
        Just("{ a = 1 }".to_owned()),
    ];
    // Mostly a line inside whatever section it lands in; sometimes a new section header too.
    let section = prop_oneof![
        4 => Just(""),
        1 => prop::sample::select(vec!["[task]\n", "[evolution.trials]\n", "[scene]\n", "[network]\n", "[teaching]\n"]),
    ];
    (section, key, value).prop_map(|(s, k, v)| format!("{s}{k} = {v}\n"))
}

/// A preset with lines cut, duplicated or added, or with bytes overwritten.
fn mutated_experiment() -> impl Strategy<Value = String> {
    let edit = prop_oneof![
        (any::<prop::sample::Index>()).prop_map(|i| (0u8, i, String::new())),
        (any::<prop::sample::Index>(), toml_fragment()).prop_map(|(i, f)| (1u8, i, f)),
        (any::<prop::sample::Index>(), "[ -~]{1,4}").prop_map(|(i, b)| (2u8, i, b)),
    ];
    (
        prop::sample::select(PRESETS.to_vec()),
        prop::collection::vec(edit, 1..6),
    )
        .prop_map(|(preset, edits)| {
            let mut lines: Vec<String> = preset.lines().map(str::to_owned).collect();
            for (kind, at, text) in edits {
                match kind {
                    0 if !lines.is_empty() => {
                        let i = at.index(lines.len());
                        lines.remove(i);
                    }
                    1 => {
                        let i = at.index(lines.len() + 1);
                        lines.insert(i, text.trim_end().to_owned());
                    }
                    _ if !lines.is_empty() => {
                        let i = at.index(lines.len());
                        let line = &mut lines[i];
                        let cut = line
                            .char_indices()
                            .map(|(k, _)| k)
                            .nth(text.len() % (line.len() + 1))
                            .unwrap_or(line.len());
                        line.insert_str(cut, &text);
                    }
                    _ => {}
                }
            }
            lines.join("\n")
        })
}

/// What the master does with an accepted experiment before any worker shows up.
fn use_experiment(e: &Experiment) {
    let shape = NetworkShape::of(e);
    let _ = shape.genetic_weights();
    let evolution = Evolution::new(e);
    assert_eq!(evolution.candidates().len(), 2 * e.evolution.parents);
    let _ = e.content_hash(&[]);
    // The run directory keeps the resolved experiment; resume must read it back unchanged.
    let again = Experiment::from_toml_str(&e.to_toml()).expect("a stored experiment reads back");
    assert_eq!(&again, e);
}

fn formula_text() -> impl Strategy<Value = String> {
    let token = prop::sample::select(vec![
        "dist",
        "touch",
        "open_far",
        "close_near",
        "grasp",
        "grasp_succ",
        "move",
        "force",
        "demo_dist",
        "+",
        "-",
        "*",
        "/",
        "(",
        ")",
        "0.5",
        "1e308",
        "1e-320",
        "0",
        " ",
        "2",
        ".",
        "e",
        "1e",
        "nope",
        "--",
        "((((((((",
    ]);
    prop_oneof![
        prop::collection::vec(token, 0..40).prop_map(|t| t.concat()),
        any::<String>(),
        "[a-z_0-9+*/(). -]{0,80}",
    ]
}

fn valid_checkpoint() -> Vec<u8> {
    let e = Experiment::from_toml_str(PRESETS[0]).unwrap();
    Checkpoint {
        experiment_hash: e.content_hash(&[]),
        history_len: 3,
        evolution: Evolution::new(&e).state(),
        finished_jobs: vec![],
        teaching_phases: vec![],
    }
    .encode()
}

/// Re-signs a (damaged) checkpoint, length and checksum, so the decoder gets past both to the
/// payload.
fn resign(mut bytes: Vec<u8>) -> Vec<u8> {
    use sha2::Digest;
    if bytes.len() < 20 + 32 {
        return bytes;
    }
    let len = bytes.len() - 32;
    bytes[12..20].copy_from_slice(&((len - 20) as u64).to_le_bytes());
    let digest = sha2::Sha256::digest(&bytes[..len]);
    bytes[len..].copy_from_slice(&digest);
    bytes
}

proptest! {
    // 256 cases each (proptest's default), or PROPTEST_CASES.
    #[test]
    fn the_experiment_loader_never_panics_and_what_it_accepts_is_usable(text in mutated_experiment()) {
        match Experiment::from_toml_str(&text) { Ok(e) => { eprintln!("ACCEPT"); use_experiment(&e); } Err(err) => eprintln!("REFUSE {err}") }
    }

    #[test]
    fn the_experiment_loader_survives_arbitrary_text(text in any::<String>()) {
        let _ = Experiment::from_toml_str(&text);
    }

    #[test]
    fn the_formula_parser_never_panics_and_what_it_accepts_evaluates(
        source in formula_text(),
        corner in prop::array::uniform9(prop_oneof![Just(0.0), Just(1.0)]),
        inside in prop::array::uniform9(0.0..=1.0f64),
    ) {
        if let Ok(f) = FitnessFormula::parse(&source) {
            // What the parser accepts is a finite number wherever components are 0 or 1 ...
            let at_corner = f.evaluate(&FitnessComponents(corner));
            prop_assert!(at_corner.is_finite(), "{} gives {} at {:?}", f.source(), at_corner, corner);
            // ... and evaluates anywhere in the cube without panicking (it may be non-finite
            // inside, as 1/(dist-0.3) is; such a trial scores 0).
            let _ = f.evaluate(&FitnessComponents(inside));
            prop_assert_eq!(FitnessFormula::parse(f.source()).unwrap(), f);
        }
    }

    #[test]
    fn the_checkpoint_decoder_never_panics_on_damaged_files(
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8),
        cut in any::<prop::sample::Index>(),
        truncate in any::<bool>(),
        resigned in any::<bool>(),
    ) {
        let original = valid_checkpoint();
        let mut bytes = original.clone();
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] ^= value;
        }
        if truncate {
            bytes.truncate(cut.index(bytes.len()));
        }
        if resigned {
            bytes = resign(bytes);
        }
        let damaged = bytes != original;
        match Checkpoint::decode(&bytes, Path::new("fuzzed.kvck")) {
            // Without a fresh checksum, no damage gets through; what is accepted is a checkpoint.
            Ok(c) => {
                prop_assert!(!damaged || resigned, "a damaged checkpoint passed its checksum");
                prop_assert_eq!(Checkpoint::decode(&c.encode(), Path::new("again.kvck")).unwrap(), c);
            }
            Err(_) => prop_assert!(damaged, "an intact checkpoint was refused"),
        }
    }

    #[test]
    fn the_checkpoint_decoder_survives_arbitrary_bytes(mut bytes in prop::collection::vec(any::<u8>(), 0..512), magic in any::<bool>()) {
        if magic && bytes.len() >= 12 {
            bytes[..8].copy_from_slice(b"KINEVOCK");
            bytes[8..12].copy_from_slice(&kinevo_master::checkpoint::FORMAT_VERSION.to_le_bytes());
        }
        let _ = Checkpoint::decode(&resign(bytes.clone()), Path::new("fuzzed.kvck"));
        let _ = Checkpoint::decode(&bytes, Path::new("fuzzed.kvck"));
    }
}
