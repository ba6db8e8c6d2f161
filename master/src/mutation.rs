//! Mutation operators (docs/algorithm.md#mutation, thesis §4.6.3–4.6.4 and §4.7.4). They touch
//! evolved genes only.

use kinevo_sim::experiment::{EvolutionConfig, MutationKind};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::genotype::Genotype;

/// How an individual of a generation came to be, as recorded in the history.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Origin {
    /// A member of the random (or zero) initial population.
    Initial,
    /// A parent that survived selection and is evaluated again.
    Survivor,
    /// Offspring made by bit flips.
    Bitflip,
    /// Offspring made by small steps.
    Small,
}

impl Origin {
    pub fn name(self) -> &'static str {
        match self {
            Origin::Initial => "initial",
            Origin::Survivor => "survivor",
            Origin::Bitflip => "bitflip",
            Origin::Small => "small",
        }
    }
}

/// The experiment's mutation operator with its parameters.
#[derive(Clone, Debug)]
pub struct Mutation {
    kind: MutationKind,
    bitflip_initial: f64,
    bitflip_decay: f64,
    bitflip_floor: f64,
    small_step: u8,
    small_rate: f64,
    mixed_bitflip_probability: f64,
}

impl Mutation {
    pub fn new(config: &EvolutionConfig) -> Self {
        Mutation {
            kind: config.mutation,
            bitflip_initial: config.bitflip.initial,
            bitflip_decay: config.bitflip.decay,
            bitflip_floor: config.bitflip.floor,
            small_step: config.small.step,
            small_rate: config.small.rate,
            mixed_bitflip_probability: config.mixed_bitflip_probability,
        }
    }

    /// The bit-flip probability of generation `generation`: `max(floor, initial·decay^g)`.
    pub fn bitflip_rate(&self, generation: u32) -> f64 {
        // libm's pow, not the C library's: the rate is the same on every CPU a run resumes on.
        let decayed = self.bitflip_initial
            * kinevo_sim::float::pow(self.bitflip_decay, f64::from(generation));
        decayed.max(self.bitflip_floor)
    }

    /// The rate reported for a generation: the bit-flip probability, or 0 where no bit flips.
    pub fn reported_rate(&self, generation: u32) -> f64 {
        match self.kind {
            MutationKind::Small => 0.0,
            MutationKind::Bitflip | MutationKind::Mixed => self.bitflip_rate(generation),
        }
    }

    /// One offspring of `parent` in generation `generation`.
    pub fn offspring(
        &self,
        parent: &Genotype,
        generation: u32,
        rng: &mut impl rand::Rng,
    ) -> (Genotype, Origin) {
        let use_bitflip = match self.kind {
            MutationKind::Bitflip => true,
            MutationKind::Small => false,
            MutationKind::Mixed => rng.random_bool(self.mixed_bitflip_probability),
        };
        if use_bitflip {
            let p = self.bitflip_rate(generation);
            (bitflip(parent, p, rng), Origin::Bitflip)
        } else {
            (
                small(parent, self.small_step, self.small_rate, rng),
                Origin::Small,
            )
        }
    }
}

/// Flips each of the 8 bits of every gene with probability `p`.
pub fn bitflip(parent: &Genotype, p: f64, rng: &mut impl rand::Rng) -> Genotype {
    // One u64 draw per bit, compared with p·2⁶⁴: exactly what `rng.random_bool(p)` does for
    // each bit in turn, but with the draws taken in one `fill_bytes` (the same bytes in the same
    // order for a block RNG such as ChaCha) — the GA's dearest step, so results stay bit for bit
    // those of the per-bit loop (tested against it below).
    assert!(
        (0.0..=1.0).contains(&p),
        "bit-flip rate {p} is not a probability"
    );
    if p == 1.0 {
        // `random_bool(1.0)` is true without a draw.
        return Genotype(parent.0.iter().map(|g| !g).collect());
    }
    let threshold = (p * 18_446_744_073_709_551_616.0) as u64; // p · 2⁶⁴, as `Bernoulli` has it
    let mut draws = vec![0u8; parent.0.len() * 64];
    rng.fill_bytes(&mut draws);
    let genes = parent
        .0
        .iter()
        .zip(draws.chunks_exact(64))
        .map(|(&g, bits)| {
            let mut mask = 0u8;
            for (bit, draw) in bits.chunks_exact(8).enumerate() {
                let v = u64::from_le_bytes(draw.try_into().expect("8 bytes"));
                mask |= u8::from(v < threshold) << bit;
            }
            g ^ mask
        })
        .collect();
    Genotype(genes)
}

/// Moves each gene with probability `rate` by a uniform integer in [−step, step], clamped to
/// [0, 255]. At `rate` 1 (the thesis: every gene) no gene draws whether it moves, so the draws
/// are the thesis' own.
pub fn small(parent: &Genotype, step: u8, rate: f64, rng: &mut impl rand::Rng) -> Genotype {
    assert!(
        rate > 0.0 && rate <= 1.0,
        "small-mutation rate {rate} is not in (0, 1]"
    );
    let step = i16::from(step);
    let genes = parent
        .0
        .iter()
        .map(|&g| {
            if rate < 1.0 && !rng.random_bool(rate) {
                return g;
            }
            (i16::from(g) + rng.random_range(-step..=step)).clamp(0, 255) as u8
        })
        .collect();
    Genotype(genes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn config(kind: MutationKind) -> EvolutionConfig {
        EvolutionConfig {
            mutation: kind,
            ..EvolutionConfig::default()
        }
    }

    #[test]
    fn bitflip_rate_matches_p() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let parent = Genotype::random(1000, &mut rng);
        for p in [0.025, 0.2, 0.5] {
            let mut flipped = 0u32;
            let rounds = 40;
            for _ in 0..rounds {
                let child = bitflip(&parent, p, &mut rng);
                flipped += parent
                    .0
                    .iter()
                    .zip(&child.0)
                    .map(|(a, b)| (a ^ b).count_ones())
                    .sum::<u32>();
            }
            let bits = f64::from(rounds) * 8000.0;
            let rate = f64::from(flipped) / bits;
            let sigma = (p * (1.0 - p) / bits).sqrt();
            assert!((rate - p).abs() < 5.0 * sigma, "p {p}: measured {rate}");
        }
    }

    /// The per-bit loop `bitflip` replaces: one `random_bool` per bit.
    fn bitflip_bit_by_bit(parent: &Genotype, p: f64, rng: &mut impl rand::Rng) -> Genotype {
        let genes = parent
            .0
            .iter()
            .map(|&g| {
                let mut mask = 0u8;
                for bit in 0..8 {
                    if rng.random_bool(p) {
                        mask |= 1 << bit;
                    }
                }
                g ^ mask
            })
            .collect();
        Genotype(genes)
    }

    #[test]
    fn bitflip_draws_exactly_what_one_random_bool_per_bit_draws() {
        for (seed, len, p) in [
            (1, 472, 0.5),
            (2, 1, 0.025),
            (3, 265, 0.3),
            (4, 13, 1.0),
            (5, 40, 0.0),
        ] {
            let mut a = ChaCha8Rng::seed_from_u64(seed);
            let mut b = ChaCha8Rng::seed_from_u64(seed);
            // Start off a block boundary and off a u64 boundary, as after other draws.
            let _: u32 = a.random();
            let _: u32 = b.random();
            let parent = Genotype::random(len, &mut a);
            let _ = Genotype::random(len, &mut b);
            for _ in 0..5 {
                assert_eq!(
                    bitflip(&parent, p, &mut a),
                    bitflip_bit_by_bit(&parent, p, &mut b)
                );
            }
            assert_eq!(
                a.random::<u64>(),
                b.random::<u64>(),
                "the streams stay in step"
            );
        }
    }

    #[test]
    fn bitflip_rate_decays_to_the_floor() {
        let m = Mutation::new(&config(MutationKind::Bitflip));
        assert_eq!(m.bitflip_rate(0), 0.5);
        assert!((m.bitflip_rate(10) - 0.5 * 0.99f64.powi(10)).abs() < 1e-12);
        assert_eq!(m.bitflip_rate(10_000), 0.025);
        assert!((1..400).all(|g| m.bitflip_rate(g) <= m.bitflip_rate(g - 1)));
    }

    #[test]
    fn small_stays_within_ten_and_in_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut genes: Vec<u8> = (0..=255).collect();
        genes.extend([0u8; 100]);
        genes.extend([255u8; 100]);
        let parent = Genotype(genes);
        let mut seen_extremes = (false, false);
        for _ in 0..50 {
            let child = small(&parent, 10, 1.0, &mut rng);
            for (&a, &b) in parent.0.iter().zip(&child.0) {
                let d = i16::from(b) - i16::from(a);
                assert!((-10..=10).contains(&d), "{a} -> {b}");
                seen_extremes.0 |= d == -10;
                seen_extremes.1 |= d == 10;
            }
        }
        assert!(
            seen_extremes.0 && seen_extremes.1,
            "the whole [-10, 10] is used"
        );
    }

    #[test]
    fn small_at_rate_one_draws_what_the_thesis_small_mutation_draws() {
        let mut a = ChaCha8Rng::seed_from_u64(6);
        let mut b = ChaCha8Rng::seed_from_u64(6);
        let parent = Genotype::random(300, &mut a);
        let _ = Genotype::random(300, &mut b);
        for _ in 0..5 {
            let every_gene = Genotype(
                parent
                    .0
                    .iter()
                    .map(|&g| (i16::from(g) + b.random_range(-3i16..=3)).clamp(0, 255) as u8)
                    .collect(),
            );
            assert_eq!(small(&parent, 3, 1.0, &mut a), every_gene);
        }
        assert_eq!(
            a.random::<u64>(),
            b.random::<u64>(),
            "the streams stay in step"
        );
    }

    #[test]
    fn small_at_a_rate_moves_that_share_of_the_genes() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let parent = Genotype::zero(2000, kinevo_sim::experiment::GeneMap::Centred);
        let rate = 0.1;
        let rounds = 20;
        let mut changed = 0u32;
        for _ in 0..rounds {
            let child = small(&parent, 1, rate, &mut rng);
            for (&a, &b) in parent.0.iter().zip(&child.0) {
                assert!(a.abs_diff(b) <= 1, "{a} -> {b}");
                changed += u32::from(a != b);
            }
        }
        // A moved gene draws one of −1, 0, +1: two thirds of the moved genes change.
        let p = rate * 2.0 / 3.0;
        let n = f64::from(rounds) * 2000.0;
        let share = f64::from(changed) / n;
        let sigma = (p * (1.0 - p) / n).sqrt();
        assert!(
            (share - p).abs() < 5.0 * sigma,
            "changed {share}, expected {p}"
        );
    }

    #[test]
    fn mixed_picks_each_kind_about_half_the_time() {
        let m = Mutation::new(&config(MutationKind::Mixed));
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let parent = Genotype::zero(10, kinevo_sim::experiment::GeneMap::Thesis);
        let n = 4000;
        let bitflips = (0..n)
            .filter(|_| m.offspring(&parent, 0, &mut rng).1 == Origin::Bitflip)
            .count();
        let share = bitflips as f64 / n as f64;
        assert!((share - 0.5).abs() < 0.04, "bitflip share {share}");
    }

    #[test]
    fn pure_kinds_always_use_their_operator() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let parent = Genotype::zero(10, kinevo_sim::experiment::GeneMap::Thesis);
        let b = Mutation::new(&config(MutationKind::Bitflip));
        let s = Mutation::new(&config(MutationKind::Small));
        assert!((0..50).all(|_| b.offspring(&parent, 0, &mut rng).1 == Origin::Bitflip));
        assert!((0..50).all(|_| s.offspring(&parent, 0, &mut rng).1 == Origin::Small));
    }
}
