//! What an observer sees of a [`Scene`]: every body with the shapes of its colliders, as the
//! simulation holds them, and each body's pose at a step. A replay records these; nothing of the
//! robot's geometry is re-derived outside the simulation.

use rapier3d::prelude::*;
use serde::Serialize;

use super::Scene;

/// One collider's shape in its body's frame (metres).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ViewShape {
    Cuboid {
        half_extents: [f32; 3],
    },
    Ball {
        radius: f32,
    },
    /// A capsule from `a` to `b` (the centres of its caps).
    Capsule {
        a: [f32; 3],
        b: [f32; 3],
        radius: f32,
    },
}

/// One collider of a body.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ViewPart {
    pub shape: ViewShape,
    /// The collider's pose in its body's frame: translation, then rotation as x, y, z, w.
    pub translation: [f32; 3],
    pub rotation: [f32; 4],
    /// The touch sensor this collider is, as an index into the sensors' touch inputs (palm
    /// patches 0–3, then the fingertips, thumb last).
    pub touch: Option<usize>,
}

/// What a body is, for drawing it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyRole {
    Table,
    Ball,
    /// A link of the torso or arm; one without colliders is a joint between links.
    Link,
    /// A phalanx of a finger or the thumb.
    Phalanx,
}

/// One body of the scene and its colliders.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ViewBody {
    pub name: String,
    pub role: BodyRole,
    pub parts: Vec<ViewPart>,
}

#[derive(Clone, Copy, Debug)]
enum Source {
    Body(RigidBodyHandle),
    /// A collider with no body (the table).
    Fixed(ColliderHandle),
}

/// The bodies of a scene and where to read their poses from; built once per trial with
/// [`Scene::view`], read every step with [`SceneView::poses`].
#[derive(Clone, Debug)]
pub struct SceneView {
    sources: Vec<Source>,
    bodies: Vec<ViewBody>,
}

/// A body's pose in the root frame: translation (m), then rotation as x, y, z, w.
pub type BodyPose = [f32; 7];

fn part(collider: &Collider, touch: Option<usize>) -> Option<ViewPart> {
    let shape = collider.shape();
    let shape = if let Some(c) = shape.as_cuboid() {
        ViewShape::Cuboid {
            half_extents: c.half_extents.into(),
        }
    } else if let Some(b) = shape.as_ball() {
        ViewShape::Ball { radius: b.radius }
    } else if let Some(c) = shape.as_capsule() {
        ViewShape::Capsule {
            a: c.segment.a.into(),
            b: c.segment.b.into(),
            radius: c.radius,
        }
    } else {
        return None;
    };
    // A collider without a body (the table) is placed by its own pose, read as its "body's".
    let pose = collider
        .position_wrt_parent()
        .copied()
        .unwrap_or(Pose::IDENTITY);
    let r = pose.rotation;
    Some(ViewPart {
        shape,
        translation: pose.translation.into(),
        rotation: [r.x, r.y, r.z, r.w],
        touch,
    })
}

impl Scene {
    /// Every body an observer draws: the table, the ball, the torso and arm links in the DH
    /// chain's order (the last one carries the palm), then each finger's phalanges, base first
    /// (the thumb last). The floor is left out.
    pub fn view(&self) -> SceneView {
        let mut touch = std::collections::HashMap::new();
        for (k, &patch) in self.palm.iter().enumerate() {
            touch.insert(patch, k);
        }
        for (f, finger) in self.fingers.iter().enumerate() {
            if let Some(&tip) = finger.colliders.last() {
                touch.insert(tip, self.palm.len() + f);
            }
        }
        let colliders = &self.world.colliders;
        let parts = |handles: &[ColliderHandle]| -> Vec<ViewPart> {
            handles
                .iter()
                .filter_map(|h| part(&colliders[*h], touch.get(h).copied()))
                .collect()
        };
        let mut view = SceneView {
            sources: vec![Source::Fixed(self.table), Source::Body(self.ball)],
            bodies: vec![
                ViewBody {
                    name: "table".into(),
                    role: BodyRole::Table,
                    parts: parts(&[self.table]),
                },
                ViewBody {
                    name: "ball".into(),
                    role: BodyRole::Ball,
                    parts: parts(&[self.ball_collider]),
                },
            ],
        };
        for (i, link) in self.links.iter().enumerate() {
            let Some(body) = *link else { continue };
            view.sources.push(Source::Body(body));
            view.bodies.push(ViewBody {
                name: format!("link {i}"),
                role: BodyRole::Link,
                parts: parts(self.world.bodies[body].colliders()),
            });
        }
        for (f, finger) in self.fingers.iter().enumerate() {
            for (p, &collider) in finger.colliders.iter().enumerate() {
                let Some(body) = colliders[collider].parent() else {
                    continue;
                };
                view.sources.push(Source::Body(body));
                view.bodies.push(ViewBody {
                    name: format!("{} phalanx {}", FINGER_NAMES[f], p + 1),
                    role: BodyRole::Phalanx,
                    parts: parts(self.world.bodies[body].colliders()),
                });
            }
        }
        view
    }

    /// Whether the table's collider is on (the task switches it off for the grasp test).
    pub fn table_on(&self) -> bool {
        self.world.colliders[self.table].collision_groups() != InteractionGroups::none()
    }
}

const FINGER_NAMES: [&str; super::FINGERS] = ["index", "middle", "ring", "little", "thumb"];

impl SceneView {
    /// The bodies, in the order of [`SceneView::poses`].
    pub fn bodies(&self) -> &[ViewBody] {
        &self.bodies
    }

    /// Appends every body's pose in `scene` now, in the order of [`SceneView::bodies`].
    pub fn poses(&self, scene: &Scene, out: &mut Vec<BodyPose>) {
        for source in &self.sources {
            let pose = match *source {
                Source::Body(h) => scene.world.bodies[h].position(),
                Source::Fixed(h) => scene.world.colliders[h].position(),
            };
            let (t, q) = (pose.translation, pose.rotation);
            out.push([t.x, t.y, t.z, q.x, q.y, q.z, q.w]);
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Quaternion, UnitQuaternion, Vector3};

    use super::*;
    use crate::experiment::SceneConfig;
    use crate::kinematics::HOME_POSTURE;

    fn pose_of(p: &BodyPose) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let p = p.map(f64::from);
        (
            Vector3::new(p[0], p[1], p[2]),
            UnitQuaternion::new_normalize(Quaternion::new(p[6], p[3], p[4], p[5])),
        )
    }

    #[test]
    fn the_view_holds_every_collider_of_the_robot_and_poses_it_as_the_simulation_does() {
        let mut scene = Scene::new(&SceneConfig::default(), &HOME_POSTURE, [-0.45, 0.1]);
        scene.set_finger_closure(0.6);
        for _ in 0..30 {
            scene.step();
        }
        let view = scene.view();
        let bodies = view.bodies();
        let roles = |r: BodyRole| bodies.iter().filter(|b| b.role == r).count();
        assert_eq!(
            (roles(BodyRole::Table), roles(BodyRole::Ball)),
            (1, 1),
            "one table, one ball"
        );
        assert_eq!(roles(BodyRole::Link), 9, "the nine moving DH links");
        assert_eq!(
            roles(BodyRole::Phalanx),
            4 * 3 + 2,
            "four fingers of 3, a thumb of 2"
        );
        let mut touch: Vec<usize> = bodies
            .iter()
            .flat_map(|b| b.parts.iter().filter_map(|p| p.touch))
            .collect();
        touch.sort_unstable();
        assert_eq!(touch, (0..9).collect::<Vec<_>>(), "each touch sensor once");
        let colliders: usize = bodies.iter().map(|b| b.parts.len()).sum();
        assert_eq!(
            colliders,
            scene.world.colliders.len() - 1,
            "every collider but the floor's"
        );

        let mut poses = Vec::new();
        view.poses(&scene, &mut poses);
        assert_eq!(poses.len(), bodies.len());
        let ball = bodies
            .iter()
            .position(|b| b.role == BodyRole::Ball)
            .unwrap();
        let (at, _) = pose_of(&poses[ball]);
        assert!((at - scene.ball_position()).norm() < 1e-6);
        // The fingertips: a tip phalanx's body pose applied to its capsule's offset is where the
        // scene places the tip (the capsule's centre), to f32's precision.
        let tips = scene.fingertip_positions();
        for (f, name) in FINGER_NAMES.iter().enumerate() {
            let last = if f == 4 { 2 } else { 3 };
            let i = bodies
                .iter()
                .position(|b| b.name == format!("{name} phalanx {last}"))
                .unwrap();
            let (origin, rotation) = pose_of(&poses[i]);
            let part = &bodies[i].parts[0];
            let centre = Vector3::from(part.translation.map(f64::from));
            let tip = origin + rotation * centre;
            assert!(
                (tip - tips[f]).norm() < 1e-5,
                "{name}: the view puts its tip at {tip:?}, the scene at {:?}",
                tips[f]
            );
        }
    }
}
