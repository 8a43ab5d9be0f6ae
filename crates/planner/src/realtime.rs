//! The real-time policy around [`Planner::step`](crate::Planner::step): when to step, which
//! inputs are fresh enough to use, how a camera's clock is put on ours, what a hold
//! commands, and what the status line counts. Plain values and functions of time, tested
//! here without a network; the planner service runs them between Zenoh and the planner, and
//! the lock-step evaluation runs the same freshness rules on the simulator's inputs.

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use serde::Deserialize;
use sightline_robot::JointLimit;

use crate::step::{Command, StepOutput};

/// When the control step runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    /// At a fixed rate.
    Clock,
    /// On a new depth frame, at most at the rate, at least every period.
    Frame,
}

/// The limits the policy applies; the planner service's settings give them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealTimeConfig {
    /// The control period.
    pub period: Duration,
    pub trigger: Trigger,
    /// A frame older than this is not fused.
    pub max_frame_age_ms: f64,
    /// No command is sent from a joint state older than this.
    pub max_joint_state_age_ms: f64,
    /// A camera whose clock runs further ahead of ours has its stamps moved back.
    pub max_clock_ahead_ms: f64,
    /// How long a command stays valid after it is sent.
    pub command_validity_ms: f64,
}

impl RealTimeConfig {
    /// The planner service's documented defaults (`planner-service/config/default.toml`) at
    /// the control period `step_s`.
    pub fn defaults(step_s: f64) -> Self {
        Self {
            period: Duration::from_secs_f64(step_s),
            trigger: Trigger::Clock,
            max_frame_age_ms: 150.0,
            max_joint_state_age_ms: 100.0,
            max_clock_ahead_ms: 20.0,
            command_validity_ms: 150.0,
        }
    }

    pub fn max_clock_ahead_ns(&self) -> i64 {
        ms_to_ns(self.max_clock_ahead_ms)
    }

    pub fn command_validity_ns(&self) -> i64 {
        ms_to_ns(self.command_validity_ms)
    }

    /// `Err(age_ns)` when a frame stamped `stamp_ns` is too old to fuse at `now_ns`.
    pub fn frame_fresh(&self, now_ns: i64, stamp_ns: i64) -> Result<(), i64> {
        within(now_ns - stamp_ns, self.max_frame_age_ms)
    }

    /// `Err(age_ns)` when a joint state received at `received_ns` is too old to command
    /// from at `now_ns` (the bridge's watchdog will stop the arm).
    pub fn joint_state_fresh(&self, now_ns: i64, received_ns: i64) -> Result<(), i64> {
        within(now_ns - received_ns, self.max_joint_state_age_ms)
    }
}

fn ms_to_ns(ms: f64) -> i64 {
    (ms * 1e6) as i64
}

/// `Err(age_ns)` when `age_ns` is past `limit_ms`.
fn within(age_ns: i64, limit_ms: f64) -> Result<(), i64> {
    if age_ns > ms_to_ns(limit_ms) {
        Err(age_ns)
    } else {
        Ok(())
    }
}

/// When steps are due: on the clock, or (frame trigger) half a period after the last one
/// once a frame has been fused since, and a period after it at the latest.
#[derive(Debug, Clone, Copy)]
pub struct StepClock {
    period: Duration,
    trigger: Trigger,
    next_tick: Instant,
    last_step: Instant,
}

impl StepClock {
    /// A clock whose first step is due at `now`.
    pub fn new(period: Duration, trigger: Trigger, now: Instant) -> Self {
        Self {
            period,
            trigger,
            next_tick: now,
            last_step: now.checked_sub(period).unwrap_or(now),
        }
    }

    pub fn period(&self) -> Duration {
        self.period
    }

    /// When the next step is due, given whether a frame was fused since the last one.
    pub fn due_at(&self, fused_since: bool) -> Instant {
        match self.trigger {
            Trigger::Clock => self.next_tick,
            Trigger::Frame if fused_since => self.last_step + self.period / 2,
            Trigger::Frame => self.last_step + self.period,
        }
    }

    /// Starts a step at `now` when one is due (true), and schedules the next; a clock that
    /// fell a whole period behind restarts from `now` rather than catching up in a burst.
    pub fn start_step(&mut self, now: Instant, fused_since: bool) -> bool {
        if now < self.due_at(fused_since) {
            return false;
        }
        if self.trigger == Trigger::Clock {
            self.next_tick += self.period;
            if self.next_tick < now {
                self.next_tick = now + self.period;
            }
        }
        self.last_step = now;
        true
    }
}

/// A moving average of what fusing one depth frame takes, and how many frames fit before a
/// step. On a loaded machine a frame can take longer than a period: fusing every fresh
/// frame first would then halve the step rate and let the joint state age past the
/// bridge's watchdog.
#[derive(Debug, Default, Clone, Copy)]
pub struct FusionCost {
    /// Seconds per frame; zero until the first fusion (everything fits).
    per_frame_s: f64,
}

impl FusionCost {
    /// The weight of the newest measurement.
    const WEIGHT: f64 = 0.2;

    pub fn observe(&mut self, took: Duration, frames: usize) {
        if frames == 0 {
            return;
        }
        let sample = took.as_secs_f64() / frames as f64;
        self.per_frame_s = if self.per_frame_s == 0.0 {
            sample
        } else {
            (1.0 - Self::WEIGHT) * self.per_frame_s + Self::WEIGHT * sample
        };
    }

    /// Seconds per frame, as measured so far.
    pub fn per_frame_s(&self) -> f64 {
        self.per_frame_s
    }

    /// How many frames to fuse at `now` with the next step due at `due_at`: those that end
    /// by then, a step being allowed to slip a quarter of a period for them; and at least
    /// one when none has been fused since the last step.
    pub fn frames_that_fit(
        &self,
        now: Instant,
        due_at: Instant,
        period: Duration,
        fused_since_step: bool,
    ) -> usize {
        let budget_s = ((due_at + period / 4).saturating_duration_since(now)).as_secs_f64();
        let fit = if self.per_frame_s > 0.0 {
            (budget_s / self.per_frame_s).floor() as usize
        } else {
            usize::MAX
        };
        if fused_since_step { fit } else { fit.max(1) }
    }
}

/// Per-camera estimate of how far its clock runs ahead of ours.
///
/// Every message gives `received − stamp` = latency − offset (offset: camera clock minus
/// ours). Latency is never negative, so the smallest value over a window bounds the
/// offset: when it is negative, the camera's clock is ahead by at least that much.
#[derive(Debug, Clone, Default)]
pub struct ClockEstimate {
    window: VecDeque<i64>,
}

impl ClockEstimate {
    const WINDOW: usize = 64;

    pub fn observe(&mut self, stamp_ns: i64, received_ns: i64) {
        if self.window.len() == Self::WINDOW {
            self.window.pop_front();
        }
        self.window.push_back(received_ns - stamp_ns);
    }

    /// How far the camera's stamps run ahead of our clock (ns, ≥ 0), as far as the
    /// evidence shows.
    pub fn ahead_ns(&self) -> i64 {
        self.window.iter().copied().min().map_or(0, |m| (-m).max(0))
    }

    /// `stamp_ns` on our clock: moved back by the estimated offset when the camera runs
    /// ahead by more than `max_ahead_ns`; and whether it was moved.
    pub fn correct(&self, stamp_ns: i64, max_ahead_ns: i64) -> (i64, bool) {
        let ahead = self.ahead_ns();
        if ahead > max_ahead_ns {
            (stamp_ns - ahead, true)
        } else {
            (stamp_ns, false)
        }
    }
}

/// What a hold commands: where the arm comes to rest braking at each joint's acceleration
/// limit from `q` at `qd` (inside the position limits), at zero velocity. Sending nothing
/// would leave the bridge's watchdog to stop the arm and make the next move pass its resume
/// check.
pub fn hold_command(q: &[f64], qd: &[f64], limits: &[JointLimit]) -> (Vec<f64>, Vec<f64>) {
    let positions = q
        .iter()
        .zip(qd)
        .zip(limits)
        .map(|((&p, &v), l)| {
            let a = l.acceleration;
            let braking = if a > 0.0 {
                v * v.abs() / (2.0 * a)
            } else {
                0.0
            };
            (p + braking).clamp(l.lower.min(p), l.upper.max(p))
        })
        .collect();
    (positions, vec![0.0; q.len()])
}

/// Counts over a few seconds of steps, for the status line.
#[derive(Debug, Default)]
pub struct StatusSummary {
    steps: u64,
    moves: u64,
    ik_failures: u64,
    seen: u64,
    /// Sightings the target gate turned away.
    rejected: u64,
    /// Frames fused per camera (their sum is the line's total).
    by_camera: BTreeMap<String, u64>,
    total_us: Vec<f64>,
}

impl StatusSummary {
    pub fn add(&mut self, out: &StepOutput) {
        self.steps += 1;
        self.moves += u64::from(matches!(out.command, Command::Move { .. }));
        self.ik_failures += u64::from(out.ik.kind().is_failure());
        self.seen += u64::from(out.target_seen);
        self.rejected += u64::from(out.target_rejected.is_some());
        self.total_us.push(out.timings.total_us);
    }

    pub fn fused_from(&mut self, camera: &str) {
        *self.by_camera.entry(camera.to_owned()).or_default() += 1;
    }

    /// Sightings turned away so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

impl std::fmt::Display for StatusSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let median = sightline_robot::stats::quantile_of(&self.total_us, 0.5);
        let by_camera: Vec<String> = self
            .by_camera
            .iter()
            .map(|(camera, n)| format!("{camera} {n}"))
            .collect();
        write!(
            f,
            "{} steps: {} moves, {} IK failures, target seen {} ({} sightings rejected), {} frames fused ({}), step median {:.1} ms",
            self.steps,
            self.moves,
            self.ik_failures,
            self.seen,
            self.rejected,
            self.by_camera.values().sum::<u64>(),
            if by_camera.is_empty() {
                "none".to_owned()
            } else {
                by_camera.join(", ")
            },
            median / 1000.0
        )
    }
}

#[cfg(test)]
mod tests {
    use sightline_robot::JointKind;

    use super::*;

    fn limit(lower: f64, upper: f64, acceleration: f64) -> JointLimit {
        JointLimit {
            joint: "j".into(),
            kind: JointKind::Revolute,
            lower,
            upper,
            velocity: 2.0,
            acceleration,
        }
    }

    /// Frames are fused as long as they end a quarter period after the step is due at the
    /// latest, and one is always fused after a step, however slow fusion has become.
    #[test]
    fn fusion_takes_what_fits_before_the_step_and_at_least_one_per_step() {
        let period = Duration::from_millis(50);
        let now = Instant::now();
        let due = now + Duration::from_millis(30);
        let mut cost = FusionCost::default();
        assert_eq!(cost.frames_that_fit(now, due, period, true), usize::MAX);
        cost.observe(Duration::from_millis(20), 2);
        // 30 ms to the step + 12.5 ms slip = 42.5 ms: four 10 ms frames.
        assert_eq!(cost.frames_that_fit(now, due, period, true), 4);
        for _ in 0..50 {
            cost.observe(Duration::from_millis(80), 1);
        }
        assert!((cost.per_frame_s() - 0.080).abs() < 1e-3, "{cost:?}");
        assert_eq!(cost.frames_that_fit(now, due, period, true), 0);
        assert_eq!(cost.frames_that_fit(now, due, period, false), 1);
        // A step already late: nothing fits but the one owed.
        let late = now - Duration::from_millis(40);
        assert_eq!(cost.frames_that_fit(now, late, period, true), 0);
        cost.observe(Duration::ZERO, 0);
        assert!((cost.per_frame_s() - 0.080).abs() < 1e-3);
    }

    /// A hold brakes to rest where v²/2a ends, in the direction of motion, inside the limits.
    #[test]
    fn a_hold_stops_where_braking_ends_inside_the_limits() {
        let limits = [
            limit(-1.0, 1.0, 10.0),
            limit(-1.0, 1.0, 10.0),
            limit(-1.0, 0.52, 10.0),
        ];
        let (q, qd) = hold_command(&[0.0, 0.5, 0.5], &[1.0, -2.0, 1.0], &limits);
        assert!((q[0] - 0.05).abs() < 1e-12, "{q:?}");
        assert!((q[1] - 0.3).abs() < 1e-12, "{q:?}");
        assert!((q[2] - 0.52).abs() < 1e-12, "{q:?}");
        assert_eq!(qd, vec![0.0; 3]);
    }

    /// The clock trigger steps once a period and restarts after falling behind; the frame
    /// trigger steps half a period after a fused frame, a period after the last step at the
    /// latest.
    #[test]
    fn steps_are_due_on_the_clock_or_after_a_frame() {
        let period = Duration::from_millis(50);
        let t0 = Instant::now();
        let mut clock = StepClock::new(period, Trigger::Clock, t0);
        assert!(clock.start_step(t0, false));
        assert!(!clock.start_step(t0 + Duration::from_millis(49), true));
        assert!(clock.start_step(t0 + Duration::from_millis(50), false));
        // 300 ms late: the next step is a period after now, not six steps in a burst.
        let late = t0 + Duration::from_millis(400);
        assert!(clock.start_step(late, false));
        assert_eq!(clock.due_at(false), late + period);

        let mut frame = StepClock::new(period, Trigger::Frame, t0);
        assert!(frame.start_step(t0, false));
        assert_eq!(frame.due_at(true), t0 + period / 2);
        assert_eq!(frame.due_at(false), t0 + period);
        assert!(!frame.start_step(t0 + Duration::from_millis(20), true));
        assert!(frame.start_step(t0 + Duration::from_millis(25), true));
    }

    /// Frames and joint states past their age limits are refused with their age.
    #[test]
    fn stale_frames_and_joint_states_are_refused() {
        let config = RealTimeConfig::defaults(0.05);
        let now = 10_000_000_000;
        assert_eq!(config.frame_fresh(now, now - 150_000_000), Ok(()));
        assert_eq!(config.frame_fresh(now, now - 151_000_000), Err(151_000_000));
        // A stamp from a clock ahead of ours is not stale.
        assert_eq!(config.frame_fresh(now, now + 5_000_000), Ok(()));
        assert_eq!(config.joint_state_fresh(now, now - 100_000_000), Ok(()));
        assert_eq!(
            config.joint_state_fresh(now, now - 101_000_000),
            Err(101_000_000)
        );
    }

    /// A camera whose clock runs ahead has its stamps moved back by the smallest observed
    /// lead; one within the tolerance is left alone.
    #[test]
    fn a_camera_clock_ahead_of_ours_is_corrected() {
        let mut clock = ClockEstimate::default();
        for (stamp, received) in [(1_050, 1_010), (2_045, 2_012), (3_060, 3_030)] {
            clock.observe(stamp * 1_000_000, received * 1_000_000);
        }
        // The smallest received − stamp is −40 ms: the clock is at least 40 ms ahead.
        assert_eq!(clock.ahead_ns(), 40_000_000);
        assert_eq!(
            clock.correct(5_000_000_000, 20_000_000),
            (4_960_000_000, true)
        );
        assert_eq!(
            clock.correct(5_000_000_000, 50_000_000),
            (5_000_000_000, false)
        );
        assert_eq!(ClockEstimate::default().ahead_ns(), 0);
    }

    #[test]
    fn the_status_line_counts_frames_per_camera() {
        let mut summary = StatusSummary::default();
        summary.fused_from("wrist");
        summary.fused_from("external");
        summary.fused_from("wrist");
        let line = summary.to_string();
        assert!(
            line.contains("3 frames fused (external 1, wrist 2)"),
            "{line}"
        );
    }
}
