//! How long the bridge took to stop, told by its own stamps.
//!
//! The bridge publishes one `JointState` per 250 Hz controller tick, stamped on its wall clock
//! and numbered by tick (`header.seq`), with the count of commands it has accepted. From a
//! recording of those states and the first `Stopped` one after a fault, [`StopTiming`] finds
//! the tick that accepted the last command and times the stop from there. Neither the test
//! process's clock nor how long a `kill` or `docker network disconnect` took to return
//! enters the figure, so a loaded machine slows the figure only where it slows the bridge.

use anyhow::{Context, ensure};
use robot_bridge::BridgeConfig;
use sightline_schemas::{BridgeMode, JointState};

use crate::Received;

/// The slack on a stop beyond the watchdog and braking time: the bridge's tick loop (tokio,
/// catching up missed ticks in bursts) delayed by the scheduler on a 2-core machine that also
/// runs the planner, the cameras and the test, plus braking rounded up to whole ticks.
pub const STOP_SLACK_S: f64 = 0.15;

/// A stop as the bridge's own stamps tell it.
#[derive(Debug, Clone)]
pub struct StopTiming {
    /// The stamp of the first state that counts the last accepted command (the command was
    /// accepted in the tick that published it).
    pub accepted_ns: i64,
    /// The stamp of the state before that one: the command was accepted after it, so
    /// `stopped_ns - accepted_after_ns` bounds the stop from above.
    pub accepted_after_ns: i64,
    /// The stamp of the first `Stopped` state.
    pub stopped_ns: i64,
    /// Controller ticks from the first state counting the last command to the `Stopped` one.
    pub ticks: u64,
    /// Ticks between that state and the one before it (1 unless the recording lost states).
    pub gap_ticks: u64,
    /// The fastest each joint moved between the last accepted command and `Stopped`.
    pub peak_speeds: Vec<f64>,
}

impl StopTiming {
    /// From the recorded states and a `Stopped` state received after the fault. The bridge
    /// publishes `Stopped` every tick while it stays stopped, so the stop is timed to the
    /// first `Stopped` state of that run, not to the one the test happened to receive first
    /// after it caused the fault (it may have stopped before, if its commands had already
    /// ceased).
    pub fn of(states: &[Received<JointState>], stopped: &JointState) -> anyhow::Result<Self> {
        let mut before: Vec<&JointState> = states
            .iter()
            .map(|s| &s.message)
            .filter(|s| s.header.seq <= stopped.header.seq)
            .collect();
        before.sort_by_key(|s| s.header.seq);
        let run_start = before
            .iter()
            .rposition(|s| s.mode != BridgeMode::Stopped)
            .map_or(0, |i| i + 1);
        let stopped = before.get(run_start).copied().unwrap_or(stopped);
        let first = before
            .iter()
            .position(|s| s.commands_accepted == stopped.commands_accepted)
            .context("no recorded state counts the bridge's last accepted command")?;
        ensure!(
            first > 0,
            "the recording starts after the bridge's last accepted command"
        );
        let (prev, counted) = (before[first - 1], before[first]);
        let mut peak_speeds = vec![0.0_f64; stopped.velocities.len()];
        for s in &before[first..] {
            for (peak, v) in peak_speeds.iter_mut().zip(&s.velocities) {
                *peak = peak.max(v.abs());
            }
        }
        Ok(Self {
            accepted_ns: counted.header.stamp_ns,
            accepted_after_ns: prev.header.stamp_ns,
            stopped_ns: stopped.header.stamp_ns,
            ticks: stopped.header.seq.saturating_sub(counted.header.seq),
            gap_ticks: counted.header.seq.saturating_sub(prev.header.seq),
            peak_speeds,
        })
    }

    /// From the last accepted command to `Stopped`, by the bridge's stamps.
    pub fn took_s(&self) -> f64 {
        (self.stopped_ns - self.accepted_ns) as f64 * 1e-9
    }

    /// The longest it can have taken (from the state before the one counting the command).
    pub fn at_most_s(&self) -> f64 {
        (self.stopped_ns - self.accepted_after_ns) as f64 * 1e-9
    }

    /// Braking from the fastest speed seen, at each joint's deceleration limit.
    pub fn braking_s(&self, config: &BridgeConfig) -> f64 {
        self.peak_speeds
            .iter()
            .zip(&config.limits)
            .map(|(v, l)| v / l.acceleration)
            .fold(0.0, f64::max)
    }

    /// Prints the stop and checks it:
    ///
    /// - on the bridge's wall clock, `Stopped` comes within the watchdog + the braking time
    ///   from the fastest speed seen + [`STOP_SLACK_S`] of the last accepted command;
    /// - its tick count equals the bridge's own account in `fault_reason` ("no valid command
    ///   for A ms …; stopped within B ms") to within two ticks of rounding, plus any ticks
    ///   the recording lost around the last command.
    ///
    /// `issued_ns`: when the test issued the fault (its wall clock, which the bridge shares);
    /// `gone_ns`: when the commanding side is known to be gone (Docker's event time). Both
    /// are printed beside the stop if known, not bounded: a `docker kill` may return, and
    /// Docker may log its event, after the bridge has already stopped. Returns the line.
    pub fn check(
        &self,
        what: &str,
        stopped: &JointState,
        config: &BridgeConfig,
        issued_ns: Option<i64>,
        gone_ns: Option<i64>,
    ) -> String {
        let braking_s = self.braking_s(config);
        let bound_s = config.watchdog_timeout_s + braking_s + STOP_SLACK_S;
        let own_ms = bridge_stop_account_ms(&stopped.fault_reason);
        let tick_ms = config.tick_s * 1e3;
        let ticks_ms = self.ticks as f64 * tick_ms;
        let account = own_ms.map_or_else(
            || "none".to_owned(),
            |(silent, braking)| {
                format!(
                    "silent {silent:.0} + stopped within {braking:.0} ms; watchdog {:.0} + \
                     stopped within {braking:.0} = {:.0} ms",
                    config.watchdog_timeout_s * 1e3,
                    config.watchdog_timeout_s * 1e3 + braking
                )
            },
        );
        let mut gone = String::new();
        if let Some(i) = issued_ns {
            gone += &format!(
                "; the test issued the fault {:.0} ms after the bridge's last command",
                (i - self.accepted_ns) as f64 * 1e-6
            );
        }
        if let Some(d) = gone_ns {
            gone += &format!(
                "; Docker's event {:.0} ms after the bridge's last command",
                (d - self.accepted_ns) as f64 * 1e-6
            );
        }
        let line = format!(
            "{what}: bridge Stopped {:.0} ms after its last accepted command (at most {:.0} ms; \
             {} ticks = {ticks_ms:.0} ms; the bridge's own account: {account}; bound {:.0} ms \
             = watchdog {:.0} + braking {:.0} + slack {:.0}){gone} ({})",
            self.took_s() * 1e3,
            self.at_most_s() * 1e3,
            self.ticks,
            bound_s * 1e3,
            config.watchdog_timeout_s * 1e3,
            braking_s * 1e3,
            STOP_SLACK_S * 1e3,
            stopped.fault_reason
        );
        eprintln!("{line}");
        assert!(
            self.at_most_s() <= bound_s,
            "{what}: Stopped {:.3} s after the last accepted command; bound {bound_s:.3} s",
            self.at_most_s()
        );
        let (silent_ms, braking_ms) = own_ms.unwrap_or_else(|| {
            panic!(
                "{what}: the bridge stopped for another reason: {}",
                stopped.fault_reason
            )
        });
        // Both count the same controller ticks; they differ by the rounding of each figure to
        // whole milliseconds and of braking to whole ticks, and by the ticks around the last
        // command if the recording lost any.
        let tolerance_ms = (2 + self.gap_ticks) as f64 * tick_ms;
        assert!(
            (ticks_ms - (silent_ms + braking_ms)).abs() <= tolerance_ms,
            "{what}: {ticks_ms:.0} ms of ticks from the last command to Stopped, but the \
             bridge says {silent_ms:.0} + {braking_ms:.0} ms"
        );
        line
    }
}

/// Asserts that no joint moved faster than its speed limit between consecutive states, on
/// the bridge's controller time: the ticks between them (`header.seq`) times the tick period.
/// The wall stamps are taken when a state is published, and the tick loop catches up missed
/// ticks in a burst, so a few ticks' motion can carry stamps a millisecond apart; an observer
/// that misses states only widens a pair. 2% and 1 mrad of slack for rounding. The reported
/// velocities must stay within the limits too. Pairs across a restart of the bridge (its
/// numbering starts again) are skipped.
pub fn assert_no_jump(what: &str, states: &[Received<JointState>], config: &BridgeConfig) {
    for pair in states.windows(2) {
        let (a, b) = (&pair[0].message, &pair[1].message);
        if b.header.seq <= a.header.seq {
            continue;
        }
        let dt_s = (b.header.seq - a.header.seq) as f64 * config.tick_s;
        for (joint, ((qa, qb), limit)) in a
            .positions
            .iter()
            .zip(&b.positions)
            .zip(&config.limits)
            .enumerate()
        {
            let step = (qb - qa).abs();
            assert!(
                step <= 1.02 * limit.velocity * dt_s + 1e-3,
                "{what}: joint {joint} moved {step:.4} rad in {} ticks ({:.0} ms; limit {:.2} rad/s); stamps {:.1} ms apart",
                b.header.seq - a.header.seq,
                dt_s * 1e3,
                limit.velocity,
                (b.header.stamp_ns - a.header.stamp_ns) as f64 * 1e-6
            );
        }
        for (joint, (v, limit)) in b.velocities.iter().zip(&config.limits).enumerate() {
            assert!(
                v.abs() <= limit.velocity * 1.001,
                "{what}: joint {joint} reported {v:.3} rad/s, over its limit {:.2}",
                limit.velocity
            );
        }
    }
}

/// The bridge's limits under its embedded default settings (the shipped iiwa), as the
/// system tests start it.
pub fn default_bridge_config() -> BridgeConfig {
    let settings = robot_bridge::Settings::defaults().expect("the embedded settings");
    bridge_config(&settings, "defaults").expect("the embedded settings' config")
}

/// The bridge's limits under the settings file at `path` (a deployment's `bridge.toml`).
pub fn bridge_config_from_file(path: &std::path::Path) -> anyhow::Result<BridgeConfig> {
    let settings = robot_bridge::Settings::from_file(path)?;
    bridge_config(&settings, &path.display().to_string())
}

/// The limits the bridge derives from `settings` and the robot model they name.
fn bridge_config(settings: &robot_bridge::Settings, origin: &str) -> anyhow::Result<BridgeConfig> {
    let model = robot_bridge::bridge::load_model(settings, origin)?;
    Ok(BridgeConfig::from_settings(settings, &model, origin)?)
}

/// "watchdog: no valid command for A ms (last seq N); stopped within B ms" → (A, B).
pub fn bridge_stop_account_ms(reason: &str) -> Option<(f64, f64)> {
    let number_after = |pattern: &str| -> Option<f64> {
        let rest = &reason[reason.find(pattern)? + pattern.len()..];
        rest.split_whitespace().next()?.parse().ok()
    };
    Some((
        number_after("no valid command for ")?,
        number_after("stopped within ")?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sightline_schemas::Header;
    use std::time::Instant;

    fn state(seq: u64, accepted: u64, speed: f64, mode: BridgeMode) -> Received<JointState> {
        Received {
            at: Instant::now(),
            message: JointState {
                header: Header::new(1_000_000_000 + seq as i64 * 4_000_000, seq, "base"),
                robot_id: "arm".into(),
                joint_names: vec!["a".into()],
                positions: vec![0.0],
                velocities: vec![speed],
                mode,
                fault_reason: String::new(),
                last_command_seq: accepted.saturating_sub(1),
                commands_accepted: accepted,
                commands_dropped: 0,
            },
        }
    }

    #[test]
    fn a_stop_is_timed_from_the_tick_that_counted_the_last_command() {
        // Commands accepted up to tick 10, silence, Stopped at tick 60 (200 ms later).
        let mut states: Vec<_> = (0..=60)
            .map(|t| state(t, t.min(10), 1.0, BridgeMode::Running))
            .collect();
        states[60].message.mode = BridgeMode::Stopped;
        states[60].message.fault_reason =
            "watchdog: no valid command for 104 ms (last seq 9); stopped within 96 ms".into();
        let stop = StopTiming::of(&states, &states[60].message).unwrap();
        assert_eq!(stop.ticks, 50);
        assert_eq!(stop.gap_ticks, 1);
        assert!((stop.took_s() - 0.2).abs() < 1e-9);
        assert!((stop.at_most_s() - 0.204).abs() < 1e-9);
        assert_eq!(stop.peak_speeds, vec![1.0]);
        assert_eq!(
            bridge_stop_account_ms(&states[60].message.fault_reason),
            Some((104.0, 96.0))
        );
    }

    #[test]
    fn a_stop_is_timed_to_the_first_stopped_state_of_its_run() {
        // Stopped from tick 60 on; the test happened to look from tick 75.
        let mut states: Vec<_> = (0..=80)
            .map(|t| state(t, t.min(10), 1.0, BridgeMode::Running))
            .collect();
        for s in &mut states[60..] {
            s.message.mode = BridgeMode::Stopped;
        }
        let stop = StopTiming::of(&states, &states[75].message).unwrap();
        assert_eq!(stop.ticks, 50);
        assert_eq!(stop.stopped_ns, states[60].message.header.stamp_ns);
    }

    #[test]
    fn a_recording_that_starts_after_the_last_command_is_an_error() {
        let states: Vec<_> = (5..=9)
            .map(|t| state(t, 3, 0.0, BridgeMode::Stopped))
            .collect();
        assert!(StopTiming::of(&states, &states[4].message).is_err());
        assert_eq!(bridge_stop_account_ms("operator stop"), None);
    }
}
