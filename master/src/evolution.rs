//! The genetic algorithm's state from one generation to the next: the 2μ candidates (parents
//! first, then one offspring each), the trial schedule and the seeded RNG. It knows nothing of
//! jobs, leases or files: [`crate::run::Run`] feeds it finished evaluations.

use std::collections::HashMap;

use kinevo_sim::experiment::{BestPick, Init, Mode, ParentFitness};
use kinevo_sim::placement::placement_seed;
use kinevo_sim::{Component, Experiment, NetworkShape};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::formula::FitnessFormula;
use crate::genotype::Genotype;
use crate::history::{GenerationRecord, IndividualRecord, TrialRecord};
use crate::mutation::{Mutation, Origin};
use crate::schedule::TrialSchedule;
use crate::selection::select_survivors;

/// One individual to evaluate this generation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Lineage id: kept while the individual survives, new for every offspring.
    pub id: u64,
    pub parent: Option<u64>,
    pub origin: Origin,
    pub genotype: Genotype,
    /// Its trials of earlier generations (`[evolution] parent_fitness = "lifetime"` or
    /// `"lower_bound"`; empty otherwise and for every offspring).
    pub lifetime: Lifetime,
}

/// An individual's trials before this generation: how many, and the sum of their scores.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Lifetime {
    pub trials: u32,
    pub score_sum: f64,
}

impl Lifetime {
    /// The mean score over these trials and this generation's `n`, whose mean is `fitness`. A
    /// failed trial scored 0 and stays in the mean for life.
    pub fn mean_with(&self, fitness: f64, n: usize) -> f64 {
        let n = n as f64;
        (self.score_sum + fitness * n) / (f64::from(self.trials) + n)
    }

    /// These trials and this generation's `n`, whose mean is `fitness`.
    fn with(&self, fitness: f64, n: usize) -> Lifetime {
        Lifetime {
            trials: self.trials + n as u32,
            score_sum: self.score_sum + fitness * n as f64,
        }
    }
}

/// One trial of a generation: which ball placement.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrialSpec {
    pub index: u32,
    pub placement_seed: u64,
}

use crate::formula::{individual_fitness, trial_scores};
pub use kinevo_sim::trial::TrialOutcome;

/// The portable state of the ChaCha generator: seed, stream and position.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RngState {
    pub seed: [u8; 32],
    pub stream: u64,
    pub word_pos: u128,
}

impl RngState {
    fn of(rng: &ChaCha8Rng) -> Self {
        RngState {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos(),
        }
    }

    fn restore(&self) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(self.word_pos);
        rng
    }
}

/// Everything a checkpoint needs to continue the evolution bit-identically.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvolutionState {
    /// The generation the candidates belong to (not yet evaluated).
    pub generation: u32,
    pub trial_level: usize,
    pub next_id: u64,
    pub candidates: Vec<Candidate>,
    pub rng: RngState,
}

/// The population and its schedule.
#[derive(Clone, Debug)]
pub struct Evolution {
    seed: u64,
    parents: usize,
    generations: u32,
    mutation: Mutation,
    parent_fitness: ParentFitness,
    best: BestPick,
    schedule: TrialSchedule,
    rng: ChaCha8Rng,
    generation: u32,
    next_id: u64,
    candidates: Vec<Candidate>,
}

impl Evolution {
    /// Generation 0 of `experiment`: μ initial parents and one offspring of each.
    pub fn new(experiment: &Experiment) -> Self {
        let ev = &experiment.evolution;
        let genes = NetworkShape::of(experiment).genetic_weights();
        let mut rng = ChaCha8Rng::seed_from_u64(experiment.seed);
        let initial: Vec<Candidate> = (0..ev.parents as u64)
            .map(|id| Candidate {
                id,
                parent: None,
                origin: Origin::Initial,
                genotype: match (ev.mode, ev.init) {
                    (Mode::Combined, Init::Zero) => Genotype::zero(genes, ev.gene_map),
                    _ => Genotype::random(genes, &mut rng),
                },
                lifetime: Lifetime::default(),
            })
            .collect();
        let mut evolution = Evolution {
            seed: experiment.seed,
            parents: ev.parents,
            generations: ev.generations,
            mutation: Mutation::new(ev),
            parent_fitness: ev.parent_fitness,
            best: ev.best,
            schedule: TrialSchedule::new(&ev.trials),
            rng,
            generation: 0,
            next_id: ev.parents as u64,
            candidates: Vec::new(),
        };
        evolution.candidates = with_offspring(
            &evolution.mutation,
            initial,
            0,
            &mut evolution.rng,
            &mut evolution.next_id,
        );
        evolution
    }

    /// Continues from a checkpoint's state.
    pub fn restore(experiment: &Experiment, state: &EvolutionState) -> Self {
        let ev = &experiment.evolution;
        Evolution {
            seed: experiment.seed,
            parents: ev.parents,
            generations: ev.generations,
            mutation: Mutation::new(ev),
            parent_fitness: ev.parent_fitness,
            best: ev.best,
            schedule: TrialSchedule::new(&ev.trials).with_level(state.trial_level),
            rng: state.rng.restore(),
            generation: state.generation,
            next_id: state.next_id,
            candidates: state.candidates.clone(),
        }
    }

    /// The state to checkpoint.
    pub fn state(&self) -> EvolutionState {
        EvolutionState {
            generation: self.generation,
            trial_level: self.schedule.level(),
            next_id: self.next_id,
            candidates: self.candidates.clone(),
            rng: RngState::of(&self.rng),
        }
    }

    /// The generation whose candidates are waiting to be evaluated.
    pub fn generation(&self) -> u32 {
        self.generation
    }

    /// Generations the run lasts.
    pub fn generations(&self) -> u32 {
        self.generations
    }

    /// True once every generation has been evaluated.
    pub fn is_finished(&self) -> bool {
        self.generation >= self.generations
    }

    /// Parents first, then their offspring in the same order.
    pub fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }

    /// Per candidate, the first earlier candidate with the same genes, if any (the candidate is
    /// then a *twin*): its trials on this generation's placements are that one's, bit for bit (a
    /// trial depends on the experiment, the genes and the placement alone), so that it need not
    /// be simulated again.
    pub fn twins(&self) -> Vec<Option<u32>> {
        let mut first: HashMap<&[u8], u32> = HashMap::with_capacity(self.candidates.len());
        self.candidates
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let i = i as u32;
                let t = *first.entry(c.genotype.0.as_slice()).or_insert(i);
                (t != i).then_some(t)
            })
            .collect()
    }

    /// Trials per individual this generation.
    pub fn trials_per_individual(&self) -> u32 {
        self.schedule.trials()
    }

    /// This generation's placements: the same for every candidate.
    pub fn trials(&self) -> Vec<TrialSpec> {
        (0..self.schedule.trials())
            .map(|index| TrialSpec {
                index,
                placement_seed: placement_seed(self.seed, self.generation, index),
            })
            .collect()
    }

    /// Scores the finished generation, selects the survivors, makes the next generation's
    /// offspring and returns the generation's history record. `outcomes[i]` are candidate `i`'s
    /// trials, in trial order.
    pub fn advance(
        &mut self,
        formula: &FitnessFormula,
        outcomes: &[Vec<TrialOutcome>],
    ) -> GenerationRecord {
        self.advance_then(formula, outcomes, |_| ()).0
    }

    /// [`Self::advance`], also calling `then` on the record as soon as it is built, on the
    /// thread that built it while the offspring are drawn (the run completes it and spells its
    /// history line there).
    pub fn advance_then<T: Send>(
        &mut self,
        formula: &FitnessFormula,
        outcomes: &[Vec<TrialOutcome>],
        then: impl FnOnce(&mut GenerationRecord) -> T + Send,
    ) -> (GenerationRecord, T) {
        assert_eq!(
            outcomes.len(),
            self.candidates.len(),
            "one outcome list per candidate"
        );
        let fitness: Vec<f64> = outcomes
            .iter()
            .map(|trials| individual_fitness(formula, trials))
            .collect();
        // With `parent_fitness = "lifetime"` or `"lower_bound"`: the mean over every trial each
        // candidate has had.
        let lifetime = self.parent_fitness.keeps_lifetimes().then(|| {
            self.candidates
                .iter()
                .zip(&fitness)
                .zip(outcomes)
                .map(|((c, &f), trials)| c.lifetime.mean_with(f, trials.len()))
                .collect::<Vec<f64>>()
        });
        // With `parent_fitness = "lower_bound"` or `best = "lower_bound"`: less two standard
        // errors (validation pairs both with lifetimes).
        let bounded =
            self.parent_fitness == ParentFitness::LowerBound || self.best == BestPick::LowerBound;
        let lower_bound = match &lifetime {
            Some(lifetime) if bounded => Some(lower_bounds(
                formula,
                &self.candidates,
                &fitness,
                lifetime,
                outcomes,
            )),
            _ => None,
        };
        // What selection ranks by.
        let ranked = match (self.parent_fitness, &lifetime, &lower_bound) {
            (ParentFitness::LowerBound, _, Some(bound)) => bound,
            (ParentFitness::Lifetime, Some(lifetime), _) => lifetime,
            _ => &fitness,
        };
        let survivors = select_survivors(ranked, self.parents);
        let parents: Vec<Candidate> = survivors
            .iter()
            .map(|&i| {
                let c = &self.candidates[i];
                Candidate {
                    origin: Origin::Survivor,
                    lifetime: match lifetime {
                        Some(_) => c.lifetime.with(fitness[i], outcomes[i].len()),
                        None => Lifetime::default(),
                    },
                    ..c.clone()
                }
            })
            .collect();
        // The record (every trial of every candidate) and the offspring (a random draw per
        // bit) are the two dear halves of a commit, and independent: build them side by side.
        let mut rng = self.rng.clone();
        let mut next_id = self.next_id;
        let (record, candidates) = std::thread::scope(|scope| {
            let record = scope.spawn(|| {
                let ranks = Ranks {
                    fitness: &fitness,
                    lifetime: lifetime.as_deref(),
                    lower_bound: lower_bound.as_deref(),
                };
                let mut record = self.record(ranks, &survivors, outcomes);
                let then = then(&mut record);
                (record, then)
            });
            let candidates = with_offspring(
                &self.mutation,
                parents,
                self.generation + 1,
                &mut rng,
                &mut next_id,
            );
            (
                record.join().expect("building a record does not panic"),
                candidates,
            )
        });
        self.schedule.observe(record.0.best_fitness);
        self.rng = rng;
        self.next_id = next_id;
        self.generation += 1;
        self.candidates = candidates;
        record
    }

    fn record(
        &self,
        ranks: Ranks<'_>,
        survivors: &[usize],
        outcomes: &[Vec<TrialOutcome>],
    ) -> GenerationRecord {
        let fitness = ranks.fitness;
        let mut sums = [0.0f64; Component::COUNT];
        let mut trials = 0usize;
        let mut failed_trials = 0u32;
        for outcome in outcomes.iter().flatten() {
            for (sum, v) in sums.iter_mut().zip(outcome.components.as_slice()) {
                *sum += v;
            }
            trials += 1;
            failed_trials += u32::from(outcome.failure.is_some());
        }
        let component_means = sums.iter().map(|s| s / trials.max(1) as f64).collect();
        let mut selected = vec![false; self.candidates.len()];
        for &i in survivors {
            selected[i] = true;
        }
        let individuals = self
            .candidates
            .iter()
            .zip(outcomes)
            .enumerate()
            .map(|(i, (c, trials))| IndividualRecord {
                candidate: i as u32,
                id: c.id,
                parent: c.parent,
                origin: c.origin,
                genes: c.genotype.to_hex(),
                fitness: fitness[i],
                lifetime_fitness: ranks.lifetime.map(|l| l[i]),
                lower_bound: ranks.lower_bound.map(|l| l[i]),
                selected: selected[i],
                trials: trials.iter().map(TrialRecord::of).collect(),
            })
            .collect();
        GenerationRecord {
            generation: self.generation,
            trials_per_individual: self.schedule.trials(),
            placement_seeds: self.trials().iter().map(|t| t.placement_seed).collect(),
            mutation_rate: self.mutation.reported_rate(self.generation),
            best_fitness: fitness.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            mean_fitness: fitness.iter().sum::<f64>() / fitness.len() as f64,
            worst_fitness: fitness.iter().copied().fold(f64::INFINITY, f64::min),
            component_names: Component::names().iter().map(|n| n.to_string()).collect(),
            component_means,
            failed_trials,
            teaching: None,
            individuals,
        }
    }
}

/// What each candidate of a generation was ranked by, in candidate order.
#[derive(Clone, Copy)]
struct Ranks<'a> {
    fitness: &'a [f64],
    lifetime: Option<&'a [f64]>,
    lower_bound: Option<&'a [f64]>,
}

/// Standard errors a lower bound lies below the mean (`best` or `parent_fitness =
/// "lower_bound"`): about the 2.5th percentile of the mean's sampling distribution.
const LOWER_BOUND_SIGMAS: f64 = 2.0;

/// Each candidate's lifetime fitness less [`LOWER_BOUND_SIGMAS`] standard errors: the spread of
/// one trial's score pooled over this generation's candidates (each about its own mean), over
/// the √ of the candidate's trials since birth. Pooled because 4–16 trials of one candidate
/// say little about its own spread; this generation's because its trials are the ones at hand
/// (a lifetime keeps only a count and a sum).
fn lower_bounds(
    formula: &FitnessFormula,
    candidates: &[Candidate],
    fitness: &[f64],
    lifetime: &[f64],
    outcomes: &[Vec<TrialOutcome>],
) -> Vec<f64> {
    let (mut squares, mut degrees) = (0.0, 0usize);
    for (trials, &mean) in outcomes.iter().zip(fitness) {
        squares += trial_scores(formula, trials)
            .map(|x| (x - mean).powi(2))
            .sum::<f64>();
        degrees += trials.len().saturating_sub(1);
    }
    // One trial each (no spread to pool), or a formula whose squared deviations overflow: the
    // bound is the lifetime fitness itself, never a non-finite number in the history.
    let spread = if degrees == 0 || !squares.is_finite() {
        0.0
    } else {
        (squares / degrees as f64).sqrt()
    };
    candidates
        .iter()
        .zip(lifetime)
        .zip(outcomes)
        .map(|((c, &mean), trials)| {
            let n = f64::from(c.lifetime.trials) + trials.len() as f64;
            mean - LOWER_BOUND_SIGMAS * spread / n.max(1.0).sqrt()
        })
        .collect()
}

/// The next generation: the parents, then one offspring of each, numbered from `next_id`.
fn with_offspring(
    mutation: &Mutation,
    parents: Vec<Candidate>,
    generation: u32,
    rng: &mut ChaCha8Rng,
    next_id: &mut u64,
) -> Vec<Candidate> {
    let mut all = parents.clone();
    for parent in &parents {
        let (genotype, origin) = mutation.offspring(&parent.genotype, generation, rng);
        all.push(Candidate {
            id: *next_id,
            parent: Some(parent.id),
            origin,
            genotype,
            lifetime: Lifetime::default(),
        });
        *next_id += 1;
    }
    all
}

#[cfg(test)]
mod tests {
    use super::*;
    use kinevo_sim::FitnessComponents;
    use kinevo_sim::experiment::GeneMap;

    fn experiment(extra: &str) -> Experiment {
        Experiment::from_toml_str(&format!(
            "name = \"t\"\nseed = 9\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"pure\"\nparents = 4\n{extra}\n\
             [fitness]\nformula = \"dist\"\n"
        ))
        .unwrap()
    }

    fn outcomes_from(e: &Evolution, score: impl Fn(&Candidate) -> f64) -> Vec<Vec<TrialOutcome>> {
        e.candidates()
            .iter()
            .map(|c| {
                let mut comps = FitnessComponents::default();
                comps.set(Component::Dist, score(c));
                vec![
                    TrialOutcome {
                        components: comps,
                        failure: None
                    };
                    e.trials_per_individual() as usize
                ]
            })
            .collect()
    }

    #[test]
    fn a_twin_is_a_later_candidate_with_an_earlier_ones_genes() {
        let zero_start = Experiment::from_toml_str(
            "name = \"t\"\nseed = 9\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"combined\"\n\
             init = \"zero\"\nmutation = \"small\"\nparents = 4\n[fitness]\nformula = \"dist\"\n",
        )
        .unwrap();
        let e = Evolution::new(&zero_start);
        let twins = e.twins();
        // The four initial parents are one genotype, run once.
        assert_eq!(twins[..4], [None, Some(0), Some(0), Some(0)]);
        for (c, twin) in twins.iter().enumerate() {
            let genes = &e.candidates()[c].genotype;
            match twin {
                Some(t) => {
                    assert!(*t < c as u32 && twins[*t as usize].is_none());
                    assert_eq!(genes, &e.candidates()[*t as usize].genotype);
                }
                None => assert!(e.candidates()[..c].iter().all(|o| &o.genotype != genes)),
            }
        }
        // Random genes: every candidate its own.
        assert!(
            Evolution::new(&experiment(""))
                .twins()
                .iter()
                .all(Option::is_none)
        );
    }

    #[test]
    fn parents_come_first_and_each_has_one_offspring() {
        let e = Evolution::new(&experiment(""));
        let c = e.candidates();
        assert_eq!(c.len(), 8);
        for i in 0..4 {
            assert_eq!(c[i].origin, Origin::Initial);
            assert_eq!(c[4 + i].parent, Some(c[i].id));
        }
    }

    #[test]
    fn a_trial_without_a_finite_score_scores_zero_and_the_fitness_stays_finite() {
        let trial = |dist: f64| {
            let mut components = FitnessComponents::default();
            components.set(kinevo_sim::Component::Dist, dist);
            TrialOutcome {
                components,
                failure: None,
            }
        };
        // Finite for every component in [0, 1], infinite for a (corrupt) dist of 1.5.
        let formula = FitnessFormula::parse("1/(1.5-dist)").unwrap();
        assert_eq!(individual_fitness(&formula, &[trial(1.5), trial(1.0)]), 1.0);
        let huge = FitnessFormula::parse("1e308*dist").unwrap();
        let f = individual_fitness(&huge, &[trial(1.0), trial(1.0)]);
        assert!(f.is_finite() && f > 9e307, "{f}");
    }

    #[test]
    fn survivors_are_re_evaluated_and_the_best_mu_survive() {
        let formula = FitnessFormula::parse("dist").unwrap();
        let mut e = Evolution::new(&experiment(""));
        let score = |c: &Candidate| f64::from(c.genotype.0[0]) / 255.0;
        let outcomes = outcomes_from(&e, score);
        let mut best: Vec<(f64, u64)> = e.candidates().iter().map(|c| (score(c), c.id)).collect();
        best.sort_by(|a, b| b.0.total_cmp(&a.0));
        let record = e.advance(&formula, &outcomes);
        assert_eq!(record.individuals.iter().filter(|i| i.selected).count(), 4);
        let kept: Vec<u64> = e.candidates()[..4].iter().map(|c| c.id).collect();
        assert_eq!(kept, best[..4].iter().map(|b| b.1).collect::<Vec<_>>());
        assert!(
            e.candidates()[..4]
                .iter()
                .all(|c| c.origin == Origin::Survivor)
        );
        assert_eq!(e.generation(), 1);
    }

    /// Generation 0: the parents score 0.8 and their offspring 0.1; generation 1: the parents
    /// 0.5 (bad luck) and the new offspring 0.6.
    fn two_generations(extra: &str) -> (Evolution, GenerationRecord) {
        let formula = FitnessFormula::parse("dist").unwrap();
        // Four trials in both generations.
        let fixed = format!("{extra}[evolution.trials]\nthresholds = []\n");
        let mut e = Evolution::new(&experiment(&fixed));
        let first: Vec<u64> = e.candidates()[..4].iter().map(|c| c.id).collect();
        let o = outcomes_from(&e, |c| if first.contains(&c.id) { 0.8 } else { 0.1 });
        e.advance(&formula, &o);
        let o = outcomes_from(&e, |c| if first.contains(&c.id) { 0.5 } else { 0.6 });
        let record = e.advance(&formula, &o);
        (e, record)
    }

    #[test]
    fn by_generation_an_unlucky_parent_gives_way_to_a_better_scoring_offspring() {
        let (e, record) = two_generations("");
        assert!(e.candidates()[..4].iter().all(|c| c.parent.is_some()));
        assert!(
            record
                .individuals
                .iter()
                .all(|i| i.lifetime_fitness.is_none())
        );
        assert!(
            e.candidates()
                .iter()
                .all(|c| c.lifetime == Lifetime::default())
        );
    }

    #[test]
    fn by_lifetime_a_parent_is_ranked_by_all_its_trials_and_keeps_its_place() {
        let (e, record) = two_generations("parent_fitness = \"lifetime\"\n");
        // The parents' mean over 8 trials is 0.65, above the offspring's 0.6 on their 4.
        assert!(e.candidates()[..4].iter().all(|c| c.parent.is_none()));
        for ind in &record.individuals {
            let expected = if ind.candidate < 4 { 0.65 } else { 0.6 };
            assert!((ind.lifetime_fitness.unwrap() - expected).abs() < 1e-12);
            assert_eq!(ind.selected, ind.candidate < 4);
        }
        // The generation's own fitness is recorded as ever; the best is what selection ranked.
        assert_eq!(record.best_fitness, 0.6);
        assert!(record.best_candidate().unwrap().0 < 4);
        let survivor = &e.candidates()[0].lifetime;
        assert_eq!(survivor.trials, 8);
        assert!((survivor.score_sum - (0.8 * 4.0 + 0.5 * 4.0)).abs() < 1e-12);
        assert!(
            e.candidates()[4..]
                .iter()
                .all(|c| c.lifetime == Lifetime::default())
        );
    }

    /// Like [`outcomes_from`], but a candidate's trials alternate `spread(c)` above and below
    /// its score.
    fn outcomes_spread(
        e: &Evolution,
        score: impl Fn(&Candidate) -> f64,
        spread: impl Fn(&Candidate) -> f64,
    ) -> Vec<Vec<TrialOutcome>> {
        let mut outcomes = outcomes_from(e, score);
        for (c, trials) in e.candidates().iter().zip(&mut outcomes) {
            for (t, trial) in trials.iter_mut().enumerate() {
                let sign = if t % 2 == 0 { 1.0 } else { -1.0 };
                let v = trial.components.get(Component::Dist) + sign * spread(c);
                trial.components.set(Component::Dist, v);
            }
        }
        outcomes
    }

    /// Generation 0: the parents score 0.8 ± 0.1, their offspring 0.1 ± 0.1; generation 1: the
    /// parents 0.5 ± 0.3 (bad luck: lifetime 0.65 over 8 trials) and the new offspring 0.7 ±
    /// 0.2 (their first 4 trials). The evolution after both, and generation 1's record.
    fn a_lucky_newcomer(parent_fitness: &str, best: &str) -> (Evolution, GenerationRecord) {
        let formula = FitnessFormula::parse("dist").unwrap();
        let fixed = format!(
            "parent_fitness = \"{parent_fitness}\"\n{best}[evolution.trials]\nthresholds = []\n"
        );
        let mut e = Evolution::new(&experiment(&fixed));
        let first: Vec<u64> = e.candidates()[..4].iter().map(|c| c.id).collect();
        let o = outcomes_spread(
            &e,
            |c| if first.contains(&c.id) { 0.8 } else { 0.1 },
            |_| 0.1,
        );
        e.advance(&formula, &o);
        let is_first = |c: &Candidate| first.contains(&c.id);
        let o = outcomes_spread(
            &e,
            |c| if is_first(c) { 0.5 } else { 0.7 },
            |c| if is_first(c) { 0.3 } else { 0.2 },
        );
        let record = e.advance(&formula, &o);
        (e, record)
    }

    /// Two standard errors below each lifetime fitness, the spread pooled over the generation:
    /// sqrt((4 · 4 · 0.09 + 4 · 4 · 0.04) / (8 · 3)). (Each candidate's own spread would rank
    /// the newcomers first: 0.7 − 0.23 against 0.65 − 0.24.)
    fn assert_bounds(record: &GenerationRecord) {
        let spread = ((16.0f64 * 0.09 + 16.0 * 0.04) / 24.0).sqrt();
        for ind in &record.individuals {
            let (mean, n) = if ind.candidate < 4 {
                (0.65, 8.0f64)
            } else {
                (0.7, 4.0)
            };
            let expected = mean - 2.0 * spread / n.sqrt();
            assert!(
                (ind.lower_bound.unwrap() - expected).abs() < 1e-12,
                "{ind:?}"
            );
        }
    }

    #[test]
    fn by_lower_bound_the_best_is_a_parent_known_over_many_trials_not_a_lucky_newcomer() {
        let (e_fitness, by_fitness) = a_lucky_newcomer("lifetime", "");
        let (e_bound, by_bound) = a_lucky_newcomer("lifetime", "best = \"lower_bound\"\n");
        // Selection is the same (the newcomers' lifetime fitness is higher), and so is all the
        // rest but the bounds.
        assert!(by_bound.individuals[4..].iter().all(|i| i.selected));
        assert_eq!(e_fitness.state(), e_bound.state());
        let mut unbounded = by_bound.clone();
        for ind in &mut unbounded.individuals {
            ind.lower_bound = None;
        }
        assert_eq!(unbounded, by_fitness);
        assert!(by_fitness.best_candidate().unwrap().0 >= 4);
        assert_bounds(&by_bound);
        // The best named is a parent that selection has just dropped.
        let (best, ind) = by_bound.best_candidate().unwrap();
        assert!(best < 4 && !ind.selected);
    }

    #[test]
    fn selected_by_lower_bound_a_parent_known_over_many_trials_keeps_its_place_against_a_lucky_newcomer()
     {
        let (_, record) = a_lucky_newcomer("lower_bound", "");
        assert_bounds(&record);
        for ind in &record.individuals {
            assert_eq!(ind.selected, ind.candidate < 4, "{ind:?}");
            assert!(ind.lifetime_fitness.is_some());
        }
        assert!(record.best_candidate().unwrap().0 < 4);
    }

    #[test]
    fn with_one_trial_each_there_is_no_spread_to_pool_and_the_bound_is_the_lifetime_fitness() {
        let formula = FitnessFormula::parse("dist").unwrap();
        let mut e = Evolution::new(&experiment(
            "parent_fitness = \"lower_bound\"\n[evolution.trials]\ninitial = 1\nthresholds = []\n",
        ));
        let o = outcomes_from(&e, |c| f64::from(c.genotype.0[0]) / 255.0);
        let record = e.advance(&formula, &o);
        for ind in &record.individuals {
            assert_eq!(ind.lower_bound, ind.lifetime_fitness);
        }
    }

    #[test]
    fn restore_continues_bit_identically() {
        let formula = FitnessFormula::parse("dist").unwrap();
        let score = |c: &Candidate| f64::from(c.genotype.0[1]) / 255.0;
        for extra in [
            "",
            "parent_fitness = \"lifetime\"\n",
            "parent_fitness = \"lifetime\"\nbest = \"lower_bound\"\n",
            "parent_fitness = \"lower_bound\"\n",
        ] {
            let mut a = Evolution::new(&experiment(extra));
            let o = outcomes_from(&a, score);
            a.advance(&formula, &o);
            let mut b = Evolution::restore(&experiment(extra), &a.state());
            for _ in 0..3 {
                // Spread trials, so that the bounds are not the lifetimes themselves.
                let (oa, ob) = (
                    outcomes_spread(&a, score, |_| 0.01),
                    outcomes_spread(&b, score, |_| 0.01),
                );
                assert_eq!(a.advance(&formula, &oa), b.advance(&formula, &ob));
            }
            assert_eq!(a.state(), b.state());
        }
    }

    #[test]
    fn zero_init_starts_at_the_zero_gene_of_the_gene_map() {
        for (map, spelling, gene) in [
            (GeneMap::Thesis, "", 127u8),
            (GeneMap::Centred, "gene_map = \"centred\"\n", 128),
        ] {
            let e = Evolution::new(
                &Experiment::from_toml_str(&format!(
                    "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution]\ninit = \"zero\"\n\
                     parents = 2\n{spelling}mutation = \"small\"\n[fitness]\nformula = \"dist\"\n"
                ))
                .unwrap(),
            );
            let first = &e.candidates()[..2];
            assert!(
                first
                    .iter()
                    .all(|c| c.genotype.0.iter().all(|&g| g == gene))
            );
            assert!(
                first
                    .iter()
                    .all(|c| c.genotype == Genotype::zero(c.genotype.len(), map))
            );
            assert_eq!(e.candidates()[0].genotype.len(), 23 * 8 + 8 * 10);
        }
    }
}
