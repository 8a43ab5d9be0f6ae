//! `sightline demo`: the whole closed loop on one machine, in real time.
//!
//! The demo's own Zenoh session is the run's router. It starts the simulator node
//! (`sightline sim-node`), the robot bridge with its simulated arm, the wrist and the external edge cameras, and the
//! planner service, each as its own process, joined over loopback TCP with no multicast.
//! It prints a live status line from what it hears on the wire, and at the end the sim
//! node's ground-truth metrics and the latencies it measured (median and p99).
//!
//! With `--ros2` the simulator also plays the ROS 2 side, on rmw_zenoh's keys on the same
//! router: one stand-in depth camera driver per camera (`sightline ros2 sim-camera`,
//! sensor_msgs/Image + CameraInfo, and a mono8 image for the wrist camera's marker detection)
//! and a stand-in ros2_control (`sightline ros2 sim-controller`: /joint_states out,
//! JointTrajectory in). The edge cameras read those topics (`--source ros2`) and the bridge
//! drives the stand-in controller (`--backend ros2`); the sim node and the planner are the
//! native demo's. The arm the cameras render and the sim node scores is then the
//! controller's, as the bridge reads it back from /joint_states.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use sightline_eval::quantile;
use sightline_schemas::{BridgeMode, JointCommand, JointState, Keys, PlannerStatus, WireMessage};
use sightline_sim::{Case, ScenarioFile};

use sightline_transport::{Mode, ZenohArgs, now_ns, ros2};
use sightline_wire::ros2::MessageType;

use crate::exit::CliError;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The case: s1-0, s1-1, s1-2 (scenario 1 with 0, 1, 2 obstacles), s2-stop, s2-move.
    #[arg(long, default_value = "s1-1")]
    scenario: String,
    /// Seconds of real time to run.
    #[arg(long, default_value_t = 30.0)]
    duration: f64,
    /// The seed of the world's random motions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The configuration of U: track_occl, track_occl_col, track_occl_reach or all.
    #[arg(long, default_value = "all")]
    u: String,
    /// Both cameras' resolution, keeping their fields of view. The paper's 640x480 makes
    /// the cameras' rendering and the planner's fusion saturate 2 cores in real time (steps
    /// then miss their period and the bridge's watchdog stops the arm); 320x240 fits.
    #[arg(long, default_value = "320x240")]
    resolution: String,
    /// When the planner steps: `clock` (a fixed 20 Hz, the default) or `frame` (on a new
    /// depth frame, at most at 20 Hz, at least every period).
    #[arg(long, default_value = "clock")]
    trigger: String,
    /// How the wrist camera finds the target: `geometric` (decided from the simulator's
    /// geometry) or `rendered` (the AprilTag detector on the camera's rendered image)
    /// [default: geometric; with --ros2 rendered, the only one a ROS 2 image allows].
    #[arg(long)]
    detection: Option<String>,
    /// The ROS 2 path: the simulator plays a ROS 2 depth camera driver per camera and
    /// ros2_control on rmw_zenoh keys; the edge cameras read it (`--source ros2`) and the
    /// bridge drives it (`--backend ros2`).
    #[arg(long)]
    ros2: bool,
    /// The ROS 2 domain (ROS_DOMAIN_ID) of the --ros2 path.
    #[arg(long, value_name = "N", default_value_t = 0, requires = "ros2")]
    ros_domain: u32,
    /// Keep every process's log in this folder [default: a fresh temporary folder].
    #[arg(long, value_name = "DIR")]
    logs: Option<PathBuf>,
    /// Seconds to wait for the planner's first status (its first start builds the
    /// reachability map, about a minute).
    #[arg(long, default_value_t = 300.0)]
    start_timeout: f64,
    /// Record the run's Zenoh traffic to this MCAP file (`sightline record`, as a process of
    /// the run: every wire channel with its schema, and the channels for people).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Serve the run to Foxglove (`sightline view`, as a process of the run): open Foxglove
    /// and connect to ws://127.0.0.1:PORT (--view-port).
    #[arg(long)]
    view: bool,
    /// The live view's port.
    #[arg(long, value_name = "PORT", default_value_t = 8765, requires = "view")]
    view_port: u16,
}

/// The service binaries the demo starts, beside `sightline` itself.
const SERVICES: [&str; 3] = ["robot-bridge", "edge-camera", "planner-service"];

/// What the --ros2 path needs of a service binary beyond its presence: a flag its `--help`
/// lists (a binary built before the ROS 2 source and backend lacks it).
const ROS2_FLAGS: [(&str, &str); 2] = [
    ("robot-bridge", "--trajectory-topic"),
    ("edge-camera", "--depth-topic"),
];

/// The ROS 2 topics of one camera on the --ros2 path: the stand-in driver publishes them and
/// the edge camera reads them.
struct CameraTopics {
    depth: String,
    info: String,
    /// The mono8 image the wrist camera's AprilTag detector reads; none for the external
    /// camera, which detects no markers in the native demo either.
    image: Option<String>,
}

impl CameraTopics {
    /// The stand-in driver's default topics (`sightline ros2 sim-camera`).
    fn of(camera: &str) -> Self {
        Self {
            depth: format!("/{camera}/depth/image_raw"),
            info: format!("/{camera}/depth/camera_info"),
            image: (camera == "wrist").then(|| format!("/{camera}/color/image_raw")),
        }
    }

    /// The topic flags, as both the stand-in and the edge camera take them.
    fn flags(&self) -> Vec<String> {
        let mut v = vec![
            "--depth-topic".to_owned(),
            self.depth.clone(),
            "--info-topic".into(),
            self.info.clone(),
        ];
        if let Some(image) = &self.image {
            v.extend(["--image-topic".to_owned(), image.clone()]);
        }
        v
    }
}

fn free_port() -> Result<u16, CliError> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")
        .context("finding a free loopback port")
        .map_err(CliError::failure)?;
    let port = listener
        .local_addr()
        .context("reading the bound port")
        .map_err(CliError::failure)?
        .port();
    Ok(port)
}

/// The folder holding `sightline` and, once built, the services.
fn binary_dir() -> Result<PathBuf, CliError> {
    let exe = std::env::current_exe()
        .context("locating the sightline binary")
        .map_err(CliError::failure)?;
    exe.parent()
        .map(Path::to_path_buf)
        .ok_or_else(|| CliError::failure(anyhow!("{} has no parent folder", exe.display())))
}

/// Whether `program --help` lists `flag` (false if it does not run).
fn lists_flag(program: &Path, flag: &str) -> bool {
    Command::new(program)
        .arg("--help")
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .output()
        .is_ok_and(|out| String::from_utf8_lossy(&out.stdout).contains(flag))
}

/// Makes sure the service binaries exist beside `sightline` and, for the --ros2 path, that
/// they have the ROS 2 source and backend: under `cargo run` it builds them with the same
/// profile; otherwise it says how.
fn ensure_services(dir: &Path, ros2: bool) -> Result<(), CliError> {
    let mut missing: Vec<String> = SERVICES
        .iter()
        .copied()
        .filter(|name| !dir.join(name).is_file())
        .map(str::to_owned)
        .collect();
    if ros2 {
        missing.extend(
            ROS2_FLAGS
                .iter()
                .filter(|(name, flag)| {
                    dir.join(name).is_file() && !lists_flag(&dir.join(name), flag)
                })
                .map(|(name, flag)| format!("{name} (built before {flag})")),
        );
    }
    if missing.is_empty() {
        return Ok(());
    }
    let release = dir.file_name().is_some_and(|n| n == "release");
    let Ok(cargo) = std::env::var("CARGO") else {
        return Err(CliError::usage(anyhow!(
            "{} missing or out of date in {}; build them first: cargo build {}--bins -p robot-bridge -p edge-camera -p planner-service",
            missing.join(", "),
            dir.display(),
            if release { "--release " } else { "" }
        )));
    };
    println!("demo: building {}", missing.join(", "));
    let mut build = Command::new(cargo);
    build.args([
        "build",
        "--bins",
        "-p",
        "robot-bridge",
        "-p",
        "edge-camera",
        "-p",
        "planner-service",
    ]);
    if release {
        build.arg("--release");
    }
    let status = build
        .status()
        .context("running cargo build for the services")
        .map_err(CliError::failure)?;
    if !status.success() {
        return Err(CliError::failure(anyhow!(
            "building the services failed ({status})"
        )));
    }
    Ok(())
}

/// One child process, its name and its log file; terminated (SIGTERM, then SIGKILL) on drop.
struct Process {
    name: &'static str,
    child: Child,
}

impl Process {
    fn spawn(
        name: &'static str,
        program: &Path,
        args: &[String],
        logs: &Path,
    ) -> Result<Self, CliError> {
        let log = |suffix: &str| {
            File::create(logs.join(format!("{name}.{suffix}")))
                .with_context(|| format!("creating the log of {name} in {}", logs.display()))
                .map_err(CliError::failure)
        };
        let child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(log("out")?)
            .stderr(log("log")?)
            .spawn()
            .with_context(|| format!("starting {name} ({})", program.display()))
            .map_err(CliError::failure)?;
        Ok(Self { name, child })
    }

    fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// CPU time used so far (s), while it runs.
    fn cpu_s(&self) -> Option<f64> {
        sightline_transport::process::cpu_seconds(Some(self.child.id()))
    }

    /// Resident and peak resident memory (MB), while it runs.
    fn memory_mb(&self) -> Option<(f64, f64)> {
        sightline_transport::process::memory_mb(Some(self.child.id()))
    }

    /// SIGTERM, then up to `grace` for a clean exit, then SIGKILL.
    fn stop(&mut self, grace: Duration) {
        if self.exited().is_some() {
            return;
        }
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let until = Instant::now() + grace;
        while Instant::now() < until {
            if self.exited().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(3));
    }
}

/// What the demo hears on the wire.
#[derive(Debug, Default)]
struct Observed {
    mode: Option<BridgeMode>,
    joint_states: u64,
    statuses: u64,
    ik_ok: u64,
    ik_ran: u64,
    seen: u64,
    distance_m: f64,
    nearest_obstacle_m: f64,
    command_latency_ms: Vec<f64>,
    frame_age_ms: Vec<f64>,
    step_ms: Vec<f64>,
    commands: u64,
    /// Samples on the --ros2 path's /joint_states (the stand-in controller's).
    ros_joint_states: u64,
    /// Samples on its trajectory topic (the bridge's).
    ros_trajectories: u64,
}

fn stats_line(name: &str, values: &[f64]) -> String {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return format!("  {name:<44} no samples");
    }
    sorted.sort_by(f64::total_cmp);
    format!(
        "  {name:<44} median {:>7.2} ms   p99 {:>7.2} ms   ({} samples)",
        quantile(&sorted, 0.5),
        quantile(&sorted, 0.99),
        values.len()
    )
}

pub fn run(args: Args) -> Result<(), CliError> {
    Case::parse(&args.scenario).map_err(CliError::usage)?;
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(CliError::usage(anyhow!(
            "--duration {} must be positive",
            args.duration
        )));
    }
    let (width, height) =
        crate::eval::parse_resolution(&args.resolution).map_err(CliError::usage)?;
    let scenario = ScenarioFile::paper()
        .with_resolution(width, height)
        .map_err(CliError::usage)?;
    let initial_joints = scenario
        .robot
        .initial_joints_rad
        .iter()
        .map(|q| format!("{q}"))
        .collect::<Vec<_>>()
        .join(",");
    // Marker detection: a ROS 2 camera gives images, not the simulator's geometry.
    let rendered = match (args.detection.as_deref(), args.ros2) {
        (None | Some("geometric"), false) => false,
        (None | Some("rendered"), true) | (Some("rendered"), false) => true,
        (Some("geometric"), true) => {
            return Err(CliError::usage(anyhow!(
                "--detection geometric needs the simulator's geometry, which a ROS 2 camera \
                 does not carry; --ros2 detects the target with the AprilTag detector on the \
                 stand-in driver's image (--detection rendered)"
            )));
        }
        (Some(other), _) => {
            return Err(CliError::usage(anyhow!(
                "--detection {other:?}: expected geometric or rendered"
            )));
        }
    };
    let dir = binary_dir()?;
    ensure_services(&dir, args.ros2)?;
    let logs = match &args.logs {
        Some(dir) => dir.clone(),
        None => std::env::temp_dir().join(format!("sightline-demo-{}", std::process::id())),
    };
    std::fs::create_dir_all(&logs)
        .with_context(|| format!("creating {}", logs.display()))
        .map_err(CliError::failure)?;
    let hub_port = free_port()?;
    let hub = format!("tcp/127.0.0.1:{hub_port}");
    let sightline = std::env::current_exe()
        .context("locating the sightline binary")
        .map_err(CliError::failure)?;
    let sim_json = logs.join("sim-node.json");
    // The world and the cameras read the same scenario file.
    let scenario_path = logs.join("scenario.toml");
    let scenario_text = toml::to_string(&scenario)
        .context("writing the scenario")
        .map_err(CliError::failure)?;
    std::fs::write(&scenario_path, scenario_text)
        .with_context(|| format!("writing {}", scenario_path.display()))
        .map_err(CliError::failure)?;
    let scenario_arg = scenario_path.display().to_string();
    if !matches!(args.trigger.as_str(), "clock" | "frame") {
        return Err(CliError::usage(anyhow!(
            "--trigger {:?}: expected clock or frame",
            args.trigger
        )));
    }
    let planner_settings = logs.join("planner.toml");
    let mut planner_toml = format!("trigger = {:?}\n", args.trigger);
    if args.ros2 {
        // Its camera goal and target (PoseStamped) on the run's ROS 2 domain.
        planner_toml += &format!("[ros2]\ndomain = {}\n", args.ros_domain);
    }
    std::fs::write(&planner_settings, planner_toml)
        .with_context(|| format!("writing {}", planner_settings.display()))
        .map_err(CliError::failure)?;
    let planner_settings = planner_settings.display().to_string();
    let wrist_settings = if rendered && !args.ros2 {
        let path = logs.join("edge-camera-wrist.toml");
        std::fs::write(&path, "[source.sim]\nmarkers = \"rendered\"\n")
            .with_context(|| format!("writing {}", path.display()))
            .map_err(CliError::failure)?;
        Some(path.display().to_string())
    } else {
        None
    };
    println!(
        "demo: case {} seed {} for {:.0} s, U = {}, cameras {}x{}; logs in {}",
        args.scenario,
        args.seed,
        args.duration,
        args.u,
        width,
        height,
        logs.display()
    );
    if args.ros2 {
        println!(
            "demo: ROS 2 on rmw_zenoh keys, domain {}: sightline ros2 sim-camera (x2) -> \
             edge-camera --source ros2, robot-bridge --backend ros2 <-> sightline ros2 \
             sim-controller",
            args.ros_domain
        );
    }

    // The demo's own session is the run's Zenoh router: it is up before any child starts,
    // every child connects to it, and it observes the run.
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting the runtime")
        .map_err(CliError::failure)?;
    let observer = ZenohArgs {
        mode: Some(Mode::Router),
        listen: vec![hub.clone()],
        ..ZenohArgs::default()
    };
    let session = runtime
        .block_on(observer.open(&Default::default()))
        .map_err(CliError::failure)?;
    let spoke = |extra: &[&str]| -> Vec<String> {
        // Every child is a client of the demo's router: clients need no listening port
        // and reach each other through it.
        let mut v: Vec<String> = vec!["-m".into(), "client".into(), "-e".into(), hub.clone()];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let mut processes = Vec::new();
    processes.push(Process::spawn(
        "sim-node",
        &sightline,
        &[
            "sim-node".to_owned(),
            "--scenario".into(),
            scenario_arg.clone(),
            "--case".into(),
            args.scenario.clone(),
            "--seed".into(),
            args.seed.to_string(),
            "--duration".into(),
            args.duration.to_string(),
            "--start".into(),
            "planner".into(),
            "--start-timeout-s".into(),
            args.start_timeout.to_string(),
            "--status-every-s".into(),
            "0".into(),
            "--json".into(),
            sim_json.display().to_string(),
            "-m".into(),
            "client".into(),
            "-e".into(),
            hub.clone(),
        ],
        &logs,
    )?);
    let domain = args.ros_domain.to_string();
    if args.ros2 {
        // The stand-in ros2_control holds the arm where the scenario starts it; the bridge
        // reads it from /joint_states.
        let mut controller_args = vec!["ros2".to_owned(), "sim-controller".into()];
        controller_args.extend(spoke(&[
            "--ros-domain",
            &domain,
            "--initial-joints",
            &initial_joints,
        ]));
        processes.push(Process::spawn(
            "sim-controller",
            &sightline,
            &controller_args,
            &logs,
        )?);
        processes.push(Process::spawn(
            "robot-bridge",
            &dir.join("robot-bridge"),
            &spoke(&["--backend", "ros2", "--ros-domain", &domain]),
            &logs,
        )?);
    } else {
        processes.push(Process::spawn(
            "robot-bridge",
            &dir.join("robot-bridge"),
            &spoke(&["--initial-joints", &initial_joints]),
            &logs,
        )?);
    }
    for camera in ["wrist", "external"] {
        let (name, driver) = if camera == "wrist" {
            ("edge-camera-wrist", "sim-camera-wrist")
        } else {
            ("edge-camera-external", "sim-camera-external")
        };
        let mut flags: Vec<String> = ["--camera-id", camera, "--scenario", &scenario_arg]
            .map(str::to_owned)
            .to_vec();
        if args.ros2 {
            let topics = CameraTopics::of(camera);
            let mut driver_flags = flags.clone();
            driver_flags.extend(["--ros-domain".to_owned(), domain.clone()]);
            driver_flags.extend(topics.flags());
            if topics.image.is_none() {
                driver_flags.push("--no-image".into());
            }
            let driver_flags: Vec<&str> = driver_flags.iter().map(String::as_str).collect();
            // `sightline ros2 sim-camera` takes its flags after the subcommand.
            let mut driver_args = vec!["ros2".to_owned(), "sim-camera".into()];
            driver_args.extend(spoke(&driver_flags));
            processes.push(Process::spawn(driver, &sightline, &driver_args, &logs)?);
            flags.extend(["--source".to_owned(), "ros2".into()]);
            flags.extend(["--ros-domain".to_owned(), domain.clone()]);
            flags.extend(topics.flags());
        }
        if let (Some(path), "wrist") = (&wrist_settings, camera) {
            flags.extend(["--settings".to_owned(), path.clone()]);
        }
        let flags: Vec<&str> = flags.iter().map(String::as_str).collect();
        processes.push(Process::spawn(
            name,
            &dir.join("edge-camera"),
            &spoke(&flags),
            &logs,
        )?);
    }
    processes.push(Process::spawn(
        "planner-service",
        &dir.join("planner-service"),
        &spoke(&["--u", &args.u, "--settings", &planner_settings]),
        &logs,
    )?);
    // The onlookers: stopped after everything they watch.
    let mut onlookers = Vec::new();
    if let Some(path) = &args.record {
        let mut record_args = vec!["record".to_owned(), "-o".into(), path.display().to_string()];
        record_args.extend(spoke(&[]));
        onlookers.push(Process::spawn("record", &sightline, &record_args, &logs)?);
        println!("demo: recording to {}", path.display());
    }
    if args.view {
        let port = args.view_port.to_string();
        let mut view_args = vec!["view".to_owned()];
        view_args.extend(spoke(&["--port", &port]));
        onlookers.push(Process::spawn("view", &sightline, &view_args, &logs)?);
        println!(
            "demo: live view for Foxglove at ws://127.0.0.1:{port} (layout: docs/foxglove/sightline-layout.json)"
        );
    }

    let keys = Keys::default();
    let observed = Arc::new(Mutex::new(Observed::default()));
    let _subscribers = runtime
        .block_on(async {
            let state = {
                let observed = observed.clone();
                session
                    .declare_subscriber(keys.robot_state("iiwa")?)
                    .callback(move |sample| {
                        if let (Ok(state), Ok(mut o)) = (
                            JointState::decode(&sample.payload().to_bytes()),
                            observed.lock(),
                        ) {
                            o.mode = Some(state.mode);
                            o.joint_states += 1;
                        }
                    })
                    .await
                    .map_err(|e| anyhow!("{e}"))?
            };
            let status = {
                let observed = observed.clone();
                session
                    .declare_subscriber(keys.planner_status("planner")?)
                    .callback(move |sample| {
                        if let (Ok(s), Ok(mut o)) = (
                            PlannerStatus::decode(&sample.payload().to_bytes()),
                            observed.lock(),
                        ) {
                            o.statuses += 1;
                            if s.ik_outcome != sightline_schemas::IkOutcome::NotRun {
                                o.ik_ran += 1;
                                o.ik_ok +=
                                    u64::from(s.ik_outcome == sightline_schemas::IkOutcome::Ok);
                            }
                            o.seen += u64::from(s.target_seen);
                            o.distance_m = s.terms.target_distance_m;
                            o.nearest_obstacle_m = s.nearest_obstacle_m;
                            if s.frames_fused > 0 {
                                o.frame_age_ms.push(f64::from(s.newest_frame_age_ms));
                            }
                            o.step_ms.push(f64::from(s.timings.total_us) / 1000.0);
                        }
                    })
                    .await
                    .map_err(|e| anyhow!("{e}"))?
            };
            let commands = {
                let observed = observed.clone();
                session
                    .declare_subscriber(keys.robot_command("iiwa")?)
                    .callback(move |sample| {
                        let received = now_ns();
                        if let (Ok(c), Ok(mut o)) = (
                            JointCommand::decode(&sample.payload().to_bytes()),
                            observed.lock(),
                        ) {
                            o.commands += 1;
                            o.command_latency_ms
                                .push((received - c.header.stamp_ns) as f64 / 1e6);
                        }
                    })
                    .await
                    .map_err(|e| anyhow!("{e}"))?
            };
            anyhow::Ok((state, status, commands))
        })
        .map_err(CliError::failure)?;
    // On the --ros2 path, the ROS 2 side's traffic, counted by its rmw_zenoh data keys.
    let ros_topics = [
        ("/joint_states", MessageType::JointState),
        (
            "/joint_trajectory_controller/joint_trajectory",
            MessageType::JointTrajectory,
        ),
    ];
    let _ros_subscribers = runtime
        .block_on(async {
            let mut subscribers = Vec::new();
            for (topic, ty) in ros_topics.into_iter().filter(|_| args.ros2) {
                let observed = observed.clone();
                let subscriber = session
                    .declare_subscriber(ros2::topic_key(args.ros_domain, topic, ty))
                    .callback(move |_| {
                        if let Ok(mut o) = observed.lock() {
                            match ty {
                                MessageType::JointState => o.ros_joint_states += 1,
                                _ => o.ros_trajectories += 1,
                            }
                        }
                    })
                    .await
                    .map_err(|e| anyhow!("{e}"))?;
                subscribers.push(subscriber);
            }
            anyhow::Ok(subscribers)
        })
        .map_err(CliError::failure)?;

    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let interrupted = interrupted.clone();
        runtime.spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                interrupted.store(true, Ordering::SeqCst);
            }
        });
    }

    // Live status until the sim node finishes its run.
    let started = Instant::now();
    let overall = Duration::from_secs_f64(args.duration + args.start_timeout + 30.0);
    let mut failed: Option<String> = None;
    loop {
        std::thread::sleep(Duration::from_millis(500));
        if interrupted.load(Ordering::SeqCst) {
            println!();
            println!("demo: interrupted");
            break;
        }
        if let Some(status) = processes[0].exited() {
            println!();
            if !status.success() {
                failed = Some(format!("sim-node exited with {status}"));
            }
            break;
        }
        if let Some(p) = processes
            .iter_mut()
            .skip(1)
            .find_map(|p| p.exited().map(|s| (p.name, s)))
        {
            println!();
            failed = Some(format!("{} exited early with {}", p.0, p.1));
            break;
        }
        if let Some(p) = onlookers
            .iter_mut()
            .find_map(|p| p.exited().map(|s| (p.name, s)))
        {
            println!();
            failed = Some(format!("{} exited early with {}", p.0, p.1));
            break;
        }
        if started.elapsed() > overall {
            println!();
            failed = Some("the run did not finish in time".into());
            break;
        }
        let line = match observed.lock() {
            Ok(o) if o.statuses == 0 => format!(
                "demo: {:>5.1} s  waiting for the planner's first step (first start builds the reachability map)",
                started.elapsed().as_secs_f64()
            ),
            Ok(o) => format!(
                "demo: {:>5.1} s  bridge {:<8} steps {:>5}  target seen {:>5.1}%  IK ok {:>5.1}%  d {:.2} m  nearest obstacle {:.2} m",
                started.elapsed().as_secs_f64(),
                o.mode.map_or("?".to_owned(), |m| m.to_string()),
                o.statuses,
                100.0 * o.seen as f64 / o.statuses.max(1) as f64,
                100.0 * o.ik_ok as f64 / o.ik_ran.max(1) as f64,
                o.distance_m,
                o.nearest_obstacle_m,
            ),
            Err(_) => break,
        };
        print!("\r{line:<140}");
        use std::io::Write as _;
        let _ = std::io::stdout().flush();
    }
    // Memory and CPU before the services stop (the sim node reports its memory itself).
    let run_s = started.elapsed().as_secs_f64();
    let memory: Vec<String> = processes
        .iter()
        .skip(1)
        .chain(onlookers.iter())
        .filter_map(|p| {
            p.memory_mb().map(|(rss, peak)| {
                let cpu = p.cpu_s().map_or(String::new(), |cpu| {
                    format!(
                        "   CPU {cpu:>6.1} s ({:>4.1}% of a core)",
                        100.0 * cpu / run_s
                    )
                });
                format!(
                    "  {:<44} resident {rss:>6.1} MB   peak {peak:>6.1} MB{cpu}",
                    p.name
                )
            })
        })
        .collect();
    for process in processes.iter_mut().rev() {
        process.stop(Duration::from_secs(5));
    }
    // The recorder closes its file (index and summary) on SIGTERM.
    for process in onlookers.iter_mut().rev() {
        process.stop(Duration::from_secs(10));
    }
    if let Some(path) = &args.record {
        match onlookers.first_mut().and_then(Process::exited) {
            Some(status) if status.success() => println!("demo: recorded {}", path.display()),
            _ => {
                failed.get_or_insert_with(|| {
                    format!("the recorder did not close {} cleanly", path.display())
                });
            }
        }
    }
    drop(_subscribers);
    drop(_ros_subscribers);
    let _ = runtime.block_on(async { session.close().await });

    // The sim node's report: its ground-truth metrics.
    if let Ok(file) = File::open(logs.join("sim-node.out")) {
        println!("--- ground truth (sim-node) ---");
        for line in BufReader::new(file).lines().map_while(Result::ok) {
            println!("{line}");
        }
    }
    let o = observed
        .lock()
        .map_err(|_| CliError::failure(anyhow!("observer state poisoned")))?;
    println!("--- on the wire (observed by the demo) ---");
    println!(
        "  {} joint states, {} planner steps, {} commands; IK ok on {} of {} steps it ran",
        o.joint_states, o.statuses, o.commands, o.ik_ok, o.ik_ran
    );
    if args.ros2 {
        println!(
            "  ROS 2 domain {}: {} /joint_states (sim-controller), {} trajectories (robot-bridge)",
            args.ros_domain, o.ros_joint_states, o.ros_trajectories
        );
    }
    println!(
        "{}",
        stats_line("planner step (start to command)", &o.step_ms)
    );
    println!(
        "{}",
        stats_line("command: step start to receipt here", &o.command_latency_ms)
    );
    println!(
        "{}",
        stats_line("newest fused frame's age at the step", &o.frame_age_ms)
    );
    if !memory.is_empty() {
        println!("--- memory and CPU of each process at the end of the run ---");
        for line in &memory {
            println!("{line}");
        }
    }
    println!("logs: {}", logs.display());
    match failed {
        Some(reason) => Err(CliError::failure(anyhow!(
            "{reason}; see the logs in {}",
            logs.display()
        ))),
        None => Ok(()),
    }
}
