//! The experiment schema: one serde type per concern, loaded from TOML with unknown fields
//! rejected. Every number of an experiment lives here, with its default documented, so that a
//! preset file says everything that differs from the thesis and nothing else.
//!
//! ```
//! let e = kinevo_sim::Experiment::from_toml_str(r#"
//!     name = "doc"
//!     [task]
//!     kind = "grasp"
//!     [fitness]
//!     formula = "0.1*dist + 0.2*touch + 0.5*grasp + 0.2*grasp_succ"
//! "#).unwrap();
//! assert_eq!(e.task.steps(), 320);
//! assert_eq!(e.evolution.parents, 20);
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// What can be wrong with an experiment file.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("cannot read experiment file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("experiment file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("experiment {name:?}: {message}")]
    Invalid { name: String, message: String },
}

/// A whole experiment: which task, which network, how it evolves and how it is scored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Short name, shown in logs and status (e.g. `grasp-combined-small`).
    pub name: String,
    /// One line for people; not used by the program.
    #[serde(default)]
    pub description: String,
    /// Seeds the master's RNG (initial genes, mutations) and every trial placement. Default 1.
    #[serde(default = "defaults::seed")]
    pub seed: u64,
    pub task: TaskConfig,
    #[serde(default)]
    pub scene: SceneConfig,
    #[serde(default)]
    pub network: NetworkConfig,
    #[serde(default)]
    pub evolution: EvolutionConfig,
    pub fitness: FitnessConfig,
    #[serde(default)]
    pub teaching: TeachingConfig,
}

mod evolution;
mod network;
mod scene;
mod task;
mod teaching;

pub(crate) mod defaults;

pub use evolution::*;
pub use network::*;
pub use scene::*;
pub use task::*;
pub use teaching::*;

impl Experiment {
    /// Parses and validates an experiment; `origin` names the source in error messages.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, ExperimentError> {
        let experiment: Experiment = toml::from_str(text).map_err(|e| ExperimentError::Parse {
            path: origin.to_owned(),
            // toml's messages span several lines with a source excerpt; keep the first, which
            // names the field and the position.
            message: one_line(&e.to_string()),
        })?;
        // Checked with every default filled in, so that a window is checked against the
        // defaults it is combined with.
        let experiment = experiment.resolve();
        experiment.validate()?;
        Ok(experiment)
    }

    /// [`Experiment::from_toml`] for text without a file name.
    pub fn from_toml_str(text: &str) -> Result<Self, ExperimentError> {
        Self::from_toml(text, Path::new("<text>"))
    }

    /// Reads, parses and validates an experiment file.
    pub fn load(path: &Path) -> Result<Self, ExperimentError> {
        let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// The same experiment with every task default written out, as stored in a run directory.
    pub fn resolve(mut self) -> Self {
        let t = &mut self.task;
        let d = t.kind.defaults();
        t.steps = Some(t.steps());
        if let Some(off) = d.table_off_steps {
            t.table_off_steps.get_or_insert(off);
        }
        if let Some((off, on)) = d.table_off_between {
            t.table_off_at.get_or_insert(off);
            t.table_on_at.get_or_insert(on);
        }
        self
    }

    /// The canonical TOML text of the resolved experiment.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("an experiment always serialises to TOML")
    }

    /// Hex SHA-256 over the canonical TOML and the fixed kinesthetic weights: what a worker must
    /// hold to be given jobs.
    pub fn content_hash(&self, kinesthetic_weights: &[f64]) -> String {
        let mut h = Sha256::new();
        h.update(self.to_toml().as_bytes());
        for w in kinesthetic_weights {
            h.update(w.to_bits().to_le_bytes());
        }
        hex::encode(h.finalize())
    }

    fn invalid(&self, message: impl Into<String>) -> ExperimentError {
        ExperimentError::Invalid {
            name: self.name.clone(),
            message: message.into(),
        }
    }

    /// `[teaching.dagger]`: every count in range, the finger's anticipation within τ.
    fn validate_dagger(&self, d: &DaggerConfig) -> Result<(), ExperimentError> {
        let kind = self.task.kind;
        let tau = self.teaching.anticipation(kind);
        for (name, value, range) in [
            ("rounds", u64::from(d.rounds), 1..=MAX_DAGGER_ROUNDS),
            ("rollouts", u64::from(d.rollouts), 1..=MAX_DEMONSTRATIONS),
            (
                "label_every",
                u64::from(d.label_every),
                1..=u64::from(self.task.steps().saturating_sub(1)),
            ),
            ("iterations", d.iterations as u64, 1..=1000),
            (
                "score_placements",
                u64::from(d.score_placements()),
                1..=MAX_SCORE_PLACEMENTS,
            ),
            (
                "grip_weight",
                u64::from(d.grip_weight()),
                1..=MAX_GRIP_WEIGHT,
            ),
            (
                "horizon",
                u64::from(d.horizon.unwrap_or(tau)),
                1..=u64::from(self.task.steps()),
            ),
            (
                "finger_anticipation",
                u64::from(d.finger_anticipation.unwrap_or(0)),
                0..=u64::from(d.horizon.unwrap_or(tau)),
            ),
        ] {
            if !range.contains(&value) {
                return Err(self.invalid(format!(
                    "teaching.dagger.{name} is {value}; it must be in {}..={}",
                    range.start(),
                    range.end()
                )));
            }
        }
        if let Some(a) = d.rollout_noise {
            if !(a > 0.0 && a <= 0.2) {
                return Err(self.invalid(format!(
                    "teaching.dagger.rollout_noise is {a}; it must be in (0, 0.2] (a share of each joint's range), or left out for none"
                )));
            }
            if self.network.arm_offset.is_some() {
                // An offset output held off by `a` moves the set-point by 2·r·a every step: a
                // drift, not the posture error the noise stands for.
                return Err(self.invalid(
                    "teaching.dagger.rollout_noise cannot be combined with network.arm_offset: an offset output held off would drift the arm every step; remove one of them",
                ));
            }
        }
        if !(d.push > 0.0 && d.push <= 10.0) {
            return Err(self.invalid(format!(
                "teaching.dagger.push is {}; it must be in (0, 10] (a multiple of teaching.force)",
                d.push
            )));
        }
        if self.evolution.alternate.is_some() {
            return Err(self.invalid(
                "teaching.dagger and evolution.alternate cannot be combined: a teaching phase re-fits from the demonstrations alone and would drop the DAgger labels; remove one of them",
            ));
        }
        if self.teaching.file.is_some() {
            return Err(self.invalid(
                "teaching.dagger is a way to teach, but teaching.file names a network already taught: remove one of them",
            ));
        }
        if self.evolution.mode == Mode::Pure {
            return Err(self
                .invalid("teaching.dagger needs a taught network: evolution.mode = \"combined\""));
        }
        if kind == TaskKind::Reach {
            return Err(self.invalid("teaching.dagger's teacher labels grasping and moving (approach, close, lift, carry): it needs task.kind = \"grasp\" or \"move\""));
        }
        if self.network.phase_units > 0 {
            return Err(self.invalid("teaching.dagger and network.phase_units cannot be combined: the teacher gives no phase labels for the network's own states; set one of them to 0"));
        }
        Ok(())
    }

    /// `[teaching] fitter` and `[teaching.adam]`: settings in range, and only with Adam.
    fn validate_fitter(&self) -> Result<(), ExperimentError> {
        let te = &self.teaching;
        if te.fitter == Fitter::Adam
            && (self.network.joint_scale == JointScale::Demonstrated
                || self.network.image_gain != 1)
        {
            return Err(self.invalid(
                "teaching.fitter = \"adam\" standardises the network's raw inputs; it cannot be combined with network.joint_scale = \"demonstrated\" or network.image_gain other than 1",
            ));
        }
        let Some(adam) = &te.adam else {
            return Ok(());
        };
        if te.fitter != Fitter::Adam {
            return Err(self.invalid(
                "[teaching.adam] is set but teaching.fitter is \"levenberg-marquardt\": add fitter = \"adam\" under [teaching], or remove [teaching.adam]",
            ));
        }
        for (name, value) in [
            ("epochs", adam.epochs),
            ("round_epochs", adam.round_epochs),
            ("batch", adam.batch),
        ] {
            if !(1..=100_000).contains(&value) {
                return Err(self.invalid(format!(
                    "teaching.adam.{name} is {value}; it must be in 1..=100000"
                )));
            }
        }
        let rate = adam.learning_rate;
        if !(rate > 0.0 && rate <= 1.0) {
            return Err(self.invalid(format!(
                "teaching.adam.learning_rate is {rate}; it must be in (0, 1]"
            )));
        }
        Ok(())
    }

    /// Checks what serde cannot: ranges and consistency. Formula names are checked by the master,
    /// which owns the formula grammar.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let t = &self.task;
        if t.steps() == 0 {
            return Err(self.invalid("task.steps must be at least 1"));
        }
        if t.table_off_steps.is_some_and(|s| s > t.steps()) {
            return Err(self.invalid("task.table_off_steps must not exceed task.steps"));
        }
        if let (Some(off), Some(on)) = (t.table_off_at, t.table_on_at)
            && !(off < on && on <= t.steps())
        {
            return Err(self.invalid("need task.table_off_at < task.table_on_at <= task.steps"));
        }
        if !positive(t.grasp_success_distance) {
            return Err(self.invalid("task.grasp_success_distance must be positive (metres)"));
        }
        if !positive(t.lift_height) {
            return Err(self.invalid("task.lift_height must be positive (metres)"));
        }
        if t.move_starts == MoveStart::Lift && t.kind != TaskKind::Move {
            return Err(self.invalid("task.move_starts = \"lift\" needs kind = \"move\""));
        }
        let sc = &self.scene;
        for (name, value) in [
            ("ball_diameter", sc.ball_diameter),
            ("ball_mass", sc.ball_mass),
            ("arm_stiffness", sc.arm_stiffness),
            ("arm_damping", sc.arm_damping),
            ("arm_armature", sc.arm_armature),
            ("arm_max_speed", sc.arm_max_speed),
            ("arm_max_torque", sc.arm_max_torque),
            ("finger_stiffness", sc.finger_stiffness),
            ("finger_damping", sc.finger_damping),
            ("finger_closure", sc.finger_closure),
        ] {
            if !positive(value) {
                return Err(self.invalid(format!("scene.{name} must be a positive number")));
            }
        }
        let [gx, gy] = sc.move_goal;
        let on_table = |v: f64, r: [f64; 2]| v.is_finite() && r[0] <= v && v <= r[1];
        if !on_table(gx, sc.table_x) || !on_table(gy, sc.table_y) {
            return Err(self.invalid("scene.move_goal must be [x, y] on the table (within scene.table_x and scene.table_y)"));
        }
        if !non_negative(sc.friction) || !sc.table_top.is_finite() {
            return Err(self.invalid("scene.friction must be >= 0 and scene.table_top finite"));
        }
        if sc.linearized_joint_substeps && sc.warmstart_joints {
            return Err(self.invalid(
                "scene.warmstart_joints needs scene.linearized_joint_substeps = false \
                 (warm-started joint rows are rebuilt at every sub-step)",
            ));
        }
        if sc.solver_iterations == 0 || sc.pgs_iterations == 0 {
            return Err(
                self.invalid("scene.solver_iterations and scene.pgs_iterations must be at least 1")
            );
        }
        // Each one multiplies what a step costs: past this a typo stalls every trial.
        if [
            sc.solver_iterations,
            sc.pgs_iterations,
            sc.stabilization_iterations,
        ]
        .iter()
        .any(|&n| n > MAX_SOLVER_ITERATIONS)
        {
            return Err(self.invalid(format!(
                "scene.solver_iterations, scene.pgs_iterations and scene.stabilization_iterations \
                 must be at most {MAX_SOLVER_ITERATIONS}"
            )));
        }
        let ordered = |r: [f64; 2]| r[0].is_finite() && r[1].is_finite() && r[0] < r[1];
        if !ordered(sc.table_x)
            || !ordered(sc.table_y)
            || sc
                .areas
                .iter()
                .any(|a| !ordered([a[0], a[1]]) || !ordered([a[2], a[3]]))
        {
            return Err(self
                .invalid("scene.table_x, table_y and every area need [min, max] with min < max"));
        }
        let te = &self.teaching;
        if !non_negative(te.force) || !non_negative(te.tolerance) {
            return Err(self.invalid("teaching.force and teaching.tolerance must be >= 0"));
        }
        // Pure evolution never teaches: its teaching settings are not used.
        if self.evolution.mode != Mode::Pure
            && (te.steps(t) == 0 || te.anticipation(t.kind) >= te.steps(t))
        {
            return Err(self.invalid(
                "teaching needs steps >= 1 and anticipation < steps (teaching.steps defaults to task.steps)",
            ));
        }
        if let Some(r) = self.network.arm_offset
            && !(r > 0.0 && r <= 1.0)
        {
            return Err(self.invalid(format!(
                "network.arm_offset is {r}; it must be in (0, 1] (a share of each joint's range)"
            )));
        }
        if self.network.joint_scale == JointScale::Demonstrated {
            if self.evolution.mode == Mode::Pure {
                return Err(self.invalid(
                    "network.joint_scale = \"demonstrated\" scales by the demonstrations, which pure evolution has none of: use evolution.mode = \"combined\" or \"taught\", or joint_scale = \"range\"",
                ));
            }
            if self.network.arm_offset.is_some() {
                return Err(self.invalid(
                    "network.joint_scale = \"demonstrated\" scales posture outputs; it cannot be combined with network.arm_offset",
                ));
            }
        }
        if !(1..=100).contains(&self.network.image_gain) {
            return Err(self.invalid(format!(
                "network.image_gain is {}; it must be in 1..=100 (1 is the thesis' image inputs)",
                self.network.image_gain
            )));
        }
        if self.network.finger_input && t.kind == TaskKind::Reach {
            return Err(self.invalid(
                "network.finger_input needs a finger output: task.kind = \"grasp\" or \"move\"",
            ));
        }
        if let Some(d) = &te.dagger {
            self.validate_dagger(d)?;
        }
        self.validate_fitter()?;
        let ev = &self.evolution;
        if ev.parents == 0 {
            return Err(self.invalid("evolution.parents must be at least 1"));
        }
        if ev.small.step == 0 && ev.mutation != MutationKind::Bitflip {
            return Err(self.invalid(
                "evolution.small.step is 0: small mutations would copy their parent; use 1 to 255",
            ));
        }
        if ev.mutation == MutationKind::Bitflip && ev.small != SmallConfig::default() {
            // Otherwise accepted and ignored, while it changes the experiment's hash.
            return Err(self.invalid(
                "[evolution.small] is set but evolution.mutation is \"bitflip\", which makes no small mutations: use mutation = \"small\" or \"mixed\", or remove [evolution.small]",
            ));
        }
        if ev.parent_fitness.keeps_lifetimes() && ev.alternate.is_some() {
            return Err(self.invalid(format!(
                "evolution.parent_fitness = \"{}\" and evolution.alternate cannot be combined: a teaching phase changes every individual's network, so its earlier trials no longer describe it; remove one of them",
                ev.parent_fitness.name()
            )));
        }
        if ev.best == BestPick::LowerBound && !ev.parent_fitness.keeps_lifetimes() {
            return Err(self.invalid(
                "evolution.best = \"lower_bound\" needs evolution.parent_fitness = \"lifetime\" (or \"lower_bound\"): the bound is taken over every trial a candidate has had, which only those keep",
            ));
        }
        let rate = ev.small.rate;
        if !(rate > 0.0 && rate <= 1.0) {
            return Err(self.invalid(format!(
                "evolution.small.rate is {rate}; it must be in (0, 1] (1 moves every gene, as the thesis does)"
            )));
        }
        if ev.trials.initial == 0 {
            return Err(self.invalid("evolution.trials.initial must be at least 1"));
        }
        // Sizes far beyond any experiment of the thesis are typos, and would make the master or a
        // worker allocate without bound: refuse them with the limit rather than run out of memory.
        let most_trials = u64::from(ev.trials.initial)
            + u64::from(ev.trials.increment) * ev.trials.thresholds.len() as u64;
        for (name, value, limit) in [
            ("evolution.parents", ev.parents as u64, MAX_PARENTS),
            (
                "trials per individual (initial + increment × thresholds)",
                most_trials,
                MAX_TRIALS,
            ),
            ("task.steps", u64::from(t.steps()), MAX_STEPS),
            (
                "network.kinesthetic_hidden",
                self.network.kinesthetic_hidden as u64,
                MAX_HIDDEN,
            ),
            (
                "network.genetic_hidden",
                self.network.genetic_hidden as u64,
                MAX_HIDDEN,
            ),
            (
                "network.phase_units",
                self.network.phase_units as u64,
                crate::phase::MAX_PHASE_UNITS as u64,
            ),
            (
                "teaching.demonstrations",
                u64::from(te.demonstrations(t.kind)),
                MAX_DEMONSTRATIONS,
            ),
            ("teaching.steps", u64::from(te.steps(t)), MAX_STEPS),
        ] {
            if value > limit {
                return Err(self.invalid(format!("{name} is {value}; at most {limit} is accepted")));
            }
        }
        let thresholds = &ev.trials.thresholds;
        if thresholds.iter().any(|t| !t.is_finite()) || thresholds.windows(2).any(|w| w[0] >= w[1])
        {
            return Err(self.invalid("evolution.trials.thresholds must be increasing"));
        }
        let b = &ev.bitflip;
        for (name, p) in [
            ("initial", b.initial),
            ("floor", b.floor),
            ("decay", b.decay),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(self.invalid(format!("evolution.bitflip.{name} must be in [0, 1]")));
            }
        }
        if !(0.0..=1.0).contains(&ev.mixed_bitflip_probability) {
            return Err(self.invalid("evolution.mixed_bitflip_probability must be in [0, 1]"));
        }
        let n = &self.network;
        match ev.mode {
            Mode::Pure if n.genetic_hidden == 0 => {
                return Err(self.invalid("pure mode needs network.genetic_hidden >= 1"));
            }
            Mode::Combined if n.kinesthetic_hidden == 0 || n.genetic_hidden == 0 => {
                return Err(self.invalid(
                    "combined mode needs network.kinesthetic_hidden and network.genetic_hidden >= 1",
                ));
            }
            Mode::Taught if n.kinesthetic_hidden == 0 => {
                return Err(self.invalid("taught mode needs network.kinesthetic_hidden >= 1"));
            }
            _ => {}
        }
        if let Some(a) = &ev.alternate {
            if ev.mode != Mode::Combined {
                return Err(self.invalid(
                    "evolution.alternate re-teaches the kinesthetic group while the genetic one \
                     evolves: it needs mode = \"combined\"",
                ));
            }
            if a.every == 0 || a.watch == 0 || a.demonstrations == 0 || a.iterations == 0 {
                return Err(self.invalid(
                    "evolution.alternate's every, watch, demonstrations and iterations must be at \
                     least 1",
                ));
            }
            if u64::from(a.watch) > MAX_TRIALS
                || u64::from(a.demonstrations) > MAX_DEMONSTRATIONS
                || a.iterations as u64 > MAX_DEMONSTRATIONS
            {
                return Err(self.invalid("evolution.alternate asks for too much work per phase"));
            }
        }
        Ok(())
    }
}

/// Upper bounds of [`Experiment::validate`]: each about 100× the largest the thesis used.
const MAX_PARENTS: u64 = 10_000;
const MAX_TRIALS: u64 = 10_000;
const MAX_STEPS: u64 = 1_000_000;
const MAX_HIDDEN: u64 = 10_000;
const MAX_DEMONSTRATIONS: u64 = 100_000;
/// Fresh placements a DAgger round is scored on at most: `kinevo evaluate`'s held-out 50 four
/// times over costs a round's scoring about what its rollouts cost.
const MAX_SCORE_PLACEMENTS: u64 = 200;

/// A grip state's label entering the fit more often than this would make the rest of the task a
/// rounding error of the fit.
const MAX_GRIP_WEIGHT: u64 = 20;

/// Every DAgger round adds a few thousand pairs and re-fits on all of them, so each costs more
/// than the one before: 32 rounds of the move preset took 13 minutes on 2 cores, 64 would take
/// about an hour.
const MAX_DAGGER_ROUNDS: u64 = 64;
/// Sub-steps, PGS and stabilization iterations: the grasp proof's sweeps went to 16 sub-steps.
const MAX_SOLVER_ITERATIONS: usize = 64;

fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn non_negative(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

/// toml's messages span several lines with a source excerpt; fold them into one line that keeps
/// the position, the offending source line and the reason ("unknown field `x`, expected ...").
fn one_line(message: &str) -> String {
    let lines: Vec<&str> = message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    let Some((first, rest)) = lines.split_first() else {
        return String::new();
    };
    let first = first.trim_start_matches("TOML parse error at ");
    let source = rest
        .iter()
        .find_map(|l| {
            l.split_once(" | ")
                .filter(|(n, _)| n.trim().parse::<u32>().is_ok())
        })
        .map(|(_, text)| text.trim());
    let reason = rest
        .last()
        .filter(|l| !l.starts_with('|') && !l.contains(" | "));
    match (source, reason) {
        (Some(source), Some(reason)) => format!("{first} (`{source}`): {reason}"),
        (None, Some(reason)) => format!("{first}: {reason}"),
        _ => first.to_owned(),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn minimal(kind: &str, mode: &str) -> Experiment {
        Experiment::from_toml_str(&format!(
            "name = \"t\"\n[task]\nkind = \"{kind}\"\n[evolution]\nmode = \"{mode}\"\n\
             [fitness]\nformula = \"dist\"\n"
        ))
        .unwrap()
    }

    #[test]
    fn defaults_follow_the_thesis() {
        let e = minimal("move", "combined");
        assert_eq!(e.task.steps, Some(370));
        assert_eq!(e.task.table_off_at, Some(200));
        assert_eq!(e.task.table_on_at, Some(220));
        assert_eq!(e.evolution.trials.thresholds, vec![0.5, 0.6, 0.7]);
        assert_eq!(e.evolution.bitflip.floor, 0.025);
    }

    #[test]
    fn unknown_field_is_rejected_with_its_name() {
        let err = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\nstepz = 3\n[fitness]\nformula = \"dist\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("stepz"), "{err}");
        assert!(!err.contains('\n'), "{err}");
    }

    #[test]
    fn negative_trials_are_rejected() {
        let err = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution.trials]\ninitial = -4\n\
             [fitness]\nformula = \"dist\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("initial"), "{err}");
    }

    /// rapier's solver switches are written only when changed, so every file written before they
    /// existed reads back the same, and a changed one survives the round trip.
    #[test]
    fn the_solver_switches_are_written_only_when_changed() {
        let plain = minimal("grasp", "pure");
        let text = plain.to_toml();
        assert!(
            !text.contains("stabilization_iterations")
                && !text.contains("warmstart_joints")
                && !text.contains("linearized_joint_substeps")
                && !text.contains("flat_broad_phase"),
            "{text}"
        );
        let mut changed = plain.clone();
        changed.scene.stabilization_iterations = 0;
        changed.scene.warmstart_joints = true;
        changed.scene.linearized_joint_substeps = false;
        changed.scene.flat_broad_phase = false;
        let back = Experiment::from_toml_str(&changed.to_toml()).unwrap();
        assert_eq!(back.scene, changed.scene);
    }

    #[test]
    fn nonsense_scene_and_teaching_values_are_rejected() {
        for (section, line, mentions) in [
            ("scene", "ball_mass = -1.0", "ball_mass"),
            ("scene", "solver_iterations = 0", "solver_iterations"),
            (
                "scene",
                "stabilization_iterations = 1000",
                "stabilization_iterations",
            ),
            ("scene", "table_x = [0.1, -0.1]", "table_x"),
            (
                "scene",
                "warmstart_joints = true",
                "linearized_joint_substeps = false",
            ),
            ("teaching", "anticipation = 400", "anticipation"),
            ("scene", "move_goal = [0.5, 0.0]", "move_goal"),
            ("evolution.trials", "thresholds = [0.5, nan]", "thresholds"),
        ] {
            let text = format!(
                "name = \"t\"\n[task]\nkind = \"grasp\"\n[{section}]\n{line}\n[fitness]\nformula = \"dist\"\n"
            );
            let err = Experiment::from_toml_str(&text).unwrap_err().to_string();
            assert!(err.contains(mentions), "{line}: {err}");
        }
    }

    #[test]
    fn teaching_levers_out_of_range_or_combined_wrongly_are_refused_naming_the_field() {
        for (kind, extra, mentions) in [
            (
                "grasp",
                "[teaching.dagger]\nrounds = 0\n",
                "teaching.dagger.rounds is 0",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nrollouts = 0\n",
                "teaching.dagger.rollouts",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nlabel_every = 0\n",
                "label_every",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nscore_placements = 0\n",
                "teaching.dagger.score_placements is 0; it must be in 1..=200",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\ngrip_weight = 0\n",
                "teaching.dagger.grip_weight is 0; it must be in 1..=20",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nhorizon = 400\n",
                "teaching.dagger.horizon is 400",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nhorizon = 20\nfinger_anticipation = 30\n",
                "finger_anticipation is 30; it must be in 0..=20",
            ),
            (
                "grasp",
                "[teaching]\nfile = \"t.json\"\n[teaching.dagger]\nrounds = 2\n",
                "teaching.file",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nlabel_every = 320\n",
                "label_every is 320",
            ),
            (
                "grasp",
                "[network]\nphase_units = 2\n[teaching.dagger]\nrounds = 2\n",
                "network.phase_units",
            ),
            (
                "grasp",
                "[network]\narm_offset = -0.1\n",
                "network.arm_offset is -0.1",
            ),
            (
                "grasp",
                "[network]\narm_offset = 1.5\n",
                "network.arm_offset",
            ),
            (
                "reach",
                "[network]\nfinger_input = true\n",
                "network.finger_input",
            ),
            (
                "reach",
                "[teaching.dagger]\nrounds = 2\n",
                "it needs task.kind = \"grasp\" or \"move\"",
            ),
            (
                "grasp",
                "mutation = \"small\"\n[evolution.small]\nstep = 0\n",
                "evolution.small.step is 0",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nrollout_noise = 0.5\n",
                "teaching.dagger.rollout_noise is 0.5; it must be in (0, 0.2]",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nrollout_noise = 0\n",
                "teaching.dagger.rollout_noise is 0",
            ),
            (
                "grasp",
                "[network]\narm_offset = 0.2\n[teaching.dagger]\nrounds = 2\nrollout_noise = 0.02\n",
                "rollout_noise cannot be combined with network.arm_offset",
            ),
            (
                "grasp",
                "parent_fitness = \"lifetime\"\nalternate = { every = 5 }\n",
                "evolution.parent_fitness = \"lifetime\" and evolution.alternate cannot be combined",
            ),
            (
                "grasp",
                "parent_fitness = \"lower_bound\"\nalternate = { every = 5 }\n",
                "evolution.parent_fitness = \"lower_bound\" and evolution.alternate cannot be combined",
            ),
            (
                "grasp",
                "best = \"lower_bound\"\n",
                "evolution.best = \"lower_bound\" needs evolution.parent_fitness = \"lifetime\"",
            ),
            (
                "grasp",
                "mutation = \"bitflip\"\n[evolution.small]\nrate = 0.05\n",
                "[evolution.small] is set but evolution.mutation is \"bitflip\"",
            ),
            (
                "grasp",
                "[evolution.small]\nstep = 3\n",
                "[evolution.small] is set but evolution.mutation is \"bitflip\"",
            ),
            (
                "grasp",
                "mutation = \"small\"\n[evolution.small]\nrate = 0\n",
                "evolution.small.rate is 0; it must be in (0, 1]",
            ),
            (
                "grasp",
                "mutation = \"small\"\n[evolution.small]\nrate = 1.5\n",
                "evolution.small.rate is 1.5",
            ),
            (
                "grasp",
                "[network]\narm_offset = 0.2\njoint_scale = \"demonstrated\"\n",
                "cannot be combined with network.arm_offset",
            ),
            (
                "grasp",
                "[teaching.adam]\nepochs = 10\n",
                "[teaching.adam] is set but teaching.fitter is",
            ),
            (
                "grasp",
                "[teaching]\nfitter = \"adam\"\n[teaching.adam]\nepochs = 0\n",
                "teaching.adam.epochs is 0; it must be in 1..=100000",
            ),
            (
                "grasp",
                "[teaching]\nfitter = \"adam\"\n[teaching.adam]\nbatch = 0\n",
                "teaching.adam.batch is 0",
            ),
            (
                "grasp",
                "[teaching]\nfitter = \"adam\"\n[teaching.adam]\nlearning_rate = -0.1\n",
                "teaching.adam.learning_rate is -0.1; it must be in (0, 1]",
            ),
            (
                "grasp",
                "[teaching]\nfitter = \"adam\"\n[network]\nimage_gain = 10\n",
                "cannot be combined with network.joint_scale",
            ),
            (
                "grasp",
                "[network]\njoint_scale = \"demonstrations\"\n",
                "joint_scale",
            ),
            (
                "grasp",
                "[network]\nimage_gain = 0\n",
                "network.image_gain is 0; it must be in 1..=100",
            ),
        ] {
            let text = format!(
                "name = \"t\"\n[task]\nkind = \"{kind}\"\n[evolution]\nmode = \"combined\"\n\
                 {extra}[fitness]\nformula = \"dist\"\n"
            );
            let err = Experiment::from_toml_str(&text).unwrap_err().to_string();
            assert!(err.contains(mentions), "{extra}: {err}");
            assert!(!err.contains('\n'), "one line: {err}");
        }
    }

    #[test]
    fn a_demonstrated_joint_scale_is_refused_for_pure_evolution() {
        let err = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"pure\"\n\
             [network]\njoint_scale = \"demonstrated\"\n[fitness]\nformula = \"dist\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("network.joint_scale") && err.contains("pure"),
            "{err}"
        );
        assert!(!err.contains('\n'), "one line: {err}");
    }

    #[test]
    fn the_new_teaching_levers_leave_the_thesis_experiments_hash_alone() {
        // Absent, they are left out of the canonical text, so every earlier run keeps its hash.
        let e = minimal("grasp", "combined");
        for lever in [
            "dagger",
            "finger_input",
            "clock_input",
            "gene_map",
            "joint_scale",
            "image_gain",
        ] {
            assert!(!e.to_toml().contains(lever), "{lever}");
        }
        let with = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"combined\"\n\
             gene_map = \"centred\"\n[network]\nfinger_input = true\nclock_input = true\njoint_scale = \"demonstrated\"\nimage_gain = 10\n\
             [teaching.dagger]\nrounds = 2\n\
             [fitness]\nformula = \"dist\"\n",
        )
        .unwrap();
        assert_ne!(e.content_hash(&[]), with.content_hash(&[]));
        assert_eq!(Experiment::from_toml_str(&with.to_toml()).unwrap(), with);
    }

    #[test]
    fn the_fit_s_output_weights_are_written_only_when_not_equal_and_a_wrong_one_is_named() {
        let adam = "name = \"t\"\n[task]\nkind = \"grasp\"\n[teaching]\nfitter = \"adam\"\n\
                    [teaching.adam]\nepochs = 10\n[fitness]\nformula = \"dist\"\n";
        let e = Experiment::from_toml_str(adam).unwrap();
        assert_eq!(
            e.teaching.adam.as_ref().unwrap().output_weights,
            OutputWeights::Equal
        );
        assert!(!e.to_toml().contains("output_weights"), "{}", e.to_toml());
        let with = Experiment::from_toml_str(&adam.replace(
            "epochs = 10\n",
            "epochs = 10\noutput_weights = \"spread\"\n",
        ))
        .unwrap();
        assert_eq!(
            with.teaching.adam.as_ref().unwrap().output_weights,
            OutputWeights::Spread
        );
        assert_ne!(e.content_hash(&[]), with.content_hash(&[]));
        assert_eq!(Experiment::from_toml_str(&with.to_toml()).unwrap(), with);
        let err = Experiment::from_toml_str(&adam.replace(
            "epochs = 10\n",
            "epochs = 10\noutput_weights = \"variance\"\n",
        ))
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("output_weights") || err.contains("variance"),
            "{err}"
        );
        assert!(err.contains("equal") && err.contains("spread"), "{err}");
    }

    #[test]
    fn the_small_mutation_rate_the_parent_fitness_the_best_pick_and_the_rollout_noise_are_written_only_when_set()
     {
        let e = minimal("grasp", "combined");
        let table: toml::Table = toml::from_str(&e.to_toml()).unwrap();
        let evolution = table["evolution"].as_table().unwrap();
        assert!(!evolution["small"].as_table().unwrap().contains_key("rate"));
        assert!(!evolution.contains_key("parent_fitness"));
        assert!(!evolution.contains_key("best"));
        let with = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"combined\"\n\
             mutation = \"small\"\nparent_fitness = \"lifetime\"\nbest = \"lower_bound\"\n\
             [evolution.small]\nstep = 1\nrate = 0.125\n\
             [fitness]\nformula = \"dist\"\n",
        )
        .unwrap();
        assert_eq!(with.evolution.small.rate, 0.125);
        assert_eq!(with.evolution.parent_fitness, ParentFitness::Lifetime);
        assert_eq!(with.evolution.best, BestPick::LowerBound);
        // Selection by the bound, with the best by it too, is accepted and written back.
        let selected = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"combined\"\n\
             parent_fitness = \"lower_bound\"\nbest = \"lower_bound\"\n\
             [fitness]\nformula = \"dist\"\n",
        )
        .unwrap();
        assert_eq!(selected.evolution.parent_fitness, ParentFitness::LowerBound);
        let table: toml::Table = toml::from_str(&selected.to_toml()).unwrap();
        assert_eq!(
            table["evolution"]["parent_fitness"].as_str(),
            Some(ParentFitness::LowerBound.name())
        );
        assert_eq!(
            Experiment::from_toml_str(&selected.to_toml()).unwrap(),
            selected
        );
        // And DAgger's rollout noise.
        let dagger = |extra: &str| {
            let e = Experiment::from_toml_str(&format!(
                "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"combined\"\n\
                 [teaching.dagger]\nrounds = 2\n{extra}[fitness]\nformula = \"dist\"\n"
            ))
            .unwrap();
            let table: toml::Table = toml::from_str(&e.to_toml()).unwrap();
            table["teaching"]["dagger"].as_table().unwrap().clone()
        };
        assert!(!dagger("").contains_key("rollout_noise"));
        assert_eq!(
            dagger("rollout_noise = 0.02\n")["rollout_noise"].as_float(),
            Some(0.02)
        );
        assert_ne!(e.content_hash(&[]), with.content_hash(&[]));
        assert_eq!(Experiment::from_toml_str(&with.to_toml()).unwrap(), with);
    }

    #[test]
    fn a_lift_height_of_zero_is_rejected() {
        let err = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"move\"\nmove_starts = \"lift\"\nlift_height = 0.0\n\
             [fitness]\nformula = \"move\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("lift_height"), "{err}");
    }

    #[test]
    fn resolved_toml_round_trips_and_hash_covers_weights() {
        let e = minimal("grasp", "combined");
        let again = Experiment::from_toml_str(&e.to_toml()).unwrap();
        assert_eq!(e, again);
        assert_eq!(e.content_hash(&[]), again.content_hash(&[]));
        assert_ne!(e.content_hash(&[]), e.content_hash(&[0.5]));
    }
}
