//! System tests of the docker compose deployment (`compose/`): the images are built from the
//! binaries `cargo test` built (`compose/build-images.sh --profile dev`), the compose projects
//! are brought up under unique names, and the test watches the deployment over Zenoh from
//! the host, as a client of the robot side's router (`robot-router`), on its container
//! address. Faults are made with the Docker CLI: `docker kill`, `docker network
//! disconnect`, and an impaired link between the robot PC and the workstation.
//!
//! Every project is taken down (`docker-compose down -v`) when its test ends, passed or
//! failed, and projects left by a test process that died are removed at the next start.
//! Docker and docker-compose are required: without them the tests fail and say so.
//!
//! The cameras render at 320×240 (a copy of the paper's scenario with the image size changed)
//! and the planner runs `F_track + F_occl + F_col`, as in `closed_loop.rs`, so that the
//! debug-built services fit a 2-core machine. The tests take the machine in turn.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use anyhow::{Context, bail, ensure};
use robot_bridge::BridgeConfig;
use sightline_schemas::{BridgeMode, JointCommand, JointState, Keys, PlannerStatus};
use sightline_system_tests::stop::{assert_no_jump, bridge_config_from_file};
use sightline_system_tests::{
    Received, Recorder, StopTiming, fused_by_camera, scratch_dir, small_scenario, target_dir,
    unique_prefix, within,
};
use sightline_transport::zenoh::Session;
use sightline_transport::{DefaultEndpoints, Mode, ZenohArgs, now_ns};

/// One deployment at a time: each is seven containers on a 2-core machine.
static DOCKER: Mutex<()> = Mutex::new(());

/// The bound on one Docker or docker-compose CLI call that does not start or stop
/// containers (inspect, ps, logs, kill, network connect, events): a timeout on a wait, not a
/// measurement. Such a call takes 0.05–2 s on a loaded 2-core machine; 30 s means the engine
/// is stuck, and the test fails saying which call.
const DOCKER_CLI: Duration = Duration::from_secs(30);

/// The tag of the images the tests build.
const TAG: &str = "systest";
const ROBOT: &str = "iiwa";
/// Project names: `sltest<pid>x<n>`, so a later run can tell which are orphans.
const PROJECT_PREFIX: &str = "sltest";

fn compose_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../compose")
}

/// A Zenoh file of the deployment (credentials of one user): `compose/config/zenoh/NAME.json5`.
fn zenoh_file(name: &str) -> PathBuf {
    compose_dir().join(format!("config/zenoh/{name}.json5"))
}

/// Runs a command to completion within `timeout`; its stdout on success, an error with its
/// output otherwise.
fn run(what: &str, command: &mut Command, timeout: Duration) -> anyhow::Result<String> {
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {what}"))?;
    let mut out = child.stdout.take().context("stdout")?;
    let mut err = child.stderr.take().context("stderr")?;
    let out_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
        s
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let deadline = Instant::now() + timeout;
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            bail!("{what} did not finish within {timeout:?}");
        }
        // Polling the child, not a bound.
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = out_reader.join().unwrap_or_default();
    let stderr = err_reader.join().unwrap_or_default();
    ensure!(
        status.success(),
        "{what} failed ({status}):\n{stderr}\n{stdout}"
    );
    Ok(stdout)
}

fn docker(args: &[&str], timeout: Duration) -> anyhow::Result<String> {
    run(
        &format!("docker {}", args.join(" ")),
        Command::new("docker").args(args),
        timeout,
    )
}

/// Fails with a clear message when Docker or docker-compose is missing.
fn require_docker() {
    let engine = docker(&["version", "--format", "{{.Server.Version}}"], DOCKER_CLI);
    let compose = run(
        "docker-compose version",
        Command::new("docker-compose").arg("version"),
        DOCKER_CLI,
    );
    if let Err(e) = engine.and(compose) {
        panic!(
            "the compose system tests need a running Docker engine and docker-compose \
             (CI has both; `apt-get install docker.io docker-compose`): {e:#}"
        );
    }
}

/// Takes down projects left by test processes that no longer run.
fn remove_orphans() {
    let Ok(listing) = docker(
        &[
            "ps",
            "-a",
            "--filter",
            "label=com.docker.compose.project",
            "--format",
            "{{.Label \"com.docker.compose.project\"}}",
        ],
        DOCKER_CLI,
    ) else {
        return;
    };
    let mut projects: Vec<&str> = listing
        .lines()
        .filter(|p| p.starts_with(PROJECT_PREFIX))
        .collect();
    projects.sort_unstable();
    projects.dedup();
    for project in projects {
        let pid = project
            .trim_start_matches(PROJECT_PREFIX)
            .split('x')
            .next()
            .unwrap_or("");
        if !pid.is_empty() && !Path::new(&format!("/proc/{pid}")).exists() {
            eprintln!("compose: removing {project}, left by a test process that died");
            remove_project(project);
        }
    }
}

/// Removes a project's containers, networks and volumes by its label (no compose file needed).
fn remove_project(project: &str) {
    let filter = format!("label=com.docker.compose.project={project}");
    // Removing a project's containers (each stops on SIGKILL at once) and networks: a few
    // seconds; a timeout, not a measurement.
    let t = Duration::from_secs(60);
    for (kind, list) in [
        ("container", vec!["ps", "-aq", "--filter", &filter]),
        ("network", vec!["network", "ls", "-q", "--filter", &filter]),
        ("volume", vec!["volume", "ls", "-q", "--filter", &filter]),
    ] {
        let ids = docker(&list, t).unwrap_or_default();
        let ids: Vec<&str> = ids.split_whitespace().collect();
        if ids.is_empty() {
            continue;
        }
        let mut args = match kind {
            "container" => vec!["rm", "-f", "-v"],
            "network" => vec!["network", "rm"],
            _ => vec!["volume", "rm", "-f"],
        };
        args.extend(ids);
        let _ = docker(&args, t);
    }
}

/// The images: built once per test process from the dev binaries beside the tests.
struct Images {
    /// (image, bytes)
    sizes: Vec<(String, u64)>,
}

const IMAGE_NAMES: [&str; 6] = [
    "router",
    "sim",
    "edge-camera",
    "planner",
    "robot-bridge",
    "impaired-link",
];

fn image_id(image: &str) -> Option<String> {
    docker(
        &["image", "inspect", "--format", "{{.Id}}", image],
        DOCKER_CLI,
    )
    .ok()
    .map(|s| s.trim().to_owned())
}

fn images() -> &'static Images {
    static IMAGES: OnceLock<Result<Images, String>> = OnceLock::new();
    let built = IMAGES.get_or_init(|| {
        (|| -> anyhow::Result<Images> {
            let old: Vec<Option<String>> = IMAGE_NAMES
                .iter()
                .map(|n| image_id(&format!("sightline/{n}:{TAG}")))
                .collect();
            let bin_dir = target_dir()?;
            let started = Instant::now();
            let out = run(
                "compose/build-images.sh",
                Command::new("bash")
                    .arg(compose_dir().join("build-images.sh"))
                    .args(["--profile", "dev", "--tag", TAG, "--bin-dir"])
                    .arg(&bin_dir),
                // A timeout: stripping and importing six images of debug binaries takes
                // 20-60 s on a loaded 2-core machine with an empty image store.
                Duration::from_secs(300),
            )?;
            eprintln!(
                "compose: images built in {:.1} s\n{out}",
                started.elapsed().as_secs_f64()
            );
            // The images these replaced, unless something still uses them.
            for (name, old) in IMAGE_NAMES.iter().zip(old) {
                if let Some(old) = old
                    && image_id(&format!("sightline/{name}:{TAG}")).as_deref() != Some(&old)
                {
                    let _ = docker(&["rmi", &old], DOCKER_CLI);
                }
            }
            let mut sizes = Vec::new();
            for name in IMAGE_NAMES {
                let image = format!("sightline/{name}:{TAG}");
                let size = docker(
                    &["image", "inspect", "--format", "{{.Size}}", &image],
                    DOCKER_CLI,
                )?;
                sizes.push((image, size.trim().parse()?));
            }
            Ok(Images { sizes })
        })()
        .map_err(|e| format!("{e:#}"))
    });
    match built {
        Ok(images) => images,
        Err(e) => panic!("building the images failed: {e}"),
    }
}

/// The simulated arm's start in `compose/config/bridge.toml` is the scenario's start.
fn check_bridge_start(scenario: &Path) -> anyhow::Result<()> {
    let file = sightline_sim::ScenarioFile::load(scenario)?;
    let path = compose_dir().join("config/bridge.toml");
    let text = std::fs::read_to_string(&path)?;
    let line = text
        .lines()
        .find(|l| l.starts_with("initial_joints_rad"))
        .with_context(|| format!("{} sets no initial_joints_rad", path.display()))?;
    let list = line.split(['[', ']']).nth(1).unwrap_or("");
    let bridge: Vec<f64> = list
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()?;
    let expected = &file.robot.initial_joints_rad;
    ensure!(
        bridge.len() == expected.len()
            && bridge
                .iter()
                .zip(expected)
                .all(|(a, b)| (a - b).abs() < 1e-6),
        "{}: initial_joints_rad {bridge:?} is not the scenario's start {expected:?}",
        path.display()
    );
    Ok(())
}

/// One compose project, taken down when dropped.
struct Project {
    name: String,
    files: Vec<PathBuf>,
    env: Vec<(String, String)>,
}

impl Project {
    fn new(files: &[&str], env: &[(&str, String)]) -> Self {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let name = format!(
            "{PROJECT_PREFIX}{}x{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        );
        Self {
            name,
            files: files.iter().map(|f| compose_dir().join(f)).collect(),
            env: env
                .iter()
                .map(|(k, v)| ((*k).to_owned(), v.clone()))
                .collect(),
        }
    }

    fn compose(&self) -> Command {
        let mut command = Command::new("docker-compose");
        command.current_dir(compose_dir()).arg("-p").arg(&self.name);
        for file in &self.files {
            command.arg("-f").arg(file);
        }
        command.env("SIGHTLINE_TAG", TAG);
        for (k, v) in &self.env {
            command.env(k, v);
        }
        command
    }

    fn run(&self, args: &[&str], timeout: Duration) -> anyhow::Result<String> {
        run(
            &format!("docker-compose -p {} {}", self.name, args.join(" ")),
            self.compose().args(args),
            timeout,
        )
    }

    fn up(&self) -> anyhow::Result<()> {
        // A timeout: creating the networks and eight containers takes 5-30 s loaded.
        self.run(&["up", "-d", "--no-build"], Duration::from_secs(180))
            .map(|_| ())
    }

    /// The container of `service`.
    fn container(&self, service: &str) -> anyhow::Result<String> {
        let id = self.run(&["ps", "-q", service], DOCKER_CLI)?;
        let id = id.trim();
        ensure!(!id.is_empty(), "{}: no container for {service}", self.name);
        Ok(id.to_owned())
    }

    /// The address of `service` on the project's `network`.
    fn address(&self, service: &str, network: &str) -> anyhow::Result<String> {
        let id = self.container(service)?;
        let format = format!(
            "{{{{with index .NetworkSettings.Networks \"{}_{network}\"}}}}{{{{.IPAddress}}}}{{{{end}}}}",
            self.name
        );
        let ip = docker(&["inspect", "--format", &format, &id], DOCKER_CLI)?;
        let ip = ip.trim();
        ensure!(
            !ip.is_empty(),
            "{service} has no address on {}_{network}",
            self.name
        );
        Ok(ip.to_owned())
    }

    fn network(&self, network: &str) -> String {
        format!("{}_{network}", self.name)
    }

    /// The last lines of a service's log (stdout and stderr), for failure messages.
    fn logs(&self, service: &str, lines: usize) -> String {
        self.run(
            &["logs", "--no-color", "--tail", &lines.to_string(), service],
            DOCKER_CLI,
        )
        .unwrap_or_else(|e| format!("(no logs: {e})"))
    }

    /// The last log line of `service` containing `pattern`.
    fn last_line(&self, service: &str, pattern: &str) -> String {
        self.logs(service, 200)
            .lines()
            .rev()
            .find(|l| l.contains(pattern))
            .map_or_else(|| "(none)".into(), |l| l.trim().to_owned())
    }

    /// The simulator's newest status line with its tracking rate. It prints one every 10 s of
    /// world time from its start, which may come after a 9 s tracking window that began at
    /// the first command: wait up to 30 s for the first (a timeout, not a measurement).
    async fn sim_tracking_line(&self) -> String {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let line = self.last_line("sim", "tracking");
            if line != "(none)" || Instant::now() > deadline {
                return line;
            }
            tokio::time::sleep(Duration::from_millis(500)).await; // polling the logs
        }
    }

    fn kill(&self, service: &str) -> anyhow::Result<()> {
        docker(&["kill", &self.container(service)?], DOCKER_CLI).map(|_| ())
    }

    fn start(&self, service: &str) -> anyhow::Result<()> {
        docker(
            &["start", &self.container(service)?],
            // A timeout: `docker start` of a stopped container takes 0.5-5 s loaded.
            Duration::from_secs(60),
        )
        .map(|_| ())
    }

    /// The host PID of a service's main process (for entering its network namespace).
    fn pid(&self, service: &str) -> anyhow::Result<u32> {
        let pid = docker(
            &[
                "inspect",
                "--format",
                "{{.State.Pid}}",
                &self.container(service)?,
            ],
            DOCKER_CLI,
        )?;
        Ok(pid.trim().parse()?)
    }
}

impl Drop for Project {
    fn drop(&mut self) {
        let down = self.run(
            &["down", "-v", "--remove-orphans", "-t", "2"],
            // A timeout: eight containers, each given 2 s to stop, then the networks.
            Duration::from_secs(120),
        );
        if let Err(e) = down {
            eprintln!("compose: down failed ({e:#}); removing by label");
        }
        remove_project(&self.name);
    }
}

/// The test's view of a deployment: a Zenoh client of one of its routers.
struct Observer {
    states: Recorder<JointState>,
    statuses: Recorder<PlannerStatus>,
    commands: Recorder<JointCommand>,
    session: Session,
}

impl Observer {
    /// Times the stop that ended in `stopped` on the bridge's stamps and checks it against
    /// the deployment's limits (`StopTiming::check`); an error if the recording cannot tell.
    fn check_stop(
        &self,
        what: &str,
        stopped: &JointState,
        issued_ns: i64,
        gone_ns: Option<i64>,
    ) -> anyhow::Result<()> {
        StopTiming::of(&self.states.snapshot(), stopped)?.check(
            what,
            stopped,
            compose_bridge_config(),
            Some(issued_ns),
            gone_ns,
        );
        Ok(())
    }

    async fn connect(
        endpoint: &str,
        prefix: &str,
        config: Option<PathBuf>,
    ) -> anyhow::Result<Self> {
        let args = ZenohArgs {
            mode: Some(Mode::Client),
            connect: vec![endpoint.to_owned()],
            config,
            ..Default::default()
        };
        let session = within(
            "the observer's session",
            Duration::from_secs(30), // a wait: a session opens in well under 1 s
            args.open(&DefaultEndpoints::default()),
        )
        .await??;
        let keys = Keys::new(prefix)?;
        let states = Recorder::start(&session, keys.robot_state(ROBOT)?).await?;
        let statuses = Recorder::start(&session, keys.all_planner_status()).await?;
        let commands = Recorder::start(&session, keys.robot_command(ROBOT)?).await?;
        Ok(Self {
            states,
            statuses,
            commands,
            session,
        })
    }

    async fn close(self) {
        let Self {
            states,
            statuses,
            commands,
            session,
        } = self;
        drop((states, statuses, commands));
        let _ = session.close().await;
    }

    /// Waits for a bridge state in `mode` received after `since`.
    /// After a fault at `fault`, undone at `undone` (`what`): the bridge is `Running` again
    /// within a minute, and no joint jumped from the fault to a second after it resumed.
    async fn resumes_without_jump(
        &self,
        what: &str,
        fault: Instant,
        undone: Instant,
    ) -> anyhow::Result<()> {
        let resumed = self
            .wait_mode(
                "the arm running again",
                BridgeMode::Running,
                undone,
                // A wait: after a restart the planner needs its session and first frames
                // (3-15 s loaded); after a reconnect Zenoh re-routes within seconds.
                Duration::from_secs(60),
            )
            .await?;
        eprintln!(
            "compose fault: {what}: bridge Running {:.1} s later",
            resumed.at.duration_since(undone).as_secs_f64()
        );
        // One more second of states to judge, measured on the bridge's stamps.
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert_no_jump(
            what,
            &self.states_between(fault, Instant::now()),
            compose_bridge_config(),
        );
        Ok(())
    }

    /// An observer of `project`'s deployment, through its robot-side router.
    async fn of(project: &Project, prefix: &str) -> anyhow::Result<Self> {
        let robot_router = project.address("robot-router", "robot")?;
        Self::connect(
            &format!("tcp/{robot_router}:7447"),
            prefix,
            Some(zenoh_file("observer")),
        )
        .await
        .with_context(|| format!("observing {}", project.name))
    }

    /// The bridge's first accepted command after a cold start.
    async fn first_command(&self) -> anyhow::Result<Received<JointState>> {
        self.states
            .wait_for(
                "the first accepted command",
                // A wait (the cold start, 5-40 s loaded: the containers starting, the
                // cameras' first frames, the planner's first step), not a measurement.
                Duration::from_secs(120),
                None,
                |s| s.commands_accepted > 0,
            )
            .await
    }

    async fn wait_mode(
        &self,
        what: &str,
        mode: BridgeMode,
        since: Instant,
        timeout: Duration,
    ) -> anyhow::Result<Received<JointState>> {
        self.states
            .wait_for(what, timeout, Some(since), |s| s.mode == mode)
            .await
    }

    /// Planner steps received in `[from, to)`.
    fn steps(&self, from: Instant, to: Instant) -> Vec<Received<PlannerStatus>> {
        self.statuses
            .snapshot()
            .into_iter()
            .filter(|s| s.at >= from && s.at < to)
            .collect()
    }

    fn states_between(&self, from: Instant, to: Instant) -> Vec<Received<JointState>> {
        self.states
            .snapshot()
            .into_iter()
            .filter(|s| s.at >= from && s.at < to)
            .collect()
    }
}

/// The share of planner steps that saw the target in a window of `seconds` from now, and
/// the number of steps. The window is the test process's sleep: a late wake-up only
/// lengthens it, so step counts asserted over it are lower bounds (20 Hz expected; the
/// asserts ask for less than half of that).
async fn track_window(observer: &Observer, seconds: f64) -> (f64, usize) {
    let from = Instant::now();
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let steps = observer.steps(from, Instant::now());
    let seen = steps.iter().filter(|s| s.message.target_seen).count();
    (seen as f64 / steps.len().max(1) as f64, steps.len())
}

/// Commands the bridge accepted after their `valid_until`: for each state that first
/// reports a new `last_command_seq`, the command was accepted after the previous state's
/// stamp; if that stamp is already past the command's `valid_until`, the bridge executed a
/// stale command. Only commands the observer also received are judged.
fn stale_accepts(states: &[Received<JointState>], commands: &[Received<JointCommand>]) -> usize {
    let mut stale = 0;
    for pair in states.windows(2) {
        let (a, b) = (&pair[0].message, &pair[1].message);
        if b.commands_accepted == a.commands_accepted || b.last_command_seq == a.last_command_seq {
            continue;
        }
        if let Some(command) = commands
            .iter()
            .rev()
            .find(|c| c.message.header.seq == b.last_command_seq)
            && a.header.stamp_ns > command.message.valid_until_ns
        {
            stale += 1;
        }
    }
    stale
}

/// The bridge's limits as the deployment's settings (`compose/config/bridge.toml`) resolve them.
fn compose_bridge_config() -> &'static BridgeConfig {
    static CONFIG: OnceLock<BridgeConfig> = OnceLock::new();
    CONFIG
        .get_or_init(|| bridge_config_from_file(&compose_dir().join("config/bridge.toml")).unwrap())
}

/// When Docker reported the first event matching `filters` (`docker events --filter`) from
/// `since_ns` on, on the host's wall clock in nanoseconds (the containers' clock too);
/// `None` if there is none within 10 s.
fn docker_event_ns(filters: &[&str], since_ns: i64) -> Option<i64> {
    let seconds = |ns: i64| format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000);
    // Docker logs the event when the kill or cut completes, before this is called: the
    // retries only cover the event log's own delay.
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        let (since, until) = (seconds(since_ns), seconds(now_ns()));
        let mut args = vec!["events", "--since", &since, "--until", &until];
        for f in filters {
            args.extend(["--filter", f]);
        }
        args.extend(["--format", "{{.TimeNano}}"]);
        let listing = docker(&args, DOCKER_CLI).ok()?;
        if let Some(t) = listing.lines().find_map(|l| l.trim().parse().ok()) {
            return Some(t);
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    None
}

/// Waits until a status line of the planner's, after the `skip` first ones printed from
/// now, counts frames fused from both cameras. (A planner step's `frames_fused` cannot tell:
/// on a loaded machine the planner fuses only what fits before its next step, one frame at
/// least, so two in one step need not happen.)
async fn wait_fusing(
    project: &Project,
    what: &str,
    skip: usize,
    timeout: Duration,
) -> anyhow::Result<()> {
    let pattern = "frames fused (";
    let started = Instant::now();
    let mut last = project.last_line("planner", pattern);
    let mut new_lines = 0;
    loop {
        let line = project.last_line("planner", pattern);
        if line != last {
            new_lines += 1;
            last = line;
            let fused = fused_by_camera(&last).unwrap_or_default();
            if new_lines > skip && ["wrist", "external"].iter().all(|c| fused.contains_key(*c)) {
                return Ok(());
            }
        }
        if started.elapsed() > timeout {
            bail!(
                "{what}: no planner status line fusing both cameras within {timeout:?}; the last: {last}"
            );
        }
        tokio::time::sleep(Duration::from_millis(500)).await; // polling the logs
    }
}

/// Asserts that the target stays in view. That is the simulator's ground truth (its share
/// of steps with the target in the wrist camera's view since the start), which must be at
/// least 0.8. The planner's own share, `seen`, is weaker: a step counts as seen only with a
/// fresh detection, and the steps it holds on a joint state older than 100 ms count as
/// unseen. On a loaded machine it has measured 0.68–0.70 with the sim at 0.92–1.00, so it
/// must only be more than half.
fn assert_tracks(what: &str, seen: f64, sim_line: &str, logs: &dyn Fn() -> String) {
    let sim_tracking = sim_tracking_rate(sim_line).unwrap_or_else(|| {
        panic!(
            "{what}: no tracking rate in the sim's line {sim_line:?}\n{}",
            logs()
        )
    });
    assert!(
        sim_tracking >= 0.8,
        "{what}: the target was in view in {sim_tracking:.2} of the sim's steps\n{}",
        logs()
    );
    assert!(
        seen > 0.5,
        "{what}: the planner saw the target in {seen:.2} of its steps\n{}",
        logs()
    );
}

/// "… | tracking 0.94 | …" (the sim node's status line) → 0.94.
fn sim_tracking_rate(line: &str) -> Option<f64> {
    let rest = &line[line.find("| tracking ")? + "| tracking ".len()..];
    rest.split_whitespace().next()?.parse().ok()
}

fn mb(bytes: u64) -> f64 {
    bytes as f64 / 1e6
}

/// The one-host deployment under test: `docker-compose.yml`, with the link between the robot
/// PC and the workstation through an impairable relay (`test/impaired-link.yml`).
struct OneHost {
    project: Project,
    observer: Observer,
    up_at: Instant,
}

impl OneHost {
    async fn start(test: &str, dir: &Path, files: &[&str]) -> anyhow::Result<Self> {
        let scenario = small_scenario(dir)?;
        check_bridge_start(&scenario)?;
        let prefix = unique_prefix(test);
        let project = Project::new(
            files,
            &[
                ("SIGHTLINE_PREFIX", prefix.clone()),
                ("SIGHTLINE_CASE", "s1-0".into()),
                ("SIGHTLINE_PLANNER_U", "track_occl_col".into()),
                ("SIGHTLINE_SCENARIO", scenario.display().to_string()),
            ],
        );
        let up_at = Instant::now();
        project.up()?;
        eprintln!(
            "compose: {} up -d returned after {:.1} s",
            project.name,
            up_at.elapsed().as_secs_f64()
        );
        let observer = Observer::of(&project, &prefix).await?;
        Ok(Self {
            project,
            observer,
            up_at,
        })
    }

    fn logs(&self) -> String {
        ["planner", "robot-bridge", "sim", "robot-router"]
            .iter()
            .map(|s| format!("--- {s} ---\n{}", self.project.logs(s, 15)))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// The tests' async runtime (each test takes the machine first, then runs on it).
fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn one_host_compose_tracks_and_survives_container_faults() {
    let _machine = DOCKER.lock().unwrap_or_else(|e| e.into_inner());
    runtime().block_on(one_host_compose_tracks_and_survives_container_faults_body());
}

async fn one_host_compose_tracks_and_survives_container_faults_body() {
    require_docker();
    remove_orphans();
    let images = images();
    for (image, size) in &images.sizes {
        eprintln!("compose: image {image}: {:.1} MB", mb(*size));
    }
    let dir = scratch_dir("compose-one-host").unwrap();
    let host = OneHost::start(
        "one-host",
        &dir,
        &["docker-compose.yml", "test/impaired-link.yml"],
    )
    .await
    .unwrap();
    let o = &host.observer;
    let fail = |e: anyhow::Error| -> ! { panic!("{e:#}\n{}", host.logs()) };

    // Cold start: up until the bridge has accepted its first command.
    let first = o.first_command().await.unwrap_or_else(|e| fail(e));
    let cold = first.at.duration_since(host.up_at);
    eprintln!(
        "compose fault test: cold start (up until the first command reached the bridge): {:.1} s",
        cold.as_secs_f64()
    );

    // Tracking, once the arm has had a few seconds to turn to the target.
    ensure_running(o, &host).await;
    // Settling time for the arm to turn to the target: not a bound.
    tokio::time::sleep(Duration::from_secs(3)).await;
    // 6 s at 20 Hz is 120 steps; 50 allows the planner to miss more than half its periods.
    let (seen, steps) = track_window(o, 6.0).await;
    let sim_line = host.project.sim_tracking_line().await;
    eprintln!(
        "compose: tracking: target seen in {:.0}% of {steps} planner steps over 6 s; sim: {sim_line}",
        100.0 * seen,
    );
    assert!(
        steps >= 50,
        "only {steps} planner steps in 6 s\n{}",
        host.logs()
    );
    assert_tracks("one host", seen, &sim_line, &|| host.logs());

    // Fault 1: docker kill the planner, while the arm runs.
    // The stop is timed on the bridge's own stamps from its last accepted command
    // (StopTiming): `docker kill` itself can take over a second to return on a loaded machine.
    // The container's id first: `docker-compose ps` takes a second or two on a loaded
    // machine, and the kill should follow the check that the arm runs at once.
    let planner = host
        .project
        .container("planner")
        .unwrap_or_else(|e| fail(e));
    ensure_running(o, &host).await;
    let killed = Instant::now();
    let killed_ns = now_ns();
    host.project.kill("planner").unwrap_or_else(|e| fail(e));
    // A timeout on a wait, not a measurement: the stop itself takes about 0.2 s.
    let stopped = o
        .wait_mode(
            "the bridge stopped",
            BridgeMode::Stopped,
            killed,
            Duration::from_secs(10),
        )
        .await
        .unwrap_or_else(|e| fail(e));
    let died_ns = docker_event_ns(&[&format!("container={planner}"), "event=die"], killed_ns);
    o.check_stop(
        "compose fault: planner killed",
        &stopped.message,
        killed_ns,
        died_ns,
    )
    .unwrap_or_else(|e| fail(e));
    host.project.start("planner").unwrap_or_else(|e| fail(e));
    let restarted = Instant::now();
    o.resumes_without_jump("planner restarted (docker start)", killed, restarted)
        .await
        .unwrap_or_else(|e| fail(e));

    // Fault 2: docker kill the external camera, once the restarted planner fuses both.
    // A wait: the restarted planner's first status line, 5 s after its start.
    wait_fusing(
        &host.project,
        "the restarted planner",
        0,
        Duration::from_secs(30),
    )
    .await
    .unwrap_or_else(|e| fail(e));
    host.project
        .kill("camera-external")
        .unwrap_or_else(|e| fail(e));
    // Steps from 0.5 s after the kill (frames in flight are fused) to 3 s: 50 expected at
    // 20 Hz; 20 allows the planner to miss more than half of its periods.
    let settled = Instant::now() + Duration::from_millis(500);
    tokio::time::sleep(Duration::from_secs(3)).await;
    let after = o.steps(settled, Instant::now());
    // One camera's frames at 20 Hz are about one per step (the planner fuses frames as
    // they arrive, so a step counts 0, 1 or 2); both cameras' would be about two.
    let fused: u32 = after.iter().map(|s| s.message.frames_fused).sum();
    let commands_after = o
        .commands
        .snapshot()
        .iter()
        .filter(|c| c.at >= settled)
        .count();
    let seen = after.iter().filter(|s| s.message.target_seen).count();
    eprintln!(
        "compose fault: external camera killed: {} steps in 2.5 s, {fused} frames fused, \
         target seen in {seen}, {commands_after} commands",
        after.len()
    );
    assert!(
        after.len() >= 20,
        "the planner stalled after a camera died\n{}",
        host.logs()
    );
    let steps = after.len() as f64;
    assert!(
        f64::from(fused) <= 1.3 * steps,
        "{fused} frames fused in {steps} steps after a camera died"
    );
    assert!(
        f64::from(fused) >= 0.5 * steps,
        "only {fused} wrist frames fused in {steps} steps"
    );
    assert!(
        commands_after > 0,
        "no command after the camera died\n{}",
        host.logs()
    );
    host.project
        .start("camera-external")
        .unwrap_or_else(|e| fail(e));
    let camera_back = Instant::now();
    // A wait: the planner's second status line after the restart (its first may count
    // frames from before the kill), 5-10 s.
    wait_fusing(
        &host.project,
        "the restarted camera",
        1,
        Duration::from_secs(40),
    )
    .await
    .unwrap_or_else(|e| fail(e));
    eprintln!(
        "compose fault: external camera restarted: fused again after {:.1} s",
        camera_back.elapsed().as_secs_f64()
    );

    // Fault 3: the robot PC loses the workstation's network.
    let network = host.project.network("workstation");
    let robot_router = host.project.container("robot-router").unwrap();
    ensure_running(o, &host).await;
    let cut = Instant::now();
    let cut_ns = now_ns();
    docker(
        &["network", "disconnect", &network, &robot_router],
        DOCKER_CLI,
    )
    .unwrap_or_else(|e| fail(e));
    // A timeout on a wait, as above; the stop is timed on the bridge's stamps.
    let stopped = o
        .wait_mode(
            "the bridge stopped",
            BridgeMode::Stopped,
            cut,
            Duration::from_secs(10),
        )
        .await
        .unwrap_or_else(|e| fail(e));
    let cut_seen_ns = docker_event_ns(
        &[
            "type=network",
            "event=disconnect",
            &format!("network={network}"),
        ],
        cut_ns,
    );
    o.check_stop(
        "compose fault: network disconnected",
        &stopped.message,
        cut_ns,
        cut_seen_ns,
    )
    .unwrap_or_else(|e| fail(e));
    // Two seconds of states in which the arm must stay stopped: a window, not a bound.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let held = o.states_between(stopped.at, Instant::now());
    assert!(
        held.iter().all(|s| s.message.mode == BridgeMode::Stopped),
        "the arm moved while the network was down"
    );
    docker(&["network", "connect", &network, &robot_router], DOCKER_CLI)
        .unwrap_or_else(|e| fail(e));
    let joined = Instant::now();
    o.resumes_without_jump("network reconnected", cut, joined)
        .await
        .unwrap_or_else(|e| fail(e));

    // Fault 4: 100 ms more latency each way and 5% packet loss on the robot PC's link.
    ensure_running(o, &host).await;
    let link = host.project.container("link").unwrap();
    let link_pid = host.project.pid("link").unwrap_or_else(|e| fail(e));
    let loss = |op: &str| -> anyhow::Result<()> {
        let pid = link_pid.to_string();
        run(
            "iptables in the link's network namespace",
            Command::new("nsenter").args([
                "-t",
                &pid,
                "-n",
                "iptables",
                op,
                "INPUT",
                "-m",
                "statistic",
                "--mode",
                "random",
                "--probability",
                "0.05",
                "-j",
                "DROP",
            ]),
            DOCKER_CLI, // iptables in the link's namespace: a CLI call as quick as Docker's
        )
        .map(|_| ())
    };
    let before = o.states.latest().unwrap().message;
    docker(&["kill", "-s", "USR1", &link], DOCKER_CLI).unwrap_or_else(|e| fail(e));
    loss("-A").unwrap_or_else(|e| fail(e));
    let impaired = Instant::now();
    // 8 s at 20 Hz is 160 steps; 40 allows the planner to lose three quarters of them.
    let (seen, steps) = track_window(o, 8.0).await;
    let window_end = Instant::now();
    loss("-D").unwrap_or_else(|e| fail(e));
    docker(&["kill", "-s", "USR2", &link], DOCKER_CLI).unwrap_or_else(|e| fail(e));
    let healed = Instant::now();
    let states = o.states_between(impaired, window_end);
    let commands = o.commands.snapshot();
    let stale = stale_accepts(&states, &commands);
    let last = states
        .last()
        .map(|s| s.message.clone())
        .unwrap_or(before.clone());
    let running = states
        .iter()
        .filter(|s| s.message.mode == BridgeMode::Running)
        .count();
    let faulted = states.iter().any(|s| s.message.mode == BridgeMode::Fault);
    eprintln!(
        "compose fault: +100 ms and 5% loss for 8 s: {steps} planner steps, target seen in \
         {:.0}%, bridge accepted {} and dropped {} commands, Running in {running} of {} \
         states, stale commands executed: {stale}",
        100.0 * seen,
        last.commands_accepted - before.commands_accepted,
        last.commands_dropped - before.commands_dropped,
        states.len()
    );
    assert_eq!(
        stale,
        0,
        "the bridge executed a stale command\n{}",
        host.logs()
    );
    assert!(
        !faulted,
        "the bridge faulted on a slow link\n{}",
        host.logs()
    );
    assert!(
        steps >= 40,
        "the planner stalled on a slow link\n{}",
        host.logs()
    );
    assert!(!states.is_empty(), "no joint state during the impairment");
    assert_no_jump("slow link", &states, compose_bridge_config());
    let resumed = o
        .wait_mode(
            "the arm running after the link healed",
            BridgeMode::Running,
            healed,
            // A wait: the relay's queue drains and commands resume within seconds.
            Duration::from_secs(60),
        )
        .await
        .unwrap_or_else(|e| fail(e));
    eprintln!(
        "compose fault: link healed: bridge Running {:.1} s later",
        resumed.at.duration_since(healed).as_secs_f64()
    );

    host.observer.close().await;
    drop(host.project);
}

/// Waits for the bridge to be running (and says why not).
async fn ensure_running(o: &Observer, host: &OneHost) {
    let since = Instant::now();
    if let Err(e) = o
        .wait_mode(
            "the arm running",
            BridgeMode::Running,
            since,
            Duration::from_secs(30), // a wait: the bridge resumes a few steps after commands start
        )
        .await
    {
        panic!("{e:#}\n{}", host.logs());
    }
}

/// The deployment's access control: only the planner's user may put on a robot's command
/// key. A foreign publisher holding another service's credentials (the cameras'), and one
/// with none, stream valid commands at the bridge; none reaches it. The same streamer with
/// the planner's credentials then moves the arm, so the path itself works.
#[test]
fn only_the_planner_may_command_the_arm() {
    let _machine = DOCKER.lock().unwrap_or_else(|e| e.into_inner());
    runtime().block_on(only_the_planner_may_command_the_arm_body());
}

async fn only_the_planner_may_command_the_arm_body() {
    require_docker();
    remove_orphans();
    images();
    let prefix = unique_prefix("acl");
    let project = Project::new(
        &["docker-compose.yml"],
        &[("SIGHTLINE_PREFIX", prefix.clone())],
    );
    project
        .run(
            &[
                "up",
                "-d",
                "--no-build",
                "router",
                "robot-router",
                "robot-bridge",
            ],
            // A timeout: three containers, 3-15 s loaded.
            Duration::from_secs(120),
        )
        .unwrap();
    let router = project.address("router", "workstation").unwrap();
    let observer = Observer::of(&project, &prefix).await.unwrap();
    observer
        .wait_mode(
            "the bridge up",
            BridgeMode::Stopped,
            Instant::now(),
            Duration::from_secs(30), // a wait: the bridge publishes its first state within ~2 s of start
        )
        .await
        .unwrap();
    let endpoint = format!("tcp/{router}:7447");
    let streamer = |config: Option<&str>, id: &str| {
        let mut args = vec![
            "-m".to_owned(),
            "client".into(),
            "-e".into(),
            endpoint.clone(),
            "--prefix".into(),
            prefix.clone(),
            "--planner-id".into(),
            id.into(),
        ];
        if let Some(c) = config {
            args.push("-c".into());
            args.push(zenoh_file(c).display().to_string());
        }
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        sightline_system_tests::Service::spawn("command-streamer", &refs).unwrap()
    };
    let started = Instant::now();
    let as_camera = streamer(Some("camera"), "intruder-camera");
    let anonymous = streamer(None, "intruder-anonymous");
    as_camera
        // A wait: the streamer connects and prints within 1-3 s.
        .wait_for_stdout("streaming from", Duration::from_secs(15))
        .unwrap();
    // Three seconds of foreign commands (60 at 20 Hz) of which none may arrive: a window.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let states = observer.states_between(started, Instant::now());
    let reached = observer.commands.len();
    let accepted = states.last().map_or(0, |s| {
        s.message.commands_accepted + s.message.commands_dropped
    });
    let moved = states.iter().any(|s| s.message.mode != BridgeMode::Stopped);
    eprintln!(
        "compose ACL: foreign publishers (camera credentials; none) streamed 3 s: {reached} \
         commands reached the robot side, the bridge accepted or dropped {accepted}, \
         bridge left Stopped: {moved}"
    );
    drop(as_camera);
    drop(anonymous);
    assert_eq!(
        reached, 0,
        "a foreign publisher's command reached the robot side"
    );
    assert_eq!(accepted, 0, "the bridge saw a foreign publisher's command");
    assert!(!moved, "the arm moved on a foreign publisher's commands");
    // The control: the planner's credentials do command the arm.
    let control = Instant::now();
    let as_planner = streamer(Some("planner"), "planner");
    let running = observer
        .wait_mode(
            "the arm running on the planner's credentials",
            BridgeMode::Running,
            control,
            // A wait: the streamer's session and first command, 1-3 s loaded.
            Duration::from_secs(20),
        )
        .await;
    drop(as_planner);
    let running = running.unwrap();
    eprintln!(
        "compose ACL: with the planner's credentials the arm ran {:.1} s after the streamer started",
        running.at.duration_since(control).as_secs_f64()
    );
    observer.close().await;
    drop(project);
}

/// The three-host split: the workstation, the robot PC and the camera box as three compose
/// projects on three Docker networks, joined only by the Zenoh endpoint of the
/// workstation's router (published on a host port), tracking the target.
#[test]
fn three_host_split_tracks_the_target() {
    let _machine = DOCKER.lock().unwrap_or_else(|e| e.into_inner());
    runtime().block_on(three_host_split_tracks_the_target_body());
}

async fn three_host_split_tracks_the_target_body() {
    require_docker();
    remove_orphans();
    images();
    let dir = scratch_dir("compose-split").unwrap();
    let scenario = small_scenario(&dir).unwrap();
    check_bridge_start(&scenario).unwrap();
    let prefix = unique_prefix("split");
    let port = sightline_system_tests::free_port().unwrap();
    let relay_port = sightline_system_tests::free_port().unwrap();
    // The hosts reach the workstation through the Docker host's address.
    let gateway = docker(
        &[
            "network",
            "inspect",
            "bridge",
            "--format",
            "{{(index .IPAM.Config 0).Gateway}}",
        ],
        DOCKER_CLI,
    )
    .unwrap();
    let mut host_address = gateway.trim().to_owned();
    if host_address.is_empty() {
        // The default bridge reports no gateway on some engines: docker0's own address.
        let ip = run(
            "ip addr show docker0",
            Command::new("ip").args(["-4", "-o", "addr", "show", "dev", "docker0"]),
            Duration::from_secs(10), // a timeout on a local command
        )
        .unwrap();
        host_address = ip
            .split_whitespace()
            .skip_while(|w| *w != "inet")
            .nth(1)
            .and_then(|a| a.split('/').next())
            .unwrap_or_default()
            .to_owned();
    }
    assert!(!host_address.is_empty(), "no address of the Docker host");
    let endpoint = format!("tcp/{host_address}:{relay_port}");
    let env = [
        ("SIGHTLINE_PREFIX", prefix.clone()),
        ("SIGHTLINE_CASE", "s1-0".into()),
        ("SIGHTLINE_PLANNER_U", "track_occl_col".into()),
        ("SIGHTLINE_SCENARIO", scenario.display().to_string()),
        ("SIGHTLINE_WORKSTATION_PORT", port.to_string()),
        ("SIGHTLINE_WORKSTATION_ENDPOINT", endpoint.clone()),
    ];
    let workstation = Project::new(&["hosts/workstation.yml"], &env);
    let robot_pc = Project::new(&["hosts/robot-pc.yml"], &env);
    let cameras = Project::new(&["hosts/camera-box.yml"], &env);
    let up_at = Instant::now();
    workstation.up().unwrap();
    // On one machine, Docker forwards nothing between two of its networks, not even to a
    // published port; a relay on the host (a host process, no container) stands in for the
    // LAN between the hosts: the robot PC and the camera box connect to the host's address,
    // the relay to the workstation's router.
    let router = workstation.address("router", "workstation").unwrap();
    let lan = sightline_system_tests::Service::spawn(
        "impaired-link",
        &[
            "--listen",
            &format!("0.0.0.0:{relay_port}"),
            "--upstream",
            &format!("{router}:7447"),
        ],
    )
    .unwrap();
    // A wait: the relay binds and prints at once.
    lan.wait_for_stdout("impaired-link:", Duration::from_secs(10))
        .unwrap();
    for p in [&robot_pc, &cameras] {
        p.up().unwrap();
    }
    let observer = Observer::of(&robot_pc, &prefix).await.unwrap();
    let logs = || {
        format!(
            "--- planner ---\n{}\n--- bridge ---\n{}\n--- sim ---\n{}",
            workstation.logs("planner", 15),
            robot_pc.logs("robot-bridge", 15),
            cameras.logs("sim", 5)
        )
    };
    let first = observer
        .first_command()
        .await
        .unwrap_or_else(|e| panic!("{e:#}\n{}", logs()));
    eprintln!(
        "compose split: three projects ({}, {}, {}) joined by {endpoint}: first command at \
         the bridge {:.1} s after the first up",
        workstation.name,
        robot_pc.name,
        cameras.name,
        first.at.duration_since(up_at).as_secs_f64()
    );
    // Each project has its own network and nothing else.
    for (p, network) in [
        (&workstation, "workstation"),
        (&robot_pc, "robot"),
        (&cameras, "cameras"),
    ] {
        let listing = docker(
            &[
                "network",
                "ls",
                "--filter",
                &format!("label=com.docker.compose.project={}", p.name),
                "--format",
                "{{.Name}}",
            ],
            DOCKER_CLI,
        )
        .unwrap();
        let networks: Vec<&str> = listing.split_whitespace().collect();
        assert_eq!(networks, vec![p.network(network)], "{}'s networks", p.name);
    }
    // Settling, then 6 s at 20 Hz (120 steps). 30 asked: three projects and the relay share
    // the two cores with the test, and 42 steps have been measured with the load average at
    // 5 (83 at 2); the one-host test asks 50.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let (seen, steps) = track_window(&observer, 6.0).await;
    let sim_line = cameras.sim_tracking_line().await;
    eprintln!(
        "compose split: tracking: target seen in {:.0}% of {steps} planner steps over 6 s; sim: {sim_line}",
        100.0 * seen,
    );
    assert!(steps >= 30, "only {steps} planner steps in 6 s\n{}", logs());
    assert_tracks("split", seen, &sim_line, &logs);
    observer.close().await;
    drop((cameras, robot_pc, lan, workstation));
}
