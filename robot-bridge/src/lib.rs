//! Robot bridge: a safety gate in front of the arm controller, with a watchdog that stops
//! the arm smoothly.
//!
//! One bridge runs per arm. It subscribes to `<prefix>/robot/<id>/command`, checks every
//! `JointCommand` in the [`gate`], interpolates the planner's 20 Hz commands to the
//! controller's rate in [`motion`], stops the arm at its deceleration limits when commands
//! stop coming (the watchdog in [`bridge`], on the bridge's own clock), and publishes
//! `JointState` at the controller's rate. The controller sits behind the [`backend`] trait:
//! the robot crate's simulated arm, or a ros2_control `joint_trajectory_controller` over
//! rmw_zenoh ([`ros2`]).
//!
//! [`bridge::Bridge`] is plain code with no clock or network of its own, driven by
//! `on_command` and `tick`, so tests run it in simulated time; [`service`] is the process
//! around it.

pub mod backend;
pub mod bridge;
pub mod gate;
pub mod motion;
pub mod ros2;
pub mod service;
pub mod settings;

pub use backend::{Backend, BackendCounters, BackendError, MeasuredState, SimulatedBackend};
pub use bridge::{Bridge, BridgeConfig, BridgeError, Counters};
pub use gate::{AcceptedCommand, DropCounts, DropReason, Gate, GateConfig, Rejection};
pub use motion::{JointLimits, Reference, SetPoint};
pub use settings::{DEFAULT_SETTINGS, Settings, SettingsError};
