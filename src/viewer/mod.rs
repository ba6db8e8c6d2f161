//! The replay page: one self-contained HTML file that animates recorded trials in 3-D with
//! three.js (vendored in `assets/three`, inlined into the page as `data:` modules, so the page
//! needs no network). The poses are the simulation's own: a [`Recorder`] reads every body's pose
//! from the scene after every step.

pub mod pages;

use std::path::Path;

use anyhow::Context;
use base64::Engine as _;
use kinevo_sim::experiment::TaskKind;
use kinevo_sim::network::SENSOR_INPUTS;
use kinevo_sim::scene::{BodyPose, Scene, SceneView, ViewBody};
use kinevo_sim::sensors::TOUCH_INPUTS;
use kinevo_sim::{Component, Experiment, FitnessComponents};
use serde::Serialize;

/// The three.js release in `assets/three` (npm package `three`, MIT licence beside it).
pub const THREE_VERSION: &str = "0.183.0";
const THREE_CORE: &str = include_str!("../../assets/three/three.core.min.js");
const THREE_MODULE: &str = include_str!("../../assets/three/three.module.min.js");
const ORBIT_CONTROLS: &str = include_str!("../../assets/three/OrbitControls.js");
const PAGE: &str = include_str!("page.html");
const APP: &str = include_str!("app.js");

/// The touch inputs' names, in the order of `sensors::TOUCH_INPUTS`.
const TOUCH_NAMES: [&str; 9] = [
    "palm 1", "palm 2", "palm 3", "palm 4", "index", "middle", "ring", "little", "thumb",
];
/// Positions are stored as multiples of 0.1 mm in an i16 (±3.27 m), rotation components as
/// multiples of 1/32767: 14 bytes per body and step.
const POSITION_UNIT: f32 = 1e-4;
const ROTATION_UNIT: f32 = 1.0 / 32767.0;

/// Where the page's camera starts (root frame: x behind the robot, y to its right, z up): in
/// front of the robot and to its right, looking over the right hand at the table.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct CameraView {
    pub eye: [f64; 3],
    pub target: [f64; 3],
    /// Vertical field of view, degrees.
    pub fov: f64,
}

impl CameraView {
    fn looking_at(table_x: [f64; 2], table_top: f64) -> CameraView {
        let cx = (table_x[0] + table_x[1]) / 2.0;
        CameraView {
            eye: [cx - 0.7, 0.9, table_top + 0.45],
            target: [cx + 0.1, 0.1, table_top + 0.1],
            fov: 40.0,
        }
    }
}

/// One recorded trial (or demonstration): what the page plays.
#[derive(Debug, Serialize)]
pub struct RecordedTrial {
    /// Shown in the trial selector.
    label: String,
    /// Name and value pairs shown beside the scene (the trial's components).
    summary: Vec<(String, f64)>,
    steps: u32,
    /// Every body's pose at every step, quantised (see `POSITION_UNIT`), base64 of little-endian
    /// i16s: step-major, then body, then x, y, z, qx, qy, qz, qw.
    poses: String,
    /// '1' where the table is on, one character per step.
    table_on: String,
    /// The touch sensors that fire in each step, a bit per sensor (bit k: `touch_names[k]`).
    touch: Vec<u16>,
    /// A label per step (the teacher's phase), if any.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    phase: Vec<&'static str>,
    /// Per-step values plotted beside the scene.
    series: Vec<Series>,
}

#[derive(Debug, Serialize)]
struct Series {
    name: String,
    values: Vec<f64>,
}

/// Records a trial step by step from the scene.
#[derive(Debug)]
pub struct Recorder {
    view: SceneView,
    goal: [f64; 3],
    poses: Vec<BodyPose>,
    steps: u32,
    table_on: String,
    touch: Vec<u16>,
    phase: Vec<&'static str>,
    series: Vec<Series>,
}

fn rounded(v: f64) -> f64 {
    // Four decimals are all the page shows; fewer digits keep the page small.
    if v.is_finite() {
        (v * 1e4).round() / 1e4
    } else {
        0.0
    }
}

impl Recorder {
    /// A recorder for a trial in `scene` (read once for its bodies) that plots, besides the
    /// palm–ball distance, the ball's height and the finger closure, the values named `extra`.
    pub fn new(scene: &Scene, extra: &[String]) -> Recorder {
        // The goal's ring lies on the table, under a ball resting there.
        let goal = scene.move_goal();
        let names = [
            "palm–ball distance (m)",
            "ball height over table (m)",
            "finger closure",
        ];
        Recorder {
            view: scene.view(),
            goal: [goal.x, goal.y, scene.table_top()],
            poses: Vec::new(),
            steps: 0,
            table_on: String::new(),
            touch: Vec::new(),
            phase: Vec::new(),
            series: names
                .iter()
                .map(|n| n.to_string())
                .chain(extra.iter().cloned())
                .map(|name| Series {
                    name,
                    values: Vec::new(),
                })
                .collect(),
        }
    }

    /// Records the scene after a step, with the inputs the network or teacher acted on and the
    /// values of the `extra` series named at [`Recorder::new`], in their order.
    pub fn record(&mut self, scene: &Scene, inputs: &[f64; SENSOR_INPUTS], extra: &[f64]) {
        debug_assert_eq!(extra.len() + 3, self.series.len());
        self.view.poses(scene, &mut self.poses);
        self.table_on.push(if scene.table_on() { '1' } else { '0' });
        let touch = inputs[TOUCH_INPUTS]
            .iter()
            .enumerate()
            .filter(|(_, v)| **v > 0.5)
            .fold(0u16, |bits, (k, _)| bits | 1 << k);
        self.touch.push(touch);
        let (ball, palm) = (scene.ball_position(), scene.palm_position());
        let values = [
            (ball - palm).norm(),
            ball.z - scene.table_top(),
            scene.finger_closure(),
        ];
        for (series, v) in self.series.iter_mut().zip(values.iter().chain(extra)) {
            series.values.push(rounded(*v));
        }
        self.steps += 1;
    }

    /// Records the teacher's phase of the step just recorded.
    pub fn label_step(&mut self, phase: &'static str) {
        self.phase.push(phase);
    }

    /// The recording, to be shown as `label` with the trial's `components` beside it.
    pub fn finish(self, label: String, components: &FitnessComponents) -> Recording {
        let mut bytes = Vec::with_capacity(self.poses.len() * 14);
        for pose in &self.poses {
            for (k, v) in pose.iter().enumerate() {
                let unit = if k < 3 { POSITION_UNIT } else { ROTATION_UNIT };
                let q = (v / unit).round().clamp(-32767.0, 32767.0) as i16;
                bytes.extend_from_slice(&q.to_le_bytes());
            }
        }
        let trial = RecordedTrial {
            label,
            summary: Component::ALL
                .iter()
                .map(|c| (c.name().to_owned(), rounded(components.get(*c))))
                .collect(),
            steps: self.steps,
            poses: base64::engine::general_purpose::STANDARD.encode(bytes),
            table_on: self.table_on,
            touch: self.touch,
            phase: self.phase,
            series: self.series,
        };
        Recording {
            bodies: self.view.bodies().to_vec(),
            goal: self.goal,
            trial,
        }
    }
}

/// A finished recording, ready for a [`Replay`].
#[derive(Debug)]
pub struct Recording {
    bodies: Vec<ViewBody>,
    goal: [f64; 3],
    trial: RecordedTrial,
}

/// Everything one page shows: the scene's bodies (the same in every trial of an experiment) and
/// the trials.
#[derive(Debug, Serialize)]
pub struct Replay {
    title: String,
    /// Seconds per step.
    dt: f64,
    camera: CameraView,
    /// The move task's goal on the table, drawn as a ring.
    goal: Option<[f64; 3]>,
    #[serde(skip)]
    show_goal: bool,
    bodies: Vec<ViewBody>,
    touch_names: [&'static str; 9],
    scale: [f32; 2],
    trials: Vec<RecordedTrial>,
}

impl Replay {
    /// An empty page of `experiment`'s scene: the camera on its table, the goal drawn for the
    /// move task.
    pub fn new(title: String, experiment: &Experiment) -> Replay {
        let scene = &experiment.scene;
        Replay {
            title,
            dt: kinevo_sim::scene::DT,
            camera: CameraView::looking_at(scene.table_x, scene.table_top),
            goal: None,
            show_goal: experiment.task.kind == TaskKind::Move,
            bodies: Vec::new(),
            touch_names: TOUCH_NAMES,
            scale: [POSITION_UNIT, ROTATION_UNIT],
            trials: Vec::new(),
        }
    }

    /// Adds a finished recording.
    pub fn push(&mut self, recording: Recording) {
        if self.trials.is_empty() {
            self.bodies = recording.bodies;
            self.goal = self.show_goal.then_some(recording.goal);
        }
        self.trials.push(recording.trial);
    }

    /// The page: the app, three.js as `data:` modules in an import map, and the recording as
    /// JSON.
    pub fn page(&self) -> anyhow::Result<String> {
        let data = serde_json::to_string(self).context("cannot encode the replay")?;
        // JSON inside a <script> element: "<" only occurs in strings, where \u003c means the same.
        let data = data.replace('<', "\\u003c");
        let module = |source: &str| {
            format!(
                "data:text/javascript;base64,{}",
                base64::engine::general_purpose::STANDARD.encode(source)
            )
        };
        let three = three_module();
        let imports = serde_json::json!({
            "imports": {
                "three/core": module(THREE_CORE),
                "three": module(&three),
                "three/addons/controls/OrbitControls.js": module(ORBIT_CONTROLS),
            }
        });
        Ok(PAGE
            .replace("{{TITLE}}", &html_escape(&self.title))
            .replace("{{THREE_VERSION}}", THREE_VERSION)
            .replace("{{IMPORT_MAP}}", &imports.to_string())
            .replace("{{APP}}", APP)
            .replace("{{DATA}}", &data))
    }

    /// Writes the page to `path`.
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        anyhow::ensure!(!self.trials.is_empty(), "nothing was recorded");
        let page = self.page()?;
        std::fs::write(path, page).with_context(|| format!("cannot write {}", path.display()))
    }
}

/// three.module imports (and re-exports) three.core by a relative path, which a `data:` module
/// cannot resolve: the import map names it instead.
fn three_module() -> String {
    THREE_MODULE.replace("\"./three.core.min.js\"", "\"three/core\"")
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_core_is_imported_through_the_import_map() {
        let three = three_module();
        assert!(three.contains("from\"three/core\""));
        assert!(
            !three.contains("from\"./") && !three.contains("import(\"./"),
            "no relative import is left for a data: module to resolve"
        );
        assert!(
            !APP.contains("</script"),
            "the app is inlined in a <script>"
        );
        let revision = THREE_VERSION.split('.').nth(1).unwrap();
        assert!(
            THREE_CORE.contains(&format!("\"{revision}\"")),
            "assets/three holds three.js r{revision}"
        );
        assert!(
            !APP.contains("</script"),
            "the app is inlined in a <script>"
        );
    }
}
