//! Saying things at a bearable rate, and the process's resident memory.

use std::time::{Duration, Instant};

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

/// Resident and peak resident memory of this process (MB), from `/proc/self/status`
/// (`VmRSS`, `VmHWM`); `None` where that file does not exist.
pub fn resident_memory_mb() -> Option<(f64, f64)> {
    memory_from_status("/proc/self/status")
}

/// The same for another process: `/proc/PID/status`; `None` once it is gone or off Linux.
pub fn process_memory_mb(pid: u32) -> Option<(f64, f64)> {
    memory_from_status(&format!("/proc/{pid}/status"))
}

fn memory_from_status(path: &str) -> Option<(f64, f64)> {
    let status = std::fs::read_to_string(path).ok()?;
    let field = |name: &str| -> Option<f64> {
        let line = status.lines().find(|l| l.starts_with(name))?;
        let kb: f64 = line[name.len()..]
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse()
            .ok()?;
        Some(kb / 1024.0)
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_throttle_says_changes_at_once_and_repeats_once_per_period() {
        let mut t = Throttle::new(Duration::from_secs(1));
        let t0 = Instant::now();
        assert_eq!(t.allow("a", t0), Some(0));
        assert_eq!(t.allow("a", t0 + Duration::from_millis(100)), None);
        assert_eq!(t.allow("a", t0 + Duration::from_millis(200)), None);
        assert_eq!(t.allow("a", t0 + Duration::from_millis(1100)), Some(2));
        assert_eq!(t.allow("b", t0 + Duration::from_millis(1150)), Some(0));
        t.reset();
        assert_eq!(t.allow("b", t0 + Duration::from_millis(1160)), Some(0));
    }

    #[test]
    fn resident_memory_is_read_on_linux() {
        if cfg!(target_os = "linux") {
            let (rss, peak) = resident_memory_mb().expect("/proc/self/status");
            assert!(rss > 0.0 && peak >= rss * 0.5, "{rss} {peak}");
            let (rss, peak) = process_memory_mb(std::process::id()).expect("/proc/PID/status");
            assert!(rss > 0.0 && peak >= rss * 0.5, "{rss} {peak}");
        }
    }
}
