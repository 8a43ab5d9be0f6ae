//! The bridge's core on the shipped iiwa with the simulated backend, in simulated time: the
//! watchdog, the controlled stop, resuming from the measured state, a restarted planner,
//! shutdown, a backend fault, and the limits held at every tick throughout.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use robot_bridge::bridge::{load_model, simulated_backend};
use robot_bridge::{Bridge, BridgeConfig, DropReason, Settings, SimulatedBackend};
use sightline_schemas::{BridgeMode, Header, JointCommand, WireMessage};

const T0_NS: i64 = 1_700_000_000_000_000_000;

struct Rig {
    bridge: Bridge<SimulatedBackend>,
    /// Wall clock of the simulated world (ns), advanced with the ticks.
    now_ns: i64,
    seq: u64,
    planner: String,
    /// (positions, velocities) after every tick, for the limit checks.
    trace: Vec<(Vec<f64>, Vec<f64>)>,
    modes: Vec<BridgeMode>,
}

impl Rig {
    fn new(settings_text: &str) -> Self {
        let settings = Settings::from_toml_str(settings_text, "test").expect("test settings");
        let model = load_model(&settings, "test").expect("the shipped iiwa");
        let config = BridgeConfig::from_settings(&settings, &model, "test").expect("a config");
        let backend = simulated_backend(&model, &settings.simulated.initial_joints_rad)
            .expect("a simulated arm");
        let bridge = Bridge::new(config, backend).expect("a bridge");
        Self {
            bridge,
            now_ns: T0_NS,
            seq: 0,
            planner: "planner".into(),
            trace: Vec::new(),
            modes: Vec::new(),
        }
    }

    fn tick_ns(&self) -> i64 {
        (self.bridge.config().tick_s * 1e9).round() as i64
    }

    fn tick(&mut self) {
        self.bridge.tick();
        self.now_ns += self.tick_ns();
        let m = self.bridge.measured();
        self.trace.push((m.positions.clone(), m.velocities.clone()));
        self.modes.push(self.bridge.mode());
    }

    fn ticks(&mut self, n: usize) {
        for _ in 0..n {
            self.tick();
        }
    }

    fn command(&mut self, positions: Vec<f64>, velocities: Vec<f64>) -> JointCommand {
        let c = JointCommand {
            header: Header::new(self.now_ns, self.seq, "iiwa_link_0"),
            planner_id: self.planner.clone(),
            joint_names: self.bridge.config().joint_names.clone(),
            positions,
            velocities,
            valid_until_ns: self.now_ns + 150_000_000,
            step: self.seq,
            newest_frame_stamp_ns: 0,
        };
        self.seq += 1;
        c
    }

    fn send(&mut self, c: &JointCommand) -> Result<(), DropReason> {
        self.bridge
            .on_command(&c.encode(), self.now_ns)
            .map_err(|r| r.reason)
    }

    /// Streams a smooth motion from the measured state for `duration_s`, 20 Hz, like the
    /// command-streamer fault actor. Returns the start positions.
    fn stream(&mut self, duration_s: f64, amplitude: f64) -> Vec<f64> {
        let q0 = self.bridge.measured().positions.clone();
        let period = self.bridge.config().command_period_s;
        let ticks_per_command = (period / self.bridge.config().tick_s).round() as usize;
        let omega = 2.0 * std::f64::consts::PI / 1.5;
        let n = (duration_s / period).round() as usize;
        for k in 0..n {
            let t = (k + 1) as f64 * period;
            let (q, v): (Vec<f64>, Vec<f64>) = q0
                .iter()
                .enumerate()
                .map(|(j, q)| {
                    let a = if j % 2 == 0 { amplitude } else { -amplitude } / 2.0;
                    (
                        q + a * (1.0 - (omega * t).cos()),
                        a * omega * (omega * t).sin(),
                    )
                })
                .unzip();
            let c = self.command(q, v);
            assert_eq!(self.send(&c), Ok(()), "streamed command {k} refused");
            self.ticks(ticks_per_command);
        }
        q0
    }

    /// Every tick within the bridge's limits: position, velocity, acceleration.
    fn assert_limits_held(&self) {
        let c = self.bridge.config();
        let dt = c.tick_s;
        for (k, pair) in self.trace.windows(2).enumerate() {
            let ((q0, v0), (q1, v1)) = (&pair[0], &pair[1]);
            for (j, l) in c.limits.iter().enumerate() {
                assert!(
                    q1[j] >= l.lower - 1e-12 && q1[j] <= l.upper + 1e-12,
                    "tick {k} joint {j} at {}",
                    q1[j]
                );
                assert!(
                    v1[j].abs() <= l.velocity * (1.0 + 1e-9),
                    "tick {k} joint {j} at {} rad/s",
                    v1[j]
                );
                let a = (v1[j] - v0[j]).abs() / dt;
                assert!(
                    a <= l.acceleration * (1.0 + 1e-6),
                    "tick {k} joint {j} at {a} rad/s²"
                );
                let dq = (q1[j] - q0[j]).abs() / dt;
                assert!(
                    dq <= l.velocity * (1.0 + 1e-9),
                    "tick {k} joint {j} moved at {dq} rad/s"
                );
            }
        }
    }
}

#[test]
fn the_bridge_comes_up_stopped_and_holds_still_without_commands() {
    let mut rig = Rig::new("");
    assert_eq!(rig.bridge.mode(), BridgeMode::Stopped);
    assert!(
        rig.bridge.reason().contains("measured state"),
        "{}",
        rig.bridge.reason()
    );
    let q0 = rig.bridge.measured().positions.clone();
    rig.ticks(500);
    assert_eq!(rig.bridge.measured().positions, q0);
    assert!(rig.modes.iter().all(|m| *m == BridgeMode::Stopped));
}

#[test]
fn leaving_stopped_needs_a_command_from_the_measured_state() {
    let mut rig = Rig::new("");
    let q0 = rig.bridge.measured().positions.clone();
    // A planner that believes the arm is at zero.
    let far = rig.command(vec![0.0; 7], vec![0.0; 7]);
    assert_eq!(rig.send(&far), Err(DropReason::Unreachable));
    rig.ticks(10);
    assert_eq!(rig.bridge.mode(), BridgeMode::Stopped);
    assert_eq!(rig.bridge.measured().positions, q0);
    let mut near = q0.clone();
    near[0] += 0.01;
    let c = rig.command(near, vec![0.0; 7]);
    assert_eq!(rig.send(&c), Ok(()));
    rig.tick();
    assert_eq!(rig.bridge.mode(), BridgeMode::Running);
    assert_eq!(rig.bridge.gate().drops().get(DropReason::Unreachable), 1);
}

#[test]
fn silence_brings_the_arm_to_a_controlled_stop_within_watchdog_and_braking_time() {
    let mut rig = Rig::new("");
    rig.stream(1.0, 0.6);
    assert_eq!(rig.bridge.mode(), BridgeMode::Running);
    let speed = rig
        .bridge
        .measured()
        .velocities
        .iter()
        .fold(0.0_f64, |m, v| m.max(v.abs()));
    assert!(speed > 0.3, "the arm should be moving, at {speed} rad/s");
    let stop_s = rig
        .bridge
        .setpoint()
        .stopping_time_s(&rig.bridge.config().limits);
    let watchdog_s = rig.bridge.config().watchdog_timeout_s;
    let start = rig.trace.len();
    // The planner goes silent. The last command was accepted one command period ago.
    let mut stopped_after = None;
    for k in 0..500 {
        rig.tick();
        if rig.bridge.mode() == BridgeMode::Stopped {
            stopped_after = Some((k + 1) as f64 * rig.bridge.config().tick_s);
            break;
        }
    }
    let stopped_after = stopped_after.expect("the bridge never reached Stopped");
    // Within the watchdog's timeout, plus the time to brake from the speed at the silence's
    // start (the arm keeps following the last command until the watchdog fires), plus a tick.
    let bound = watchdog_s + stop_s + 0.1 * stop_s + 2.0 * rig.bridge.config().tick_s;
    assert!(
        stopped_after <= bound,
        "stopped after {stopped_after} s, bound {bound} s"
    );
    assert!(rig.modes[start..].contains(&BridgeMode::Stopping));
    assert!(
        rig.bridge.reason().contains("watchdog"),
        "{}",
        rig.bridge.reason()
    );
    assert!(rig.bridge.measured().velocities.iter().all(|v| *v == 0.0));
    rig.assert_limits_held();
}

#[test]
fn a_restarted_planner_resumes_without_a_jump() {
    let mut rig = Rig::new("");
    rig.stream(0.8, 0.5);
    // The planner restarts at once: same id, seq from 0, later stamps, from the measured state.
    rig.seq = 0;
    rig.stream(0.8, 0.5);
    assert_eq!(rig.bridge.gate().drops().total(), 0);
    assert_eq!(rig.bridge.mode(), BridgeMode::Running);
    // And once more after a pause long enough for the watchdog to stop the arm.
    rig.ticks(150);
    assert_eq!(rig.bridge.mode(), BridgeMode::Stopped);
    rig.seq = 0;
    rig.stream(0.8, 0.5);
    assert_eq!(rig.bridge.gate().drops().total(), 0);
    rig.assert_limits_held();
}

#[test]
fn wild_commands_are_clamped_to_every_limit() {
    let mut rig = Rig::new("");
    let q0 = rig.bridge.measured().positions.clone();
    let c = rig.command(q0, vec![0.0; 7]);
    assert_eq!(rig.send(&c), Ok(()));
    rig.tick();
    // Far beyond the position limits, alternating, with absurd velocities.
    for k in 0..60 {
        let sign = if k % 8 < 4 { 1.0 } else { -1.0 };
        let c = rig.command(vec![sign * 10.0; 7], vec![-sign * 50.0; 7]);
        assert_eq!(rig.send(&c), Ok(()));
        rig.ticks(12);
    }
    rig.assert_limits_held();
}

#[test]
fn a_shutdown_stops_the_arm_under_control_and_refuses_what_comes_after() {
    let mut rig = Rig::new("");
    rig.stream(1.0, 0.6);
    rig.bridge.begin_shutdown();
    assert_eq!(rig.bridge.mode(), BridgeMode::Stopping);
    let q = rig.bridge.measured().positions.clone();
    let c = rig.command(q, vec![0.0; 7]);
    assert_eq!(rig.send(&c), Err(DropReason::ShuttingDown));
    for _ in 0..200 {
        if rig.bridge.is_done() {
            break;
        }
        rig.tick();
    }
    assert!(rig.bridge.is_done());
    assert_eq!(rig.bridge.mode(), BridgeMode::Stopped);
    assert!(
        rig.bridge.reason().contains("shut down"),
        "{}",
        rig.bridge.reason()
    );
    rig.assert_limits_held();
}

#[test]
fn a_burst_is_latest_wins() {
    let mut rig = Rig::new("");
    let q0 = rig.bridge.measured().positions.clone();
    for k in 0..1000 {
        let mut q = q0.clone();
        q[0] += 0.00001 * k as f64;
        let c = rig.command(q, vec![0.0; 7]);
        rig.now_ns += 1000; // 1 µs apart
        assert_eq!(rig.send(&c), Ok(()));
    }
    let c = rig.bridge.counters();
    assert_eq!(c.accepted, 1000);
    assert_eq!(c.superseded, 999);
    // The planner then holds the burst's last target: the arm goes there, not to any
    // earlier one.
    let mut last = q0.clone();
    last[0] += 0.00999;
    for _ in 0..20 {
        let c = rig.command(last.clone(), vec![0.0; 7]);
        assert_eq!(rig.send(&c), Ok(()));
        rig.ticks(12);
    }
    let moved = rig.bridge.measured().positions[0] - q0[0];
    assert!((moved - 0.00999).abs() < 1e-6, "moved {moved}");
    rig.assert_limits_held();
}

#[test]
fn the_published_state_carries_mode_reason_and_counters() {
    let mut rig = Rig::new("");
    rig.send(&JointCommand::default_for_test()).ok();
    let _ = rig.bridge.on_command(b"garbage", rig.now_ns);
    rig.tick();
    let state = rig.bridge.state_message(rig.now_ns);
    let decoded = sightline_schemas::JointState::decode(&state.encode()).unwrap();
    assert_eq!(decoded.mode, BridgeMode::Stopped);
    assert_eq!(decoded.robot_id, "iiwa");
    assert_eq!(decoded.joint_names.len(), 7);
    assert_eq!(decoded.commands_dropped, 2);
    assert!(!decoded.fault_reason.is_empty());
}

trait DefaultForTest {
    fn default_for_test() -> Self;
}

impl DefaultForTest for JointCommand {
    /// A command for joints the arm does not have.
    fn default_for_test() -> Self {
        JointCommand {
            header: Header::new(T0_NS, 0, "x"),
            planner_id: "p".into(),
            joint_names: vec!["shoulder".into()],
            positions: vec![0.0],
            velocities: vec![0.0],
            valid_until_ns: T0_NS + 1_000_000_000,
            step: 0,
            newest_frame_stamp_ns: 0,
        }
    }
}

/// The simulated arm behind a switch that makes its state stop coming (as a ROS 2
/// controller's `/joint_states` can), recording every set point written.
struct Flaky {
    inner: SimulatedBackend,
    failing: Arc<AtomicBool>,
    written: Vec<(Vec<f64>, Vec<f64>)>,
}

impl robot_bridge::Backend for Flaky {
    fn name(&self) -> &'static str {
        "flaky"
    }

    fn joint_names(&self) -> &[String] {
        self.inner.joint_names()
    }

    fn write(
        &mut self,
        setpoint: &robot_bridge::SetPoint,
        dt_s: f64,
    ) -> Result<(), robot_bridge::BackendError> {
        self.written
            .push((setpoint.positions.clone(), setpoint.velocities.clone()));
        self.inner.write(setpoint, dt_s)
    }

    fn read(
        &mut self,
        state: &mut robot_bridge::MeasuredState,
    ) -> Result<(), robot_bridge::BackendError> {
        if self.failing.load(Ordering::Relaxed) {
            return Err(robot_bridge::BackendError::Controller {
                backend: "flaky",
                message: "no state".into(),
            });
        }
        self.inner.read(state)
    }
}

#[test]
fn a_backend_fault_brakes_under_control_streams_the_stop_and_holds() {
    let settings = Settings::defaults().unwrap();
    let model = load_model(&settings, "test").unwrap();
    let config = BridgeConfig::from_settings(&settings, &model, "test").unwrap();
    let inner = simulated_backend(&model, &settings.simulated.initial_joints_rad).unwrap();
    let failing = Arc::new(AtomicBool::new(false));
    let backend = Flaky {
        inner,
        failing: Arc::clone(&failing),
        written: Vec::new(),
    };
    let mut bridge = Bridge::new(config.clone(), backend).unwrap();
    // Move joint 1 along a ramp the gate accepts from rest.
    let q0 = bridge.measured().positions.clone();
    let mut now_ns = T0_NS;
    let ticks_per_command = (config.command_period_s / config.tick_s).round() as usize;
    for k in 0..20u64 {
        let t = (k + 1) as f64 * config.command_period_s;
        let mut q = q0.clone();
        let mut v = vec![0.0; 7];
        q[0] += 0.4 * (1.0 - (2.0 * t).cos());
        v[0] = 0.8 * (2.0 * t).sin();
        let c = JointCommand {
            header: Header::new(now_ns, k, "iiwa_link_0"),
            planner_id: "p".into(),
            joint_names: config.joint_names.clone(),
            positions: q,
            velocities: v,
            valid_until_ns: now_ns + 150_000_000,
            step: k,
            newest_frame_stamp_ns: 0,
        };
        bridge.on_command(&c.encode(), now_ns).unwrap();
        for _ in 0..ticks_per_command {
            bridge.tick();
            now_ns += (config.tick_s * 1e9) as i64;
        }
    }
    let speed = bridge.setpoint().velocities[0].abs();
    assert!(speed > 0.3, "moving at {speed} rad/s");
    let stop_s = bridge.setpoint().stopping_time_s(&config.limits);
    // The state stops coming: Fault at the next tick, counted, and the stop begins.
    failing.store(true, Ordering::Relaxed);
    bridge.tick();
    assert_eq!(bridge.mode(), BridgeMode::Fault);
    assert!(
        bridge.reason().contains("stopping within"),
        "{}",
        bridge.reason()
    );
    assert_eq!(bridge.counters().faults, 1);
    let fault_at = bridge.backend().written.len();
    let mut braking_ticks = 0;
    while bridge.setpoint().velocities.iter().any(|v| *v != 0.0) {
        bridge.tick();
        braking_ticks += 1;
        assert!(braking_ticks < 1000, "never came to rest");
    }
    assert!(
        braking_ticks as f64 * config.tick_s <= stop_s + 2.0 * config.tick_s,
        "{braking_ticks} ticks for a {stop_s} s stop"
    );
    assert!(
        bridge.reason().contains("stopped within"),
        "{}",
        bridge.reason()
    );
    for _ in 0..10 {
        bridge.tick();
    }
    // Every braking set point went to the backend, each within the deceleration limit of
    // the last, ending in holds at one position with zero velocity.
    let written = &bridge.backend().written;
    for pair in written[fault_at - 1..].windows(2) {
        for (j, l) in config.limits.iter().enumerate() {
            let dv = (pair[1].1[j] - pair[0].1[j]).abs();
            assert!(dv <= l.acceleration * config.tick_s * (1.0 + 1e-9), "{dv}");
        }
    }
    let holds = &written[written.len() - 10..];
    assert!(
        holds
            .iter()
            .all(|(q, v)| q == &holds[0].0 && v.iter().all(|v| *v == 0.0))
    );
    // Still one fault, commands refused, and done once shut down.
    assert_eq!(bridge.counters().faults, 1);
    let q = bridge.measured().positions.clone();
    let c = JointCommand {
        header: Header::new(now_ns, 100, "iiwa_link_0"),
        planner_id: "p".into(),
        joint_names: config.joint_names.clone(),
        positions: q,
        velocities: vec![0.0; 7],
        valid_until_ns: now_ns + 150_000_000,
        step: 100,
        newest_frame_stamp_ns: 0,
    };
    assert_eq!(
        bridge.on_command(&c.encode(), now_ns).unwrap_err().reason,
        DropReason::Faulted
    );
    assert!(!bridge.is_done());
    bridge.begin_shutdown();
    assert!(bridge.is_done());
}
