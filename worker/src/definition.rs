//! The experiment as the worker runs it, and the cache of them keyed by hash: all the state a
//! worker keeps, none of which the master needs.

use std::collections::HashMap;
use std::sync::Arc;

use kinevo_proto::v1 as pb;
use kinevo_sim::demo_distance::TaughtReference;
use kinevo_sim::{Component, Experiment, NetworkShape};
use tonic::Status;

/// An experiment as the worker runs it.
#[derive(Debug)]
pub(crate) struct Definition {
    pub(crate) experiment: Experiment,
    pub(crate) shape: NetworkShape,
    pub(crate) kinesthetic: Vec<f64>,
    /// What `demo_dist` compares with, when the formula uses it.
    pub(crate) taught: Option<TaughtReference>,
}

impl Definition {
    /// The experiment of a `GetExperiment` reply, with the demonstrations rebuilt (seconds of
    /// simulation) when the formula uses `demo_dist`.
    pub(crate) fn of(reply: &pb::GetExperimentResponse) -> Result<Self, String> {
        let experiment =
            Experiment::from_toml_str(&reply.experiment_toml).map_err(|e| e.to_string())?;
        let shape = NetworkShape::of(&experiment);
        let demo_dist = Component::DemoDist.name();
        let taught = if reply.formula_components.iter().any(|c| c == demo_dist)
            && !reply.kinesthetic_weights.is_empty()
        {
            Some(
                TaughtReference::of_experiment(&experiment, &reply.kinesthetic_weights)
                    .map_err(|e| e.to_string())?,
            )
        } else {
            None
        };
        Ok(Definition {
            experiment,
            shape,
            kinesthetic: reply.kinesthetic_weights.clone(),
            taught,
        })
    }
}

/// Whether the master scores the components this build measures, in the same order.
pub(crate) fn check_components(master: &[String]) -> Result<(), Status> {
    let ours = Component::names();
    if master != ours {
        // Another build: its reports would be read in the wrong order.
        return Err(Status::invalid_argument(format!(
            "the master scores components {master:?}, this worker measures {ours:?}: run one kinevo build on master and workers"
        )));
    }
    Ok(())
}

/// The experiments this worker has run, by hash, and which of them the master runs now.
#[derive(Debug, Default)]
pub(crate) struct Definitions {
    by_hash: HashMap<String, Arc<Definition>>,
    /// The hash of the experiment the master runs, as last fetched.
    current: Option<String>,
}

impl Definitions {
    /// The hash of the experiment the master runs, as last fetched; `None` when it must be
    /// fetched (first, or again).
    pub(crate) fn current(&self) -> Option<&str> {
        self.current.as_deref()
    }

    /// The master may run another experiment now: the next round fetches it again. The
    /// definitions stay cached, so coming back to one costs no rebuilding.
    pub(crate) fn forget_current(&mut self) {
        self.current = None;
    }

    /// Whether the experiment `hash` is built already.
    pub(crate) fn knows(&self, hash: &str) -> bool {
        self.by_hash.contains_key(hash)
    }

    pub(crate) fn insert(&mut self, hash: String, definition: Definition) {
        self.by_hash.insert(hash, Arc::new(definition));
    }

    /// The master runs experiment `hash`, which [`Definitions::insert`] has built.
    pub(crate) fn set_current(&mut self, hash: String) {
        self.current = Some(hash);
    }

    /// The built experiment `hash`; it must be known.
    pub(crate) fn get(&self, hash: &str) -> Arc<Definition> {
        self.by_hash[hash].clone()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A `GetExperiment` reply for a small pure-mode experiment named `name`.
    pub(crate) fn reply(name: &str, hash: &str) -> pb::GetExperimentResponse {
        pb::GetExperimentResponse {
            experiment_hash: hash.into(),
            experiment_toml: format!(
                "name = \"{name}\"\nseed = 3\n[task]\nkind = \"grasp\"\nsteps = 20\n[evolution]\nmode = \"pure\"\n\
                 parents = 1\ngenerations = 1\n[evolution.trials]\ninitial = 1\nthresholds = []\n[fitness]\nformula = \"dist\"\n"
            ),
            kinesthetic_weights: Vec::new(),
            component_names: Component::names().into_iter().map(String::from).collect(),
            formula_components: vec!["dist".into()],
        }
    }

    #[test]
    fn a_reply_becomes_its_experiment_without_demonstrations_unless_demo_dist_is_scored() {
        let definition = Definition::of(&reply("one", "h1")).unwrap();
        assert_eq!(definition.experiment.name, "one");
        assert!(definition.taught.is_none());
        assert!(definition.kinesthetic.is_empty());
        let broken = pb::GetExperimentResponse {
            experiment_toml: "not toml [".into(),
            ..reply("one", "h1")
        };
        assert!(Definition::of(&broken).is_err());
    }

    #[test]
    fn a_stale_experiment_is_fetched_again_and_the_new_one_replaces_it() {
        let mut definitions = Definitions::default();
        assert_eq!(definitions.current(), None, "nothing fetched yet");
        definitions.insert("h1".into(), Definition::of(&reply("one", "h1")).unwrap());
        definitions.set_current("h1".into());
        assert_eq!(definitions.current(), Some("h1"));
        let first = definitions.get("h1");

        // The master said the experiment is stale: the next round fetches it.
        definitions.forget_current();
        assert_eq!(definitions.current(), None);

        // The master now runs another experiment: it becomes current.
        assert!(!definitions.knows("h2"), "h2 must be built");
        definitions.insert("h2".into(), Definition::of(&reply("two", "h2")).unwrap());
        definitions.set_current("h2".into());
        assert_eq!(definitions.current(), Some("h2"));
        assert_eq!(definitions.get("h2").experiment.name, "two");

        // Back to the first: known, so not rebuilt.
        definitions.forget_current();
        assert!(definitions.knows("h1"));
        definitions.set_current("h1".into());
        assert!(Arc::ptr_eq(&definitions.get("h1"), &first));
    }

    #[test]
    fn a_master_of_another_build_scoring_other_components_is_an_invalid_argument() {
        let ours: Vec<String> = Component::names().into_iter().map(String::from).collect();
        assert!(check_components(&ours).is_ok());
        let mut reordered = ours.clone();
        reordered.reverse();
        for master in [reordered, ours[1..].to_vec()] {
            let status = check_components(&master).unwrap_err();
            assert_eq!(status.code(), tonic::Code::InvalidArgument);
            assert!(
                status
                    .message()
                    .contains("run one kinevo build on master and workers"),
                "{}",
                status.message()
            );
        }
    }
}
