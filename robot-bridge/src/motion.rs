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
//! after it arrives) and velocities `V` there. Its reference runs from where the previous
//! reference is when the command arrives (position and velocity) along a cubic Hermite curve
//! into `(P, V)` at `t_P`, then along the line `r(t) = P + V·(t − t_P)` up to
//! `t_P + max_extrapolation`, and holds after that; all clamped into the position limits. So
//! the reference is continuous in position and velocity across commands, and its acceleration
//! is that of the planner's path. The set point moves at the reference's speed
//! plus a closing speed towards it: `|e|/τ` for a gap `e = r − p` (a first-order pull with
//! time constant `τ`, at least one tick), but never more than the relative speed that can
//! still be braked to zero within `|e|`, so that large gaps close time-optimally without
//! overshoot; all of it clipped by the limits above. A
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
    /// How fast the set point closes a small gap to the reference: a first-order time
    /// constant (s). 0 lands on it in one tick, which turns every small jump between one
    /// command's line and the next into an acceleration spike (within the limits, but
    /// harsh); a few ticks smooth them out. Large gaps close as fast as braking allows.
    pub closing_time_s: f64,
    /// Where the reference starts: from this state it runs along a cubic Hermite curve into
    /// `(positions, velocities)` at `at_s`, so that position and velocity stay continuous
    /// from one command to the next. `None`: the line alone.
    pub blend: Option<Blend>,
}

/// The start of a reference's Hermite blend: the state it leaves from, and when it joins the
/// command's line.
#[derive(Debug, Clone, PartialEq)]
pub struct Blend {
    pub from_s: f64,
    pub to_s: f64,
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
}

/// The share of each joint's acceleration limit a blend may use; the rest is left for the set
/// point to close gaps with.
pub const BLEND_ACCELERATION_SHARE: f64 = 0.8;

/// The longest a blend may take (s): a command further away than that is followed at the
/// limits by the set point instead.
pub const MAX_BLEND_S: f64 = 2.0;

/// The Hermite curve from `(p0, v0)` to `(p1, v1)` over `h` seconds, at `s ∈ [0, 1]`.
#[inline]
fn hermite(p0: f64, v0: f64, p1: f64, v1: f64, h: f64, s: f64) -> (f64, f64) {
    let (s2, s3) = (s * s, s * s * s);
    let r = (2.0 * s3 - 3.0 * s2 + 1.0) * p0
        + (s3 - 2.0 * s2 + s) * h * v0
        + (3.0 * s2 - 2.0 * s3) * p1
        + (s3 - s2) * h * v1;
    let v = (6.0 * s2 - 6.0 * s) * (p0 - p1) / h
        + (3.0 * s2 - 4.0 * s + 1.0) * v0
        + (3.0 * s2 - 2.0 * s) * v1;
    (r, v)
}

/// The largest acceleration of that curve (it is linear in time, so at an end).
#[inline]
fn hermite_peak_acceleration(p0: f64, v0: f64, p1: f64, v1: f64, h: f64) -> f64 {
    let d = 6.0 * (p1 - p0) / (h * h);
    (d - (4.0 * v0 + 2.0 * v1) / h)
        .abs()
        .max((-d + (2.0 * v0 + 4.0 * v1) / h).abs())
}

impl Reference {
    /// A reference for a new command at controller time `now_s`, blended from where the
    /// previous reference is now (or from the set point, when there is none), so that the
    /// reference's position and velocity are continuous across commands. The blend joins
    /// the command's line at `at_s`, or later if that would need more than
    /// [`BLEND_ACCELERATION_SHARE`] of a joint's acceleration limit (then the arm arrives
    /// late rather than overshooting).
    #[allow(clippy::too_many_arguments)]
    pub fn blended(
        previous: Option<&Reference>,
        setpoint: &SetPoint,
        limits: &[JointLimits],
        now_s: f64,
        positions: Vec<f64>,
        velocities: Vec<f64>,
        at_s: f64,
        until_s: f64,
        closing_time_s: f64,
    ) -> Self {
        let (p0, v0): (Vec<f64>, Vec<f64>) = match previous {
            Some(r) => (0..limits.len())
                .map(|j| r.at(j, now_s, &limits[j]))
                .unzip(),
            None => (setpoint.positions.clone(), setpoint.velocities.clone()),
        };
        let mut reference = Self {
            positions,
            velocities,
            at_s,
            until_s,
            closing_time_s,
            blend: None,
        };
        if at_s <= now_s {
            return reference;
        }
        let mut h = at_s - now_s;
        while h < MAX_BLEND_S {
            let fits = limits.iter().enumerate().all(|(j, l)| {
                let (p1, v1) = reference.line(j, now_s + h);
                hermite_peak_acceleration(p0[j], v0[j], p1, v1, h)
                    <= BLEND_ACCELERATION_SHARE * l.acceleration
            });
            if fits {
                break;
            }
            h = (h * 1.25).min(MAX_BLEND_S);
        }
        reference.blend = Some(Blend {
            from_s: now_s,
            to_s: now_s + h,
            positions: p0,
            velocities: v0,
        });
        reference
    }

    /// The command's line (then hold) for joint `j` at `t_s`.
    #[inline]
    fn line(&self, j: usize, t_s: f64) -> (f64, f64) {
        let (moving, t) = if t_s < self.until_s {
            (true, t_s)
        } else {
            (false, self.until_s)
        };
        let r = self.positions[j] + self.velocities[j] * (t - self.at_s);
        (r, if moving { self.velocities[j] } else { 0.0 })
    }

    /// The unclamped reference of joint `j` at `t_s`: the blend, then the line, then the hold.
    #[inline]
    fn raw(&self, j: usize, t_s: f64) -> (f64, f64) {
        if let Some(b) = &self.blend
            && t_s < b.to_s
        {
            let h = b.to_s - b.from_s;
            let (p1, v1) = self.line(j, b.to_s);
            let s = ((t_s - b.from_s) / h).clamp(0.0, 1.0);
            return hermite(b.positions[j], b.velocities[j], p1, v1, h, s);
        }
        self.line(j, t_s)
    }

    /// The reference position and velocity of joint `j` at time `t_s`, clamped into `l`.
    #[inline]
    pub fn at(&self, j: usize, t_s: f64, l: &JointLimits) -> (f64, f64) {
        let (r, v) = self.raw(j, t_s);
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
            let closing = braking_speed(e.abs(), l.acceleration, dt_s)
                .min(e.abs() / reference.closing_time_s.max(dt_s));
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

/// Whether `target` is within one command period of `p` at the joint's velocity limit
/// `v_max` (within `tolerance`): a command a planner computed from the measured state `p`
/// (its IK bounds each joint's step by `v_max · T`). From rest such a step takes the set
/// point longer than `T` under the acceleration limit; the set point stretches it.
#[inline]
pub fn within_one_step(p: f64, target: f64, v_max: f64, horizon_s: f64, tolerance: f64) -> bool {
    (target - p).abs() <= v_max * horizon_s + tolerance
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

    /// A reference that is the line through `positions` at t = 0, without a blend.
    fn line(positions: [f64; 2], velocities: [f64; 2], until_s: f64) -> Reference {
        Reference {
            positions: positions.to_vec(),
            velocities: velocities.to_vec(),
            at_s: 0.0,
            until_s,
            closing_time_s: 0.0,
            blend: None,
        }
    }

    /// Follows `reference` for `ticks` ticks from `t`, checking every tick; the time after.
    fn follow_checked(
        sp: &mut SetPoint,
        reference: &Reference,
        l: &[JointLimits],
        mut t: f64,
        ticks: usize,
    ) -> f64 {
        for _ in 0..ticks {
            let before = sp.clone();
            sp.follow(reference, l, t, DT);
            t += DT;
            assert_within(&before, sp, l);
        }
        t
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
                closing_time_s: 0.0,
                blend: None,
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

    /// Peak acceleration following lines that jump by `jump` at every command.
    fn peak_acceleration(closing_time_s: f64, jump: f64) -> f64 {
        let l = limits();
        let mut sp = SetPoint::at_rest(&[0.0, 0.0]);
        let mut t = 0.0;
        let mut peak = 0.0_f64;
        for k in 0..40 {
            let reference = Reference {
                positions: vec![0.2 * (t + 0.05) + if k % 2 == 0 { jump } else { 0.0 }, 0.0],
                velocities: vec![0.2, 0.0],
                at_s: t + 0.05,
                until_s: t + 0.1,
                closing_time_s,
                blend: None,
            };
            for _ in 0..12 {
                let before = sp.clone();
                sp.follow(&reference, &l, t, DT);
                t += DT;
                assert_within(&before, &sp, &l);
                if k > 20 {
                    peak = peak.max((sp.velocities[0] - before.velocities[0]).abs() / DT);
                }
            }
        }
        peak
    }

    #[test]
    fn blended_references_are_continuous_and_gentle_on_a_curved_path() {
        let l = limits();
        let mut sp = SetPoint::at_rest(&[0.0, 0.0]);
        let mut previous: Option<Reference> = None;
        let (mut t, mut peak) = (0.0, 0.0_f64);
        // q = 0.2·(1 − cos 4t): peak acceleration 3.2 rad/s², a third of the limit.
        let path = |t: f64| (0.2 * (1.0 - (4.0 * t).cos()), 0.8 * (4.0 * t).sin());
        for _ in 0..60 {
            let (p, v) = path(t + 0.05);
            let r = Reference::blended(
                previous.as_ref(),
                &sp,
                &l,
                t,
                vec![p, 0.0],
                vec![v, 0.0],
                t + 0.05,
                t + 0.1,
                0.03,
            );
            if let Some(old) = &previous {
                let (a, b) = (old.at(0, t, &l[0]), r.at(0, t, &l[0]));
                assert!(
                    (a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12,
                    "{a:?} {b:?}"
                );
            }
            for _ in 0..12 {
                let before = sp.clone();
                sp.follow(&r, &l, t, DT);
                t += DT;
                assert_within(&before, &sp, &l);
                peak = peak.max((sp.velocities[0] - before.velocities[0]).abs() / DT);
            }
            previous = Some(r);
        }
        assert!(peak < 0.6 * 10.0, "peak acceleration {peak} rad/s²");
        // And it is on the path, one period behind the planner.
        let (p, _) = path(t);
        assert!(
            (sp.positions[0] - p).abs() < 0.01,
            "{} vs {p}",
            sp.positions[0]
        );
    }

    #[test]
    fn small_mismatches_between_commands_are_smoothed_not_snapped() {
        // Half a milliradian between one command's line and the next.
        let snapped = peak_acceleration(0.0, 0.0005);
        let smoothed = peak_acceleration(0.03, 0.0005);
        assert!(
            snapped >= 0.9 * 10.0,
            "one-tick closing peaks at {snapped} rad/s²"
        );
        assert!(
            smoothed <= 0.5 * 10.0,
            "smoothed closing peaks at {smoothed} rad/s²"
        );
    }

    #[test]
    fn a_step_is_taken_within_the_limits_and_settles() {
        let l = limits();
        let mut sp = SetPoint::at_rest(&[0.0, 0.0]);
        follow_checked(&mut sp, &line([0.9, -1.9], [0.0, 0.0], 0.0), &l, 0.0, 3000);
        assert!((sp.positions[0] - 0.9).abs() < 1e-12, "{:?}", sp.positions);
        assert!((sp.positions[1] + 1.9).abs() < 1e-12, "{:?}", sp.positions);
        assert_eq!(sp.velocities, vec![0.0, 0.0]);
    }

    #[test]
    fn a_reference_beyond_a_position_limit_stops_at_the_limit_smoothly() {
        let l = limits();
        let mut sp = SetPoint::at_rest(&[0.0, 0.0]);
        follow_checked(
            &mut sp,
            &line([0.0, 0.0], [1.5, -0.5], 100.0),
            &l,
            0.0,
            2000,
        );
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
        follow_checked(&mut sp, &line([5.0, 5.0], [0.0, 0.0], 0.0), &l, 0.0, 150);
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
        let reference = line([0.5, 0.0], [0.0, 0.0], 0.0);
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
