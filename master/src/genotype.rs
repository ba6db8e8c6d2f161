//! Genotypes: one integer gene in [0, 255] per evolved connection, and the gene → weight map.

use rand::RngExt;
use serde::{Deserialize, Serialize};

pub use kinevo_sim::network::gene_weight;

/// The gene whose weight is closest to 0. Genes 127 and 128 tie (∓0.0196); the lower is taken.
pub const ZERO_GENE: u8 = 127;

/// The evolved genes of one individual.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Genotype(pub Vec<u8>);

impl Genotype {
    /// Uniform random genes in [0, 255].
    pub fn random(len: usize, rng: &mut impl rand::Rng) -> Self {
        Genotype((0..len).map(|_| rng.random::<u8>()).collect())
    }

    /// Every gene at [`ZERO_GENE`]: the network behaves as taught.
    pub fn zero(len: usize) -> Self {
        Genotype(vec![ZERO_GENE; len])
    }

    /// The phenotype: one weight per gene.
    pub fn weights(&self) -> Vec<f64> {
        self.0.iter().copied().map(gene_weight).collect()
    }

    /// The genes as lower-case hex, two digits each (the history's spelling). `hex::encode_to_slice`
    /// rather than `hex::encode`: a generation's commit spells every genotype, and the
    /// character-by-character iterator was a tenth of it.
    pub fn to_hex(&self) -> String {
        let mut digits = vec![0u8; 2 * self.0.len()];
        hex::encode_to_slice(&self.0, &mut digits).expect("two digits per gene");
        String::from_utf8(digits).expect("hex digits are ASCII")
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_spelling_is_two_lower_case_digits_per_gene() {
        assert_eq!(Genotype(vec![0, 10, 255, 128]).to_hex(), "000aff80");
        assert_eq!(
            Genotype(vec![0, 10, 255]).to_hex(),
            hex::encode([0u8, 10, 255])
        );
    }

    #[test]
    fn gene_range_maps_to_plus_minus_five() {
        assert_eq!(gene_weight(0), -5.0);
        assert_eq!(gene_weight(255), 5.0);
        assert!(gene_weight(ZERO_GENE).abs() < 0.02);
        assert!(gene_weight(ZERO_GENE).abs() <= gene_weight(128).abs());
    }
}
