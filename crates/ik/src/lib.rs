//! Collision-aware inverse kinematics: the real-time step IK and the random-restart solver.

pub mod analytic;
