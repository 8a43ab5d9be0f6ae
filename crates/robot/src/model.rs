//! The robot model: a serial chain built from a URDF, its joint limits, the links fixed to it
//! and their collision capsules, and the queries on it. Building one from a URDF (parsing,
//! choosing the chain, [`LoadOptions`]) is in `urdf.rs`.
//!
//! The model's links are, in order: the chain from the base link (index 0) to the tip link,
//! then the links attached to the chain by fixed joints only (a camera body, a flange frame
//! past the tip), parents before children. Links reached only through movable joints off the
//! chain (a gripper's fingers, a second arm) and links above the base are not modelled: they
//! are listed by [`RobotModel::off_chain_links`] and asking for them is
//! [`RobotError::NotOnChain`].
//!
//! Joint values `q` are indexed by degree of freedom: the movable, non-mimic joints on the
//! chain, base to tip. A mimic joint on the chain moves as `multiplier * q[leader] + offset`.

use std::path::PathBuf;

use nalgebra::{Isometry3, Unit, Vector3};

use crate::error::{LoadWarning, RobotError};
use crate::geometry::Capsule;

/// The kinds of joint a chain can hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

impl JointKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::Revolute => "revolute",
            Self::Continuous => "continuous",
            Self::Prismatic => "prismatic",
            Self::Fixed => "fixed",
        }
    }

    /// Whether the joint moves (revolute, continuous or prismatic).
    pub fn is_movable(self) -> bool {
        self != Self::Fixed
    }

    /// Whether the joint rotates (revolute or continuous).
    pub fn is_rotational(self) -> bool {
        matches!(self, Self::Revolute | Self::Continuous)
    }
}

/// What drives a movable joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// Its own degree of freedom, `q[index]`.
    Dof(usize),
    /// A mimic joint: `multiplier * q[leader_dof] + offset`.
    Mimic {
        leader_dof: usize,
        multiplier: f64,
        offset: f64,
    },
}

impl Drive {
    #[inline]
    pub fn value(&self, q: &[f64]) -> f64 {
        match *self {
            Drive::Dof(i) => q[i],
            Drive::Mimic {
                leader_dof,
                multiplier,
                offset,
            } => multiplier * q[leader_dof] + offset,
        }
    }

    /// The degree of freedom it follows and d(joint value)/d(`q[dof]`).
    #[inline]
    pub fn dof_and_gain(&self) -> (usize, f64) {
        match *self {
            Drive::Dof(i) => (i, 1.0),
            Drive::Mimic {
                leader_dof,
                multiplier,
                ..
            } => (leader_dof, multiplier),
        }
    }
}

/// The joint leading into a model link from its parent.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    /// The joint's `<origin>`: the joint frame (= the child link's frame at zero) in the parent.
    pub parent_from_joint: Isometry3<f64>,
    /// The unit `<axis>`, in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// `None` for fixed joints.
    pub drive: Option<Drive>,
}

/// A link of the model.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub name: String,
    /// Index of the parent link in the model; `None` for the base.
    pub parent: Option<usize>,
    /// The joint from the parent; `None` for the base.
    pub joint: Option<Joint>,
    /// On the base-to-tip chain (else fixed to it).
    pub on_chain: bool,
    /// The rigid body it belongs to: links joined by fixed joints share one.
    pub body: usize,
}

/// The limits of one degree of freedom (radians or metres, per second, per second²).
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimit {
    pub joint: String,
    pub kind: JointKind,
    /// `-inf` for continuous joints.
    pub lower: f64,
    /// `+inf` for continuous joints.
    pub upper: f64,
    pub velocity: f64,
    pub acceleration: f64,
}

impl JointLimit {
    /// Whether `value` lies within the position limit.
    pub fn contains(&self, value: f64) -> bool {
        value >= self.lower && value <= self.upper
    }
}

/// Where a link capsule came from.
#[derive(Debug, Clone, PartialEq)]
pub enum ShapeSource {
    Sphere,
    Capsule,
    Cylinder,
    Box,
    /// The bounding capsule of a mesh's vertices.
    Mesh {
        path: PathBuf,
    },
    /// Given by the configuration's `[[collision.links]]`.
    Override,
}

/// One capsule of a link, in the link's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkCapsule {
    /// Index of the link in the model.
    pub link: usize,
    pub capsule_in_link: Capsule,
    pub source: ShapeSource,
}

/// The kinematic step that places one link relative to its parent (hot-path copy of the
/// joint data).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Step {
    pub(crate) parent: usize,
    pub(crate) parent_from_joint: Isometry3<f64>,
    /// The origin has no rotation (most URDF joints): skip a quaternion product.
    pub(crate) origin_rotation_is_identity: bool,
    pub(crate) motion: Motion,
}

#[derive(Debug, Clone, Copy)]
pub(crate) enum Motion {
    Fixed,
    Revolute {
        axis: Unit<Vector3<f64>>,
        drive: Drive,
    },
    Prismatic {
        axis: Unit<Vector3<f64>>,
        /// `parent_from_joint.rotation * axis`.
        axis_in_parent: Vector3<f64>,
        drive: Drive,
    },
}

/// A robot model: the chain, the fixed attachments, limits and the collision capsules.
#[derive(Debug, Clone)]
pub struct RobotModel {
    pub(crate) robot_name: String,
    pub(crate) links: Vec<Link>,
    /// `steps[i]` places `links[i]`; `steps[0]` is unused (the base).
    pub(crate) steps: Vec<Step>,
    pub(crate) tip: usize,
    pub(crate) chain_len: usize,
    /// For each link, the model links from the base (exclusive) to it (inclusive).
    pub(crate) paths: Vec<Vec<usize>>,
    pub(crate) limits: Vec<JointLimit>,
    pub(crate) capsules: Vec<LinkCapsule>,
    /// For each link, the range of its capsules in `capsules`.
    pub(crate) link_capsules: Vec<std::ops::Range<usize>>,
    pub(crate) self_collision_pairs: Vec<[usize; 2]>,
    pub(crate) links_without_shape: Vec<String>,
    pub(crate) off_chain: Vec<String>,
    pub(crate) all_link_names: Vec<String>,
    pub(crate) warnings: Vec<LoadWarning>,
    pub(crate) world_from_base: Isometry3<f64>,
}

impl RobotModel {
    /// The `<robot name>`.
    pub fn robot_name(&self) -> &str {
        &self.robot_name
    }

    /// Every model link: the chain first (base at 0, tip at [`Self::tip_index`]), then the
    /// links fixed to it.
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// The number of model links: the length of a `base_from_links` buffer.
    pub fn num_links(&self) -> usize {
        self.links.len()
    }

    /// The number of degrees of freedom: the length of `q`.
    pub fn dof(&self) -> usize {
        self.limits.len()
    }

    pub fn base_link(&self) -> &str {
        &self.links[0].name
    }

    pub fn tip_link(&self) -> &str {
        &self.links[self.tip].name
    }

    pub fn tip_index(&self) -> usize {
        self.tip
    }

    /// The chain's links, base to tip.
    pub fn chain_links(&self) -> &[Link] {
        &self.links[..self.chain_len]
    }

    /// Indices (into [`Self::links`]) of the links on the path from the base to the tip
    /// whose joint is driven, base first: where each moving joint's origin is.
    pub fn driven_links_to_tip(&self) -> Vec<usize> {
        let links = &self.links;
        let mut chain = vec![self.tip];
        let mut at = self.tip;
        while let Some(parent) = links[at].parent {
            chain.push(parent);
            at = parent;
        }
        chain.reverse();
        chain
            .into_iter()
            .filter(|&i| links[i].joint.as_ref().is_some_and(|j| j.drive.is_some()))
            .collect()
    }

    /// Per-DOF limits, in `q` order.
    pub fn joint_limits(&self) -> &[JointLimit] {
        &self.limits
    }

    /// The DOF names (joint names), in `q` order.
    pub fn dof_names(&self) -> Vec<String> {
        self.limits.iter().map(|l| l.joint.clone()).collect()
    }

    /// URDF links that are not in the model (above the base, on other branches, or below a
    /// movable joint off the chain).
    pub fn off_chain_links(&self) -> &[String] {
        &self.off_chain
    }

    /// What the loader worked around (a missing mesh, a zero velocity limit, ...).
    pub fn warnings(&self) -> &[LoadWarning] {
        &self.warnings
    }

    /// The index of a model link by name.
    pub fn link_index(&self, name: &str) -> Result<usize, RobotError> {
        if let Some(i) = self.links.iter().position(|l| l.name == name) {
            return Ok(i);
        }
        if self.all_link_names.iter().any(|n| n == name) {
            Err(RobotError::NotOnChain {
                link: name.to_owned(),
                base: self.base_link().to_owned(),
                tip: self.tip_link().to_owned(),
                model_links: self.links.iter().map(|l| l.name.clone()).collect(),
            })
        } else {
            Err(RobotError::UnknownLink {
                name: name.to_owned(),
                available: self.all_link_names.clone(),
            })
        }
    }

    /// Where the base stands in the world.
    pub fn world_from_base(&self) -> &Isometry3<f64> {
        &self.world_from_base
    }

    pub fn set_world_from_base(&mut self, world_from_base: Isometry3<f64>) {
        self.world_from_base = world_from_base;
    }

    /// Checks that a link-pose buffer has one entry per model link.
    pub(crate) fn check_pose_buffer(
        &self,
        frame_from_links: &[Isometry3<f64>],
    ) -> Result<(), RobotError> {
        if frame_from_links.len() != self.links.len() {
            return Err(RobotError::BufferSize {
                what: "link pose",
                expected: self.links.len(),
                got: frame_from_links.len(),
            });
        }
        Ok(())
    }

    /// Checks `q`: its length and that every value is finite. Limits are not checked.
    pub fn check_joint_count(&self, q: &[f64]) -> Result<(), RobotError> {
        if q.len() != self.limits.len() {
            return Err(RobotError::WrongJointCount {
                expected: self.limits.len(),
                got: q.len(),
                names: self.dof_names(),
            });
        }
        for (value, limit) in q.iter().zip(&self.limits) {
            if !value.is_finite() {
                return Err(RobotError::NonFinite {
                    joint: limit.joint.clone(),
                    value: *value,
                });
            }
        }
        Ok(())
    }

    /// Checks `q` against the position limits; the first violation is the error.
    pub fn check_limits(&self, q: &[f64]) -> Result<(), RobotError> {
        self.check_joint_count(q)?;
        match self.limit_violations(q).into_iter().next() {
            Some(violation) => Err(violation),
            None => Ok(()),
        }
    }

    /// Every position-limit violation in `q` (an `OutOfLimit` each).
    pub fn limit_violations(&self, q: &[f64]) -> Vec<RobotError> {
        q.iter()
            .zip(&self.limits)
            .filter(|(v, l)| !l.contains(**v))
            .map(|(v, l)| RobotError::OutOfLimit {
                joint: l.joint.clone(),
                value: *v,
                limit: [l.lower, l.upper],
            })
            .collect()
    }

    /// Clamps each value into its position limit.
    pub fn clamp_to_limits(&self, q: &mut [f64]) {
        for (v, l) in q.iter_mut().zip(&self.limits) {
            *v = v.clamp(l.lower, l.upper);
        }
    }

    /// The capsules of every link, in link frames.
    pub fn capsules(&self) -> &[LinkCapsule] {
        &self.capsules
    }

    /// The capsules of one link, as a range into [`Self::capsules`].
    pub fn link_capsule_range(&self, link: usize) -> std::ops::Range<usize> {
        self.link_capsules.get(link).cloned().unwrap_or(0..0)
    }

    /// Pairs of capsule indices checked for self-collision.
    pub fn self_collision_pairs(&self) -> &[[usize; 2]] {
        &self.self_collision_pairs
    }

    /// Links whose collision shape could not be built (only with
    /// [`CollisionRequirement::Optional`]).
    pub fn links_without_shape(&self) -> &[String] {
        &self.links_without_shape
    }

    /// Whether every link's collision geometry was built.
    pub fn collision_complete(&self) -> bool {
        self.links_without_shape.is_empty()
    }
}
