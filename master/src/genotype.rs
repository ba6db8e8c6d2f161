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
    fn gene_range_maps_to_plus_minus_five() {
        assert_eq!(gene_weight(0), -5.0);
        assert_eq!(gene_weight(255), 5.0);
        assert!(gene_weight(ZERO_GENE).abs() < 0.02);
        assert!(gene_weight(ZERO_GENE).abs() <= gene_weight(128).abs());
    }
}
