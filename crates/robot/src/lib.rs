//! Robot model: URDF to kinematic chain, forward kinematics, Jacobians, joint limits and a
//! capsule collision model.
//!
//! Frames are in the names: `base_from_tip` maps points in the tip frame to the base frame.
//! Units are metres, radians and seconds.
//!
//! At a glance:
//! - Load: [`RobotModel::load`]`(path, &`[`LoadOptions`]`)` or [`RobotModel::from_urdf_str`];
//!   the shipped arm is [`iiwa14::model`] / [`iiwa14::scenario_model`] (base at world
//!   (−1.0, 0.5, 0.8)). Errors are [`RobotError`] variants with names and values in them.
//! - Links: [`RobotModel::links`] (the chain base → tip, then links fixed to it),
//!   [`RobotModel::link_index`], [`RobotModel::tip_index`]; joint values `q` have
//!   [`RobotModel::dof`] entries, limits in [`RobotModel::joint_limits`].
//! - Kinematics, allocation-free: [`RobotModel::fk_all`] / [`RobotModel::fk_all_in_world`]
//!   into a `&mut [Isometry3<f64>]` of [`RobotModel::num_links`];
//!   [`RobotModel::jacobian_from_poses`] (cheapest after FK) or [`RobotModel::jacobian`] into
//!   a `Matrix6xX` of [`RobotModel::new_jacobian`]: linear rows 0–2, angular rows 3–5, in the
//!   poses' frame. Allocating conveniences: [`RobotModel::fk_all_vec`],
//!   [`RobotModel::base_from_tip`], [`RobotModel::jacobian_vec`].
//! - Collision: [`RobotModel::capsules`] in link frames; [`RobotModel::pose_capsules`] into a
//!   `&mut [Capsule]` of [`RobotModel::num_capsules`]; [`RobotModel::min_self_distance`],
//!   [`RobotModel::link_point_distance`], [`RobotModel::link_link_distance`].
//! - [`SimulatedArm`]: limit-respecting, physics-free joint motion for the simulator and
//!   the robot bridge.
//!
//! ```
//! use sightline_robot::{iiwa14, RobotModel};
//!
//! let model: RobotModel = iiwa14::model().unwrap();
//! let q = [0.0; 7];
//! let base_from_camera = model.base_from_tip(&q).unwrap();
//! assert!((base_from_camera.translation.vector.z - 1.331).abs() < 1e-9);
//! ```

pub mod collision;
pub mod config;
pub mod error;
pub mod field;
pub mod fit;
pub mod geometry;
pub mod iiwa14;
pub mod kinematics;
pub mod mesh;
pub mod model;
pub mod mount;
pub mod sim_arm;
pub mod stats;
mod urdf;

pub use collision::PairDistance;
pub use config::{CapsuleSpec, CollisionConfig, LimitsConfig, LinkShapeOverride, RobotConfig};
pub use error::{LoadWarning, RobotError};
pub use field::{DistanceField, NoObstacles};
pub use geometry::Capsule;
pub use model::{Drive, Joint, JointKind, JointLimit, Link, LinkCapsule, RobotModel, ShapeSource};
pub use mount::CameraMount;
pub use sim_arm::{ArmJointLimits, SimulatedArm};
pub use urdf::{CollisionRequirement, LoadOptions};
