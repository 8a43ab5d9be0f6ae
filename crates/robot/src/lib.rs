//! Robot model: URDF to kinematic chain, forward kinematics, Jacobians, joint limits and a
//! capsule collision model.
//!
//! Frames are in the names: `base_from_tip` maps points in the tip frame to the base frame.
//! Units are metres, radians and seconds.

pub mod field;
pub mod geometry;

pub use field::{DistanceField, NoObstacles};
pub use geometry::Capsule;
