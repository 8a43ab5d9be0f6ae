//! Planner service: subscribes to every camera under the deployment prefix and to the arm's
//! joint state, runs the paper's control step ([`sightline_planner::Planner::step`]) at a
//! fixed rate on the newest data, and publishes joint commands and its status (with its
//! camera goal and target estimate), its map's occupied voxels for viewers — and, for RViz
//! on the ROS 2 graph (rmw_zenoh's keys, `[ros2]` in the settings), its camera goal and the
//! target as `geometry_msgs/msg/PoseStamped`.
//!
//! - [`settings`]: the documented settings, validated at load.
//! - [`inputs`]: what has arrived, decoded and verified, with per-camera clock estimates.
//! - [`service`]: the Zenoh wiring and the control loop.
//! - [`map_view`]: the map for viewers and recorders, made and sent off the control thread.

pub mod inputs;
pub mod map_view;
pub mod service;
pub mod settings;

pub use service::{Args, ServiceError, run};
pub use settings::Settings;
