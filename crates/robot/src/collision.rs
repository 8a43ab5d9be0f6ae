//! Posed collision capsules and distance queries.
//!
//! A model's capsules ([`RobotModel::capsules`]) live in link frames; posing them for a
//! configuration writes them into a caller buffer in whatever frame the link poses are in
//! (base or world). Capsule-capsule distances are exact segment distances minus the radii
//! ([`Capsule::distance_to_capsule`]); the tests check them against `parry3d-f64`.

use nalgebra::{Isometry3, Point3};

use crate::error::RobotError;
use crate::geometry::Capsule;
use crate::model::RobotModel;

/// The closest pair found by a distance query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairDistance {
    /// Signed distance (negative when overlapping), metres.
    pub distance_m: f64,
    /// Capsule indices (into [`RobotModel::capsules`]).
    pub capsules: [usize; 2],
}

impl RobotModel {
    /// The number of capsules: the length of a posed-capsule buffer.
    pub fn num_capsules(&self) -> usize {
        self.capsules.len()
    }

    /// [`RobotModel::pose_capsules`] into `capsules`, first sized to the model's capsules
    /// (allocation-free once it has been).
    pub fn pose_capsules_into(
        &self,
        frame_from_links: &[Isometry3<f64>],
        capsules: &mut Vec<Capsule>,
    ) -> Result<(), RobotError> {
        capsules.resize(
            self.capsules.len(),
            Capsule {
                a: Point3::origin(),
                b: Point3::origin(),
                radius_m: 0.0,
            },
        );
        self.pose_capsules(frame_from_links, capsules)
    }

    /// Poses every capsule with the given link poses (from [`RobotModel::fk_all`] or
    /// [`RobotModel::fk_all_in_world`]); the capsules come out in the poses' frame.
    /// Allocation-free.
    pub fn pose_capsules(
        &self,
        frame_from_links: &[Isometry3<f64>],
        capsules_in_frame: &mut [Capsule],
    ) -> Result<(), RobotError> {
        self.check_pose_buffer(frame_from_links)?;
        if capsules_in_frame.len() != self.capsules.len() {
            return Err(RobotError::BufferSize {
                what: "capsule",
                expected: self.capsules.len(),
                got: capsules_in_frame.len(),
            });
        }
        for (out, lc) in capsules_in_frame.iter_mut().zip(&self.capsules) {
            *out = lc.capsule_in_link.transformed(&frame_from_links[lc.link]);
        }
        Ok(())
    }

    /// Allocating convenience: every capsule in the world frame for `q`.
    pub fn capsules_in_world(&self, q: &[f64]) -> Result<Vec<Capsule>, RobotError> {
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        self.fk_all_in_world(q, &mut poses)?;
        let mut capsules = vec![
            Capsule {
                a: Point3::origin(),
                b: Point3::origin(),
                radius_m: 0.0
            };
            self.capsules.len()
        ];
        self.pose_capsules(&poses, &mut capsules)?;
        Ok(capsules)
    }

    /// The smallest signed distance over the self-collision pairs of posed capsules, or
    /// `None` when no pair is checked.
    pub fn min_self_distance(&self, posed: &[Capsule]) -> Option<PairDistance> {
        let mut best: Option<PairDistance> = None;
        for &[i, j] in &self.self_collision_pairs {
            let (Some(a), Some(b)) = (posed.get(i), posed.get(j)) else {
                continue;
            };
            let distance_m = a.distance_to_capsule(b);
            if best.is_none_or(|b| distance_m < b.distance_m) {
                best = Some(PairDistance {
                    distance_m,
                    capsules: [i, j],
                });
            }
        }
        best
    }

    /// Whether any self-collision pair of posed capsules is closer than `margin_m`.
    pub fn in_self_collision(&self, posed: &[Capsule], margin_m: f64) -> bool {
        self.self_collision_pairs
            .iter()
            .any(|&[i, j]| match (posed.get(i), posed.get(j)) {
                (Some(a), Some(b)) => a.distance_to_capsule(b) < margin_m,
                _ => false,
            })
    }

    /// The signed distance from a point to a link (its nearest capsule), with posed
    /// capsules; `None` when the link has no capsule.
    pub fn link_point_distance(
        &self,
        posed: &[Capsule],
        link: usize,
        point: &Point3<f64>,
    ) -> Option<f64> {
        posed
            .get(self.link_capsule_range(link))?
            .iter()
            .map(|c| c.distance_to_point(point))
            .min_by(f64::total_cmp)
    }

    /// The signed distance between two links (their nearest capsules), with posed capsules;
    /// `None` when either has no capsule.
    pub fn link_link_distance(
        &self,
        posed: &[Capsule],
        link_a: usize,
        link_b: usize,
    ) -> Option<f64> {
        let a = posed.get(self.link_capsule_range(link_a))?;
        let b = posed.get(self.link_capsule_range(link_b))?;
        a.iter()
            .flat_map(|ca| b.iter().map(move |cb| ca.distance_to_capsule(cb)))
            .min_by(f64::total_cmp)
    }

    /// The signed distance from a point to the whole robot and the nearest capsule's index.
    pub fn robot_point_distance(posed: &[Capsule], point: &Point3<f64>) -> Option<(f64, usize)> {
        posed
            .iter()
            .enumerate()
            .map(|(i, c)| (c.distance_to_point(point), i))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }
}
