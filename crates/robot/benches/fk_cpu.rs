//! `robot fk (thread CPU time)`: the `fk` bench's target measured in the benchmark thread's
//! CPU time instead of wall time, so that a machine shared with other work (the 2-core VM
//! runs several builds at once) does not count the time spent waiting for a core.
//!
//! Run: `cargo bench -p sightline-robot --bench fk_cpu`.

use std::time::Duration;

use cpu_time::ThreadTime;
use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, criterion_group, criterion_main};

/// Criterion measurement: CPU time of the calling thread (`CLOCK_THREAD_CPUTIME_ID`).
struct ThreadCpuTime;

static WALL: WallTime = WallTime;

impl Measurement for ThreadCpuTime {
    type Intermediate = ThreadTime;
    type Value = Duration;

    fn start(&self) -> ThreadTime {
        ThreadTime::now()
    }

    fn end(&self, started: ThreadTime) -> Duration {
        started.elapsed()
    }

    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }

    fn zero(&self) -> Duration {
        Duration::ZERO
    }

    fn to_f64(&self, value: &Duration) -> f64 {
        value.as_nanos() as f64
    }

    fn formatter(&self) -> &dyn ValueFormatter {
        WALL.formatter()
    }
}

mod workload;

fn bench_fk_cpu(c: &mut Criterion<ThreadCpuTime>) {
    let mut w = workload::IiwaFk::new();
    let mut group = c.benchmark_group("robot fk (thread CPU time)");
    group
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    group.bench_function("fk_all + tip jacobian_from_poses (iiwa14, 7 dof)", |b| {
        b.iter(|| w.fk_all_and_tip_jacobian())
    });
    group.bench_function("fk_all (iiwa14, 11 links)", |b| b.iter(|| w.fk_all()));
    group.finish();
}

fn cpu_criterion() -> Criterion<ThreadCpuTime> {
    Criterion::default().with_measurement(ThreadCpuTime)
}

criterion_group! {
    name = benches;
    config = cpu_criterion();
    targets = bench_fk_cpu
}
criterion_main!(benches);
