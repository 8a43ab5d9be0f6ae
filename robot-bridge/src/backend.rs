//! The arm controller behind the bridge.
//!
//! The bridge calls [`Backend::write`] once per controller tick with the set point for the
//! end of that tick (already checked, clamped and interpolated), then [`Backend::read`] for
//! the measured state it publishes and starts resumed motion from. A backend does no safety
//! checking of its own beyond what its hardware does; it reports what went wrong as a
//! [`BackendError`], which puts the bridge in `Fault`.
//!
//! [`SimulatedBackend`] wraps the robot crate's kinematic [`SimulatedArm`]; its time advances
//! by the bridge's ticks. A real controller implements the same two calls: `write` sends the
//! set point, `read` returns the newest state received (and an error when it is too old).
//! [`crate::ros2::Ros2Backend`] is one: a ros2_control `joint_trajectory_controller` reached
//! over rmw_zenoh, JointTrajectory out and `/joint_states` back.

use std::collections::BTreeMap;

use sightline_robot::{RobotError, SimulatedArm};

use crate::motion::SetPoint;

/// What went wrong in the controller.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("{backend} backend: {source}")]
    Robot {
        backend: &'static str,
        #[source]
        source: RobotError,
    },
    #[error("{backend} backend: {message}")]
    Controller {
        backend: &'static str,
        message: String,
    },
}

/// The measured joint state, in the backend's joint order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeasuredState {
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
}

/// A backend's own figures (samples received and dropped by reason, messages sent, …), by
/// name, for the bridge's summary and exit counters.
pub type BackendCounters = BTreeMap<&'static str, u64>;

/// An arm controller.
pub trait Backend: Send {
    /// A short name for logs and errors.
    fn name(&self) -> &'static str;

    /// The joints, in the order of every set point and state.
    fn joint_names(&self) -> &[String];

    /// Sends the set point for the end of the coming tick of `dt_s` seconds.
    fn write(&mut self, setpoint: &SetPoint, dt_s: f64) -> Result<(), BackendError>;

    /// The newest measured state.
    fn read(&mut self, state: &mut MeasuredState) -> Result<(), BackendError>;

    /// The backend's own figures; none by default.
    fn counters(&self) -> BackendCounters {
        BackendCounters::new()
    }
}

/// The robot crate's simulated arm as a controller: it follows each set point within its own
/// position, velocity and acceleration limits and steps by the bridge's tick.
#[derive(Debug, Clone)]
pub struct SimulatedBackend {
    arm: SimulatedArm,
    names: Vec<String>,
    /// Scratch buffers for the velocity command.
    hold_at: Vec<f64>,
    velocity: Vec<f64>,
}

impl SimulatedBackend {
    pub fn new(arm: SimulatedArm, names: Vec<String>) -> Self {
        let n = names.len();
        Self {
            arm,
            names,
            hold_at: vec![0.0; n],
            velocity: vec![0.0; n],
        }
    }

    pub fn arm(&self) -> &SimulatedArm {
        &self.arm
    }
}

impl Backend for SimulatedBackend {
    fn name(&self) -> &'static str {
        "simulated"
    }

    fn joint_names(&self) -> &[String] {
        &self.names
    }

    /// Drives the arm in velocity mode: the velocity that lands on the set point this tick,
    /// as the arm's feed-forward, with its position target where the arm is now. The arm
    /// advances its target by the feed-forward before it closes the remaining error, so a
    /// target of `q − v·dt` means "no error, move at `v`"; its own limits still apply.
    fn write(&mut self, setpoint: &SetPoint, dt_s: f64) -> Result<(), BackendError> {
        let q = self.arm.positions();
        for (((hold, velocity), target), now) in self
            .hold_at
            .iter_mut()
            .zip(&mut self.velocity)
            .zip(&setpoint.positions)
            .zip(q)
        {
            *velocity = (target - now) / dt_s;
            *hold = now - *velocity * dt_s;
        }
        self.arm
            .command(&self.hold_at, Some(&self.velocity))
            .map_err(|source| BackendError::Robot {
                backend: "simulated",
                source,
            })?;
        self.arm.step(dt_s);
        Ok(())
    }

    fn read(&mut self, state: &mut MeasuredState) -> Result<(), BackendError> {
        state.positions.clear();
        state.positions.extend_from_slice(self.arm.positions());
        state.velocities.clear();
        state.velocities.extend_from_slice(self.arm.velocities());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use sightline_robot::ArmJointLimits;

    use super::*;
    use crate::motion::{JointLimits, Reference};

    #[test]
    fn the_simulated_arm_follows_a_limited_set_point_stream_exactly() {
        let arm_limits = ArmJointLimits {
            lower: -2.0,
            upper: 2.0,
            velocity: 1.5,
            acceleration: 10.0,
        };
        let arm = SimulatedArm::new(
            vec!["a".into(), "b".into()],
            vec![arm_limits; 2],
            &[0.0, 0.5],
        )
        .unwrap();
        let mut backend = SimulatedBackend::new(arm, vec!["a".into(), "b".into()]);
        let limits = [JointLimits {
            lower: -1.9,
            upper: 1.9,
            velocity: 1.4,
            acceleration: 9.5,
        }; 2];
        let mut sp = SetPoint::at_rest(&[0.0, 0.5]);
        let mut state = MeasuredState::default();
        let dt = 0.004;
        let mut t = 0.0;
        for k in 0..500 {
            let reference = Reference {
                positions: vec![(t * 2.0_f64).sin(), 0.5 - 0.3 * (t * 3.0_f64).sin()],
                velocities: vec![2.0 * (t * 2.0_f64).cos(), -0.9 * (t * 3.0_f64).cos()],
                at_s: t,
                until_s: t + 0.05,
                closing_time_s: 0.0,
                blend: None,
            };
            if k > 300 {
                sp.brake(&limits, dt);
            } else {
                sp.follow(&reference, &limits, t, dt);
            }
            backend.write(&sp, dt).unwrap();
            backend.read(&mut state).unwrap();
            t += dt;
            for j in 0..2 {
                assert!(
                    (state.positions[j] - sp.positions[j]).abs() < 1e-9,
                    "tick {k} joint {j}: arm {} set point {}",
                    state.positions[j],
                    sp.positions[j]
                );
                assert!((state.velocities[j] - sp.velocities[j]).abs() < 1e-6);
            }
        }
        assert!(backend.arm().is_at_rest());
    }
}
