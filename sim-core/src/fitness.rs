//! The fitness components of docs/fitness.md#components (thesis eqs. 4.3–4.11), measured step by
//! step from what the simulation observes. The formulas are plain functions so each can be checked
//! on a constructed situation.

use nalgebra::Vector3;

use crate::components::{Component, FitnessComponents};

/// `exp(-4·|b - p|²)`.
pub fn dist(ball: &Vector3<f64>, palm: &Vector3<f64>) -> f64 {
    crate::float::exp(-4.0 * (ball - palm).norm_squared())
}

/// `min(1, sqrt(p_c / 10))`.
pub fn touch(palm_contact_steps: u32) -> f64 {
    (f64::from(palm_contact_steps) / 10.0).sqrt().min(1.0)
}

/// Eq. 4.9's mean normal force, `F̄ = (1/T)·Σ_t Σ_o |F_N,t(p, o)|` in newtons (every contact of
/// the robot's hand and arm with the ball and the table), brought into [0, 1] as
/// `F̄ / (F̄ + F_ref)`. Near zero this is eq. 4.9 itself (`F̄ / 100` for `F_ref` = 100 N, the
/// thesis' own scale); it grows with the force as eq. 4.9 does but saturates, so that no trial
/// leaves [0, 1] and `0.05·force` stays below the smallest bonus (0.1) whatever the robot does
/// (§4.6.5's rule). Measured on the grasp task (320 steps, `sim-core/examples/
/// force_distribution.rs`): demonstrations that held the ball average 2.4 N (force 0.023); the
/// taught network 9.8 N (p90 16.6 N, force ≤ 0.15); 80 random `grasp-pure` networks × 4 trials
/// have a median of 0 N, a p90 of 262 N and a maximum of 1331 N — a 1000 N·m/rad arm motor
/// pressing the hand into the table — which the plain 1/100 would have scored 13.3 and this
/// scores 0.93.
pub fn normalised_force(mean_newtons: f64) -> f64 {
    if mean_newtons.is_nan() {
        return 0.0;
    }
    if mean_newtons == f64::INFINITY {
        return 1.0;
    }
    let f = mean_newtons.max(0.0);
    f / (f + FORCE_REFERENCE)
}

/// `F_ref` of [`normalised_force`], newtons: eq. 4.9's 1/100.
pub const FORCE_REFERENCE: f64 = 100.0;

/// `exp(-4·|c - b|)`.
pub fn move_score(goal: &Vector3<f64>, ball: &Vector3<f64>) -> f64 {
    crate::float::exp(-4.0 * (goal - ball).norm())
}

/// Whether the ball is held: ball and palm above the table top and the ball within
/// `max_distance` of the palm.
pub fn grasp_success(
    ball: &Vector3<f64>,
    palm: &Vector3<f64>,
    table_top: f64,
    max_distance: f64,
) -> bool {
    ball.z > table_top && palm.z > table_top && (ball - palm).norm() < max_distance
}

/// `d_c = (1 - |b - centroid(p, touching fingertips)|)³`.
pub fn grasp_centring(
    ball: &Vector3<f64>,
    palm: &Vector3<f64>,
    touching_tips: &[Vector3<f64>],
) -> f64 {
    if touching_tips.is_empty() {
        return 0.0;
    }
    let centroid =
        (palm + touching_tips.iter().sum::<Vector3<f64>>()) / (touching_tips.len() + 1) as f64;
    (1.0 - (ball - centroid).norm()).max(0.0).powi(3)
}

/// What one step contributes.
#[derive(Clone, Debug)]
pub struct StepObservation<'a> {
    pub ball: Vector3<f64>,
    pub palm: Vector3<f64>,
    pub palm_on_ball: bool,
    /// Positions of the fingertips touching the ball.
    pub tips_on_ball: &'a [Vector3<f64>],
    /// Mean finger extension in [0, 1].
    pub extension: f64,
    /// Normal contact force of the robot (hand and arm) on every object, N.
    pub robot_force: f64,
    /// Whether grasp quality still accumulates (move: only until the table goes off).
    pub grasp_window: bool,
}

/// Accumulates the components over a trial of `steps` control steps.
#[derive(Clone, Debug, Default)]
pub struct ComponentMeter {
    steps: u32,
    palm_contacts: u32,
    touched: bool,
    open_sum: f64,
    open_steps: u32,
    close_sum: f64,
    close_steps: u32,
    max_tips: usize,
    centring_sum: f64,
    force_sum: f64,
    move_sum: f64,
    move_steps: u32,
    move_over_trial: bool,
    dist: Option<f64>,
    grasp_succ: Option<bool>,
    move_final: Option<f64>,
}

impl ComponentMeter {
    pub fn new(steps: u32) -> Self {
        ComponentMeter {
            steps,
            ..Default::default()
        }
    }

    /// Feeds one step.
    pub fn observe(&mut self, o: &StepObservation<'_>) {
        if o.palm_on_ball {
            self.palm_contacts += 1;
            self.touched = true;
        }
        if !self.touched {
            self.open_sum += o.extension;
            self.open_steps += 1;
        }
        if self.palm_contacts >= 5 {
            self.close_sum += 1.0 - o.extension;
            self.close_steps += 1;
        }
        if o.grasp_window {
            self.max_tips = self.max_tips.max(o.tips_on_ball.len());
            self.centring_sum += grasp_centring(&o.ball, &o.palm, o.tips_on_ball);
        }
        self.force_sum += o.robot_force;
    }

    /// Records `dist` now (the end of the trial, or just before the table goes off).
    pub fn record_dist(&mut self, ball: &Vector3<f64>, palm: &Vector3<f64>) {
        self.dist = Some(dist(ball, palm));
    }

    pub fn record_grasp_success(&mut self, held: bool) {
        self.grasp_succ = Some(held);
    }

    /// Adds one step of the move task's running `move` mean.
    pub fn observe_move(&mut self, goal: &Vector3<f64>, ball: &Vector3<f64>) {
        self.move_sum += move_score(goal, ball);
        self.move_steps += 1;
    }

    /// Divides the running `move` sum by the trial's steps rather than by the steps it was
    /// observed (the move task with `move_starts = "lift"`).
    pub fn average_move_over_trial(&mut self) {
        self.move_over_trial = true;
    }

    /// Counts steps that a trial stopped early skipped, as scoring 0 for `move`.
    pub fn skip_move_steps(&mut self, n: u32) {
        self.move_steps += n;
    }

    /// Records `move` at the end of the trial (tasks scored on the final position).
    pub fn record_final_move(&mut self, goal: &Vector3<f64>, ball: &Vector3<f64>) {
        self.move_final = Some(move_score(goal, ball));
    }

    /// The components of the trial.
    pub fn finish(&self) -> FitnessComponents {
        let mut c = FitnessComponents::default();
        let t = f64::from(self.steps.max(1));
        c.set(Component::Dist, self.dist.unwrap_or(0.0));
        c.set(Component::Touch, touch(self.palm_contacts));
        c.set(Component::OpenFar, ratio(self.open_sum, self.open_steps));
        c.set(
            Component::CloseNear,
            ratio(self.close_sum, self.close_steps),
        );
        let n = self.max_tips as f64;
        c.set(Component::Grasp, n * n / 25.0 * self.centring_sum / t);
        c.set(
            Component::GraspSucc,
            f64::from(u8::from(self.grasp_succ.unwrap_or(false))),
        );
        let mv = match self.move_final {
            Some(m) => m,
            None if self.move_over_trial => self.move_sum / t,
            None => ratio(self.move_sum, self.move_steps),
        };
        c.set(Component::Move, mv);
        c.set(Component::Force, normalised_force(self.force_sum / t));
        for v in c.0.iter_mut() {
            if !v.is_finite() {
                *v = 0.0;
            }
        }
        c
    }
}

fn ratio(sum: f64, n: u32) -> f64 {
    if n == 0 { 0.0 } else { sum / f64::from(n) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn dist_is_one_at_the_ball_and_exp_minus_one_half_a_metre_away() {
        let b = Vector3::new(-0.35, 0.1, -0.05);
        assert!(close(dist(&b, &b), 1.0));
        assert!(close(
            dist(&b, &(b + Vector3::new(0.0, 0.5, 0.0))),
            crate::float::exp(-1.0)
        ));
    }

    #[test]
    fn touch_saturates_at_ten_steps() {
        assert_eq!(touch(0), 0.0);
        assert!(close(touch(10), 1.0));
        assert!(close(touch(40), 1.0));
        assert!(close(touch(5), 0.5f64.sqrt()));
    }

    #[test]
    fn grasp_success_needs_the_ball_held_above_the_table() {
        let top = -0.0826;
        let palm = Vector3::new(-0.35, 0.1, 0.05);
        let held = palm - Vector3::new(0.0, 0.0, 0.035);
        assert!(grasp_success(&held, &palm, top, 0.08));
        let on_floor = Vector3::new(-0.35, 0.1, -0.6);
        assert!(!grasp_success(&on_floor, &palm, top, 0.08));
        let slipped = palm - Vector3::new(0.0, 0.0, 0.09);
        assert!(!grasp_success(&slipped, &palm, top, 0.08));
    }

    #[test]
    fn open_far_and_close_near_follow_the_first_touch_and_the_fifth_contact() {
        let mut m = ComponentMeter::new(20);
        let ball = Vector3::zeros();
        let obs = |palm_on_ball, extension| StepObservation {
            ball,
            palm: ball,
            palm_on_ball,
            tips_on_ball: &[],
            extension,
            robot_force: 0.0,
            grasp_window: true,
        };
        for _ in 0..4 {
            m.observe(&obs(false, 1.0)); // open while far
        }
        // Touching: still open for 4 steps, half closed at the 5th, closed from the 6th.
        for k in 1..=10 {
            let extension = match k {
                1..=4 => 1.0,
                5 => 0.5,
                _ => 0.0,
            };
            m.observe(&obs(true, extension));
        }
        let c = m.finish();
        assert!(close(c.get(Component::OpenFar), 1.0));
        // p_c reaches 5 at the 5th touching step: steps 5–10 count, (0.5 + 5·1) / 6. Counting
        // from the 4th contact would give 5.5 / 7, from the 6th 1.0.
        assert!(
            close(c.get(Component::CloseNear), 5.5 / 6.0),
            "{}",
            c.get(Component::CloseNear)
        );
        assert!(close(c.get(Component::Touch), 1.0));
    }

    #[test]
    fn grasp_rewards_more_fingertips_and_a_centred_ball() {
        let ball = Vector3::new(0.0, 0.0, 0.0);
        let palm = Vector3::new(0.0, 0.0, 0.035);
        let tips = [
            Vector3::new(0.035, 0.0, 0.0),
            Vector3::new(-0.035, 0.0, -0.0),
        ];
        let d = grasp_centring(&ball, &palm, &tips);
        assert!(d > 0.95 && d <= 1.0, "{d}");
        let mut m = ComponentMeter::new(1);
        m.observe(&StepObservation {
            ball,
            palm,
            palm_on_ball: true,
            tips_on_ball: &tips,
            extension: 0.5,
            robot_force: 0.0,
            grasp_window: true,
        });
        assert!(close(m.finish().get(Component::Grasp), 4.0 / 25.0 * d));
        assert_eq!(grasp_centring(&ball, &palm, &[]), 0.0);
    }

    #[test]
    fn force_is_the_mean_robot_force_saturating_at_one() {
        let mut m = ComponentMeter::new(4);
        for f in [2.0, 4.0, 6.0, 8.0] {
            m.observe(&StepObservation {
                ball: Vector3::zeros(),
                palm: Vector3::zeros(),
                palm_on_ball: false,
                tips_on_ball: &[],
                extension: 1.0,
                robot_force: f,
                grasp_window: true,
            });
        }
        // A mean of 5 N: 5/105, within 5 % of eq. 4.9's 5/100.
        assert!(close(m.finish().get(Component::Force), 5.0 / 105.0));
        assert!(close(normalised_force(100.0), 0.5));
        assert!(normalised_force(1e9) < 1.0 && normalised_force(1e9) > 0.999);
        assert_eq!(normalised_force(0.0), 0.0);
        // §4.6.5: the malus never outweighs the smallest bonus.
        assert!(0.05 * normalised_force(f64::MAX) < 0.1);
        assert_eq!(normalised_force(f64::INFINITY), 1.0);
    }

    #[test]
    fn move_is_exp_minus_four_distance_and_its_mean_counts_skipped_steps_as_zero() {
        let goal = Vector3::new(-0.476, 0.0, -0.0826);
        assert!(close(move_score(&goal, &goal), 1.0));
        let mut m = ComponentMeter::new(10);
        m.observe_move(&goal, &goal);
        m.skip_move_steps(1);
        assert!(close(m.finish().get(Component::Move), 0.5));
    }
}
