//! `sensor_msgs/JointState` in a model's joint order, and the short
//! `trajectory_msgs/JointTrajectory` a `joint_trajectory_controller` takes.
//!
//! A driver publishes its joints in its own order, and may publish joints the model does not
//! have (a gripper's fingers); it must publish every model joint with a finite position.

use super::msg::{Duration, Header, JointState, JointTrajectory, JointTrajectoryPoint};

/// Why a joint state cannot be read in the model's order.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JointStateError {
    #[error("joint state has {names} names but {positions} positions")]
    Lengths { names: usize, positions: usize },
    #[error("joint state has {names} names but {velocities} velocities (expected 0 or as many)")]
    VelocityLengths { names: usize, velocities: usize },
    #[error("joint state lacks the model's joint {0:?} (it has {1:?})")]
    Missing(String, Vec<String>),
    #[error("joint state names {0:?} twice")]
    Duplicate(String),
    #[error("joint {joint:?}: {what} {value} is not finite")]
    NotFinite {
        joint: String,
        what: &'static str,
        value: f64,
    },
}

/// Reads joint states in a model's order. It remembers where each model joint sat in the
/// last message, so a driver that keeps its order (they all do) costs no search.
#[derive(Debug, Clone)]
pub struct JointOrder {
    model: Vec<String>,
    index: Vec<usize>,
}

impl JointOrder {
    pub fn new(model: Vec<String>) -> Self {
        let index = (0..model.len()).collect();
        Self { model, index }
    }

    pub fn names(&self) -> &[String] {
        &self.model
    }

    /// Positions and velocities (zeros when the message has none) in the model's order.
    pub fn read(
        &mut self,
        state: &JointState,
        positions: &mut Vec<f64>,
        velocities: &mut Vec<f64>,
    ) -> Result<(), JointStateError> {
        let n = state.name.len();
        if state.position.len() != n {
            return Err(JointStateError::Lengths {
                names: n,
                positions: state.position.len(),
            });
        }
        if !(state.velocity.is_empty() || state.velocity.len() == n) {
            return Err(JointStateError::VelocityLengths {
                names: n,
                velocities: state.velocity.len(),
            });
        }
        // When the message names exactly the model's joints at the remembered places, it is a
        // permutation of them (no duplicates possible); otherwise search, and refuse duplicates.
        let same_places = n == self.model.len()
            && self
                .model
                .iter()
                .zip(&self.index)
                .all(|(joint, &i)| state.name.get(i) == Some(joint));
        for (k, joint) in self.model.iter().enumerate() {
            if !same_places {
                let mut found = state.name.iter().enumerate().filter(|(_, s)| *s == joint);
                let Some((i, _)) = found.next() else {
                    return Err(JointStateError::Missing(joint.clone(), state.name.clone()));
                };
                if found.next().is_some() {
                    return Err(JointStateError::Duplicate(joint.clone()));
                }
                self.index[k] = i;
            }
        }
        positions.clear();
        velocities.clear();
        for (k, joint) in self.model.iter().enumerate() {
            let i = self.index[k];
            let q = state.position[i];
            let v = state.velocity.get(i).copied().unwrap_or(0.0);
            for (what, value) in [("position", q), ("velocity", v)] {
                if !value.is_finite() {
                    return Err(JointStateError::NotFinite {
                        joint: joint.clone(),
                        what,
                        value,
                    });
                }
            }
            positions.push(q);
            velocities.push(v);
        }
        Ok(())
    }
}

/// A one-point trajectory: reach `positions` with `velocities` `seconds_ahead` from now (a
/// zero stamp, which a `joint_trajectory_controller` reads as "start now"). Streamed at the
/// bridge's rate, each replaces the last; the controller interpolates from its current state.
pub fn trajectory_to(
    joint_names: &[String],
    positions: &[f64],
    velocities: &[f64],
    seconds_ahead: f64,
) -> JointTrajectory {
    JointTrajectory {
        header: Header::default(),
        joint_names: joint_names.to_vec(),
        points: vec![JointTrajectoryPoint {
            positions: positions.to_vec(),
            velocities: velocities.to_vec(),
            accelerations: Vec::new(),
            effort: Vec::new(),
            time_from_start: Duration::from_secs_f64(seconds_ahead),
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(names: &[&str], q: &[f64]) -> JointState {
        JointState {
            name: names.iter().map(|s| s.to_string()).collect(),
            position: q.to_vec(),
            ..JointState::default()
        }
    }

    #[test]
    fn a_drivers_order_and_extra_joints_are_read_in_the_models_order() {
        let mut order = JointOrder::new(vec!["a".into(), "b".into()]);
        let (mut q, mut v) = (Vec::new(), Vec::new());
        order
            .read(
                &state(&["finger", "b", "a"], &[9.0, 2.0, 1.0]),
                &mut q,
                &mut v,
            )
            .unwrap();
        assert_eq!(q, [1.0, 2.0]);
        assert_eq!(v, [0.0, 0.0]);
        order
            .read(&state(&["a", "b"], &[3.0, 4.0]), &mut q, &mut v)
            .unwrap();
        assert_eq!(q, [3.0, 4.0]);
    }

    #[test]
    fn missing_duplicate_ragged_and_nan_joint_states_are_errors() {
        let mut order = JointOrder::new(vec!["a".into(), "b".into()]);
        let (mut q, mut v) = (Vec::new(), Vec::new());
        let e = order
            .read(&state(&["a"], &[1.0]), &mut q, &mut v)
            .unwrap_err();
        assert!(
            matches!(e, JointStateError::Missing(ref j, _) if j == "b"),
            "{e}"
        );
        let e = order
            .read(&state(&["a", "b", "b"], &[1.0, 2.0, 3.0]), &mut q, &mut v)
            .unwrap_err();
        assert_eq!(e, JointStateError::Duplicate("b".into()));
        let e = order
            .read(&state(&["a", "b"], &[1.0]), &mut q, &mut v)
            .unwrap_err();
        assert!(matches!(e, JointStateError::Lengths { .. }), "{e}");
        let e = order
            .read(&state(&["a", "b"], &[1.0, f64::NAN]), &mut q, &mut v)
            .unwrap_err();
        assert!(matches!(e, JointStateError::NotFinite { .. }), "{e}");
    }

    #[test]
    fn a_trajectory_point_lands_the_given_time_ahead() {
        let t = trajectory_to(&["a".into()], &[1.0], &[0.5], 0.0125);
        assert_eq!(
            t.points[0].time_from_start,
            Duration {
                sec: 0,
                nanosec: 12_500_000
            }
        );
        assert_eq!(t.header.stamp.to_ns(), 0);
    }
}
