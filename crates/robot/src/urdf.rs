//! Building a [`RobotModel`] from a URDF: parsing (urdf-rs), choosing the base-to-tip chain,
//! the links fixed to it, degrees of freedom and mimic joints, joint limits (with the
//! configuration's defaults), collision capsules from the URDF's geometry or the
//! configuration's overrides, and the self-collision pairs; all as [`LoadOptions`] ask.

use std::collections::{BTreeSet, HashMap, VecDeque};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::config::RobotConfig;
use crate::error::{LoadWarning, RobotError};
use crate::fit;
use crate::geometry::Capsule;
use crate::mesh::{self, PackageSearch};
use crate::model::{
    Drive, Joint, JointKind, JointLimit, Link, LinkCapsule, Motion, RobotModel, ShapeSource, Step,
};

/// Whether the collision model must be complete.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CollisionRequirement {
    /// A mesh that cannot be found or read is an error (unless an override gives the shape).
    #[default]
    Required,
    /// A mesh that cannot be found or read is a warning; that link has no shape. For
    /// kinematics-only use.
    Optional,
}

/// How to build a model from a URDF.
#[derive(Debug, Clone)]
pub struct LoadOptions {
    /// The chain's base link; default: the URDF's only root link.
    pub base_link: Option<String>,
    /// The chain's tip link; default: the link below the base with the most movable joints
    /// above it (then the deepest), if there is exactly one such.
    pub tip_link: Option<String>,
    /// Folders searched first for `package://` URIs.
    pub package_paths: Vec<PathBuf>,
    /// Also search `ROS_PACKAGE_PATH`. Default true.
    pub use_ros_package_path: bool,
    pub config: RobotConfig,
    pub collision: CollisionRequirement,
    /// Where the base stands in the world. Default identity.
    pub world_from_base: Isometry3<f64>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            base_link: None,
            tip_link: None,
            package_paths: Vec::new(),
            use_ros_package_path: true,
            config: RobotConfig::default(),
            collision: CollisionRequirement::Required,
            world_from_base: Isometry3::identity(),
        }
    }
}

impl LoadOptions {
    /// Options for the chain from `base_link` to `tip_link`, other fields default.
    pub fn chain(base_link: &str, tip_link: &str) -> Self {
        Self {
            base_link: Some(base_link.to_owned()),
            tip_link: Some(tip_link.to_owned()),
            ..Self::default()
        }
    }
}

fn finite3(v: &[f64; 3], context: &str, what: &str) -> Result<Vector3<f64>, RobotError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(Vector3::new(v[0], v[1], v[2]))
    } else {
        Err(RobotError::InvalidValue {
            context: context.to_owned(),
            message: format!("{what} {v:?} is not finite"),
        })
    }
}

fn pose_to_isometry(pose: &urdf_rs::Pose, context: &str) -> Result<Isometry3<f64>, RobotError> {
    let xyz = finite3(&pose.xyz, context, "origin xyz")?;
    let rpy = finite3(&pose.rpy, context, "origin rpy")?;
    Ok(Isometry3::from_parts(
        Translation3::from(xyz),
        UnitQuaternion::from_euler_angles(rpy.x, rpy.y, rpy.z),
    ))
}

impl RobotModel {
    /// Reads a URDF file and builds the model. Relative mesh paths and `package://` URIs
    /// are resolved against the file's folder (see [`crate::mesh`]).
    pub fn load(urdf_path: &Path, options: &LoadOptions) -> Result<Self, RobotError> {
        let text = std::fs::read_to_string(urdf_path).map_err(|source| RobotError::Io {
            path: urdf_path.to_owned(),
            source,
        })?;
        let dir = urdf_path
            .parent()
            .map(|p| {
                if p.as_os_str().is_empty() {
                    PathBuf::from(".")
                } else {
                    p.to_owned()
                }
            })
            .map(|p| std::fs::canonicalize(&p).unwrap_or(p));
        Self::from_urdf_str(
            &text,
            &urdf_path.display().to_string(),
            dir.as_deref(),
            options,
        )
    }

    /// Builds the model from URDF text. `origin` names the text in errors; `urdf_dir` is the
    /// folder relative mesh paths start from (and the first `package://` search folder).
    pub fn from_urdf_str(
        text: &str,
        origin: &str,
        urdf_dir: Option<&Path>,
        options: &LoadOptions,
    ) -> Result<Self, RobotError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| RobotError::MalformedUrdf {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        let search = PackageSearch {
            package_paths: options.package_paths.clone(),
            urdf_dir: urdf_dir.map(Path::to_owned),
            ros_package_path: if options.use_ros_package_path {
                PackageSearch::ros_package_path_from_env()
            } else {
                Vec::new()
            },
        };
        Builder::new(&robot, origin, options, search)?.build()
    }
}

/// Builds a model from a parsed URDF.
struct Builder<'a> {
    robot: &'a urdf_rs::Robot,
    origin: &'a str,
    options: &'a LoadOptions,
    search: PackageSearch,
    link_by_name: HashMap<&'a str, usize>,
    /// URDF joint index whose child is the link, by URDF link index.
    parent_joint: Vec<Option<usize>>,
    /// URDF joint indices whose parent is the link, by URDF link index.
    child_joints: Vec<Vec<usize>>,
    warnings: Vec<LoadWarning>,
}

impl<'a> Builder<'a> {
    fn new(
        robot: &'a urdf_rs::Robot,
        origin: &'a str,
        options: &'a LoadOptions,
        search: PackageSearch,
    ) -> Result<Self, RobotError> {
        let malformed = |message: String| RobotError::MalformedUrdf {
            origin: origin.to_owned(),
            message,
        };
        if robot.links.is_empty() {
            return Err(malformed("the robot has no links".to_owned()));
        }
        let mut link_by_name = HashMap::new();
        for (i, link) in robot.links.iter().enumerate() {
            if link_by_name.insert(link.name.as_str(), i).is_some() {
                return Err(malformed(format!("link `{}` is defined twice", link.name)));
            }
        }
        let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
        let mut child_joints: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
        let mut joint_names = BTreeSet::new();
        for (j, joint) in robot.joints.iter().enumerate() {
            if !joint_names.insert(joint.name.as_str()) {
                return Err(malformed(format!(
                    "joint `{}` is defined twice",
                    joint.name
                )));
            }
            let find = |name: &str| {
                link_by_name.get(name).copied().ok_or_else(|| {
                    malformed(format!(
                        "joint `{}` refers to unknown link `{name}`",
                        joint.name
                    ))
                })
            };
            let parent = find(&joint.parent.link)?;
            let child = find(&joint.child.link)?;
            if parent == child {
                return Err(malformed(format!(
                    "joint `{}` joins link `{}` to itself",
                    joint.name, joint.parent.link
                )));
            }
            if let Some(other) = parent_joint[child] {
                return Err(malformed(format!(
                    "link `{}` is the child of two joints, `{}` and `{}`",
                    joint.child.link, robot.joints[other].name, joint.name
                )));
            }
            parent_joint[child] = Some(j);
            child_joints[parent].push(j);
        }
        Ok(Self {
            robot,
            origin,
            options,
            search,
            link_by_name,
            parent_joint,
            child_joints,
            warnings: Vec::new(),
        })
    }

    fn link_names(&self) -> Vec<String> {
        self.robot.links.iter().map(|l| l.name.clone()).collect()
    }

    fn find_link(&self, name: &str) -> Result<usize, RobotError> {
        self.link_by_name
            .get(name)
            .copied()
            .ok_or_else(|| RobotError::UnknownLink {
                name: name.to_owned(),
                available: self.link_names(),
            })
    }

    fn parent_of(&self, link: usize) -> Option<usize> {
        self.parent_joint[link].and_then(|j| {
            self.link_by_name
                .get(self.robot.joints[j].parent.link.as_str())
                .copied()
        })
    }

    fn child_of(&self, joint: usize) -> usize {
        self.link_by_name[self.robot.joints[joint].child.link.as_str()]
    }

    fn choose_base(&self) -> Result<usize, RobotError> {
        if let Some(name) = &self.options.base_link {
            return self.find_link(name);
        }
        let roots: Vec<usize> = (0..self.robot.links.len())
            .filter(|&i| self.parent_joint[i].is_none())
            .collect();
        match roots.as_slice() {
            [root] => Ok(*root),
            [] => Err(RobotError::MalformedUrdf {
                origin: self.origin.to_owned(),
                message: "the joints form a loop: no link is a root".to_owned(),
            }),
            _ => Err(RobotError::AmbiguousLink {
                role: "base",
                reason: format!(
                    "the URDF has {} root links; name one as the base",
                    roots.len()
                ),
                candidates: roots
                    .iter()
                    .map(|&i| self.robot.links[i].name.clone())
                    .collect(),
            }),
        }
    }

    fn choose_tip(&self, base: usize) -> Result<usize, RobotError> {
        if let Some(name) = &self.options.tip_link {
            return self.find_link(name);
        }
        // Walk the subtree below the base: score = (movable joints above, depth).
        let mut best: Vec<usize> = Vec::new();
        let mut best_score = (0usize, 0usize);
        let mut queue = VecDeque::from([(base, 0usize, 0usize)]);
        let mut visited = 0usize;
        while let Some((link, movable, depth)) = queue.pop_front() {
            visited += 1;
            if visited > self.robot.links.len() {
                break;
            }
            let score = (movable, depth);
            if score > best_score {
                best_score = score;
                best.clear();
            }
            if score == best_score {
                best.push(link);
            }
            for &j in &self.child_joints[link] {
                let is_movable =
                    !matches!(self.robot.joints[j].joint_type, urdf_rs::JointType::Fixed);
                queue.push_back((
                    self.child_of(j),
                    movable + usize::from(is_movable),
                    depth + 1,
                ));
            }
        }
        match best.as_slice() {
            [tip] => Ok(*tip),
            _ => Err(RobotError::AmbiguousLink {
                role: "tip",
                reason: format!(
                    "several links below `{}` are equally far down the tree; name one as the tip",
                    self.robot.links[base].name
                ),
                candidates: best
                    .iter()
                    .map(|&i| self.robot.links[i].name.clone())
                    .collect(),
            }),
        }
    }

    /// URDF link indices from the base to the tip.
    fn chain(&self, base: usize, tip: usize) -> Result<Vec<usize>, RobotError> {
        let mut path = vec![tip];
        let mut current = tip;
        while current != base {
            match self.parent_of(current) {
                Some(parent) if path.len() <= self.robot.links.len() => {
                    path.push(parent);
                    current = parent;
                }
                _ => {
                    // Is the base below the tip instead?
                    let mut up = self.parent_of(base);
                    let mut steps = 0;
                    while let Some(link) = up {
                        if link == tip {
                            return Err(RobotError::NoChain {
                                base: self.robot.links[base].name.clone(),
                                tip: self.robot.links[tip].name.clone(),
                                reason: "the base link is below the tip link; swap them".to_owned(),
                            });
                        }
                        steps += 1;
                        if steps > self.robot.links.len() {
                            break;
                        }
                        up = self.parent_of(link);
                    }
                    return Err(RobotError::NoChain {
                        base: self.robot.links[base].name.clone(),
                        tip: self.robot.links[tip].name.clone(),
                        reason: "the tip link is not below the base link in the URDF's tree"
                            .to_owned(),
                    });
                }
            }
        }
        path.reverse();
        Ok(path)
    }

    fn joint_kind(joint: &urdf_rs::Joint) -> Result<JointKind, RobotError> {
        use urdf_rs::JointType as T;
        match joint.joint_type {
            T::Revolute => Ok(JointKind::Revolute),
            T::Continuous => Ok(JointKind::Continuous),
            T::Prismatic => Ok(JointKind::Prismatic),
            T::Fixed => Ok(JointKind::Fixed),
            T::Floating | T::Planar | T::Spherical => Err(RobotError::UnsupportedJoint {
                joint: joint.name.clone(),
                kind: format!("{:?}", joint.joint_type).to_lowercase(),
            }),
        }
    }

    fn build(mut self) -> Result<RobotModel, RobotError> {
        let base = self.choose_base()?;
        let tip = self.choose_tip(base)?;
        let chain = self.chain(base, tip)?;

        // Model links: the chain, then links fixed to it (breadth first).
        let mut order: Vec<usize> = chain.clone();
        let mut in_model: Vec<bool> = vec![false; self.robot.links.len()];
        for &l in &chain {
            in_model[l] = true;
        }
        let mut queue: VecDeque<usize> = chain.iter().copied().collect();
        while let Some(link) = queue.pop_front() {
            for &j in &self.child_joints[link] {
                let child = self.child_of(j);
                if in_model[child] {
                    continue;
                }
                if matches!(self.robot.joints[j].joint_type, urdf_rs::JointType::Fixed) {
                    in_model[child] = true;
                    order.push(child);
                    queue.push_back(child);
                }
            }
        }
        let model_index: HashMap<usize, usize> =
            order.iter().enumerate().map(|(m, &u)| (u, m)).collect();
        let off_chain: Vec<String> = (0..self.robot.links.len())
            .filter(|&i| !in_model[i])
            .map(|i| self.robot.links[i].name.clone())
            .collect();
        let ignored_geometry: Vec<&str> = (0..self.robot.links.len())
            .filter(|&i| !in_model[i] && !self.robot.links[i].collision.is_empty())
            .map(|i| self.robot.links[i].name.as_str())
            .collect();
        if !ignored_geometry.is_empty() {
            self.warnings.push(LoadWarning {
                subject: None,
                message: format!(
                    "links off the chain are not modelled, their collision geometry is ignored: {}",
                    ignored_geometry.join(", ")
                ),
            });
        }

        // Degrees of freedom: movable, non-mimic joints on the chain.
        let mut dof_of_joint: HashMap<&str, usize> = HashMap::new();
        let mut limits = Vec::new();
        for &l in &chain[1..] {
            let Some(j) = self.parent_joint[l] else {
                continue;
            };
            let joint = &self.robot.joints[j];
            let kind = Self::joint_kind(joint)?;
            if kind.is_movable() && joint.mimic.is_none() {
                dof_of_joint.insert(joint.name.as_str(), limits.len());
                limits.push(self.joint_limit(joint, kind)?);
            }
        }

        let mut links = Vec::with_capacity(order.len());
        let mut steps = Vec::with_capacity(order.len());
        let mut next_body = 1usize;
        for (m, &u) in order.iter().enumerate() {
            let urdf_link = &self.robot.links[u];
            if m == 0 {
                links.push(Link {
                    name: urdf_link.name.clone(),
                    parent: None,
                    joint: None,
                    on_chain: true,
                    body: 0,
                });
                steps.push(Step {
                    parent: 0,
                    parent_from_joint: Isometry3::identity(),
                    origin_rotation_is_identity: true,
                    motion: Motion::Fixed,
                });
                continue;
            }
            let j = self.parent_joint[u].ok_or_else(|| RobotError::MalformedUrdf {
                origin: self.origin.to_owned(),
                message: format!("link `{}` has no parent joint", urdf_link.name),
            })?;
            let joint = &self.robot.joints[j];
            let parent = model_index[&self.link_by_name[joint.parent.link.as_str()]];
            let kind = Self::joint_kind(joint)?;
            let context = format!("joint `{}`", joint.name);
            let parent_from_joint = pose_to_isometry(&joint.origin, &context)?;
            let axis_raw = finite3(&joint.axis.xyz, &context, "axis")?;
            let axis = if kind.is_movable() {
                Unit::try_new(axis_raw, 1e-12).ok_or_else(|| RobotError::InvalidValue {
                    context: context.clone(),
                    message: "the axis has zero length".to_owned(),
                })?
            } else {
                Unit::try_new(axis_raw, 1e-12).unwrap_or(Vector3::x_axis())
            };
            let drive = if kind.is_movable() {
                Some(match &joint.mimic {
                    None => Drive::Dof(dof_of_joint[joint.name.as_str()]),
                    Some(mimic) => {
                        let leader_dof = dof_of_joint
                            .get(mimic.joint.as_str())
                            .copied()
                            .ok_or_else(|| RobotError::MimicLeaderNotOnChain {
                                joint: joint.name.clone(),
                                leader: mimic.joint.clone(),
                            })?;
                        let multiplier = mimic.multiplier.unwrap_or(1.0);
                        let offset = mimic.offset.unwrap_or(0.0);
                        if !(multiplier.is_finite() && offset.is_finite()) {
                            return Err(RobotError::InvalidValue {
                                context,
                                message: "mimic multiplier and offset must be finite".to_owned(),
                            });
                        }
                        Drive::Mimic {
                            leader_dof,
                            multiplier,
                            offset,
                        }
                    }
                })
            } else {
                None
            };
            let motion = match (kind, drive) {
                (JointKind::Revolute | JointKind::Continuous, Some(drive)) => {
                    Motion::Revolute { axis, drive }
                }
                (JointKind::Prismatic, Some(drive)) => Motion::Prismatic {
                    axis,
                    axis_in_parent: parent_from_joint.rotation * axis.into_inner(),
                    drive,
                },
                _ => Motion::Fixed,
            };
            let body = if kind.is_movable() {
                next_body += 1;
                next_body - 1
            } else {
                links[parent].body
            };
            links.push(Link {
                name: urdf_link.name.clone(),
                parent: Some(parent),
                joint: Some(Joint {
                    name: joint.name.clone(),
                    kind,
                    parent_from_joint,
                    axis,
                    drive,
                }),
                on_chain: m < chain.len(),
                body,
            });
            steps.push(Step {
                parent,
                parent_from_joint,
                origin_rotation_is_identity: parent_from_joint.rotation
                    == UnitQuaternion::identity(),
                motion,
            });
        }

        let paths: Vec<Vec<usize>> = (0..links.len())
            .map(|i| {
                let mut path = Vec::new();
                let mut current = i;
                while current != 0 {
                    path.push(current);
                    current = links[current].parent.unwrap_or(0);
                }
                path.reverse();
                path
            })
            .collect();

        let (capsules, link_capsules, links_without_shape) = self.collision_shapes(&links)?;
        let self_collision_pairs = self.self_pairs(&links, &capsules)?;

        Ok(RobotModel {
            robot_name: self.robot.name.clone(),
            tip: chain.len() - 1,
            chain_len: chain.len(),
            links,
            steps,
            paths,
            limits,
            capsules,
            link_capsules,
            self_collision_pairs,
            links_without_shape,
            off_chain,
            all_link_names: self.link_names(),
            warnings: self.warnings,
            world_from_base: self.options.world_from_base,
        })
    }

    fn joint_limit(
        &mut self,
        joint: &urdf_rs::Joint,
        kind: JointKind,
    ) -> Result<JointLimit, RobotError> {
        let config = &self.options.config.limits;
        let context = format!("joint `{}`", joint.name);
        let limit = &joint.limit;
        let (lower, upper) = match kind {
            JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
            _ => {
                if limit.lower == 0.0
                    && limit.upper == 0.0
                    && limit.velocity == 0.0
                    && limit.effort == 0.0
                {
                    return Err(RobotError::InvalidValue {
                        context,
                        message: format!(
                            "a {} joint needs <limit lower upper velocity>; use type=\"continuous\" for an unbounded joint",
                            kind.name()
                        ),
                    });
                }
                if limit.lower.is_nan() || limit.upper.is_nan() || limit.lower > limit.upper {
                    return Err(RobotError::InvalidValue {
                        context,
                        message: format!(
                            "position limit [{}, {}] is not a range",
                            limit.lower, limit.upper
                        ),
                    });
                }
                (limit.lower, limit.upper)
            }
        };
        let velocity = if limit.velocity.is_finite() && limit.velocity > 0.0 {
            limit.velocity
        } else {
            let fallback = if kind.is_rotational() {
                config.default_velocity_rad_per_s
            } else {
                config.default_velocity_m_per_s
            };
            self.warnings.push(LoadWarning {
                subject: Some(joint.name.clone()),
                message: format!(
                    "velocity limit {} is unusable; using the configured default {fallback}",
                    limit.velocity
                ),
            });
            fallback
        };
        let acceleration = if let Some(a) = config.acceleration.get(&joint.name) {
            *a
        } else if limit.acceleration.is_finite() && limit.acceleration > 0.0 {
            limit.acceleration
        } else if kind.is_rotational() {
            config.default_acceleration_rad_per_s2
        } else {
            config.default_acceleration_m_per_s2
        };
        Ok(JointLimit {
            joint: joint.name.clone(),
            kind,
            lower,
            upper,
            velocity,
            acceleration,
        })
    }

    #[allow(clippy::type_complexity)]
    fn collision_shapes(
        &mut self,
        links: &[Link],
    ) -> Result<(Vec<LinkCapsule>, Vec<std::ops::Range<usize>>, Vec<String>), RobotError> {
        let collision = &self.options.config.collision;
        let config_error = |message: String| RobotError::Config {
            origin: "collision.links".to_owned(),
            message,
        };
        for o in &collision.links {
            if !self.link_by_name.contains_key(o.link.as_str()) {
                return Err(config_error(format!(
                    "override for unknown link `{}`; the URDF has: {}",
                    o.link,
                    self.link_names().join(", ")
                )));
            }
        }
        let mut capsules = Vec::new();
        let mut ranges = Vec::with_capacity(links.len());
        let mut without_shape = Vec::new();
        for (m, link) in links.iter().enumerate() {
            let start = capsules.len();
            if let Some(o) = collision.links.iter().find(|o| o.link == link.name) {
                for spec in &o.capsules {
                    capsules.push(LinkCapsule {
                        link: m,
                        capsule_in_link: Capsule {
                            a: Point3::from(spec.a),
                            b: Point3::from(spec.b),
                            radius_m: spec.radius_m + collision.padding_m,
                        },
                        source: ShapeSource::Override,
                    });
                }
                ranges.push(start..capsules.len());
                continue;
            }
            let urdf_link = &self.robot.links[self.link_by_name[link.name.as_str()]];
            let mut missing = false;
            for element in &urdf_link.collision {
                let context = format!("collision of link `{}`", link.name);
                let link_from_geometry = pose_to_isometry(&element.origin, &context)?;
                match self.geometry_capsule(&link.name, &element.geometry, &context)? {
                    Ok((capsule, source)) => {
                        let capsule_in_link = Capsule {
                            a: link_from_geometry * capsule.a,
                            b: link_from_geometry * capsule.b,
                            radius_m: capsule.radius_m + collision.padding_m,
                        };
                        capsules.push(LinkCapsule {
                            link: m,
                            capsule_in_link,
                            source,
                        });
                    }
                    Err(error) => match self.options.collision {
                        CollisionRequirement::Required => return Err(error),
                        CollisionRequirement::Optional => {
                            missing = true;
                            self.warnings.push(LoadWarning {
                                subject: Some(link.name.clone()),
                                message: format!("no collision shape: {error}"),
                            });
                        }
                    },
                }
            }
            if missing {
                without_shape.push(link.name.clone());
            }
            ranges.push(start..capsules.len());
        }
        Ok((capsules, ranges, without_shape))
    }

    /// The bounding capsule of one URDF geometry in its own frame. The outer error is fatal
    /// (bad numbers); the inner one is a mesh that could not be used.
    #[allow(clippy::type_complexity)]
    fn geometry_capsule(
        &self,
        link: &str,
        geometry: &urdf_rs::Geometry,
        context: &str,
    ) -> Result<Result<(Capsule, ShapeSource), RobotError>, RobotError> {
        use urdf_rs::Geometry as G;
        let positive = |values: &[f64]| -> Result<(), RobotError> {
            if values.iter().all(|v| v.is_finite() && *v >= 0.0) {
                Ok(())
            } else {
                Err(RobotError::InvalidValue {
                    context: context.to_owned(),
                    message: format!("dimensions {values:?} must be finite and non-negative"),
                })
            }
        };
        Ok(Ok(match geometry {
            G::Sphere { radius } => {
                positive(&[*radius])?;
                (fit::sphere(*radius), ShapeSource::Sphere)
            }
            G::Capsule { radius, length } => {
                positive(&[*radius, *length])?;
                (fit::capsule_z(*radius, *length), ShapeSource::Capsule)
            }
            G::Cylinder { radius, length } => {
                positive(&[*radius, *length])?;
                (fit::cylinder(*radius, *length), ShapeSource::Cylinder)
            }
            G::Box { size } => {
                positive(&size.0)?;
                (fit::cuboid(size.0), ShapeSource::Box)
            }
            G::Mesh { filename, scale } => {
                let scale = finite3(
                    &scale.map(|s| s.0).unwrap_or([1.0; 3]),
                    context,
                    "mesh scale",
                )?;
                let mesh_error = |reason: String| RobotError::Mesh {
                    link: link.to_owned(),
                    uri: filename.clone(),
                    reason,
                };
                let path = match self.search.resolve(filename) {
                    Ok(path) => path,
                    Err(reason) => return Ok(Err(mesh_error(reason))),
                };
                let vertices = match mesh::read_vertices(&path) {
                    Ok(v) => v,
                    Err(reason) => return Ok(Err(mesh_error(reason))),
                };
                let scaled: Vec<Point3<f64>> = vertices
                    .iter()
                    .map(|v| Point3::from(v.coords.component_mul(&scale)))
                    .collect();
                match fit::capsule_from_points(&scaled) {
                    Some(capsule) => (capsule, ShapeSource::Mesh { path }),
                    None => return Ok(Err(mesh_error("the mesh has no vertices".to_owned()))),
                }
            }
        }))
    }

    fn self_pairs(
        &self,
        links: &[Link],
        capsules: &[LinkCapsule],
    ) -> Result<Vec<[usize; 2]>, RobotError> {
        let collision = &self.options.config.collision;
        let mut ignored: BTreeSet<(usize, usize)> = BTreeSet::new();
        for [a, b] in &collision.ignore_pairs {
            for name in [a, b] {
                if !self.link_by_name.contains_key(name.as_str()) {
                    return Err(RobotError::Config {
                        origin: "collision.ignore_pairs".to_owned(),
                        message: format!(
                            "unknown link `{name}`; the URDF has: {}",
                            self.link_names().join(", ")
                        ),
                    });
                }
            }
            let (Some(ia), Some(ib)) = (
                links.iter().position(|l| &l.name == a),
                links.iter().position(|l| &l.name == b),
            ) else {
                continue; // a link off the chain: nothing to ignore
            };
            ignored.insert((ia.min(ib), ia.max(ib)));
        }
        let adjacent = |x: usize, y: usize| {
            let (bx, by) = (links[x].body, links[y].body);
            links.iter().any(|l| {
                l.joint.as_ref().is_some_and(|j| j.kind.is_movable())
                    && l.parent.is_some_and(|p| {
                        (links[p].body == bx && l.body == by)
                            || (links[p].body == by && l.body == bx)
                    })
            })
        };
        let mut pairs = Vec::new();
        for i in 0..capsules.len() {
            for j in i + 1..capsules.len() {
                let (li, lj) = (capsules[i].link, capsules[j].link);
                if links[li].body == links[lj].body
                    || ignored.contains(&(li.min(lj), li.max(lj)))
                    || (collision.skip_adjacent && adjacent(li, lj))
                {
                    continue;
                }
                pairs.push([i, j]);
            }
        }
        Ok(pairs)
    }
}
