//! Robot model: URDF to kinematic chain, forward kinematics, Jacobians, joint limits and a
//! capsule collision model.
//!
//! Frames are in the names: `base_from_tip` maps points in the tip frame to the base frame.
//! Units are metres, radians and seconds.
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
pub mod sim_arm;

pub use collision::PairDistance;
pub use config::{CapsuleSpec, CollisionConfig, LimitsConfig, LinkShapeOverride, RobotConfig};
pub use error::{LoadWarning, RobotError};
pub use field::{DistanceField, NoObstacles};
pub use geometry::Capsule;
pub use model::{
    CollisionRequirement, Drive, Joint, JointKind, JointLimit, Link, LinkCapsule, LoadOptions,
    RobotModel, ShapeSource,
};
pub use sim_arm::{ArmJointLimits, SimulatedArm};
