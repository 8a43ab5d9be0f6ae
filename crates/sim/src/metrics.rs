//! Ground-truth metrics of the paper's Section V-C, and per-step traces.
//!
//! For one test: failure by collision (any arm link or the camera touching an obstacle, in
//! ground-truth geometry; the test ends at that step), elapsed steps, the IK failure rate
//! and the tracking rate over the elapsed steps.

use serde::{Deserialize, Serialize};
pub use sightline_ik::IkOutcomeKind;
use sightline_robot::Capsule;

use crate::detect::Miss;
use crate::world::Obstacle;

/// The objective's term values at the chosen pose, as the planner reports them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TermValues {
    pub f_track: f64,
    pub f_occl: f64,
    pub f_col: f64,
    pub f_reach: f64,
    pub total: f64,
}

/// The nearest obstacle to the arm, in ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Nearest {
    /// Distance between surfaces (0 when touching or overlapping).
    pub distance_m: f64,
    pub obstacle_id: u32,
    /// Index into the arm's capsules (the camera body is the last).
    pub capsule_index: usize,
}

/// The nearest obstacle to any of the arm's capsules, or `None` without obstacles.
pub fn nearest_obstacle(arm: &[Capsule], obstacles: &[Obstacle]) -> Option<Nearest> {
    let mut best: Option<Nearest> = None;
    for obstacle in obstacles {
        let reach = obstacle.body.bounding_radius_m();
        let centre = nalgebra::Point3::from(obstacle.body.world_from_body.translation.vector);
        for (index, capsule) in arm.iter().enumerate() {
            // A cheap lower bound first: centre distance less both bounding radii.
            let bound = capsule.distance_to_point(&centre) - reach;
            if best.is_some_and(|b| bound >= b.distance_m) {
                continue;
            }
            let distance_m = obstacle.body.distance_to_capsule_m(capsule);
            if best.is_none_or(|b| distance_m < b.distance_m) {
                best = Some(Nearest {
                    distance_m,
                    obstacle_id: obstacle.id,
                    capsule_index: index,
                });
            }
        }
    }
    best
}

/// True when any capsule of the arm touches any obstacle.
pub fn in_collision(arm: &[Capsule], obstacles: &[Obstacle]) -> bool {
    nearest_obstacle(arm, obstacles).is_some_and(|n| n.distance_m <= 0.0)
}

/// What happened in one step, for the trace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: u32,
    /// Time at the step's start (s).
    pub time_s: f64,
    /// Ground-truth camera–target distance and angle off the optical axis at the step's
    /// start (what the planner saw).
    pub target_distance_m: f64,
    pub target_angle_rad: f64,
    /// Whether the wrist camera's detection found the target this step, and why not.
    pub detected: bool,
    pub miss: Option<Miss>,
    pub ik: IkOutcomeKind,
    pub terms: Option<TermValues>,
    /// Nearest ground-truth obstacle distance over the step's substeps (m); `None` without
    /// obstacles.
    pub nearest_obstacle_m: Option<f64>,
    /// Which obstacle that was (the colliding one when `collided`).
    pub nearest_obstacle_id: Option<u32>,
    /// The step ended in a collision.
    pub collided: bool,
    /// With rendered detection: what the image-based detector found beside the geometric
    /// ground truth (`detected` and `miss` are then the detector's). `None` with the
    /// geometric detection.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rendered: Option<RenderedStep>,
}

/// One step of rendered detection, beside what the geometric detection would have said.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RenderedStep {
    /// The geometric detection's verdict on the same view: a face's marker in view, in
    /// range, within its angle and unblocked (and why not).
    pub geometric_visible: bool,
    pub geometric_miss: Option<Miss>,
    /// Faces whose tags were read (bit i: face i).
    pub faces_seen: u8,
    /// The fused pose's RMS reprojection error (px), when found.
    pub reprojection_error_px: Option<f64>,
    /// Distance from the found target centre to the true one (m), when found.
    pub position_error_m: Option<f64>,
    /// The target's speed relative to the camera, and the camera's turn rate, over the
    /// step before the frame (ground truth; what blurs the image).
    pub relative_speed_m_per_s: f64,
    pub camera_turn_rad_per_s: f64,
    /// The smallest angle between a face's normal and the direction from the face's
    /// centre to the camera: how squarely the best face is seen (degrees).
    pub best_face_angle_deg: f64,
}

/// The four metrics of one test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestMetrics {
    /// Failure by collision.
    pub collided: bool,
    /// The step (0-based) in which the collision happened.
    pub collision_step: Option<u32>,
    /// Steps elapsed: the test's length, or up to and including the colliding step.
    pub elapsed_steps: u32,
    /// Steps whose IK failed.
    pub ik_failures: u32,
    /// Steps whose detection found the target.
    pub tracked_steps: u32,
    pub ik_failure_rate: f64,
    pub tracking_rate: f64,
    /// Smallest ground-truth arm–obstacle distance over the test (m).
    pub min_obstacle_distance_m: Option<f64>,
}

/// Accumulates a test's records into its metrics.
#[derive(Debug, Clone, Default)]
pub struct MetricsRecorder {
    records: Vec<StepRecord>,
    collision_step: Option<u32>,
}

impl MetricsRecorder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Records a step. After a collision the test is over: further steps are refused
    /// (returns false) and not counted.
    pub fn record(&mut self, record: StepRecord) -> bool {
        if self.collision_step.is_some() {
            return false;
        }
        if record.collided {
            self.collision_step = Some(record.step);
        }
        self.records.push(record);
        true
    }

    pub fn ended(&self) -> bool {
        self.collision_step.is_some()
    }

    pub fn records(&self) -> &[StepRecord] {
        &self.records
    }

    pub fn into_records(self) -> Vec<StepRecord> {
        self.records
    }

    pub fn metrics(&self) -> TestMetrics {
        let elapsed = self.records.len() as u32;
        let ik_failures = self.records.iter().filter(|r| r.ik.is_failure()).count() as u32;
        let tracked = self.records.iter().filter(|r| r.detected).count() as u32;
        let rate = |n: u32| {
            if elapsed == 0 {
                0.0
            } else {
                f64::from(n) / f64::from(elapsed)
            }
        };
        TestMetrics {
            collided: self.collision_step.is_some(),
            collision_step: self.collision_step,
            elapsed_steps: elapsed,
            ik_failures,
            tracked_steps: tracked,
            ik_failure_rate: rate(ik_failures),
            tracking_rate: rate(tracked),
            min_obstacle_distance_m: self
                .records
                .iter()
                .filter_map(|r| r.nearest_obstacle_m)
                .reduce(f64::min),
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Isometry3, Point3, Vector3};

    use super::*;
    use crate::shapes::{Body, Shape};

    fn record(step: u32, detected: bool, ik: IkOutcomeKind, collided: bool) -> StepRecord {
        StepRecord {
            step,
            time_s: f64::from(step) * 0.05,
            target_distance_m: 1.0,
            target_angle_rad: 0.0,
            detected,
            miss: None,
            ik,
            terms: None,
            nearest_obstacle_m: Some(1.0 - f64::from(step) * 0.01),
            nearest_obstacle_id: Some(0),
            collided,
            rendered: None,
        }
    }

    #[test]
    fn rates_are_over_elapsed_steps_and_the_test_ends_at_a_collision() {
        let mut recorder = MetricsRecorder::new();
        for step in 0..10 {
            let ik = if step % 5 == 0 {
                IkOutcomeKind::Unreachable
            } else {
                IkOutcomeKind::Ok
            };
            assert!(recorder.record(record(step, step < 6, ik, step == 9)));
        }
        assert!(!recorder.record(record(10, true, IkOutcomeKind::Ok, false)));
        let m = recorder.metrics();
        assert!(m.collided);
        assert_eq!(m.collision_step, Some(9));
        assert_eq!(m.elapsed_steps, 10);
        assert_eq!(m.ik_failures, 2);
        assert!((m.ik_failure_rate - 0.2).abs() < 1e-12);
        assert!((m.tracking_rate - 0.6).abs() < 1e-12);
        assert!((m.min_obstacle_distance_m.expect("obstacles") - 0.91).abs() < 1e-12);
    }

    #[test]
    fn not_run_is_not_an_ik_failure() {
        let mut recorder = MetricsRecorder::new();
        recorder.record(record(0, false, IkOutcomeKind::NotRun, false));
        recorder.record(record(1, true, IkOutcomeKind::Collision, false));
        let m = recorder.metrics();
        assert_eq!(m.ik_failures, 1);
        assert!(!m.collided);
        assert_eq!(m.elapsed_steps, 2);
    }

    #[test]
    fn nearest_obstacle_finds_the_closest_pair() {
        let arm = [
            Capsule {
                a: Point3::new(0.0, 0.0, 0.0),
                b: Point3::new(0.0, 0.0, 1.0),
                radius_m: 0.1,
            },
            Capsule {
                a: Point3::new(0.0, 0.0, 1.0),
                b: Point3::new(1.0, 0.0, 1.0),
                radius_m: 0.05,
            },
        ];
        let obstacle = |id, x, y, z| Obstacle {
            id,
            body: Body {
                shape: Shape::Sphere { radius_m: 0.2 },
                world_from_body: Isometry3::translation(x, y, z),
            },
            velocity_m_per_s: Vector3::zeros(),
            nominal_speed_m_per_s: 0.0,
        };
        let obstacles = [obstacle(0, 3.0, 0.0, 0.0), obstacle(1, 1.0, 0.5, 1.0)];
        let n = nearest_obstacle(&arm, &obstacles).expect("obstacles");
        assert_eq!(n.obstacle_id, 1);
        assert_eq!(n.capsule_index, 1);
        assert!((n.distance_m - 0.25).abs() < 1e-9);
        assert!(!in_collision(&arm, &obstacles));
        let touching = [obstacle(2, 0.25, 0.0, 0.5)];
        assert!(in_collision(&arm, &touching));
        assert!(nearest_obstacle(&arm, &[]).is_none());
    }
}
