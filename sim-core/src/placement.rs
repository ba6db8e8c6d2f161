//! Seeds of ball placements.
//!
//! A placement depends on (experiment seed, generation, trial index) alone, so every candidate of
//! a generation meets the same balls, and a run gives the same results whichever worker ran which
//! trial. The simulator turns a seed into a position inside one of the table's areas.

/// The seed of trial `trial` in generation `generation` of an experiment seeded with `seed`.
pub fn placement_seed(seed: u64, generation: u32, trial: u32) -> u64 {
    let mut x = splitmix64(seed ^ 0x6b69_6e65_766f_0001);
    x = splitmix64(x ^ u64::from(generation));
    splitmix64(x ^ (u64::from(trial) << 32))
}

/// The seed of held-out placement `trial` of an experiment seeded with `seed`: a stream of its
/// own (another domain constant than [`placement_seed`]'s), so the placements an evaluation
/// scores on are not those evolution selected on.
pub fn held_out_placement_seed(seed: u64, trial: u32) -> u64 {
    let x = splitmix64(seed ^ 0x6b69_6e65_766f_0002);
    splitmix64(x ^ (u64::from(trial) << 32))
}

/// SplitMix64's finaliser: a fixed, portable bit mixer (Steele, Lea & Flood 2014).
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_differ_by_generation_trial_and_experiment_but_repeat_exactly() {
        let a = placement_seed(1, 0, 0);
        assert_eq!(a, placement_seed(1, 0, 0));
        assert_ne!(a, placement_seed(1, 0, 1));
        assert_ne!(a, placement_seed(1, 1, 0));
        assert_ne!(a, placement_seed(2, 0, 0));
        // A fixed value: a change here breaks the reproducibility of every earlier run.
        assert_eq!(placement_seed(7, 3, 2), 1_792_553_615_278_572_843);
    }

    #[test]
    fn held_out_seeds_are_none_of_the_seeds_evolution_uses() {
        let evolution: std::collections::HashSet<u64> = (0..2000)
            .flat_map(|g| (0..16).map(move |t| placement_seed(7, g, t)))
            .collect();
        let held_out: std::collections::HashSet<u64> =
            (0..1000).map(|t| held_out_placement_seed(7, t)).collect();
        assert_eq!(
            held_out.len(),
            1000,
            "every held-out placement has its own seed"
        );
        assert!(evolution.is_disjoint(&held_out));
        assert_ne!(held_out_placement_seed(7, 0), held_out_placement_seed(8, 0));
    }
}
