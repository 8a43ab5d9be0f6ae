//! System tests of the whole closed loop: the real `sightline sim-node`, `robot-bridge`,
//! two `edge-camera`s and `planner-service` as separate processes, clients of the test's
//! Zenoh router on a free loopback port (multicast off, a timeout on every wait).
//!
//! The cameras render at 320×240 (a copy of the paper's scenario with only the image size
//! changed) so that five debug-built processes fit two cores; the planner runs
//! `F_track + F_occl + F_col` (F_reach needs the reachability map, which the lock-step
//! evaluation covers). The tests take the machine in turn.
//!
//! Build the binaries first (`cargo build --bins`), or run `cargo test --workspace`.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, ensure};
use sightline_schemas::{BridgeMode, JointCommand, JointState, Keys, PlannerStatus};
use sightline_system_tests::stop::{assert_no_jump, default_bridge_config};
use sightline_system_tests::{
    Hub, Recorder, Service, StopTiming, WAIT, fused_by_camera, scratch_dir, small_scenario,
    unique_prefix, within,
};
use sightline_transport::now_ns;

const ROBOT: &str = "iiwa";
const PLANNER: &str = "planner";

/// One closed loop at a time: each is five processes on a 2-core machine.
static MACHINE: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// The processes of one loop, and the test's recorders of its streams.
struct Loop {
    hub: Hub,
    prefix: String,
    scenario: PathBuf,
    dir: PathBuf,
    sim: Service,
    _bridge: Service,
    cameras: Vec<Service>,
    planner: Option<Service>,
    states: Recorder<JointState>,
    statuses: Recorder<PlannerStatus>,
    commands: Recorder<JointCommand>,
}

impl Loop {
    fn client(&self) -> Vec<String> {
        vec![
            "-m".into(),
            "client".into(),
            "-e".into(),
            self.hub.endpoint().into(),
            "--prefix".into(),
            self.prefix.clone(),
        ]
    }

    fn spawn(&self, name: &str, args: &[String]) -> anyhow::Result<Service> {
        let mut all = self.client();
        all.extend(args.iter().cloned());
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        Service::spawn(name, &refs)
    }

    fn spawn_camera(&self, id: &str, extra: &[&str]) -> anyhow::Result<Service> {
        let mut args = vec![
            "--camera-id".to_owned(),
            id.to_owned(),
            "--scenario".into(),
            self.scenario.display().to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        self.spawn("edge-camera", &args)
    }

    fn spawn_planner(&self) -> anyhow::Result<Service> {
        self.spawn("planner-service", &["--u".into(), "track_occl_col".into()])
    }

    /// Starts the loop: the sim node runs `case` for `duration_s` once the planner's first
    /// status arrives.
    async fn start(
        test: &str,
        case: &str,
        duration_s: f64,
        camera_extra: &[(&str, &[&str])],
    ) -> anyhow::Result<Self> {
        let hub = Hub::start().await?;
        let prefix = unique_prefix(test);
        let dir = scratch_dir(test)?;
        let scenario = small_scenario(&dir)?;
        let keys = Keys::new(&prefix)?;
        let states = Recorder::start(hub.session(), keys.robot_state(ROBOT)?).await?;
        let statuses = Recorder::start(hub.session(), keys.planner_status(PLANNER)?).await?;
        let commands = Recorder::start(hub.session(), keys.robot_command(ROBOT)?).await?;
        let sim_json = dir.join("sim.json");
        let client = |extra: &[String]| {
            let mut v = vec![
                "-m".to_owned(),
                "client".into(),
                "-e".into(),
                hub.endpoint().into(),
                "--prefix".into(),
                prefix.clone(),
            ];
            v.extend(extra.iter().cloned());
            v
        };
        let sim_args = client(&[
            "sim-node".into(),
            "--scenario".into(),
            scenario.display().to_string(),
            "--case".into(),
            case.into(),
            "--duration".into(),
            duration_s.to_string(),
            "--start".into(),
            "planner".into(),
            "--json".into(),
            sim_json.display().to_string(),
        ]);
        // `sightline sim-node` takes its flags after the subcommand.
        let mut sim_argv: Vec<String> = vec!["sim-node".into()];
        sim_argv.extend(sim_args.into_iter().filter(|a| a != "sim-node"));
        let sim_refs: Vec<&str> = sim_argv.iter().map(String::as_str).collect();
        let sim = Service::spawn("sightline", &sim_refs)?;
        let q0 = initial_joints(&scenario)?;
        let bridge_args = client(&["--initial-joints".into(), q0]);
        let bridge_refs: Vec<&str> = bridge_args.iter().map(String::as_str).collect();
        let bridge = Service::spawn("robot-bridge", &bridge_refs)?;
        let mut this = Loop {
            hub,
            prefix,
            scenario,
            dir,
            sim,
            _bridge: bridge,
            cameras: Vec::new(),
            planner: None,
            states,
            statuses,
            commands,
        };
        for id in ["wrist", "external"] {
            let extra = camera_extra
                .iter()
                .find(|(c, _)| *c == id)
                .map_or(&[][..], |(_, e)| *e);
            let camera = this.spawn_camera(id, extra)?;
            this.cameras.push(camera);
        }
        this.planner = Some(this.spawn_planner()?);
        Ok(this)
    }

    /// Waits for the planner to step with `frames` frames fused.
    async fn wait_fusing(&self, frames: u32, timeout: Duration) -> anyhow::Result<()> {
        self.statuses
            .wait_for("a planner step fusing frames", timeout, None, |s| {
                s.frames_fused >= frames
            })
            .await
            .map(|_| ())
            .map_err(|e| anyhow!("{e}\nplanner: {}", self.planner_tail()))
    }

    /// Waits for a status line of the planner's that counts frames fused from both cameras
    /// (a step's `frames_fused` cannot tell: on a loaded machine the planner fuses only what
    /// fits before its next step, so two in one step need not happen).
    async fn wait_fusing_both(&self, timeout: Duration) -> anyhow::Result<()> {
        let planner = self.planner.as_ref().context("no planner")?;
        within(
            "a planner status line fusing both cameras",
            timeout,
            async {
                loop {
                    let both = planner.stderr().iter().any(|line| {
                        fused_by_camera(line)
                            .is_some_and(|f| f.contains_key("wrist") && f.contains_key("external"))
                    });
                    if both {
                        return;
                    }
                    tokio::time::sleep(Duration::from_millis(200)).await; // polling
                }
            },
        )
        .await
        .map_err(|e| anyhow!("{e}\nplanner: {}", self.planner_tail()))
    }

    fn planner_tail(&self) -> String {
        self.planner
            .as_ref()
            .map_or("(not running)".into(), |p| p.stderr_tail(20))
    }

    /// The sim node's final report.
    fn sim_report(&mut self, timeout: Duration) -> anyhow::Result<serde_json::Value> {
        let status = self.sim.wait_exit(timeout)?;
        ensure!(
            status.success(),
            "sim-node failed ({status}): {}",
            self.sim.stderr_tail(20)
        );
        let path = self.dir.join("sim.json");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        Ok(serde_json::from_str(&text)?)
    }
}

fn initial_joints(scenario: &Path) -> anyhow::Result<String> {
    let file = sightline_sim::ScenarioFile::load(scenario)?;
    Ok(file
        .robot
        .initial_joints_rad
        .iter()
        .map(|q| q.to_string())
        .collect::<Vec<_>>()
        .join(","))
}

fn rate(report: &serde_json::Value, key: &str) -> anyhow::Result<f64> {
    report["metrics"][key]
        .as_f64()
        .ok_or_else(|| anyhow!("the sim node's report has no metrics.{key}: {report}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_closed_loop_tracks_the_target() {
    let _machine = MACHINE.lock().await;
    let mut run = Loop::start("tracks", "s1-0", 10.0, &[]).await.unwrap();
    // A timeout on the sim node's exit: its scenario lasts 10 s of wall time, and the start
    // of five processes up to the first command 5-40 s loaded.
    let report = run.sim_report(Duration::from_secs(120)).unwrap();
    let tracking = rate(&report, "tracking_rate").unwrap();
    let commands = run.commands.len();
    eprintln!("closed loop, 10 s, no obstacles: tracking {tracking:.3}, {commands} commands");
    assert!(
        commands > 20,
        "the planner sent only {commands} commands: {}",
        run.planner_tail()
    );
    assert!(
        tracking > 0.8,
        "tracking rate {tracking} over 10 s (want > 0.8): {report}"
    );
    assert_no_jump(
        "closed loop",
        &run.states.snapshot(),
        &default_bridge_config(),
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killing_one_camera_leaves_the_loop_running_on_the_other() {
    let _machine = MACHINE.lock().await;
    let mut run = Loop::start("one-camera", "s1-0", 12.0, &[]).await.unwrap();
    // A wait for both cameras' frames to be fused (5-40 s loaded, as above).
    run.wait_fusing_both(Duration::from_secs(60)).await.unwrap();
    // SIGKILL the external camera (the second one started).
    run.cameras[1].kill().unwrap();
    let killed = Instant::now();
    // The planner keeps stepping on the wrist camera's frames alone... From 0.5 s after the
    // kill (frames in flight are fused), 20 steps (1 s at 20 Hz), within WAIT (15 s).
    let settled = killed + Duration::from_millis(500);
    let later = within("steps after the kill", WAIT, async {
        loop {
            let steps: Vec<_> = run
                .statuses
                .snapshot()
                .into_iter()
                .filter(|s| s.at >= settled)
                .collect();
            if steps.len() >= 20 {
                return steps;
            }
            tokio::time::sleep(Duration::from_millis(50)).await; // polling
        }
    })
    .await
    .unwrap();
    // One camera's frames at 20 Hz are about one per step (the planner fuses frames as they
    // arrive, so a step counts 0, 1 or 2); both cameras' would be about two.
    let fused: u32 = later.iter().map(|s| s.message.frames_fused).sum();
    let steps = later.len() as f64;
    assert!(
        f64::from(fused) <= 1.3 * steps,
        "{fused} frames fused in {steps} steps after one camera died"
    );
    assert!(
        f64::from(fused) >= 0.5 * steps,
        "only {fused} wrist frames fused in {steps} steps"
    );
    // ... and keeps commanding the arm.
    let commands_after = run
        .commands
        .snapshot()
        .iter()
        .filter(|c| c.at >= settled)
        .count();
    assert!(
        commands_after > 0,
        "no command after the camera died: {}",
        run.planner_tail()
    );
    let report = run.sim_report(Duration::from_secs(120)).unwrap(); // a timeout, as above
    eprintln!(
        "after losing the external camera: tracking {}",
        rate(&report, "tracking_rate").unwrap()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_planner_stops_the_bridge_and_a_restarted_one_resumes_without_a_jump() {
    let _machine = MACHINE.lock().await;
    let mut run = Loop::start("planner-restart", "s1-0", 30.0, &[])
        .await
        .unwrap();
    // A wait for the loop's cold start (5-40 s loaded).
    run.states
        .wait_for("the arm running", Duration::from_secs(60), None, |s| {
            s.mode == BridgeMode::Running
        })
        .await
        .map_err(|e| anyhow!("{e}\nplanner: {}", run.planner_tail()))
        .unwrap();
    let mut planner = run.planner.take().unwrap();
    let killed_ns = now_ns();
    planner.kill().unwrap();
    let killed = Instant::now();
    // A timeout on the wait, not a measurement: the stop is timed on the bridge's own
    // stamps, from its last accepted command (watchdog 100 ms, then a controlled stop within
    // the deceleration limits).
    let stopped = run
        .states
        .wait_for(
            "the bridge to stop",
            Duration::from_secs(10),
            Some(killed),
            |s| s.mode == BridgeMode::Stopped,
        )
        .await
        .unwrap();
    StopTiming::of(&run.states.snapshot(), &stopped.message)
        .unwrap()
        .check(
            "planner killed",
            &stopped.message,
            &default_bridge_config(),
            Some(killed_ns),
            None,
        );
    assert!(!stopped.message.fault_reason.is_empty(), "a stop says why");
    // A new planner process with the same id: its sequence numbers start again at 0.
    run.planner = Some(run.spawn_planner().unwrap());
    let restarted = Instant::now();
    run.states
        .wait_for(
            "the arm running again",
            // A wait: the new planner opens its session and fuses frames first (1-10 s).
            Duration::from_secs(60),
            Some(restarted),
            |s| s.mode == BridgeMode::Running,
        )
        .await
        .map_err(|e| anyhow!("{e}\nplanner: {}", run.planner_tail()))
        .unwrap();
    // Two seconds of motion to judge for jumps: a window, not a bound.
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_no_jump(
        "closed loop",
        &run.states.snapshot(),
        &default_bridge_config(),
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn camera_clocks_200_ms_off_are_corrected_or_refused_never_fused_at_the_wrong_pose() {
    let _machine = MACHINE.lock().await;
    // The wrist camera's clock runs 200 ms ahead, the external one's 200 ms behind.
    let run = Loop::start(
        "skewed-clocks",
        "s1-0",
        8.0,
        &[
            ("wrist", &["--clock-offset-ms", "200"]),
            ("external", &["--clock-offset-ms", "-200"]),
        ],
    )
    .await
    .unwrap();
    run.wait_fusing(1, Duration::from_secs(60)).await.unwrap(); // a wait for the cold start
    let planner = run.planner.as_ref().unwrap();
    planner
        .wait_for_stderr("`wrist`: its clock runs ahead of ours", WAIT)
        .map_err(|e| anyhow!("{e}\nplanner: {}", run.planner_tail()))
        .unwrap();
    planner
        .wait_for_stderr("camera `external`: frame is", WAIT)
        .map_err(|e| anyhow!("{e}\nplanner: {}", run.planner_tail()))
        .unwrap();
    // Only the corrected wrist frames are fused: one camera's frames at 20 Hz, about one
    // per step (the planner fuses frames as they arrive, so a step may count 0, 1 or 2),
    // where both cameras' would be about two per step.
    // A 2 s window (40 steps at 20 Hz; at least 20 asked: a late wake-up only lengthens it).
    let watched = Instant::now();
    tokio::time::sleep(Duration::from_secs(2)).await;
    let statuses = run.statuses.snapshot();
    let recent: Vec<_> = statuses.iter().filter(|s| s.at >= watched).collect();
    let fused: u32 = recent.iter().map(|s| s.message.frames_fused).sum();
    assert!(recent.len() >= 20, "{} steps in 2 s", recent.len());
    assert!(fused > 0, "the corrected wrist frames are fused");
    assert!(
        f64::from(fused) <= 1.3 * recent.len() as f64,
        "{fused} frames fused in {} steps: a frame behind by 200 ms was fused",
        recent.len()
    );
}
