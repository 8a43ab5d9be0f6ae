//! What every Sightline process needs besides its session: stopping on a signal, saying
//! repeated things at a bearable rate, and its resident memory.

use std::collections::HashMap;
use std::time::{Duration, Instant};

/// The signal that asked the process to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shutdown {
    /// SIGINT (Ctrl-C).
    Interrupt,
    /// SIGTERM (docker stop, systemd, kill).
    Terminate,
}

impl Shutdown {
    pub fn name(self) -> &'static str {
        match self {
            Shutdown::Interrupt => "SIGINT",
            Shutdown::Terminate => "SIGTERM",
        }
    }
}

/// Resolves at the first SIGINT or SIGTERM. Called inside a Tokio runtime, it watches both
/// from the call on (a signal that arrives before the future is first polled is not lost);
/// outside one, from its first poll. A signal that cannot be watched is never reported; the
/// other still is.
pub fn shutdown_signal() -> impl std::future::Future<Output = Shutdown> + Send {
    use tokio::signal::unix::{Signal, SignalKind, signal};
    let eager = tokio::runtime::Handle::try_current().is_ok();
    let watch = |kind: SignalKind| eager.then(|| signal(kind).ok()).flatten();
    let (mut interrupt, mut terminate) = (
        watch(SignalKind::interrupt()),
        watch(SignalKind::terminate()),
    );
    async move {
        if !eager {
            interrupt = signal(SignalKind::interrupt()).ok();
            terminate = signal(SignalKind::terminate()).ok();
        }
        async fn next(s: &mut Option<Signal>) {
            match s {
                Some(s) => {
                    s.recv().await;
                }
                None => std::future::pending::<()>().await,
            }
        }
        tokio::select! {
            () = next(&mut interrupt) => Shutdown::Interrupt,
            () = next(&mut terminate) => Shutdown::Terminate,
        }
    }
}

/// The multi-threaded Tokio runtime every Sightline process runs on: two workers (the
/// machines it targets have few cores, and the real-time loops run on their own threads).
pub fn runtime() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
}

/// Lets a repeated message through when its reason changes, and otherwise at most once per
/// period, counting what it held back.
#[derive(Debug, Clone)]
pub struct Throttle {
    period: Duration,
    last: Option<(Instant, &'static str)>,
    held_back: u64,
}

impl Throttle {
    pub fn new(period: Duration) -> Self {
        Throttle {
            period,
            last: None,
            held_back: 0,
        }
    }

    /// `Some(n)` when a message of kind `kind` should be said now, `n` being how many were
    /// held back since the last one said; `None` to stay quiet.
    pub fn allow(&mut self, kind: &'static str, now: Instant) -> Option<u64> {
        let due = match self.last {
            None => true,
            Some((at, last_kind)) => last_kind != kind || now.duration_since(at) >= self.period,
        };
        if due {
            self.last = Some((now, kind));
            Some(std::mem::take(&mut self.held_back))
        } else {
            self.held_back += 1;
            None
        }
    }

    /// Forgets the last message, so the next one of any kind is said.
    pub fn reset(&mut self) {
        self.last = None;
        self.held_back = 0;
    }
}

/// A warning at most once per period for each kind, independently of the others.
#[derive(Debug, Clone)]
pub struct PerKind {
    last: HashMap<&'static str, Instant>,
    every: Duration,
}

impl PerKind {
    pub fn new(every: Duration) -> Self {
        Self {
            last: HashMap::new(),
            every,
        }
    }

    /// True when a message of `kind` may be said now.
    pub fn ready(&mut self, kind: &'static str) -> bool {
        let now = Instant::now();
        match self.last.get(kind) {
            Some(t) if now.duration_since(*t) < self.every => false,
            _ => {
                self.last.insert(kind, now);
                true
            }
        }
    }
}

/// Resident and peak resident memory (`VmRSS`, `VmHWM`, kB) of process `pid`, this one
/// when `None`, from `/proc/PID/status`; `None` once it is gone or off Linux.
pub fn memory_kb(pid: Option<u32>) -> Option<(u64, u64)> {
    let path = match pid {
        Some(pid) => format!("/proc/{pid}/status"),
        None => "/proc/self/status".to_owned(),
    };
    let status = std::fs::read_to_string(path).ok()?;
    let field = |name: &str| -> Option<u64> {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse().ok())
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

/// [`memory_kb`] in MB (MiB).
pub fn memory_mb(pid: Option<u32>) -> Option<(f64, f64)> {
    memory_kb(pid).map(|(rss, hwm)| (rss as f64 / 1024.0, hwm as f64 / 1024.0))
}

/// CPU time (user + system, seconds) a process has used so far, from `/proc/<pid>/stat`
/// (this process's with `None`); `None` where there is no procfs or no such process.
pub fn cpu_seconds(pid: Option<u32>) -> Option<f64> {
    let path = match pid {
        Some(pid) => format!("/proc/{pid}/stat"),
        None => "/proc/self/stat".to_owned(),
    };
    let stat = std::fs::read_to_string(path).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count from after it.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of the line, 12 and 13 after the name.
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    // USER_HZ is 100 on every Linux ABI Sightline runs on (sysconf(_SC_CLK_TCK)).
    Some(ticks as f64 / 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_throttle_says_changes_at_once_and_repeats_once_per_period() {
        let mut t = Throttle::new(Duration::from_secs(1));
        let t0 = Instant::now();
        assert_eq!(t.allow("a", t0), Some(0));
        assert_eq!(t.allow("a", t0 + Duration::from_millis(500)), None);
        assert_eq!(t.allow("a", t0 + Duration::from_millis(600)), None);
        assert_eq!(t.allow("a", t0 + Duration::from_millis(1000)), Some(2));
        assert_eq!(t.allow("b", t0 + Duration::from_millis(1100)), Some(0));
        t.reset();
        assert_eq!(t.allow("b", t0 + Duration::from_millis(1200)), Some(0));
    }

    #[test]
    fn each_kind_has_its_own_period() {
        let mut w = PerKind::new(Duration::from_secs(60));
        assert!(w.ready("a"));
        assert!(!w.ready("a"));
        assert!(w.ready("b"));
    }

    #[test]
    fn this_process_has_a_resident_size_on_linux() {
        if cfg!(target_os = "linux") {
            let (rss, hwm) = memory_kb(None).expect("/proc/self/status");
            assert!(rss > 0 && hwm >= rss, "{rss} {hwm}");
            let (mb, _) = memory_mb(Some(std::process::id())).unwrap();
            assert!(mb > 0.0);
        }
        assert_eq!(memory_kb(Some(u32::MAX)), None);
    }

    #[test]
    fn this_process_has_used_cpu_time_on_linux() {
        if cfg!(target_os = "linux") {
            let before = cpu_seconds(None).expect("/proc/self/stat");
            let spin = Instant::now();
            let mut x = 0u64;
            while spin.elapsed() < Duration::from_millis(300) {
                x = x.wrapping_mul(31).wrapping_add(1);
            }
            std::hint::black_box(x);
            let after = cpu_seconds(Some(std::process::id())).expect("/proc/<pid>/stat");
            assert!(after >= before + 0.1, "{before} -> {after}");
        }
        assert_eq!(cpu_seconds(Some(u32::MAX)), None);
    }
}
