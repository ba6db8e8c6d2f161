//! The flat broad phase (kinevo's rapier patch, `[scene] flat_broad_phase`) finds the contacts
//! rapier's BVH finds: on a small scene with the scene's collision groups, the same colliders
//! touch at every step, a pair the groups rule out is never made, and a collider whose groups
//! are switched off and on again (the table of the grasp and move tasks) loses and regains its
//! contacts.

use std::collections::BTreeSet;

use rapier3d::prelude::*;

const ROBOT: Group = Group::GROUP_1;
const TABLE: Group = Group::GROUP_2;
const OBJECT: Group = Group::GROUP_3;
const FLOOR: Group = Group::GROUP_4;

fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

struct Bench {
    world: PhysicsWorld,
    table: ColliderHandle,
    balls: Vec<RigidBodyHandle>,
    robot: Vec<ColliderHandle>,
}

/// A floor, a table over part of it, a "robot" of two rails above the table, and three balls
/// dropped onto the rails, the table and the floor.
fn bench(flat: bool) -> Bench {
    let mut bench = Bench {
        world: PhysicsWorld::new(),
        table: ColliderHandle::invalid(),
        balls: Vec::new(),
        robot: Vec::new(),
    };
    let world = &mut bench.world;
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = 0.01;
    // CCD off, as in kinevo's scene: the flat broad phase has no tree for it to search.
    world.integration_parameters.max_ccd_substeps = 0;
    if flat {
        world.broad_phase = BroadPhaseBvh::flat();
    }
    world.insert_collider(
        ColliderBuilder::cuboid(2.0, 2.0, 0.05)
            .translation(Vector::new(0.0, 0.0, -0.55))
            .collision_groups(groups(FLOOR, OBJECT)),
        None,
    );
    let table = world.insert_collider(
        ColliderBuilder::cuboid(0.3, 0.3, 0.02)
            .translation(Vector::new(0.0, 0.0, -0.02))
            .collision_groups(groups(TABLE, ROBOT | OBJECT)),
        None,
    );
    bench.table = table;
    // Two rails the first ball comes to rest on, held in place (dynamic bodies, as the robot's
    // links are, with their motion locked). The rails overlap each other (a robot pair the groups
    // rule out), and the first is continued by a second capsule overlapping it end to end, clear
    // of the ball (a pair on one body).
    let mut robot = Vec::new();
    for (y, capsules) in [(-0.02, &[0.0, -0.09][..]), (0.02, &[0.0][..])] {
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(-0.04, y, 0.06))
                .locked_axes(LockedAxes::all())
                .can_sleep(false),
        );
        for &dx in capsules {
            robot.push(
                world.insert_collider(
                    ColliderBuilder::capsule_x(0.05, 0.025)
                        .translation(Vector::new(dx, 0.0, 0.0))
                        .collision_groups(groups(ROBOT, TABLE | OBJECT)),
                    Some(body),
                ),
            );
        }
    }
    bench.robot = robot;
    for (x, y) in [(-0.04, 0.0), (0.2, 0.1), (0.45, -0.1)] {
        bench.drop_ball(x, y);
    }
    bench
}

impl Bench {
    fn drop_ball(&mut self, x: f32, y: f32) {
        let body = self.world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(x, y, 0.3))
                .can_sleep(false),
        );
        self.world.insert_collider(
            ColliderBuilder::ball(0.035).collision_groups(groups(OBJECT, ROBOT | TABLE | FLOOR)),
            Some(body),
        );
        self.balls.push(body);
    }
}

/// The collider pairs with an active contact, each as its two collider indices, lower first.
fn touching(world: &PhysicsWorld) -> BTreeSet<(u32, u32)> {
    world
        .narrow_phase
        .contact_pairs()
        .filter(|p| p.has_any_active_contact())
        .map(|p| {
            let (a, b) = (
                p.collider1.into_raw_parts().0,
                p.collider2.into_raw_parts().0,
            );
            (a.min(b), a.max(b))
        })
        .collect()
}

#[test]
fn the_flat_broad_phase_finds_the_contacts_the_bvh_finds() {
    let mut flat = bench(true);
    let mut bvh = bench(false);
    assert!(flat.world.broad_phase.is_flat() && !bvh.world.broad_phase.is_flat());
    let mut table_contacts = [0usize; 3];
    for step in 0..300 {
        // The table goes away as the grasp task's does, and comes back.
        let phase = match step {
            0..100 => 0,
            100..200 => 1,
            _ => 2,
        };
        if step == 100 || step == 200 {
            for b in [&mut flat, &mut bvh] {
                let g = if step == 100 {
                    InteractionGroups::none()
                } else {
                    groups(TABLE, ROBOT | OBJECT)
                };
                b.world.colliders[b.table].set_collision_groups(g);
            }
        }
        // A ball added while the table is off, above it: its pairs are listed without the
        // table, which it reaches only after the table is back (step 200), so it lands on the
        // table only if the groups' change lists its pair with the table again.
        if step == 190 {
            flat.drop_ball(0.1, -0.1);
            bvh.drop_ball(0.1, -0.1);
        }
        flat.world.step();
        bvh.world.step();

        let flat_touching = touching(&flat.world);
        assert_eq!(
            flat_touching,
            touching(&bvh.world),
            "step {step}: other contacts"
        );
        for p in flat.world.narrow_phase.contact_pairs() {
            assert!(
                !(flat.robot.contains(&p.collider1) && flat.robot.contains(&p.collider2)),
                "step {step}: a pair of two robot colliders, which the groups rule out"
            );
        }
        let table = flat.table.into_raw_parts().0;
        table_contacts[phase] += flat_touching
            .iter()
            .filter(|&&(a, b)| a == table || b == table)
            .count();
        for (&f, &b) in flat.balls.iter().zip(&bvh.balls) {
            let (f, b) = (
                flat.world.bodies[f].translation(),
                bvh.world.bodies[b].translation(),
            );
            assert!(
                (f - b).length() < 1e-3,
                "step {step}: a ball at {f:?} with the flat broad phase, {b:?} with the BVH"
            );
        }
    }
    assert!(
        table_contacts[0] > 0 && table_contacts[1] == 0 && table_contacts[2] > 0,
        "the table touched things {table_contacts:?} times before, while and after it was off"
    );
    let robot_contacts = touching(&flat.world)
        .iter()
        .filter(|&&(a, b)| {
            flat.robot
                .iter()
                .any(|r| [a, b].contains(&r.into_raw_parts().0))
        })
        .count();
    assert!(
        robot_contacts > 0,
        "no ball rests on the robot: the test does not see the robot's pairs"
    );
    // The balls that fell through the table rest on the floor.
    let lowest = flat
        .balls
        .iter()
        .map(|&b| flat.world.bodies[b].translation().z)
        .fold(f32::INFINITY, f32::min);
    assert!(
        lowest < -0.4,
        "no ball fell to the floor: lowest at z = {lowest}"
    );
}
