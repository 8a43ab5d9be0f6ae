//! A simulated arm: kinematics only, no dynamics. It holds joint positions and velocities
//! and, each [`SimulatedArm::step`], moves towards the commanded position as fast as the
//! position, velocity and acceleration limits allow, braking in time to stop on the target
//! and before any position limit. [`SimulatedArm::command_stop`] brings it to rest at the
//! largest allowed deceleration. Deterministic: the same commands and steps give the same
//! bits.
//!
//! The integration is explicit and per joint: the new velocity `v'` is the desired velocity
//! clamped to `±v_max` and to `v ± a_max·dt`, and the position moves by `v'·dt`. The desired
//! velocity is the largest that can still be braked to zero within the remaining distance in
//! whole steps of `dt`, i.e. `a·dt·(sqrt(1/4 + 2e/(a·dt²)) − 1/2)`, and no more than `e/dt`
//! (which lands exactly on the target).

use crate::error::RobotError;
use crate::model::{JointLimit, RobotModel};

/// The limits the simulated arm obeys, per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmJointLimits {
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub acceleration: f64,
}

impl From<&JointLimit> for ArmJointLimits {
    fn from(l: &JointLimit) -> Self {
        Self {
            lower: l.lower,
            upper: l.upper,
            velocity: l.velocity,
            acceleration: l.acceleration,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// Move to (and hold) the target.
    Track,
    /// Decelerate to rest, then hold where it stopped.
    Stop,
}

/// A physics-free simulated arm.
#[derive(Debug, Clone)]
pub struct SimulatedArm {
    names: Vec<String>,
    limits: Vec<ArmJointLimits>,
    q: Vec<f64>,
    qd: Vec<f64>,
    target: Vec<f64>,
    target_velocity: Vec<f64>,
    mode: Mode,
    time_s: f64,
}

/// The fastest speed from which the joint can still stop within `distance` in whole steps.
#[inline]
fn braking_speed(distance: f64, acceleration: f64, dt_s: f64) -> f64 {
    if distance <= 0.0 {
        return 0.0;
    }
    let a_dt2 = acceleration * dt_s * dt_s;
    acceleration * dt_s * ((0.25 + 2.0 * distance / a_dt2).sqrt() - 0.5)
}

/// The fastest speed towards a position limit `distance` away that can still stop before it:
/// the braking speed less the `a·dt²/8` that fractional braking steps may add, or, within that
/// slack, the speed that lands exactly on the limit if it can be stopped in one step.
#[inline]
fn limit_speed(distance: f64, acceleration: f64, dt_s: f64) -> f64 {
    if distance <= 0.0 {
        return 0.0;
    }
    let slack = acceleration * dt_s * dt_s / 8.0;
    let land = distance / dt_s;
    braking_speed(distance - slack, acceleration, dt_s)
        .max(land.min(acceleration * dt_s))
        .min(land)
}

impl SimulatedArm {
    /// An arm at rest at `initial_q`, holding it. Names are used in errors.
    pub fn new(
        names: Vec<String>,
        limits: Vec<ArmJointLimits>,
        initial_q: &[f64],
    ) -> Result<Self, RobotError> {
        if names.len() != limits.len() {
            return Err(RobotError::BufferSize {
                what: "joint name",
                expected: limits.len(),
                got: names.len(),
            });
        }
        for (name, l) in names.iter().zip(&limits) {
            let ok = !l.lower.is_nan()
                && !l.upper.is_nan()
                && l.lower <= l.upper
                && l.velocity.is_finite()
                && l.velocity > 0.0
                && l.acceleration.is_finite()
                && l.acceleration > 0.0;
            if !ok {
                return Err(RobotError::InvalidValue {
                    context: format!("simulated joint `{name}`"),
                    message: format!(
                        "limits {l:?} need lower <= upper and positive finite velocity and acceleration"
                    ),
                });
            }
        }
        let mut arm = Self {
            q: vec![0.0; limits.len()],
            qd: vec![0.0; limits.len()],
            target: vec![0.0; limits.len()],
            target_velocity: vec![0.0; limits.len()],
            names,
            limits,
            mode: Mode::Track,
            time_s: 0.0,
        };
        arm.reset(initial_q)?;
        Ok(arm)
    }

    /// An arm with the model's DOFs and limits.
    pub fn from_model(model: &RobotModel, initial_q: &[f64]) -> Result<Self, RobotError> {
        Self::new(
            model.dof_names(),
            model
                .joint_limits()
                .iter()
                .map(ArmJointLimits::from)
                .collect(),
            initial_q,
        )
    }

    fn check(&self, values: &[f64]) -> Result<(), RobotError> {
        if values.len() != self.limits.len() {
            return Err(RobotError::WrongJointCount {
                expected: self.limits.len(),
                got: values.len(),
                names: self.names.clone(),
            });
        }
        if let Some((name, value)) = self.names.iter().zip(values).find(|(_, v)| !v.is_finite()) {
            return Err(RobotError::NonFinite {
                joint: name.clone(),
                value: *value,
            });
        }
        Ok(())
    }

    /// Puts the arm at rest at `q` (which must be within the position limits), holding it.
    pub fn reset(&mut self, q: &[f64]) -> Result<(), RobotError> {
        self.check(q)?;
        for ((name, value), l) in self.names.iter().zip(q).zip(&self.limits) {
            if *value < l.lower || *value > l.upper {
                return Err(RobotError::OutOfLimit {
                    joint: name.clone(),
                    value: *value,
                    limit: [l.lower, l.upper],
                });
            }
        }
        self.q.copy_from_slice(q);
        self.target.copy_from_slice(q);
        self.qd.fill(0.0);
        self.target_velocity.fill(0.0);
        self.mode = Mode::Track;
        Ok(())
    }

    /// Commands a position to move to and hold; targets beyond a limit are clamped into it.
    pub fn command_position(&mut self, q_target: &[f64]) -> Result<(), RobotError> {
        self.command(q_target, None)
    }

    /// Commands a position and, optionally, the velocity the target moves with (a
    /// feed-forward: the target advances by `velocity·dt` each step, within the limits,
    /// until the next command).
    pub fn command(
        &mut self,
        q_target: &[f64],
        velocity: Option<&[f64]>,
    ) -> Result<(), RobotError> {
        self.check(q_target)?;
        if let Some(v) = velocity {
            self.check(v)?;
        }
        for (i, l) in self.limits.iter().enumerate() {
            self.target[i] = q_target[i].clamp(l.lower, l.upper);
            self.target_velocity[i] = velocity.map_or(0.0, |v| v[i].clamp(-l.velocity, l.velocity));
        }
        self.mode = Mode::Track;
        Ok(())
    }

    /// Brings the arm to rest as fast as the acceleration limits allow, then holds it there.
    /// A later command resumes tracking.
    pub fn command_stop(&mut self) {
        self.mode = Mode::Stop;
        self.target_velocity.fill(0.0);
    }

    /// Advances the arm by `dt_s` seconds. A non-positive or non-finite `dt_s` does nothing.
    pub fn step(&mut self, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        self.time_s += dt_s;
        let stopped = self.mode == Mode::Stop;
        for i in 0..self.limits.len() {
            let l = self.limits[i];
            let (x, v) = (self.q[i], self.qd[i]);
            let a_dt = l.acceleration * dt_s;
            let desired = if stopped {
                0.0
            } else {
                let ff = self.target_velocity[i];
                if ff != 0.0 {
                    self.target[i] = (self.target[i] + ff * dt_s).clamp(l.lower, l.upper);
                }
                let e = self.target[i] - x;
                let approach = braking_speed(e.abs(), l.acceleration, dt_s).min(e.abs() / dt_s);
                ff + approach.copysign(e)
            };
            // Never faster than the limit, and able to stop before a position limit (with the
            // a·dt²/8 slack of fractional braking steps).
            let up = limit_speed(l.upper - x, l.acceleration, dt_s);
            let down = limit_speed(x - l.lower, l.acceleration, dt_s);
            let bounded = desired.clamp(-l.velocity, l.velocity).clamp(-down, up);
            let v_new = bounded.clamp(v - a_dt, v + a_dt);
            let x_new = (x + v_new * dt_s).clamp(l.lower, l.upper);
            self.q[i] = x_new;
            self.qd[i] = v_new;
            if stopped && v_new == 0.0 {
                self.target[i] = x_new;
            }
        }
        if stopped && self.qd.iter().all(|v| *v == 0.0) {
            self.target.copy_from_slice(&self.q);
        }
    }

    pub fn positions(&self) -> &[f64] {
        &self.q
    }

    pub fn velocities(&self) -> &[f64] {
        &self.qd
    }

    /// The (clamped) target it is moving to.
    pub fn target(&self) -> &[f64] {
        &self.target
    }

    pub fn limits(&self) -> &[ArmJointLimits] {
        &self.limits
    }

    /// Simulated seconds since creation.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Whether every joint is at rest.
    pub fn is_at_rest(&self) -> bool {
        self.qd.iter().all(|v| *v == 0.0)
    }

    /// Whether it is stopping (or stopped) after [`SimulatedArm::command_stop`].
    pub fn is_stopping(&self) -> bool {
        self.mode == Mode::Stop
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm(q0: &[f64]) -> SimulatedArm {
        let limits = vec![
            ArmJointLimits {
                lower: -1.0,
                upper: 1.0,
                velocity: 1.5,
                acceleration: 10.0,
            },
            ArmJointLimits {
                lower: -2.0,
                upper: 2.0,
                velocity: 0.5,
                acceleration: 2.0,
            },
        ];
        SimulatedArm::new(vec!["a".into(), "b".into()], limits, q0).unwrap()
    }

    /// Steps the arm and checks every limit at every tick.
    fn run_checked(arm: &mut SimulatedArm, dt: f64, steps: usize) {
        for _ in 0..steps {
            let v_before = arm.velocities().to_vec();
            arm.step(dt);
            for (i, l) in arm.limits().to_vec().iter().enumerate() {
                let (x, v) = (arm.positions()[i], arm.velocities()[i]);
                assert!(
                    x >= l.lower && x <= l.upper,
                    "joint {i} at {x} outside limits"
                );
                assert!(v.abs() <= l.velocity + 1e-12, "joint {i} velocity {v}");
                let acc = (v - v_before[i]).abs() / dt;
                assert!(
                    acc <= l.acceleration * (1.0 + 1e-9),
                    "joint {i} acceleration {acc}"
                );
            }
        }
    }

    #[test]
    fn reaches_the_target_within_limits_and_settles() {
        let mut a = arm(&[0.0, 0.0]);
        a.command_position(&[0.8, -1.5]).unwrap();
        run_checked(&mut a, 0.001, 6000);
        assert!((a.positions()[0] - 0.8).abs() < 1e-9, "{:?}", a.positions());
        assert!((a.positions()[1] + 1.5).abs() < 1e-9, "{:?}", a.positions());
        assert!(a.is_at_rest(), "{:?}", a.velocities());
    }

    #[test]
    fn takes_at_least_the_time_the_velocity_limit_allows() {
        let mut a = arm(&[0.0, 0.0]);
        a.command_position(&[0.0, 1.5]).unwrap();
        // 1.5 rad at 0.5 rad/s needs at least 3 s.
        run_checked(&mut a, 0.01, 290);
        assert!(a.positions()[1] < 1.5 - 1e-3, "{:?}", a.positions());
        run_checked(&mut a, 0.01, 200);
        assert!((a.positions()[1] - 1.5).abs() < 1e-9);
    }

    #[test]
    fn targets_beyond_a_limit_stop_at_the_limit_without_hitting_it_hard() {
        let mut a = arm(&[0.0, 0.0]);
        a.command_position(&[5.0, 0.0]).unwrap();
        assert_eq!(a.target()[0], 1.0);
        run_checked(&mut a, 0.002, 2000);
        assert!((a.positions()[0] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_feed_forward_into_a_limit_brakes_before_it() {
        let mut a = arm(&[0.5, 0.0]);
        // The target sits on the limit and keeps moving outwards: only the limit braking
        // keeps the joint from running into the limit at speed.
        a.command(&[1.0, 0.0], Some(&[1.5, 0.0])).unwrap();
        for _ in 0..2000 {
            let before = a.velocities()[0];
            a.step(0.001);
            let (x, v) = (a.positions()[0], a.velocities()[0]);
            assert!(
                (v - before).abs() <= 10.0 * 0.001 * (1.0 + 1e-9),
                "acceleration at x = {x}"
            );
            if x == 1.0 {
                assert!(
                    v <= 10.0 * 0.001 * (1.0 + 1e-9),
                    "pressing on the limit at {v} rad/s"
                );
            }
        }
        assert!((a.positions()[0] - 1.0).abs() < 1e-9);
        assert!(a.is_at_rest());
    }

    #[test]
    fn stop_decelerates_at_the_limit_and_holds() {
        let mut a = arm(&[-0.9, -1.9]);
        a.command_position(&[0.9, 1.9]).unwrap();
        run_checked(&mut a, 0.005, 100);
        let v = a.velocities().to_vec();
        assert!(v[0] > 1.0 && v[1] > 0.4, "{v:?}");
        a.command_stop();
        // From 1.5 rad/s at 10 rad/s² the first joint needs 0.15 s; from 0.5 at 2, 0.25 s.
        run_checked(&mut a, 0.005, 20);
        assert!(!a.is_at_rest());
        run_checked(&mut a, 0.005, 40);
        assert!(a.is_at_rest(), "{:?}", a.velocities());
        let held = a.positions().to_vec();
        run_checked(&mut a, 0.005, 100);
        assert_eq!(a.positions(), held.as_slice());
    }

    #[test]
    fn velocity_feed_forward_tracks_a_moving_target() {
        let mut a = arm(&[0.0, 0.0]);
        a.command(&[0.0, 0.0], Some(&[0.3, -0.2])).unwrap();
        run_checked(&mut a, 0.01, 100);
        // After 1 s the target is at (0.3, -0.2) and the arm follows at the target speed.
        assert!(
            (a.velocities()[0] - 0.3).abs() < 1e-6,
            "{:?}",
            a.velocities()
        );
        assert!((a.positions()[0] - 0.3).abs() < 0.05, "{:?}", a.positions());
    }

    #[test]
    fn identical_runs_give_identical_bits() {
        let run = || {
            let mut a = arm(&[0.1, -0.3]);
            a.command_position(&[-0.7, 1.2]).unwrap();
            for k in 0..500 {
                a.step(0.003);
                if k == 200 {
                    a.command_stop();
                }
                if k == 300 {
                    a.command_position(&[0.5, 0.5]).unwrap();
                }
            }
            (a.positions().to_vec(), a.velocities().to_vec())
        };
        let (q1, v1) = run();
        let (q2, v2) = run();
        assert_eq!(
            q1.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            q2.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(v1, v2);
    }

    #[test]
    fn bad_commands_are_errors() {
        let mut a = arm(&[0.0, 0.0]);
        assert!(matches!(
            a.command_position(&[0.0]),
            Err(RobotError::WrongJointCount { .. })
        ));
        assert!(matches!(
            a.command_position(&[f64::NAN, 0.0]),
            Err(RobotError::NonFinite { .. })
        ));
        assert!(matches!(
            a.reset(&[3.0, 0.0]),
            Err(RobotError::OutOfLimit { .. })
        ));
        a.step(f64::NAN);
        a.step(-1.0);
        assert_eq!(a.positions(), &[0.0, 0.0]);
    }
}
