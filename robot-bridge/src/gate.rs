//! The safety gate: every command buffer passes here before anything reaches the arm.
//!
//! [`Gate::check`] decodes a buffer and refuses it, with a [`DropReason`], when it is
//! - **malformed**: not a `JointCommand` the wire crate can verify and validate;
//! - **non-finite**: a NaN or infinite position or velocity (the wire decoder refuses those;
//!   they are counted apart from other malformed buffers);
//! - **stale**: its `valid_until_ns` has passed on the bridge's clock;
//! - **future-stamped**: stamped more than `max_future_stamp` ahead of the bridge's clock;
//! - **duplicated** or **out of order** (below);
//! - for an **unknown joint**, or **missing** one of the arm's joints (names may come in any
//!   order: they are mapped onto the arm's order);
//! - **unreachable**: when the arm is stopped or stopping, a command that it could not reach
//!   from its measured state within one command period (so that moving again needs commands
//!   that start from where the arm is, not from where a planner last thought it was).
//!
//! ## Order and duplicates
//!
//! Commands are ordered by their header's `(stamp_ns, seq)`, compared as a pair, across every
//! sender: a command is accepted only if its pair is greater than the last accepted one's.
//! The stamp comes first so that a planner that restarts (same `planner_id`, `seq` from 0
//! again) is accepted at once: its stamps are later. `seq` only breaks ties between equal
//! stamps. A pair equal to one of the last [`RECENT_KEYS`] accepted pairs is a *duplicate*
//! (the same command delivered twice); any other pair not greater than the last accepted is
//! *out of order*. A bad clock cannot lock the bridge out for longer than `max_future_stamp`,
//! since commands stamped further ahead are refused before they can set the order.
//!
//! Every drop is counted by reason and logged with its context, at most once per interval
//! per reason (with the number not logged since). Nothing here panics on input.

use std::collections::VecDeque;
use std::fmt;
use std::time::{Duration, Instant};

use sightline_schemas::{Header, JointCommand, WireError, WireMessage};

use crate::motion::{JointLimits, reachable, within_one_step};

/// How many accepted `(stamp, seq)` pairs are remembered to tell duplicates from commands
/// that are merely out of order.
pub const RECENT_KEYS: usize = 64;

/// Why a command was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DropReason {
    Malformed,
    NonFinite,
    Stale,
    FutureStamp,
    OutOfOrder,
    Duplicate,
    UnknownJoint,
    MissingJoint,
    Unreachable,
    /// The bridge is stopping for good (SIGTERM/SIGINT).
    ShuttingDown,
    /// The bridge is in `Fault` and needs an operator.
    Faulted,
}

impl DropReason {
    pub const ALL: [DropReason; 11] = [
        Self::Malformed,
        Self::NonFinite,
        Self::Stale,
        Self::FutureStamp,
        Self::OutOfOrder,
        Self::Duplicate,
        Self::UnknownJoint,
        Self::MissingJoint,
        Self::Unreachable,
        Self::ShuttingDown,
        Self::Faulted,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Malformed => "malformed",
            Self::NonFinite => "non_finite",
            Self::Stale => "stale",
            Self::FutureStamp => "future_stamp",
            Self::OutOfOrder => "out_of_order",
            Self::Duplicate => "duplicate",
            Self::UnknownJoint => "unknown_joint",
            Self::MissingJoint => "missing_joint",
            Self::Unreachable => "unreachable",
            Self::ShuttingDown => "shutting_down",
            Self::Faulted => "faulted",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

impl fmt::Display for DropReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A refused command: the reason and what was wrong, for the log.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    pub reason: DropReason,
    pub detail: String,
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.reason, self.detail)
    }
}

fn reject(reason: DropReason, detail: impl Into<String>) -> Rejection {
    Rejection {
        reason,
        detail: detail.into(),
    }
}

/// Drops counted by reason.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DropCounts([u64; DropReason::ALL.len()]);

impl DropCounts {
    pub fn get(&self, reason: DropReason) -> u64 {
        self.0[reason.index()]
    }

    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }

    fn add(&mut self, reason: DropReason) {
        self.0[reason.index()] += 1;
    }

    /// `(reason, count)` for every reason, in [`DropReason::ALL`] order.
    pub fn iter(&self) -> impl Iterator<Item = (DropReason, u64)> + '_ {
        DropReason::ALL.iter().map(|r| (*r, self.get(*r)))
    }
}

impl serde::Serialize for DropCounts {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(DropReason::ALL.len()))?;
        for (reason, count) in self.iter() {
            map.serialize_entry(reason.name(), &count)?;
        }
        map.end()
    }
}

/// What the wire decoder's refusal means to the gate.
pub fn classify_wire_error(error: &WireError) -> DropReason {
    match error {
        WireError::Invalid { reason, .. } if reason.starts_with("is not finite") => {
            DropReason::NonFinite
        }
        _ => DropReason::Malformed,
    }
}

/// A command that passed the gate, in the arm's joint order.
#[derive(Debug, Clone, PartialEq)]
pub struct AcceptedCommand {
    pub planner_id: String,
    pub stamp_ns: i64,
    pub seq: u64,
    pub step: u64,
    pub valid_until_ns: i64,
    pub newest_frame_stamp_ns: i64,
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
}

/// The measured state a resuming command must start from.
#[derive(Debug, Clone, Copy)]
pub struct ResumeFrom<'a> {
    pub positions: &'a [f64],
    pub velocities: &'a [f64],
    pub limits: &'a [JointLimits],
    /// The command period: how far ahead a command's positions are.
    pub horizon_s: f64,
    pub tolerance: f64,
}

/// The gate's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateConfig {
    pub max_future_stamp_ns: i64,
    pub drop_log_interval: Duration,
}

/// Logs drops at most once per interval per reason.
#[derive(Debug)]
struct DropLog {
    interval: Duration,
    last: [Option<Instant>; DropReason::ALL.len()],
    unlogged: [u64; DropReason::ALL.len()],
}

impl DropLog {
    fn new(interval: Duration) -> Self {
        Self {
            interval,
            last: [None; DropReason::ALL.len()],
            unlogged: [0; DropReason::ALL.len()],
        }
    }

    fn note(&mut self, rejection: &Rejection, planner_id: Option<&str>, total: u64) {
        let i = rejection.reason.index();
        let now = Instant::now();
        if self.last[i].is_some_and(|t| now.duration_since(t) < self.interval) {
            self.unlogged[i] += 1;
            return;
        }
        self.last[i] = Some(now);
        let unlogged = std::mem::take(&mut self.unlogged[i]);
        tracing::warn!(
            reason = rejection.reason.name(),
            planner = planner_id.unwrap_or("?"),
            count = total,
            not_logged_since_last = unlogged,
            "dropped a command: {}",
            rejection.detail
        );
    }
}

/// The safety gate of one arm.
#[derive(Debug)]
pub struct Gate {
    joint_names: Vec<String>,
    config: GateConfig,
    last_key: Option<(i64, u64)>,
    recent: VecDeque<(i64, u64)>,
    last_planner: Option<String>,
    /// The last name order seen and its mapping onto the arm's order.
    mapping: Option<(Vec<String>, Vec<usize>)>,
    accepted: u64,
    drops: DropCounts,
    log: DropLog,
}

impl Gate {
    /// A gate for an arm with these joints (the order of set points and state).
    pub fn new(joint_names: Vec<String>, config: GateConfig) -> Self {
        Self {
            joint_names,
            log: DropLog::new(config.drop_log_interval),
            config,
            last_key: None,
            recent: VecDeque::with_capacity(RECENT_KEYS),
            last_planner: None,
            mapping: None,
            accepted: 0,
            drops: DropCounts::default(),
        }
    }

    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    pub fn drops(&self) -> &DropCounts {
        &self.drops
    }

    /// Counts and logs a command refused outside [`Gate::check`] (shutting down, faulted).
    pub fn refuse(&mut self, rejection: Rejection) -> Rejection {
        self.drops.add(rejection.reason);
        let total = self.drops.get(rejection.reason);
        self.log.note(&rejection, None, total);
        rejection
    }

    /// Checks one buffer at the bridge's wall-clock time `now_ns`. `resume` is the measured
    /// state when the arm is not following commands (stopped or stopping).
    pub fn check(
        &mut self,
        buf: &[u8],
        now_ns: i64,
        resume: Option<ResumeFrom<'_>>,
    ) -> Result<AcceptedCommand, Rejection> {
        let command = match JointCommand::decode(buf) {
            Ok(command) => command,
            Err(e) => {
                let rejection = reject(
                    classify_wire_error(&e),
                    format!("{e} ({} bytes)", buf.len()),
                );
                return Err(self.refuse(rejection));
            }
        };
        match self.admit(command, now_ns, resume) {
            Ok(accepted) => {
                self.accepted += 1;
                let key = (accepted.stamp_ns, accepted.seq);
                if let Some((_, last_seq)) = self.last_key
                    && accepted.seq < last_seq
                    && self.last_planner.as_deref() == Some(accepted.planner_id.as_str())
                {
                    tracing::info!(
                        planner = accepted.planner_id,
                        "planner restarted its sequence ({last_seq} → {}); accepted by its later stamp",
                        accepted.seq
                    );
                }
                if self.last_planner.as_deref() != Some(accepted.planner_id.as_str()) {
                    tracing::info!(
                        planner = accepted.planner_id,
                        previous = self.last_planner.as_deref().unwrap_or("none"),
                        "commands now come from planner `{}`",
                        accepted.planner_id
                    );
                    self.last_planner = Some(accepted.planner_id.clone());
                }
                self.last_key = Some(key);
                if self.recent.len() == RECENT_KEYS {
                    self.recent.pop_front();
                }
                self.recent.push_back(key);
                Ok(accepted)
            }
            Err((rejection, planner)) => {
                self.drops.add(rejection.reason);
                let total = self.drops.get(rejection.reason);
                self.log.note(&rejection, Some(&planner), total);
                Err(rejection)
            }
        }
    }

    fn admit(
        &mut self,
        command: JointCommand,
        now_ns: i64,
        resume: Option<ResumeFrom<'_>>,
    ) -> Result<AcceptedCommand, (Rejection, String)> {
        let JointCommand {
            header,
            planner_id,
            joint_names,
            positions,
            velocities,
            valid_until_ns,
            step,
            newest_frame_stamp_ns,
        } = command;
        let fail = |r: Rejection| (r, planner_id.clone());
        let context = format!("seq {} step {step}", header.seq);
        self.check_timing(&header, valid_until_ns, now_ns, &context)
            .map_err(fail)?;
        let order = self.map_joints(&joint_names).map_err(fail)?;
        let mut q = vec![0.0; self.joint_names.len()];
        let mut qd = vec![0.0; self.joint_names.len()];
        for (i, &j) in order.iter().enumerate() {
            q[j] = positions[i];
            qd[j] = velocities[i];
        }
        if let Some(from) = resume {
            self.check_resume(&q, &from, &context).map_err(fail)?;
        }
        Ok(AcceptedCommand {
            planner_id,
            stamp_ns: header.stamp_ns,
            seq: header.seq,
            step,
            valid_until_ns,
            newest_frame_stamp_ns,
            positions: q,
            velocities: qd,
        })
    }

    /// A command must be valid now, not stamped ahead of the bridge's clock by more than
    /// allowed, and newer than the last accepted one.
    fn check_timing(
        &self,
        header: &Header,
        valid_until_ns: i64,
        now_ns: i64,
        context: &str,
    ) -> Result<(), Rejection> {
        if valid_until_ns < now_ns {
            return Err(reject(
                DropReason::Stale,
                format!(
                    "{context} expired {:.1} ms ago",
                    (now_ns - valid_until_ns) as f64 * 1e-6
                ),
            ));
        }
        if header.stamp_ns > now_ns.saturating_add(self.config.max_future_stamp_ns) {
            return Err(reject(
                DropReason::FutureStamp,
                format!(
                    "{context} stamped {:.1} ms ahead of the bridge's clock (at most {:.1} ms allowed)",
                    (header.stamp_ns - now_ns) as f64 * 1e-6,
                    self.config.max_future_stamp_ns as f64 * 1e-6
                ),
            ));
        }
        let key = (header.stamp_ns, header.seq);
        if let Some(last) = self.last_key
            && key <= last
        {
            let (reason, what) = if self.recent.contains(&key) {
                (DropReason::Duplicate, "repeats an accepted command")
            } else {
                (DropReason::OutOfOrder, "is older than the last accepted")
            };
            return Err(reject(
                reason,
                format!(
                    "{context} (stamp {}) {what} (stamp {}, seq {})",
                    key.0, last.0, last.1
                ),
            ));
        }
        Ok(())
    }

    /// Resuming from rest, each joint's target must be within one step of the measured
    /// state at its limits.
    fn check_resume(
        &self,
        q: &[f64],
        from: &ResumeFrom<'_>,
        context: &str,
    ) -> Result<(), Rejection> {
        for (j, l) in from.limits.iter().enumerate() {
            let target = q[j].clamp(l.lower, l.upper);
            let (p, v) = (from.positions[j], from.velocities[j]);
            if !reachable(p, v, target, l.acceleration, from.horizon_s, from.tolerance)
                && !within_one_step(p, target, l.velocity, from.horizon_s, from.tolerance)
            {
                return Err(reject(
                    DropReason::Unreachable,
                    format!(
                        "{context}: joint `{}` asks for {:.4} but the arm is at {:.4} ({:.3}/s): more than one {:.0} ms step at its speed limit (±{:.4}) away; start from the measured state",
                        self.joint_names[j],
                        target,
                        p,
                        v,
                        from.horizon_s * 1e3,
                        l.velocity * from.horizon_s + from.tolerance,
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Where each received name sits in the arm's order. Names are distinct (the decoder
    /// checks); the last order seen is cached, since a planner sends the same one each time.
    fn map_joints(&mut self, names: &[String]) -> Result<Vec<usize>, Rejection> {
        if let Some((cached, order)) = &self.mapping
            && cached.as_slice() == names
        {
            return Ok(order.clone());
        }
        let mut order = Vec::with_capacity(names.len());
        for name in names {
            match self.joint_names.iter().position(|n| n == name) {
                Some(j) => order.push(j),
                None => {
                    return Err(reject(
                        DropReason::UnknownJoint,
                        format!(
                            "joint `{name}` is not one of the arm's ({})",
                            self.joint_names.join(", ")
                        ),
                    ));
                }
            }
        }
        if order.len() < self.joint_names.len() {
            let missing: Vec<&str> = self
                .joint_names
                .iter()
                .enumerate()
                .filter(|(j, _)| !order.contains(j))
                .map(|(_, n)| n.as_str())
                .collect();
            return Err(reject(
                DropReason::MissingJoint,
                format!("no value for joint(s) {}", missing.join(", ")),
            ));
        }
        self.mapping = Some((names.to_vec(), order.clone()));
        Ok(order)
    }
}

#[cfg(test)]
mod tests {
    use sightline_schemas::Header;

    use super::*;

    const NOW: i64 = 1_700_000_000_000_000_000;
    const MS: i64 = 1_000_000;

    fn names() -> Vec<String> {
        (1..=3).map(|i| format!("j{i}")).collect()
    }

    fn gate() -> Gate {
        Gate::new(
            names(),
            GateConfig {
                max_future_stamp_ns: 500 * MS,
                drop_log_interval: Duration::from_secs(1),
            },
        )
    }

    fn command(stamp_ns: i64, seq: u64, q: [f64; 3]) -> JointCommand {
        JointCommand {
            header: Header::new(stamp_ns, seq, "iiwa_link_0"),
            planner_id: "planner".into(),
            joint_names: names(),
            positions: q.to_vec(),
            velocities: vec![0.0; 3],
            valid_until_ns: stamp_ns + 150 * MS,
            step: seq,
            newest_frame_stamp_ns: 0,
        }
    }

    fn check(g: &mut Gate, c: &JointCommand) -> Result<AcceptedCommand, DropReason> {
        g.check(&c.encode(), NOW, None).map_err(|r| r.reason)
    }

    #[test]
    fn a_valid_command_is_accepted_and_counted() {
        let mut g = gate();
        let a = check(&mut g, &command(NOW, 0, [0.1, 0.2, 0.3])).unwrap();
        assert_eq!(a.positions, vec![0.1, 0.2, 0.3]);
        assert_eq!(g.accepted(), 1);
        assert_eq!(g.drops().total(), 0);
    }

    #[test]
    fn malformed_buffers_are_counted_and_dropped() {
        let mut g = gate();
        let good = command(NOW, 0, [0.0; 3]).encode();
        let bad: Vec<Vec<u8>> = vec![
            vec![],
            vec![0xff; 3],
            b"not a flatbuffer at all".to_vec(),
            good[..good.len() / 2].to_vec(),
            {
                let mut b = good.clone();
                b[0] ^= 0x5a;
                b
            },
            sightline_schemas::golden::joint_state().encode(),
        ];
        for buf in &bad {
            let r = g.check(buf, NOW, None).unwrap_err();
            assert_eq!(r.reason, DropReason::Malformed, "{r}");
        }
        assert_eq!(g.drops().get(DropReason::Malformed), bad.len() as u64);
        assert_eq!(g.accepted(), 0);
    }

    #[test]
    fn nan_and_infinite_values_are_counted_as_non_finite() {
        let mut g = gate();
        for (q, v) in [
            ([f64::NAN, 0.0, 0.0], 0.0),
            ([0.0, f64::INFINITY, 0.0], 0.0),
            ([0.0, 0.0, 0.0], f64::NEG_INFINITY),
        ] {
            let mut c = command(NOW, 0, q);
            c.velocities[2] = v;
            // The typed encoder writes the NaN; the decoder refuses it.
            assert_eq!(check(&mut g, &c), Err(DropReason::NonFinite));
        }
        assert_eq!(g.drops().get(DropReason::NonFinite), 3);
    }

    #[test]
    fn stale_and_future_commands_are_dropped() {
        let mut g = gate();
        let mut c = command(NOW - 200 * MS, 0, [0.0; 3]);
        c.valid_until_ns = NOW - 1;
        assert_eq!(check(&mut g, &c), Err(DropReason::Stale));
        let c = command(NOW + 600 * MS, 1, [0.0; 3]);
        assert_eq!(check(&mut g, &c), Err(DropReason::FutureStamp));
        // Neither set the order: a command stamped now is still accepted.
        assert!(check(&mut g, &command(NOW, 2, [0.0; 3])).is_ok());
    }

    #[test]
    fn duplicates_and_out_of_order_commands_are_told_apart() {
        let mut g = gate();
        let first = command(NOW - 100 * MS, 0, [0.0; 3]);
        let second = command(NOW - 50 * MS, 1, [0.0; 3]);
        let third = command(NOW, 2, [0.0; 3]);
        assert!(check(&mut g, &first).is_ok());
        assert!(check(&mut g, &third).is_ok());
        assert_eq!(check(&mut g, &second), Err(DropReason::OutOfOrder));
        assert_eq!(check(&mut g, &third), Err(DropReason::Duplicate));
        assert_eq!(check(&mut g, &first), Err(DropReason::Duplicate));
        // Same stamp, higher seq: a tie broken by the sequence number.
        assert!(check(&mut g, &command(NOW, 3, [0.0; 3])).is_ok());
        assert_eq!(g.drops().get(DropReason::OutOfOrder), 1);
        assert_eq!(g.drops().get(DropReason::Duplicate), 2);
    }

    #[test]
    fn a_restarted_planner_with_seq_from_zero_is_accepted_by_its_stamp() {
        let mut g = gate();
        for k in 0..50 {
            assert!(
                check(
                    &mut g,
                    &command(NOW - (100 - k) * MS, 1000 + k as u64, [0.0; 3])
                )
                .is_ok()
            );
        }
        // Restart: seq 0, but later stamps.
        assert!(check(&mut g, &command(NOW, 0, [0.0; 3])).is_ok());
        assert!(check(&mut g, &command(NOW + MS, 1, [0.0; 3])).is_ok());
        assert_eq!(g.drops().total(), 0);
    }

    #[test]
    fn joints_in_any_order_are_mapped_and_unknown_or_missing_ones_dropped() {
        let mut g = gate();
        let mut c = command(NOW, 0, [0.3, 0.1, 0.2]);
        c.joint_names = vec!["j3".into(), "j1".into(), "j2".into()];
        let a = check(&mut g, &c).unwrap();
        assert_eq!(a.positions, vec![0.1, 0.2, 0.3]);
        // The cached order is used again, and a different order still maps right.
        c.header.seq = 1;
        assert_eq!(check(&mut g, &c).unwrap().positions, vec![0.1, 0.2, 0.3]);
        c.header.seq = 2;
        c.joint_names = vec!["j2".into(), "j3".into(), "j1".into()];
        assert_eq!(check(&mut g, &c).unwrap().positions, vec![0.2, 0.3, 0.1]);

        let mut unknown = command(NOW + MS, 3, [0.0; 3]);
        unknown.joint_names[1] = "elbow".into();
        assert_eq!(check(&mut g, &unknown), Err(DropReason::UnknownJoint));
        let mut missing = command(NOW + MS, 4, [0.0; 3]);
        missing.joint_names.pop();
        missing.positions.pop();
        missing.velocities.pop();
        assert_eq!(check(&mut g, &missing), Err(DropReason::MissingJoint));
    }

    #[test]
    fn leaving_a_stop_needs_a_command_from_the_measured_state() {
        let mut g = gate();
        let limits = [JointLimits {
            lower: -3.0,
            upper: 3.0,
            velocity: 2.0,
            acceleration: 10.0,
        }; 3];
        let measured = [0.5, 0.0, -0.5];
        let rest = [0.0; 3];
        let from = ResumeFrom {
            positions: &measured,
            velocities: &rest,
            limits: &limits,
            horizon_s: 0.05,
            tolerance: 0.005,
        };
        // A planner that still thinks the arm is at zero.
        let far = command(NOW, 0, [0.0, 0.0, 0.0]);
        let r = g.check(&far.encode(), NOW, Some(from)).unwrap_err();
        assert_eq!(r.reason, DropReason::Unreachable);
        assert!(r.detail.contains("j1"), "{r}");
        // One that starts from the measured state (within 12.5 mrad + 5 mrad).
        let near = command(NOW + MS, 1, [0.51, 0.0, -0.49]);
        assert!(g.check(&near.encode(), NOW, Some(from)).is_ok());
        // A planner's full step from the measured state: one period at the speed limit
        // (0.1 rad + 5 mrad) is accepted; the set point stretches it under the
        // acceleration limit. A hair more is not.
        let step = command(NOW + 2 * MS, 2, [0.6, 0.0, -0.5]);
        assert!(g.check(&step.encode(), NOW, Some(from)).is_ok());
        let beyond = command(NOW + 3 * MS, 3, [0.61, 0.0, -0.5]);
        let r = g.check(&beyond.encode(), NOW, Some(from)).unwrap_err();
        assert_eq!(r.reason, DropReason::Unreachable);
    }

    #[test]
    fn every_reason_has_a_distinct_name() {
        let mut seen = std::collections::HashSet::new();
        for r in DropReason::ALL {
            assert!(seen.insert(r.name()));
            assert_eq!(DropReason::ALL[r.index()], r);
        }
    }
}
