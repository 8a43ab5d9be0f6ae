//! System tests of the robot bridge: the real `robot-bridge` binary over Zenoh on loopback
//! (dynamic ports, multicast off, a timeout on every wait), driven by the test's own session
//! and by the `command-streamer` fault actor.
//!
//! Every test checks the whole published `JointState` stream against the bridge's limits:
//! positions inside the limits, and between consecutive states (by header `seq`, one per
//! controller tick) speeds and accelerations within the velocity and acceleration limits.

use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, ensure};
use robot_bridge::BridgeConfig;
use sightline_schemas::{BridgeMode, Header, JointCommand, JointState, Keys, WireMessage};
use sightline_system_tests::stop::default_bridge_config as bridge_config;
use sightline_system_tests::{Hub, Received, Recorder, Service, StopTiming, WAIT, unique_prefix};
use sightline_transport::{command_publisher, now_ns};

const ROBOT: &str = "iiwa";
const MS: i64 = 1_000_000;

struct Rig {
    hub: Hub,
    prefix: String,
    bridge: Service,
    states: Recorder<JointState>,
}

impl Rig {
    async fn start(test: &str, extra: &[&str]) -> anyhow::Result<Self> {
        let hub = Hub::start().await?;
        let prefix = unique_prefix(test);
        let keys = Keys::new(&prefix)?;
        let states = Recorder::start(hub.session(), keys.robot_state(ROBOT)?).await?;
        let mut args = vec![
            "-e",
            hub.endpoint(),
            "--prefix",
            &prefix,
            "--robot-id",
            ROBOT,
        ];
        args.extend_from_slice(extra);
        let bridge = Service::spawn("robot-bridge", &args)?;
        bridge.wait_for_stdout("ready", WAIT)?;
        states
            .wait_for("the bridge's first state", WAIT, None, |_| true)
            .await
            .with_context(|| bridge.stderr_tail(20))?;
        Ok(Self {
            hub,
            prefix,
            bridge,
            states,
        })
    }

    fn streamer(&self, planner_id: &str, amplitude_rad: f64) -> anyhow::Result<Service> {
        let amplitude = amplitude_rad.to_string();
        let s = Service::spawn(
            "command-streamer",
            &[
                "-m",
                "client",
                "-e",
                self.hub.endpoint(),
                "--prefix",
                &self.prefix,
                "--robot-id",
                ROBOT,
                "--planner-id",
                planner_id,
                "--amplitude-rad",
                &amplitude,
                "--period-s",
                "1.5",
            ],
        )?;
        s.wait_for_stdout("streaming", WAIT)?;
        Ok(s)
    }

    /// Starts a streamer and waits until the bridge runs and, `after` that, the arm moves
    /// faster than `speed` (rad/s).
    async fn start_moving(
        &self,
        planner_id: &str,
        amplitude_rad: f64,
        after: Duration,
        speed: f64,
    ) -> anyhow::Result<Service> {
        let planner = self.streamer(planner_id, amplitude_rad)?;
        // `after` is a settling delay before looking for speed, not a bound; every wait here
        // is bounded by WAIT (15 s) and fails with the bridge's stderr.
        let running = self.wait_mode(BridgeMode::Running, None).await?;
        self.states
            .wait_for("the arm at speed", WAIT, Some(running.at + after), |s| {
                max_speed(s) > speed
            })
            .await?;
        Ok(planner)
    }

    fn latest(&self) -> anyhow::Result<JointState> {
        self.states
            .latest()
            .map(|r| r.message)
            .ok_or_else(|| anyhow!("no state yet"))
    }

    async fn wait_mode(
        &self,
        mode: BridgeMode,
        since: Option<Instant>,
    ) -> anyhow::Result<Received<JointState>> {
        self.states
            .wait_for(&format!("mode {mode}"), WAIT, since, |s| s.mode == mode)
            .await
            .with_context(|| self.bridge.stderr_tail(20))
    }

    /// The first state that counts at least `n` dropped commands: the bridge has handled
    /// every command sent before the `n`th refused one (within [`WAIT`]).
    async fn wait_dropped(&self, n: u64) -> anyhow::Result<JointState> {
        self.states
            .wait_for(&format!("{n} commands dropped"), WAIT, None, |s| {
                s.commands_dropped >= n
            })
            .await
            .map(|r| r.message)
            .with_context(|| self.bridge.stderr_tail(20))
    }

    /// SIGTERM, exit status 0, and the counters line it prints.
    fn terminate(&mut self) -> anyhow::Result<serde_json::Value> {
        self.bridge.terminate()?;
        let status = self.bridge.wait_exit(WAIT)?;
        ensure!(
            status.code() == Some(0),
            "bridge exited with {status}: {}",
            self.bridge.stderr_tail(20)
        );
        let line = self
            .bridge
            .stdout()
            .into_iter()
            .find_map(|l| l.strip_prefix("counters ").map(str::to_owned))
            .ok_or_else(|| anyhow!("no counters line; stdout: {:?}", self.bridge.stdout()))?;
        Ok(serde_json::from_str(&line)?)
    }
}

/// Checks the recorded stream against the limits; returns the largest per-tick speed and
/// acceleration seen, as fractions of their limits.
fn assert_limits_held(states: &[Received<JointState>], config: &BridgeConfig) -> (f64, f64) {
    let dt = config.tick_s;
    let (mut worst_v, mut worst_a) = (0.0_f64, 0.0_f64);
    for s in states {
        for (j, l) in config.limits.iter().enumerate() {
            let q = s.message.positions[j];
            assert!(
                q >= l.lower - 1e-9 && q <= l.upper + 1e-9,
                "state seq {}: joint {j} at {q} outside [{}, {}]",
                s.message.header.seq,
                l.lower,
                l.upper
            );
        }
    }
    for pair in states.windows(2) {
        let (a, b) = (&pair[0].message, &pair[1].message);
        let ticks = b.header.seq.saturating_sub(a.header.seq);
        if ticks == 0 {
            continue;
        }
        let span = ticks as f64 * dt;
        for (j, l) in config.limits.iter().enumerate() {
            let speed = (b.positions[j] - a.positions[j]).abs() / span;
            let accel = (b.velocities[j] - a.velocities[j]).abs() / span;
            assert!(
                speed <= l.velocity * (1.0 + 1e-6) + 1e-9,
                "seq {}→{}: joint {j} moved at {speed} rad/s (limit {})",
                a.header.seq,
                b.header.seq,
                l.velocity
            );
            assert!(
                accel <= l.acceleration * (1.0 + 1e-6) + 1e-9,
                "seq {}→{}: joint {j} accelerated at {accel} rad/s² (limit {})",
                a.header.seq,
                b.header.seq,
                l.acceleration
            );
            worst_v = worst_v.max(speed / l.velocity);
            worst_a = worst_a.max(accel / l.acceleration);
        }
    }
    (worst_v, worst_a)
}

fn max_speed(s: &JointState) -> f64 {
    s.velocities.iter().fold(0.0, |m, v| m.max(v.abs()))
}

fn command_from(state: &JointState, positions: Vec<f64>, stamp_ns: i64, seq: u64) -> JointCommand {
    JointCommand {
        header: Header::new(stamp_ns, seq, "iiwa_link_0"),
        planner_id: "test".into(),
        joint_names: state.joint_names.clone(),
        velocities: vec![0.0; positions.len()],
        positions,
        valid_until_ns: stamp_ns + 150 * MS,
        step: seq,
        newest_frame_stamp_ns: 0,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killing_the_commanding_process_stops_the_arm_within_watchdog_and_braking_time()
-> anyhow::Result<()> {
    let config = bridge_config();
    let rig = Rig::start("kill", &[]).await?;
    // Let it move for a while, then kill the planner while the arm is at speed.
    let mut planner = rig
        .start_moving("planner", 0.6, Duration::from_millis(500), 0.4)
        .await?;
    let killed_ns = now_ns();
    planner.kill()?;
    let killed_at = Instant::now();
    let at_kill = rig.latest()?;
    ensure!(
        at_kill.mode == BridgeMode::Running,
        "not running at the kill: {:?}",
        at_kill.mode
    );
    let stopping = rig.wait_mode(BridgeMode::Stopping, Some(killed_at)).await?;
    let stopped = rig.wait_mode(BridgeMode::Stopped, Some(killed_at)).await?;
    // Timed on the bridge's own stamps from its last accepted command, bounded by the
    // watchdog + braking from the fastest speed seen + slack (StopTiming::check).
    let stop = StopTiming::of(&rig.states.snapshot(), &stopped.message)?;
    stop.check(
        "planner killed",
        &stopped.message,
        &config,
        Some(killed_ns),
        None,
    );
    assert!(
        stopping.message.fault_reason.contains("watchdog"),
        "{}",
        stopping.message.fault_reason
    );
    assert!(
        stopped.message.fault_reason.contains("watchdog"),
        "{}",
        stopped.message.fault_reason
    );
    assert_eq!(max_speed(&stopped.message), 0.0);
    // It stays stopped: a 300 ms window of states to judge (75 ticks), not a bound.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let later = rig.latest()?;
    assert_eq!(later.mode, BridgeMode::Stopped);
    assert_eq!(later.positions, stopped.message.positions);
    let (v, a) = assert_limits_held(&rig.states.snapshot(), &config);
    eprintln!("peak speed {v:.2} and acceleration {a:.2} of the limits");
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_nan_out_of_order_stale_unknown_and_burst_commands_are_counted_and_dropped()
-> anyhow::Result<()> {
    let config = bridge_config();
    // A long watchdog, so that the arm keeps Running between the test's hand-sent commands.
    let settings = std::env::temp_dir().join(format!("bridge-faults-{}.toml", std::process::id()));
    std::fs::write(&settings, "[watchdog]\ntimeout_s = 2.0\n")?;
    let mut rig = Rig::start(
        "faults",
        &["--settings", settings.to_str().unwrap_or_default()],
    )
    .await?;
    let keys = Keys::new(&rig.prefix)?;
    let publisher = command_publisher(rig.hub.session(), keys.robot_command(ROBOT)?).await?;
    let state = rig.latest()?;
    assert_eq!(state.mode, BridgeMode::Stopped);
    let q0 = state.positions.clone();
    let mut seq = 0;
    let mut next = |q: Vec<f64>| {
        seq += 1;
        command_from(&state, q, now_ns(), seq)
    };
    let send = |bytes: Vec<u8>| {
        let p = &publisher;
        async move {
            p.put(bytes).await.map_err(|e| anyhow!("{e}"))?;
            // Paced, so that no buffer is lost to congestion before the bridge counts it.
            tokio::time::sleep(Duration::from_millis(3)).await;
            anyhow::Ok(())
        }
    };

    // While Stopped: garbage of every shape.
    let good = next(q0.clone()).encode();
    let malformed: Vec<Vec<u8>> = vec![
        vec![],
        vec![0; 3],
        b"definitely not a flatbuffer".to_vec(),
        good[..good.len() / 2].to_vec(),
        good[4..].to_vec(),
        state.encode(),
        vec![0xff; 4096],
        vec![0xab; 70_000],
    ];
    for b in &malformed {
        send(b.clone()).await?;
    }
    let mut non_finite = 0;
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for field in 0..2 {
            let mut c = next(q0.clone());
            if field == 0 {
                c.positions[3] = bad;
            } else {
                c.velocities[5] = bad;
            }
            // The typed encoder writes the NaN as it is; the bridge's decoder refuses it.
            send(c.encode()).await?;
            non_finite += 1;
        }
    }
    let mut unknown = next(q0.clone());
    unknown.joint_names[2] = "elbow".into();
    send(unknown.encode()).await?;
    let mut missing = next(q0.clone());
    missing.joint_names.pop();
    missing.positions.pop();
    missing.velocities.pop();
    send(missing.encode()).await?;
    let mut stale = next(q0.clone());
    stale.header.stamp_ns -= 500 * MS;
    stale.valid_until_ns = stale.header.stamp_ns + 150 * MS;
    send(stale.encode()).await?;
    let mut future = next(q0.clone());
    future.header.stamp_ns += 5_000 * MS;
    future.valid_until_ns = future.header.stamp_ns + 150 * MS;
    send(future.encode()).await?;
    // A planner that thinks the arm is elsewhere: refused while Stopped.
    let elsewhere = next(q0.iter().map(|q| q + 0.3).collect());
    send(elsewhere.encode()).await?;
    // Waits for the bridge to have counted every one of them (it handles them in order), on
    // its own counter rather than after a fixed sleep.
    let refused = malformed.len() as u64 + non_finite + 5;
    let held = rig.wait_dropped(refused).await?;
    assert_eq!(held.mode, BridgeMode::Stopped);
    assert_eq!(held.positions, q0, "the arm moved on refused commands");
    assert_eq!(held.commands_accepted, 0);

    // A valid command from the measured state: Running.
    let first = next(q0.clone());
    let first_bytes = first.encode();
    send(first_bytes.clone()).await?;
    rig.wait_mode(BridgeMode::Running, None).await?;
    // Out of order (older stamps, still valid) and duplicates (the same bytes again).
    for k in 1..=4 {
        let mut old = next(q0.clone());
        old.header.stamp_ns = first.header.stamp_ns - k * MS;
        send(old.encode()).await?;
    }
    for _ in 0..3 {
        send(first_bytes.clone()).await?;
    }
    let mid = rig.wait_dropped(refused + 7).await?;
    assert_eq!(mid.commands_accepted, 1);

    // A burst of 1,000 valid commands as fast as the publisher goes, with targets far outside
    // the limits, alternating: latest wins, and the limits hold.
    let burst_from = Instant::now();
    let stamp0 = now_ns();
    for k in 0..1000u64 {
        let sign = if (k / 100) % 2 == 0 { 1.0 } else { -1.0 };
        let c = command_from(&state, vec![sign * 10.0; 7], stamp0 + k as i64, 10_000 + k);
        publisher
            .put(c.encode())
            .await
            .map_err(|e| anyhow!("{e}"))?;
    }
    // Printed only: how fast the test's publisher went.
    let burst_s = burst_from.elapsed().as_secs_f64();
    // The watchdog (2 s here) stops the arm after the burst.
    let stopped = rig.wait_mode(BridgeMode::Stopped, Some(burst_from)).await?;
    let summary = rig.terminate()?;
    let counters = &summary["counters"];
    let dropped = &counters["dropped"];
    let count = |reason: &str| dropped[reason].as_u64().unwrap_or(u64::MAX);
    eprintln!("burst sent in {burst_s:.3} s; bridge counters: {counters}");
    assert_eq!(count("malformed"), malformed.len() as u64, "{counters}");
    assert_eq!(count("non_finite"), non_finite, "{counters}");
    assert_eq!(count("unknown_joint"), 1, "{counters}");
    assert_eq!(count("missing_joint"), 1, "{counters}");
    // One stale command on purpose; under load some of the burst can reach the bridge after
    // its 150 ms validity too, and is refused as stale (counted, never executed).
    assert!(count("stale") >= 1, "{counters}");
    assert_eq!(count("future_stamp"), 1, "{counters}");
    assert_eq!(count("unreachable"), 1, "{counters}");
    assert_eq!(count("out_of_order"), 4, "{counters}");
    assert_eq!(count("duplicate"), 3, "{counters}");
    let accepted = counters["accepted"].as_u64().unwrap_or(0);
    let burst_accepted = accepted - 1;
    let superseded = counters["superseded"].as_u64().unwrap_or(0);
    // Zenoh drops what it must of a burst on congestion (commands are sent
    // drop-on-congestion, by design): how many arrive is its choice and the machine's load
    // (81 of 1,000 has been seen), not the bridge's. What arrives is all valid, all accepted,
    // and replaced before a tick used it but for one per tick.
    assert!(burst_accepted >= 1, "none of the burst reached the bridge");
    assert!(burst_accepted + (count("stale") - 1) <= 1000, "{counters}");
    assert_eq!(
        count("out_of_order") + count("duplicate"),
        7,
        "burst commands refused: {counters}"
    );
    // Each controller tick uses at most one command; the ticks that can have used one are
    // those from the first state counting a burst command to the first counting them all,
    // by the bridge's own tick numbers (not the test's clock: delivery may trail the sending),
    // and one more (the last command counted in a tick may be used in the next).
    let states = rig.states.snapshot();
    let tick_of = |count: u64| {
        states
            .iter()
            .find(|s| s.message.commands_accepted >= count)
            .map(|s| s.message.header.seq)
    };
    let (first_tick, last_tick) = (
        tick_of(mid.commands_accepted + 1).context("no state counts a burst command")?,
        tick_of(stopped.message.commands_accepted).context("no state counts the whole burst")?,
    );
    let ticks_in_burst = last_tick - first_tick + 2;
    assert!(
        superseded + ticks_in_burst >= burst_accepted,
        "latest wins: {superseded} of {burst_accepted} superseded over {ticks_in_burst} ticks"
    );
    assert_eq!(
        stopped.message.commands_dropped,
        counters["dropped_total"].as_u64().unwrap_or(0)
    );
    let (v, a) = assert_limits_held(&states, &config);
    eprintln!("peak speed {v:.2} and acceleration {a:.2} of the limits");
    assert!(
        v > 0.5,
        "the burst's wild targets should have driven the arm hard ({v:.2})"
    );
    std::fs::remove_file(&settings).ok();
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bridge_comes_up_stopped_and_moves_only_on_fresh_commands_from_the_measured_state()
-> anyhow::Result<()> {
    let config = bridge_config();
    let initial = [0.2, 0.4, -0.3, -1.2, 0.1, 0.6, -0.5];
    let joints = initial.map(|q| q.to_string()).join(",");
    let mut rig = Rig::start("fresh", &["--initial-joints", &joints]).await?;
    let keys = Keys::new(&rig.prefix)?;
    let first = rig.latest()?;
    assert_eq!(first.mode, BridgeMode::Stopped);
    assert_eq!(first.positions, initial);
    assert!(first.velocities.iter().all(|v| *v == 0.0));

    // A planner that still believes the arm is at its home: refused, and nothing moves.
    let publisher = command_publisher(rig.hub.session(), keys.robot_command(ROBOT)?).await?;
    // Paced at 20 Hz like a planner: a rate, not a bound.
    let mut interval = tokio::time::interval(Duration::from_millis(50));
    for seq in 0..10 {
        interval.tick().await;
        let c = command_from(&first, vec![0.0; 7], now_ns(), seq);
        publisher
            .put(c.encode())
            .await
            .map_err(|e| anyhow!("{e}"))?;
    }
    let after = rig.wait_dropped(10).await?;
    assert_eq!(after.mode, BridgeMode::Stopped);
    assert_eq!(after.positions, initial);
    assert_eq!(after.commands_accepted, 0);
    assert_eq!(after.commands_dropped, 10);

    // A planner that starts from the measured state moves it.
    let _planner = rig.streamer("planner", 0.4)?;
    let running = rig.wait_mode(BridgeMode::Running, None).await?;
    rig.states
        .wait_for("motion", WAIT, Some(running.at), |s| max_speed(s) > 0.1)
        .await?;
    let (v, a) = assert_limits_held(&rig.states.snapshot(), &config);
    eprintln!("peak speed {v:.2} and acceleration {a:.2} of the limits");
    // SIGTERM while moving: a controlled stop, then exit 0.
    let summary = rig.terminate()?;
    let states = rig.states.snapshot();
    let last = &states.last().ok_or_else(|| anyhow!("no states"))?.message;
    assert_eq!(last.mode, BridgeMode::Stopped);
    assert!(
        last.fault_reason.contains("shut down"),
        "{}",
        last.fault_reason
    );
    assert!(states.iter().any(|s| s.message.mode == BridgeMode::Stopping
        && s.message.fault_reason.contains("shutting down")));
    assert_eq!(summary["counters"]["dropped"]["unreachable"], 10);
    assert_limits_held(&states, &config);
    Ok(())
}

/// The planner is SIGKILLed at speed and a new process with the same planner id starts at
/// once, its sequence numbers from 0. On loopback it is back within tens of milliseconds,
/// before the watchdog fires, so this exercises the ordering rule (its commands are accepted
/// by their later stamps) and the set point's blend from motion into the new commands; the
/// resume from `Stopped` is covered by the test above.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_planner_same_id_seq_from_zero_resumes_without_a_jump() -> anyhow::Result<()> {
    let config = bridge_config();
    let rig = Rig::start("restart", &[]).await?;
    let mut planner = rig
        .start_moving("planner", 0.6, Duration::from_millis(400), 0.3)
        .await?;
    let before = rig.latest()?;
    ensure!(
        before.last_command_seq > 5,
        "the first planner sent only {} commands",
        before.last_command_seq
    );
    planner.kill()?;
    let killed_at = Instant::now();
    // The same planner id again, sequence numbers from 0.
    let _restarted = rig.streamer("planner", 0.6)?;
    let resumed = rig
        .states
        .wait_for(
            "the restarted planner's commands",
            WAIT,
            Some(killed_at),
            |s| {
                s.mode == BridgeMode::Running
                    && s.last_command_seq < before.last_command_seq
                    && s.commands_accepted > before.commands_accepted
            },
        )
        .await
        .with_context(|| rig.bridge.stderr_tail(20))?;
    rig.states
        .wait_for("motion after the restart", WAIT, Some(resumed.at), |s| {
            max_speed(s) > 0.3
        })
        .await?;
    let states = rig.states.snapshot();
    let (v, a) = assert_limits_held(&states, &config);
    let latest = rig.latest()?;
    assert_eq!(
        latest.commands_dropped, 0,
        "a restarted planner's commands were refused"
    );
    eprintln!(
        "resumed {:.3} s after the kill; peak speed {v:.2} and acceleration {a:.2} of the limits",
        resumed.at.duration_since(killed_at).as_secs_f64()
    );
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bridge_resident_memory_stays_within_30_mb() -> anyhow::Result<()> {
    let rig = Rig::start("memory", &[]).await?;
    let _planner = rig.streamer("planner", 0.4)?;
    rig.wait_mode(BridgeMode::Running, None).await?;
    // Two seconds of streaming (500 ticks) before reading the peak: a window, not a bound.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (rss_kb, hwm_kb) = rig.bridge.resident_memory_kb()?;
    eprintln!("robot-bridge resident memory while streaming: VmRSS {rss_kb} kB, VmHWM {hwm_kb} kB");
    assert!(
        hwm_kb <= 30 * 1024,
        "peak resident memory {hwm_kb} kB exceeds 30 MB"
    );
    Ok(())
}
