//! Building the scene: the world, the table and the ball, the arm's chain of links and joints
//! from the DH table, and the hand with its fingers.

use super::*;

impl Scene {
    /// The robot at `home` (9 arm angles), fingers open, the ball resting on the table at
    /// (x, y) in the root frame.
    pub fn new(config: &SceneConfig, home: &[f64; ARM_DOF], ball_xy: [f64; 2]) -> Scene {
        let mut world = PhysicsWorld::new();
        if config.flat_broad_phase {
            world.broad_phase = BroadPhaseBvh::flat();
        }
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        let ip = &mut world.integration_parameters;
        ip.dt = DT as f32;
        ip.num_solver_iterations = config.solver_iterations.max(1);
        ip.num_internal_pgs_iterations = config.pgs_iterations.max(1);
        ip.num_internal_stabilization_iterations = config.stabilization_iterations;
        ip.warmstart_joints = config.warmstart_joints;
        ip.linearized_joint_substeps = config.linearized_joint_substeps;
        // CCD off: nothing here moves fast enough to tunnel (the ball falls 15 cm at most, onto a
        // 3 cm table or the floor), and its checks cost 3 % of a step.
        ip.max_ccd_substeps = 0;
        let friction = config.friction as f32;

        // Table and floor.
        let [x0, x1] = config.table_x;
        let [y0, y1] = config.table_y;
        let thickness = 0.03;
        let table = world.insert_collider(
            ColliderBuilder::cuboid(
                ((x1 - x0) / 2.0) as f32,
                ((y1 - y0) / 2.0) as f32,
                thickness / 2.0,
            )
            .translation(Vector::new(
                ((x0 + x1) / 2.0) as f32,
                ((y0 + y1) / 2.0) as f32,
                config.table_top as f32 - thickness / 2.0,
            ))
            .friction(friction)
            .collision_groups(table_groups()),
            None,
        );
        world.insert_collider(
            ColliderBuilder::cuboid(2.0, 2.0, 0.05)
                .translation(Vector::new(0.0, 0.0, -0.65))
                .friction(friction)
                .collision_groups(floor_groups()),
            None,
        );

        // Ball.
        let r = (config.ball_diameter / 2.0) as f32;
        let ball = world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(
                    ball_xy[0] as f32,
                    ball_xy[1] as f32,
                    config.table_top as f32 + r,
                ))
                .can_sleep(false),
        );
        let ball_collider = world.insert_collider(
            ColliderBuilder::ball(r)
                .mass(config.ball_mass as f32)
                .friction(friction)
                .collision_groups(object_groups()),
            Some(ball),
        );

        // Arm: the fixed base at H0, then one body per moving DH link, placed at `home`; the
        // locked torso roll is folded into the yaw joint's parent frame.
        let base = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(&h0())));
        let mut parent = base;
        let mut parent_pose = h0();
        let mut parent_extra = Isometry3::identity();
        let mut arm = Vec::with_capacity(ARM_DOF);
        let mut links = [None; RIGHT_ARM.len()];
        let mut arm_colliders = Vec::new();
        let mut hand = base;
        let x_to_z = Isometry3::rotation(Vector3::y() * -std::f64::consts::FRAC_PI_2);
        let mut k_home = 0;
        for (i, l) in RIGHT_ARM.iter().enumerate() {
            if i == TORSO_ROLL {
                parent_extra = l.transform(0.0);
                continue;
            }
            let q = home[k_home];
            k_home += 1;
            let pose = parent_pose * parent_extra * l.transform(q);
            // The link's mass as the URDF gives it (the hand's on the last link), as a solid ball
            // plus the armature: the rotor inertia geared joints reflect onto their link. Without
            // it an impulse-joint chain gives its lightest links (the 36 g wrist, the shoulder's
            // zero-length links) almost no stiffness and they twist off their axes.
            let mass = LINK_MASS[i]
                + if i == RIGHT_ARM.len() - 1 {
                    HAND_MASS
                } else {
                    0.0
                };
            let radius = if mass > 1.0 { 0.08 } else { 0.03 };
            let inertia = 0.4 * mass * radius * radius + config.arm_armature as f32;
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(to_pose(&pose))
                    .additional_mass_properties(MassProperties::new(
                        Vector::ZERO,
                        mass,
                        Vector::splat(inertia),
                    ))
                    .can_sleep(false),
            );
            if let Some(&(_, radius)) = ARM_CAPSULES.iter().find(|(k, _)| *k == i) {
                // The body's frame is DH frame i; the previous frame's origin sits at
                // Rx(−α)·(−a, 0, −d) in it, whatever the joint angle.
                let (sa, ca) = crate::float::sin_cos(l.alpha);
                let joint_end = Vector::new(-l.a as f32, (-l.d * sa) as f32, (-l.d * ca) as f32);
                arm_colliders.push(
                    world.insert_collider(
                        ColliderBuilder::capsule_from_endpoints(joint_end, Vector::ZERO, radius)
                            .mass(0.0)
                            .friction(friction)
                            .collision_groups(robot_groups()),
                        Some(body),
                    ),
                );
            }
            links[i] = Some(body);
            let frame1 = parent_extra * l.rotation(0.0) * x_to_z;
            let frame2 = l.fixed().inverse() * x_to_z;
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(to_pose(&frame1))
                .local_frame2(to_pose(&frame2))
                .limits(JointAxis::AngX, [l.min as f32, l.max as f32])
                .motor_model(JointAxis::AngX, MotorModel::ForceBased)
                .motor_position(
                    JointAxis::AngX,
                    q as f32,
                    config.arm_stiffness as f32,
                    config.arm_damping as f32,
                )
                .motor_max_force(JointAxis::AngX, config.arm_max_torque as f32)
                .contacts_enabled(false)
                .build();
            arm.push(world.insert_impulse_joint(parent, body, joint));
            parent = body;
            parent_pose = pose;
            parent_extra = Isometry3::identity();
            hand = body;
        }
        let arm: [ImpulseJointHandle; ARM_DOF] = arm.try_into().expect("nine arm joints");

        let mut scene = Scene {
            world,
            config: config.clone(),
            arm,
            links,
            arm_colliders,
            hand,
            palm: [ColliderHandle::invalid(); PALM_PATCHES],
            fingers: Vec::new(),
            ball,
            ball_collider,
            table,
            closure: 0.0,
            set_points: *home,
            arm_free: false,
            free_damping: 0.0,
        };
        scene.set_arm_targets(home);
        scene.build_hand();
        scene
    }

    fn build_hand(&mut self) {
        let friction = self.config.friction as f32;
        let hand_pose = *self.world.bodies[self.hand].position();
        let [hx, hy, hz] = PALM_HALF;
        // Four palm patches (2 × 2 over the face), their faces flush with the palm frame's z = 0.
        for (k, patch) in self.palm.iter_mut().enumerate() {
            let sx = if k % 2 == 0 { -0.5 } else { 0.5 };
            let sy = if k / 2 == 0 { -0.5 } else { 0.5 };
            *patch = self.world.insert_collider(
                ColliderBuilder::cuboid(hx / 2.0, hy / 2.0, hz)
                    .translation(Vector::new(sx * hx, sy * hy, -hz))
                    .mass(0.0)
                    .friction(friction)
                    .collision_groups(robot_groups()),
                Some(self.hand),
            );
        }
        let closure_max = self.config.finger_closure.to_radians() as f32;
        // Four fingers at the palm's front edge, curling towards the face (+z): joint axis −y.
        let spacing = 2.0 * hy / 4.0;
        for f in 0..4 {
            let y = -hy + spacing * (f as f32 + 0.5);
            let base = Vector::new(hx, y, -0.009);
            let finger = self.chain(
                hand_pose,
                base,
                1.0,
                Vector::NEG_Y,
                &FINGER_PHALANGES,
                closure_max,
                friction,
            );
            self.fingers.push(finger);
        }
        // The thumb at the wrist edge pointing back, curling towards the face: it opposes the
        // fingers across the ball.
        let base = Vector::new(-hx, 0.0, -0.011);
        let thumb = self.chain(
            hand_pose,
            base,
            -1.0,
            Vector::Y,
            &THUMB_PHALANGES,
            closure_max,
            friction,
        );
        self.fingers.push(thumb);
    }

    /// A finger of capsules from `base` (palm frame) along `direction`·x, hinged about `axis`.
    #[allow(clippy::too_many_arguments)]
    fn chain(
        &mut self,
        hand_pose: Pose,
        base: Vector,
        direction: f32,
        axis: Vector,
        phalanges: &[(f32, f32, f32)],
        closure_max: f32,
        friction: f32,
    ) -> Finger {
        let mut parent = self.hand;
        let mut anchor = base;
        let mut joints = Vec::new();
        let mut colliders = Vec::new();
        let mut offset = base;
        for &(length, radius, mass) in phalanges {
            // Each phalanx body's origin sits at its joint; the capsule runs along ±x from it.
            let body = self.world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(hand_pose * Pose::from_translation(offset))
                    .can_sleep(false),
            );
            let half = (length / 2.0 - radius).max(0.001);
            colliders.push(
                self.world.insert_collider(
                    ColliderBuilder::capsule_x(half, radius)
                        .translation(Vector::new(direction * length / 2.0, 0.0, 0.0))
                        .mass(mass)
                        .friction(friction)
                        .collision_groups(robot_groups()),
                    Some(body),
                ),
            );
            let joint = RevoluteJointBuilder::new(axis)
                .local_anchor1(anchor)
                .local_anchor2(Vector::ZERO)
                .limits([0.0, closure_max.max(0.1) + 0.2])
                .motor_model(MotorModel::ForceBased)
                .motor_position(
                    0.0,
                    self.config.finger_stiffness as f32,
                    self.config.finger_damping as f32,
                )
                .contacts_enabled(false);
            joints.push(self.world.insert_impulse_joint(parent, body, joint));
            parent = body;
            anchor = Vector::new(direction * length, 0.0, 0.0);
            offset += Vector::new(direction * length, 0.0, 0.0);
        }
        Finger { joints, colliders }
    }
}
