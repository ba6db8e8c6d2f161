//! `[evolution]`: the genetic algorithm — mode, initial population, gene map, mutation,
//! trial schedule, alternation with teaching.

use serde::{Deserialize, Serialize};

use super::defaults;

/// Which weights a run evolves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Every weight evolved from random genes; no kinesthetic group.
    Pure,
    /// Kinesthetic weights fixed from the teaching file; only the genetic group evolves.
    Combined,
    /// Teaching only: nothing evolves (the reaching experiment).
    Taught,
}

/// Initial genes of the genetic group in combined mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Init {
    /// Uniform in [0, 255].
    Random,
    /// The gene closest to weight 0, so the network starts as taught (used with small mutations).
    Zero,
}

/// `[evolution] gene_map`: the weight each of a gene's 256 values stands for
/// ([`GeneMap::weight`](crate::network) is the map itself).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GeneMap {
    /// The thesis' `w = −5 + 10·g/255`: ±5 at the ends, and no gene whose weight is 0 — the
    /// `zero` genes (127) give −0.0196, which moves a taught network's outputs by about 1.7 %
    /// of a joint's range (EXPERIMENTS.md, "the 'zero' genes").
    #[default]
    Thesis,
    /// Not in the thesis: `w = 10·(g − 128)/256`, from −5 to +4.96 in steps of 1/25.6, and gene
    /// 128 is exactly 0 — so `init = "zero"` starts evolution from the taught network itself.
    Centred,
}

impl GeneMap {
    fn is_thesis(&self) -> bool {
        *self == GeneMap::Thesis
    }
}

/// `[evolution] parent_fitness`: the fitness selection ranks a parent by.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParentFitness {
    /// The thesis: this generation's trials only, as for an offspring.
    #[default]
    Generation,
    /// Not in the thesis: the mean over every trial since the individual was born, this
    /// generation's included (averaging over re-evaluations, Jin & Branke, IEEE TEC 9(3), 2005).
    /// A parent is still evaluated afresh every generation, so luck is diluted instead of kept:
    /// an offspring must beat a parent's long-run mean on its own trials, and a lucky offspring
    /// that survives falls back as its trials accumulate. On 16 trials a taught network's
    /// fitness swings by about ±0.1 from one generation to the next, more than most mutations
    /// change it (EXPERIMENTS.md, "kinevo's move").
    Lifetime,
    /// Not in the thesis: the lifetime fitness less two standard errors (as `best =
    /// "lower_bound"` computes it), so a newcomer must beat a parent known over many trials by
    /// more than its own luck can explain; under lifetime fitness a lucky newcomer enters on its
    /// first 16 trials and pushes out a parent whose mean is known. The best is then the one
    /// with the highest bound. Measured on move-dagger-adam's teaching it is safe and slow: no
    /// seed's `move` fell below its taught network's, and on one seed it kept the taught
    /// network over better mutants (EXPERIMENTS.md, "A best that is not the luckiest").
    LowerBound,
}

impl ParentFitness {
    fn is_generation(&self) -> bool {
        *self == ParentFitness::Generation
    }

    /// Whether candidates keep their trials since birth (every choice but `generation`).
    pub fn keeps_lifetimes(&self) -> bool {
        !self.is_generation()
    }

    /// The name in experiment files.
    pub fn name(&self) -> &'static str {
        match self {
            ParentFitness::Generation => "generation",
            ParentFitness::Lifetime => "lifetime",
            ParentFitness::LowerBound => "lower_bound",
        }
    }
}

/// `[evolution] best`: which candidate of a generation is named its best — the individual the
/// run's summary, `GetIndividual` and `kinevo evaluate` take.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BestPick {
    /// The one selection ranked first: the highest fitness (lifetime fitness under
    /// `parent_fitness = "lifetime"`, the lower bound under `"lower_bound"`).
    #[default]
    Fitness,
    /// Not in the thesis: the highest lower bound on the mean score, lifetime fitness less two
    /// standard errors (the generation's pooled spread of a trial's score over the √ of the
    /// candidate's trials since birth). Needs `parent_fitness = "lifetime"` (with
    /// `"lower_bound"` the best is picked by the bound already). The highest fitness
    /// of 40 candidates on 16 trials is mostly the luckiest newcomer's (EXPERIMENTS.md, "kinevo's
    /// move"); a parent with hundreds of trials behind it is known to within a few hundredths.
    /// Selection is unchanged, so the best may be a candidate it has just dropped. With one
    /// trial per candidate there is no spread to pool, and the bound is the lifetime fitness.
    LowerBound,
}

impl BestPick {
    fn is_fitness(&self) -> bool {
        *self == BestPick::Fitness
    }
}

/// Which mutation operator makes offspring.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MutationKind {
    /// Each bit of each gene flips with a decaying probability.
    Bitflip,
    /// Each gene moves by a uniform integer in [-step, step].
    Small,
    /// Each offspring is made by `bitflip` or `small`, chosen with probability 0.5.
    Mixed,
}

/// The genetic algorithm (docs/algorithm.md#genetic-algorithm).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvolutionConfig {
    /// Default `combined`.
    #[serde(default = "defaults::mode")]
    pub mode: Mode,
    /// Default `random`.
    #[serde(default = "defaults::init")]
    pub init: Init,
    /// μ: parents kept each generation; each makes one offspring. Default 20.
    #[serde(default = "defaults::parents")]
    pub parents: usize,
    /// Generations a run lasts. Default 100.
    #[serde(default = "defaults::generations")]
    pub generations: u32,
    /// How a gene becomes a weight. Default `thesis`.
    #[serde(default, skip_serializing_if = "GeneMap::is_thesis")]
    pub gene_map: GeneMap,
    /// Default `bitflip`.
    #[serde(default = "defaults::mutation")]
    pub mutation: MutationKind,
    #[serde(default)]
    pub bitflip: BitflipConfig,
    #[serde(default)]
    pub small: SmallConfig,
    /// `mixed`: probability that an offspring is made by `bitflip`. Default 0.5.
    #[serde(default = "defaults::mixed_bitflip_probability")]
    pub mixed_bitflip_probability: f64,
    #[serde(default)]
    pub trials: TrialScheduleConfig,
    /// What a parent is selected by. Default `generation`, the thesis'; written to files only
    /// when set.
    #[serde(default, skip_serializing_if = "ParentFitness::is_generation")]
    pub parent_fitness: ParentFitness,
    /// Which candidate is a generation's best. Default `fitness`; written to files only when set.
    #[serde(default, skip_serializing_if = "BestPick::is_fitness")]
    pub best: BestPick,
    /// Alternating teaching and evolution (thesis ch. 5); absent: evolution only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alternate: Option<AlternateConfig>,
}

/// `[evolution] alternate = { every = N, ... }`: every N generations the best individual is
/// watched on fresh placements, the teacher corrects it on the sub-task it fails first, and the
/// kinesthetic weights are re-fitted on the old and the new demonstrations (the thesis' chapter-5
/// "intelligent teacher"; `kinevo_sim::teaching::reteach`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlternateConfig {
    /// Generations between two teaching phases: one comes before generations N, 2N, ...
    pub every: u32,
    /// Fresh placements the best individual is watched on. Default 8.
    #[serde(default = "defaults::alternate_watch")]
    pub watch: u32,
    /// Corrected demonstrations added per teaching phase. Default 4.
    #[serde(default = "defaults::alternate_demonstrations")]
    pub demonstrations: u32,
    /// Levenberg–Marquardt iterations of each re-fit, from the weights in force. Default 20.
    #[serde(default = "defaults::alternate_iterations")]
    pub iterations: usize,
}

impl Default for EvolutionConfig {
    fn default() -> Self {
        EvolutionConfig {
            mode: defaults::mode(),
            init: defaults::init(),
            parents: defaults::parents(),
            generations: defaults::generations(),
            gene_map: GeneMap::Thesis,
            mutation: defaults::mutation(),
            bitflip: BitflipConfig::default(),
            small: SmallConfig::default(),
            mixed_bitflip_probability: defaults::mixed_bitflip_probability(),
            trials: TrialScheduleConfig::default(),
            parent_fitness: ParentFitness::Generation,
            best: BestPick::Fitness,
            alternate: None,
        }
    }
}

/// `p_g = max(floor, initial · decay^g)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BitflipConfig {
    /// Default 0.5.
    #[serde(default = "defaults::bitflip_initial")]
    pub initial: f64,
    /// Default 0.99 per generation.
    #[serde(default = "defaults::bitflip_decay")]
    pub decay: f64,
    /// Default 0.025.
    #[serde(default = "defaults::bitflip_floor")]
    pub floor: f64,
}

impl Default for BitflipConfig {
    fn default() -> Self {
        BitflipConfig {
            initial: defaults::bitflip_initial(),
            decay: defaults::bitflip_decay(),
            floor: defaults::bitflip_floor(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmallConfig {
    /// Largest change of one gene. Default 10.
    #[serde(default = "defaults::small_step")]
    pub step: u8,
    /// The share of genes a small mutation moves (not in the thesis below 1): each gene is
    /// moved with this probability, by a uniform integer in [−step, step]. Default 1, the
    /// thesis: every gene. Under the centred gene map one step of every one of a genetic
    /// group's genes moves a taught network's outputs by about as much as its error against
    /// the teacher, which already costs it balls (EXPERIMENTS.md, "kinevo's move"). In (0, 1];
    /// written to files only when set, so every experiment without it keeps its content hash.
    #[serde(
        default = "defaults::small_rate",
        skip_serializing_if = "defaults::is_small_rate"
    )]
    pub rate: f64,
}

impl Default for SmallConfig {
    fn default() -> Self {
        SmallConfig {
            step: defaults::small_step(),
            rate: defaults::small_rate(),
        }
    }
}

/// Trials per individual: start at `initial`; each time a generation's best fitness passes the
/// next threshold, every later generation uses `increment` more. Never lowered.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialScheduleConfig {
    /// Default 4.
    #[serde(default = "defaults::trials_initial")]
    pub initial: u32,
    /// Default 4.
    #[serde(default = "defaults::trials_increment")]
    pub increment: u32,
    /// Increasing best-fitness thresholds. Default [0.5, 0.6, 0.7] (so 4 → 8 → 12 → 16).
    #[serde(default = "defaults::trials_thresholds")]
    pub thresholds: Vec<f64>,
}

impl Default for TrialScheduleConfig {
    fn default() -> Self {
        TrialScheduleConfig {
            initial: defaults::trials_initial(),
            increment: defaults::trials_increment(),
            thresholds: defaults::trials_thresholds(),
        }
    }
}
