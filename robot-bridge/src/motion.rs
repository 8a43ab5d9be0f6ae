//! Set-point generation at the controller's rate: following the planner's commands, braking
//! to a stop, and what the arm can reach from where it is.
//!
//! The set point is a per-joint state `(p, v)` that the bridge advances every tick of `dt`.
//! Whatever it follows, each tick obeys, per joint:
//! - `|v' − v| ≤ a·dt` (so velocity is continuous and acceleration bounded),
//! - `|v'| ≤ v_max`, and `p' = p + v'·dt` (so position is continuous),
//! - `lower ≤ p' ≤ upper`, approached only at a speed from which the joint can still stop
//!   in whole ticks before the limit.
//!
//! Following: a command gives positions `P` to be reached at a time `t_P` (one command period
//! after it arrives) and velocities `V` there. Its reference is the line
//! `r(t) = P + V·(t − t_P)`, clamped into the position limits, followed up to
//! `t_P + max_extrapolation` and held after that. The set point closes the gap `e = r − p`
//! at the reference's speed plus the fastest relative speed that can still be braked to zero
//! within `|e|` (and no faster than lands exactly on it), clipped by the limits above. A
//! planner whose velocities are the finite differences of its positions gets a reference that
//! passes through the arm's position when the command arrives, so the set point follows it
//! exactly, at the planner's pace, one period behind.

/// The limits the bridge moves a joint within (already shrunk by the settings' margins).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub acceleration: f64,
}

/// The fastest speed from which a joint braking at `acceleration` in whole ticks of `dt_s`
/// comes to rest within `distance`: the `n`-tick braking distance is `a·dt²·n(n+1)/2`.
#[inline]
pub fn braking_speed(distance: f64, acceleration: f64, dt_s: f64) -> f64 {
    if distance <= 0.0 {
        return 0.0;
    }
    let step = acceleration * dt_s;
    step * ((0.25 + 2.0 * distance / (step * dt_s)).sqrt() - 0.5)
}

/// The fastest speed towards a position limit `distance` away: what can still be braked
/// before it (less a quarter tick of slack for fractional braking ticks), or, close to it,
/// the speed that lands on it in one tick if that can be stopped in one tick.
#[inline]
fn speed_towards_limit(distance: f64, acceleration: f64, dt_s: f64) -> f64 {
    if distance <= 0.0 {
        return 0.0;
    }
    let landing = distance / dt_s;
    let slack = 0.125 * acceleration * dt_s * dt_s;
    braking_speed(distance - slack, acceleration, dt_s)
        .max(landing.min(acceleration * dt_s))
        .min(landing)
}

/// One joint's next velocity towards `desired`, within every limit, from `(p, v)`.
#[inline]
fn bounded_velocity(desired: f64, p: f64, v: f64, l: &JointLimits, dt_s: f64) -> f64 {
    let up = speed_towards_limit(l.upper - p, l.acceleration, dt_s);
    let down = speed_towards_limit(p - l.lower, l.acceleration, dt_s);
    let step = l.acceleration * dt_s;
    desired
        .clamp(-l.velocity, l.velocity)
        .clamp(-down, up)
        .clamp(v - step, v + step)
}

/// Moves one joint by `v_new` for a tick, never out of its position limits. A joint already
/// outside them (a resume from a measured state beyond the margin) is not pulled in by a
/// jump: it brakes at the acceleration limit (no speed is allowed outwards) and comes back.
#[inline]
fn advance(p: &mut f64, v: &mut f64, v_new: f64, l: &JointLimits, dt_s: f64) {
    let p_new = *p + v_new * dt_s;
    let p_new = if (l.lower..=l.upper).contains(p) {
        p_new.clamp(l.lower, l.upper)
    } else {
        p_new
    };
    *v = (p_new - *p) / dt_s;
    *p = p_new;
}

/// What a command asks for, in the bridge's time (seconds on its controller clock).
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Positions to be at when the controller clock reads `at_s` (backend joint order).
    pub positions: Vec<f64>,
    /// Velocities at that point.
    pub velocities: Vec<f64>,
    pub at_s: f64,
    /// The reference moves along `velocities` until this time, then holds.
    pub until_s: f64,
}

impl Reference {
    /// The reference position and velocity of joint `j` at time `t_s`, clamped into `l`.
    #[inline]
    pub fn at(&self, j: usize, t_s: f64, l: &JointLimits) -> (f64, f64) {
        let (moving, t) = if t_s < self.until_s {
            (true, t_s)
        } else {
            (false, self.until_s)
        };
        let r = self.positions[j] + self.velocities[j] * (t - self.at_s);
        let v = if moving { self.velocities[j] } else { 0.0 };
        if r <= l.lower {
            (l.lower, v.max(0.0))
        } else if r >= l.upper {
            (l.upper, v.min(0.0))
        } else {
            (r, v.clamp(-l.velocity, l.velocity))
        }
    }
}

/// The set point the bridge sends to the controller.
#[derive(Debug, Clone, PartialEq)]
pub struct SetPoint {
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
}

impl SetPoint {
    /// At rest at `positions`.
    pub fn at_rest(positions: &[f64]) -> Self {
        Self {
            positions: positions.to_vec(),
            velocities: vec![0.0; positions.len()],
        }
    }

    /// Starts from a measured state as it is: a joint outside the limits moves back in, and
    /// one faster than the limit slows down, both within the acceleration limit.
    pub fn reset_to(&mut self, positions: &[f64], velocities: &[f64]) {
        self.positions.copy_from_slice(positions);
        self.velocities.copy_from_slice(velocities);
    }

    /// One tick following `reference`; `t_s` is the controller time at the start of the tick.
    pub fn follow(&mut self, reference: &Reference, limits: &[JointLimits], t_s: f64, dt_s: f64) {
        for (j, l) in limits.iter().enumerate() {
            let (p, v) = (&mut self.positions[j], &mut self.velocities[j]);
            let (r, vr) = reference.at(j, t_s, l);
            let e = r - *p;
            let closing = braking_speed(e.abs(), l.acceleration, dt_s).min(e.abs() / dt_s);
            let v_new = bounded_velocity(vr + closing.copysign(e), *p, *v, l, dt_s);
            advance(p, v, v_new, l, dt_s);
        }
    }

    /// One tick of a controlled stop at the deceleration limit. True once every joint rests.
    pub fn brake(&mut self, limits: &[JointLimits], dt_s: f64) -> bool {
        let mut at_rest = true;
        for (j, l) in limits.iter().enumerate() {
            let (p, v) = (&mut self.positions[j], &mut self.velocities[j]);
            let v_new = bounded_velocity(0.0, *p, *v, l, dt_s);
            advance(p, v, v_new, l, dt_s);
            at_rest &= *v == 0.0;
        }
        at_rest
    }

    /// Holds still.
    pub fn hold(&mut self) {
        self.velocities.fill(0.0);
    }

    /// The longest any joint needs to stop from its current speed.
    pub fn stopping_time_s(&self, limits: &[JointLimits]) -> f64 {
        self.velocities
            .iter()
            .zip(limits)
            .map(|(v, l)| v.abs() / l.acceleration)
            .fold(0.0, f64::max)
    }
}

/// Whether a joint moving at `v` from `p` can be at `target` after `horizon_s` under
/// acceleration `a` (within `tolerance`): the reachable interval is
/// `p + v·T ± a·T²/2`, the velocity limit aside (the set point clamps that).
#[inline]
pub fn reachable(p: f64, v: f64, target: f64, a: f64, horizon_s: f64, tolerance: f64) -> bool {
    let coast = p + v * horizon_s;
    (target - coast).abs() <= 0.5 * a * horizon_s * horizon_s + tolerance
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.004;

    fn limits() -> Vec<JointLimits> {
        vec![
            JointLimits {
                lower: -1.0,
                upper: 1.0,
                velocity: 1.5,
                acceleration: 10.0,
            },
            JointLimits {
                lower: -2.0,
                upper: 2.0,
                velocity: 0.5,
                acceleration: 2.0,
            },
        ]
    }

    /// Checks one tick against every limit.
    fn assert_within(before: &SetPoint, after: &SetPoint, limits: &[JointLimits]) {
        for (j, l) in limits.iter().enumerate() {
            let (p, v) = (after.positions[j], after.velocities[j]);
            assert!(p >= l.lower && p <= l.upper, "joint {j} at {p}");
            assert!(
                v.abs() <= l.velocity * (1.0 + 1e-12),
                "joint {j} at {v} rad/s"
            );
            let a = (v - before.velocities[j]).abs() / DT;
            assert!(
                a <= l.acceleration * (1.0 + 1e-9),
                "joint {j} at {a} rad/s²"
            );
            let dp = after.positions[j] - before.positions[j];
            assert!(
                (dp - v * DT).abs() < 1e-12,
                "position and velocity disagree"
            );
        }
    }

    #[test]
    fn a_finite_difference_reference_is_followed_exactly() {
        let l = limits();
        let mut sp = SetPoint::at_rest(&[0.0, 0.0]);
        // A planner moving joint 0 at 0.3 rad/s, 20 Hz, from where the arm is; the set point
        // starts at rest, so it takes the acceleration limit to catch up, then locks on.
        let period = 0.05;
        let mut t = 0.0;
        let mut worst_late = 0.0_f64;
        for k in 0..40 {
            // The point on the line q = 0.3·t one period ahead (short of the limit at 1).
            let reference = Reference {
                positions: vec![0.3 * (t + period), 0.0],
                velocities: vec![0.3, 0.0],
                at_s: t + period,
                until_s: t + 2.0 * period,
            };
            for _ in 0..(period / DT).round() as usize {
                let before = sp.clone();
                sp.follow(&reference, &l, t, DT);
                t += DT;
                assert_within(&before, &sp, &l);
                if k > 5 {
                    let (r, _) = reference.at(0, t, &l[0]);
                    worst_late = worst_late.max((r - sp.positions[0]).abs());
                }
            }
        }
        assert!(
            worst_late < 1e-9,
            "set point off the reference by {worst_late}"
        );
        assert!((sp.velocities[0] - 0.3).abs() < 1e-9);
    }

    #[test]
    fn a_step_is_taken_within_the_limits_and_settles() {
        let l = limits();
        let mut sp = SetPoint::at_rest(&[0.0, 0.0]);
        let reference = Reference {
            positions: vec![0.9, -1.9],
            velocities: vec![0.0, 0.0],
            at_s: 0.0,
            until_s: 0.0,
        };
        let mut t = 0.0;
        for _ in 0..3000 {
            let before = sp.clone();
            sp.follow(&reference, &l, t, DT);
            t += DT;
            assert_within(&before, &sp, &l);
        }
        assert!((sp.positions[0] - 0.9).abs() < 1e-12, "{:?}", sp.positions);
        assert!((sp.positions[1] + 1.9).abs() < 1e-12, "{:?}", sp.positions);
        assert_eq!(sp.velocities, vec![0.0, 0.0]);
    }

    #[test]
    fn a_reference_beyond_a_position_limit_stops_at_the_limit_smoothly() {
        let l = limits();
        let mut sp = SetPoint::at_rest(&[0.0, 0.0]);
        let reference = Reference {
            positions: vec![0.0, 0.0],
            velocities: vec![1.5, -0.5],
            at_s: 0.0,
            until_s: 100.0,
        };
        let mut t = 0.0;
        for _ in 0..2000 {
            let before = sp.clone();
            sp.follow(&reference, &l, t, DT);
            t += DT;
            assert_within(&before, &sp, &l);
        }
        assert!((sp.positions[0] - 1.0).abs() < 1e-9, "{:?}", sp.positions);
        assert!((sp.positions[1] + 2.0).abs() < 1e-9, "{:?}", sp.positions);
    }

    #[test]
    fn braking_stops_within_the_deceleration_limit_and_in_the_predicted_time() {
        let l = limits();
        let mut sp = SetPoint {
            positions: vec![0.0, 0.0],
            velocities: vec![1.5, -0.5],
        };
        let predicted = sp.stopping_time_s(&l);
        assert!((predicted - 0.25).abs() < 1e-12);
        let mut ticks = 0;
        loop {
            let before = sp.clone();
            let done = sp.brake(&l, DT);
            assert_within(&before, &sp, &l);
            ticks += 1;
            if done {
                break;
            }
            assert!(ticks < 1000);
        }
        assert!(
            (ticks as f64 * DT - predicted).abs() <= DT + 1e-12,
            "{ticks} ticks"
        );
    }

    #[test]
    fn braking_near_a_limit_never_crosses_it() {
        let l = limits();
        // Heading for the limit as fast as the set point would ever let it.
        let mut sp = SetPoint::at_rest(&[0.0, 0.0]);
        let push = Reference {
            positions: vec![5.0, 5.0],
            velocities: vec![0.0, 0.0],
            at_s: 0.0,
            until_s: 0.0,
        };
        let mut t = 0.0;
        for _ in 0..150 {
            sp.follow(&push, &l, t, DT);
            t += DT;
        }
        while !sp.brake(&l, DT) {}
        assert!(sp.positions[0] <= 1.0 && sp.positions[1] <= 2.0);
    }

    #[test]
    fn a_joint_starting_outside_its_limits_moves_in_without_a_jump() {
        let l = limits();
        let mut sp = SetPoint {
            positions: vec![1.05, 0.0],
            velocities: vec![1.6, 0.0],
        };
        let reference = Reference {
            positions: vec![0.5, 0.0],
            velocities: vec![0.0, 0.0],
            at_s: 0.0,
            until_s: 0.0,
        };
        let mut t = 0.0;
        // Braking from 1.6 rad/s at 10 rad/s² takes it 0.128 rad further out, no more.
        let furthest = 1.05 + 1.6 * 1.6 / 20.0 + 1.6 * DT;
        for _ in 0..1000 {
            let before = sp.clone();
            sp.follow(&reference, &l, t, DT);
            t += DT;
            let a = (sp.velocities[0] - before.velocities[0]).abs() / DT;
            assert!(a <= 10.0 * (1.0 + 1e-9), "{a} rad/s²");
            assert!(sp.positions[0] <= furthest, "{}", sp.positions[0]);
        }
        assert!((sp.positions[0] - 0.5).abs() < 1e-9, "{:?}", sp.positions);
    }

    #[test]
    fn reach_is_the_acceleration_parabola_around_the_coasting_point() {
        // From rest, 10 rad/s² for 50 ms: 12.5 mrad.
        assert!(reachable(0.0, 0.0, 0.0125, 10.0, 0.05, 0.0));
        assert!(!reachable(0.0, 0.0, 0.013, 10.0, 0.05, 0.0));
        assert!(reachable(0.0, 0.0, 0.017, 10.0, 0.05, 0.005));
        // Moving at 1 rad/s the coasting point is 50 mrad ahead.
        assert!(reachable(0.0, 1.0, 0.05, 10.0, 0.05, 0.0));
        assert!(!reachable(0.0, 1.0, 0.0, 10.0, 0.05, 0.0));
    }
}
