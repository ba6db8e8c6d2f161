//! Genotypes: one integer gene in [0, 255] per evolved connection, and the gene → weight map.

use rand::RngExt;
use serde::{Deserialize, Serialize};

use kinevo_sim::experiment::GeneMap;
pub use kinevo_sim::network::gene_weight;

/// The evolved genes of one individual. Serialised as bytes: the same encoding as a `Vec<u8>` in
/// postcard and JSON (tested), but written at once instead of gene by gene — a checkpoint holds
/// every genotype of the population.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Genotype(pub Vec<u8>);

impl Serialize for Genotype {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_bytes(&self.0)
    }
}

impl<'de> Deserialize<'de> for Genotype {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Genes;
        impl<'de> serde::de::Visitor<'de> for Genes {
            type Value = Genotype;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("genes, one byte each")
            }
            fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<Genotype, E> {
                Ok(Genotype(v.to_vec()))
            }
            fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<Genotype, E> {
                Ok(Genotype(v))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Genotype, A::Error> {
                let mut genes = Vec::with_capacity(seq.size_hint().unwrap_or(0));
                while let Some(g) = seq.next_element()? {
                    genes.push(g);
                }
                Ok(Genotype(genes))
            }
        }
        deserializer.deserialize_bytes(Genes)
    }
}

impl Genotype {
    /// Uniform random genes in [0, 255].
    pub fn random(len: usize, rng: &mut impl rand::Rng) -> Self {
        Genotype((0..len).map(|_| rng.random::<u8>()).collect())
    }

    /// Every gene at the map's gene closest to weight 0: the network behaves as taught (exactly
    /// so under the `centred` map).
    pub fn zero(len: usize, map: GeneMap) -> Self {
        Genotype(vec![map.zero_gene(); len])
    }

    /// The phenotype: one weight per gene.
    pub fn weights(&self, map: GeneMap) -> Vec<f64> {
        self.0.iter().map(|&g| map.weight(g)).collect()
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
    fn genes_encode_as_a_vec_of_bytes_would_in_postcard_and_json() {
        let genes = vec![0u8, 1, 127, 128, 255, 42];
        let g = Genotype(genes.clone());
        assert_eq!(
            postcard::to_stdvec(&g).unwrap(),
            postcard::to_stdvec(&genes).unwrap()
        );
        assert_eq!(
            serde_json::to_string(&g).unwrap(),
            serde_json::to_string(&genes).unwrap()
        );
        let back: Genotype = postcard::from_bytes(&postcard::to_stdvec(&genes).unwrap()).unwrap();
        assert_eq!(back, g);
        let back: Genotype = serde_json::from_str(&serde_json::to_string(&genes).unwrap()).unwrap();
        assert_eq!(back, g);
    }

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
        let zero = Genotype::zero(3, GeneMap::Thesis);
        assert!(zero.weights(GeneMap::Thesis).iter().all(|w| w.abs() < 0.02));
        assert_eq!(
            Genotype::zero(3, GeneMap::Centred).weights(GeneMap::Centred),
            [0.0; 3]
        );
    }
}
