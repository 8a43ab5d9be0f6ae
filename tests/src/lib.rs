//! Helpers for the system tests: locating the built binaries, spawning them with kill-on-drop,
//! free ports, a test Zenoh hub, recorders of typed streams, and timeouts on every wait.
//!
//! The binaries are the workspace's own, found next to the test executable's target
//! directory (`target/<profile>/`). `cargo test --workspace` builds them (each service package
//! has an integration test of its own, which is what makes Cargo build its binary); for
//! `cargo test -p sightline-system-tests` alone, build them first with
//! `cargo build -p <package>`.
//!
//! Every process gets its Zenoh endpoints from the test (dynamic loopback ports), multicast
//! scouting stays off, and every wait has a timeout.
//!
//! ```no_run
//! # async fn demo() -> anyhow::Result<()> {
//! use sightline_system_tests::{Hub, Service};
//! let hub = Hub::start().await?;
//! let bridge = Service::spawn("robot-bridge", &["-e", hub.endpoint(), "--prefix", "t/1"])?;
//! bridge.wait_for_stdout("ready", sightline_system_tests::WAIT)?;
//! # Ok(()) }
//! ```

use std::future::{Future, IntoFuture};
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use sightline_schemas::WireMessage;
use sightline_transport::zenoh::Session;
use sightline_transport::zenoh::pubsub::Subscriber;
use sightline_transport::{DefaultEndpoints, Mode, ZenohArgs};

pub mod stop;
pub use stop::StopTiming;

/// The default bound on any single wait: a timeout, never a measurement. Each wait it
/// bounds takes well under a second (a session opening, a subscription, a state or frame at
/// 20-250 Hz, a process printing its ready line); 15 s means the process is stuck, and the
/// test fails saying what it waited for.
pub const WAIT: Duration = Duration::from_secs(15);

/// The target directory of the running test (`target/<profile>`): the test executable lives
/// in its `deps/` folder.
pub fn target_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the test executable")?;
    let deps = exe
        .parent()
        .ok_or_else(|| anyhow!("test executable {} has no parent folder", exe.display()))?;
    let dir = if deps.ends_with("deps") {
        deps.parent().unwrap_or(deps)
    } else {
        deps
    };
    Ok(dir.to_owned())
}

/// The path of a workspace binary built next to the tests, or an error saying how to build it.
pub fn binary(name: &str) -> anyhow::Result<PathBuf> {
    let dir = target_dir()?;
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if path.is_file() {
        Ok(path)
    } else {
        bail!(
            "binary `{name}` not found at {}: build it first with `cargo build --bin {name}` \
             (same profile and CARGO_TARGET_DIR as the tests), or run `cargo test --workspace`, \
             which builds it",
            path.display()
        )
    }
}

/// A free TCP port on loopback (bound, read and released; a race with another process taking
/// it in between is possible but unlikely).
pub fn free_port() -> anyhow::Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").context("binding a loopback port")?;
    Ok(listener.local_addr()?.port())
}

/// A Zenoh endpoint on a free loopback port.
pub fn free_endpoint() -> anyhow::Result<String> {
    Ok(format!("tcp/127.0.0.1:{}", free_port()?))
}

/// A scratch folder of this test process, `sightline-<test>-<pid>` under the temporary
/// folder (created if missing).
pub fn scratch_dir(test: &str) -> anyhow::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("sightline-{test}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

/// The paper's scenario with both cameras at 320×240 (fields of view kept), written to
/// `dir/scenario-320x240.toml`: what five debug-built processes can render and fuse in real
/// time on 2 cores.
pub fn small_scenario(dir: &Path) -> anyhow::Result<PathBuf> {
    let scenario = sightline_sim::ScenarioFile::paper().with_resolution(320, 240)?;
    let path = dir.join("scenario-320x240.toml");
    std::fs::write(&path, toml::to_string(&scenario)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The frames fused per camera in one of the planner's status lines
/// ("… 198 frames fused (external 99, wrist 99), step median …"); `None` for another line.
/// A camera is named only when at least one of its frames was fused in the line's window.
pub fn fused_by_camera(line: &str) -> Option<std::collections::BTreeMap<String, u64>> {
    let start = line.find("frames fused (")? + "frames fused (".len();
    let list = &line[start..start + line[start..].find(')')?];
    if list == "none" {
        return Some(Default::default());
    }
    list.split(", ")
        .map(|entry| {
            let (camera, n) = entry.rsplit_once(' ')?;
            Some((camera.to_owned(), n.parse().ok()?))
        })
        .collect()
}

/// A key prefix no other test uses, so parallel tests never see each other's traffic.
pub fn unique_prefix(test: &str) -> String {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let clean: String = test
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    format!(
        "systest/{}-{}-{}",
        clean,
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

/// Awaits `future`, or fails after `timeout` naming what was awaited.
pub async fn within<F: Future>(
    what: &str,
    timeout: Duration,
    future: F,
) -> anyhow::Result<F::Output> {
    tokio::time::timeout(timeout, future)
        .await
        .map_err(|_| anyhow!("timed out after {timeout:?} waiting for {what}"))
}

/// Lines a child wrote to one of its streams, with a condition variable to wait on.
#[derive(Default)]
struct Lines {
    lines: Mutex<Vec<String>>,
    changed: Condvar,
}

impl Lines {
    fn reader(self: &Arc<Self>, stream: impl Read + Send + 'static, echo: Option<String>) {
        let lines = Arc::clone(self);
        std::thread::spawn(move || {
            for line in BufReader::new(stream).lines() {
                let Ok(line) = line else { break };
                if let Some(name) = &echo {
                    eprintln!("[{name}] {line}");
                }
                lines
                    .lines
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push(line);
                lines.changed.notify_all();
            }
        });
    }

    fn snapshot(&self) -> Vec<String> {
        self.lines.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    fn wait_for(&self, pattern: &str, timeout: Duration) -> Option<String> {
        let deadline = Instant::now() + timeout;
        let mut lines = self.lines.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            if let Some(line) = lines.iter().find(|l| l.contains(pattern)) {
                return Some(line.clone());
            }
            let left = deadline.checked_duration_since(Instant::now())?;
            lines = self
                .changed
                .wait_timeout(lines, left)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }
}

/// A spawned binary, killed (SIGKILL) and reaped when dropped. Its stdout and stderr are
/// collected line by line; set `SIGHTLINE_TEST_ECHO=1` to also echo them to the test's
/// stderr, prefixed with the binary's name.
pub struct Service {
    name: String,
    child: Child,
    stdout: Arc<Lines>,
    stderr: Arc<Lines>,
    status: Option<ExitStatus>,
}

impl Service {
    /// Starts workspace binary `name` with `args`.
    pub fn spawn(name: &str, args: &[&str]) -> anyhow::Result<Self> {
        let path = binary(name)?;
        let mut child = Command::new(&path)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {}", path.display()))?;
        let echo = std::env::var_os("SIGHTLINE_TEST_ECHO").map(|_| name.to_owned());
        let stdout = Arc::new(Lines::default());
        let stderr = Arc::new(Lines::default());
        if let Some(out) = child.stdout.take() {
            stdout.reader(out, echo.clone());
        }
        if let Some(err) = child.stderr.take() {
            stderr.reader(err, echo);
        }
        Ok(Self {
            name: name.to_owned(),
            child,
            stdout,
            stderr,
            status: None,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Every line written to stdout so far.
    pub fn stdout(&self) -> Vec<String> {
        self.stdout.snapshot()
    }

    /// Every line written to stderr so far.
    pub fn stderr(&self) -> Vec<String> {
        self.stderr.snapshot()
    }

    /// The last `n` lines of stderr, for failure messages.
    pub fn stderr_tail(&self, n: usize) -> String {
        let lines = self.stderr();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }

    /// Waits for a stdout line containing `pattern`.
    pub fn wait_for_stdout(&self, pattern: &str, timeout: Duration) -> anyhow::Result<String> {
        self.stdout.wait_for(pattern, timeout).ok_or_else(|| {
            anyhow!(
                "{} printed no line containing {pattern:?} within {timeout:?}; stderr ends:\n{}",
                self.name,
                self.stderr_tail(30)
            )
        })
    }

    /// Waits for a stderr line containing `pattern`.
    pub fn wait_for_stderr(&self, pattern: &str, timeout: Duration) -> anyhow::Result<String> {
        self.stderr.wait_for(pattern, timeout).ok_or_else(|| {
            anyhow!(
                "{} logged no line containing {pattern:?} within {timeout:?}; stderr ends:\n{}",
                self.name,
                self.stderr_tail(30)
            )
        })
    }

    /// Sends a signal by name (`TERM`, `INT`, `KILL`, `STOP`, ...) with the system's `kill`.
    pub fn signal(&self, signal: &str) -> anyhow::Result<()> {
        let status = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(self.pid().to_string())
            .status()
            .context("running kill")?;
        if !status.success() {
            bail!("kill -{signal} {} failed: {status}", self.pid());
        }
        Ok(())
    }

    /// SIGTERM: ask it to stop.
    pub fn terminate(&self) -> anyhow::Result<()> {
        self.signal("TERM")
    }

    /// SIGKILL, and reap it.
    pub fn kill(&mut self) -> anyhow::Result<ExitStatus> {
        if let Some(status) = self.status {
            return Ok(status);
        }
        self.child.kill().ok();
        let status = self.child.wait().context("reaping a killed child")?;
        self.status = Some(status);
        Ok(status)
    }

    /// Waits for it to exit by itself.
    pub fn wait_exit(&mut self, timeout: Duration) -> anyhow::Result<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.status {
                return Ok(status);
            }
            if let Some(status) = self.child.try_wait()? {
                self.status = Some(status);
                // Let the reader threads drain what is left in the pipes (the process has
                // exited; the pipes are already closed).
                std::thread::sleep(Duration::from_millis(50));
                return Ok(status);
            }
            if Instant::now() > deadline {
                bail!(
                    "{} did not exit within {timeout:?}; stderr ends:\n{}",
                    self.name,
                    self.stderr_tail(30)
                );
            }
            std::thread::sleep(Duration::from_millis(10)); // polling
        }
    }

    /// (VmRSS, VmHWM) in kB from `/proc/<pid>/status`, while it runs.
    pub fn resident_memory_kb(&self) -> anyhow::Result<(u64, u64)> {
        sightline_transport::process::memory_kb(Some(self.pid()))
            .ok_or_else(|| anyhow!("/proc/{}/status has no VmRSS/VmHWM", self.pid()))
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        if self.status.is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The test's own Zenoh session: a router listening on a free loopback port, which every
/// spawned process connects to (`-e <endpoint>`). Multicast scouting is off.
///
/// Routing: the router routes for its clients, and between a client and a peer. Two *peers*
/// that only connect to it (and listen nowhere) do not reach each other: peers expect to mesh
/// directly. So start at most one process under test as a peer and the rest with
/// `-m client`, or give each peer a `-l` endpoint of its own (`free_endpoint()`).
pub struct Hub {
    session: Session,
    endpoint: String,
}

impl Hub {
    pub async fn start() -> anyhow::Result<Self> {
        let endpoint = free_endpoint()?;
        let args = ZenohArgs {
            mode: Some(Mode::Router),
            listen: vec![endpoint.clone()],
            ..Default::default()
        };
        let session = within(
            "the test hub's session",
            WAIT,
            args.open(&DefaultEndpoints::default()),
        )
        .await??;
        Ok(Self { session, endpoint })
    }

    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }

    pub fn session(&self) -> &Session {
        &self.session
    }
}

/// One message received on a recorded stream.
#[derive(Debug, Clone)]
pub struct Received<T> {
    /// When the test received it (its own clock).
    pub at: Instant,
    pub message: T,
}

struct RecorderInner<T> {
    messages: Mutex<Vec<Received<T>>>,
    decode_errors: AtomicU64,
}

/// Records every message of one type published on a key, decoded and timestamped on receipt.
pub struct Recorder<T> {
    inner: Arc<RecorderInner<T>>,
    _subscriber: Subscriber<()>,
}

impl<T: WireMessage + Clone + Send + Sync + 'static> Recorder<T> {
    pub async fn start(session: &Session, key: String) -> anyhow::Result<Self> {
        let inner = Arc::new(RecorderInner {
            messages: Mutex::new(Vec::new()),
            decode_errors: AtomicU64::new(0),
        });
        let sink = Arc::clone(&inner);
        let subscriber = within(
            "a subscription",
            WAIT,
            session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    let at = Instant::now();
                    match T::decode(&sample.payload().to_bytes()) {
                        Ok(message) => sink
                            .messages
                            .lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .push(Received { at, message }),
                        Err(_) => {
                            sink.decode_errors.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                })
                .into_future(),
        )
        .await?
        .map_err(|e| anyhow!("subscribing to {key}: {e}"))?;
        Ok(Self {
            inner,
            _subscriber: subscriber,
        })
    }

    /// Everything received so far.
    pub fn snapshot(&self) -> Vec<Received<T>> {
        self.inner
            .messages
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    pub fn len(&self) -> usize {
        self.inner
            .messages
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn latest(&self) -> Option<Received<T>> {
        self.inner
            .messages
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .last()
            .cloned()
    }

    /// Buffers on the key that did not decode as `T`.
    pub fn decode_errors(&self) -> u64 {
        self.inner.decode_errors.load(Ordering::Relaxed)
    }

    /// Waits for a message received after `since` (if given) that satisfies `predicate`.
    pub async fn wait_for(
        &self,
        what: &str,
        timeout: Duration,
        since: Option<Instant>,
        predicate: impl Fn(&T) -> bool,
    ) -> anyhow::Result<Received<T>> {
        let found = within(what, timeout, async {
            loop {
                {
                    let messages = self
                        .inner
                        .messages
                        .lock()
                        .unwrap_or_else(|e| e.into_inner());
                    if let Some(hit) = messages
                        .iter()
                        .filter(|r| since.is_none_or(|s| r.at >= s))
                        .find(|r| predicate(&r.message))
                    {
                        return hit.clone();
                    }
                }
                tokio::time::sleep(Duration::from_millis(2)).await; // polling, under `within`
            }
        })
        .await?;
        Ok(found)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_planners_status_line_gives_the_frames_fused_per_camera() {
        let line = "planner_1 | INFO planner_service::service: 100 steps: 90 moves, 4 IK failures, \
                    target seen 99 (0 sightings rejected), 198 frames fused (external 99, wrist 98), \
                    step median 0.6 ms; dropped inputs: Counters { .. }";
        let fused = fused_by_camera(line).unwrap();
        assert_eq!(fused.get("external"), Some(&99));
        assert_eq!(fused.get("wrist"), Some(&98));
        assert_eq!(fused.len(), 2);
        assert_eq!(
            fused_by_camera("0 frames fused (none), step median 0.0 ms"),
            Some(Default::default())
        );
        assert_eq!(fused_by_camera("camera `wrist`: mount known"), None);
        assert_eq!(fused_by_camera("3 frames fused (wrist x)"), None);
    }
}
