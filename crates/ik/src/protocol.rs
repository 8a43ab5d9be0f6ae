//! The TRAC-IK benchmark protocol (Beeson & Ames, 2015): draw random joint vectors inside
//! the limits, take their forward-kinematics poses, and solve each from a different random
//! start. `sightline robot ik --random N` runs it.

use std::time::Instant;

use cpu_time::ThreadTime;
use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use sightline_robot::stats::quantile;

use crate::{IkError, RestartIk};

/// What the protocol measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProtocolReport {
    pub samples: usize,
    pub seed: u64,
    pub solved: usize,
    /// `solved / samples`.
    pub success_rate: f64,
    /// Wall-clock time per solve (solved or not), milliseconds.
    pub mean_ms: f64,
    pub median_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    /// The same in the thread's CPU time (what a solve costs, without the time spent
    /// waiting for a core on a shared machine), milliseconds.
    pub cpu_mean_ms: f64,
    pub cpu_median_ms: f64,
    pub cpu_p99_ms: f64,
    /// Attempts per solve (1: solved from the random start without a restart).
    pub mean_attempts: f64,
    /// Solves that the time budget ended.
    pub stopped_by_budget: usize,
}

/// Runs the protocol with `samples` poses. The goals and starts come from a ChaCha8
/// generator seeded with `seed`; solve `i` uses the restart seed `seed + i + 1`.
/// Single-threaded, so the times are one core's.
pub fn random_poses(ik: &RestartIk, samples: usize, seed: u64) -> Result<ProtocolReport, IkError> {
    let model = ik.model();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut times_ms = Vec::with_capacity(samples);
    let mut cpu_ms = Vec::with_capacity(samples);
    let (mut solved, mut attempts, mut stopped_by_budget) = (0usize, 0usize, 0usize);
    for i in 0..samples {
        let q_true = ik.random_configuration(&mut rng);
        let start = ik.random_configuration(&mut rng);
        let goal: Isometry3<f64> = model.world_from_base() * model.base_from_tip(&q_true)?;
        let began = Instant::now();
        let began_cpu = ThreadTime::now();
        let out = ik.solve(&goal, &start, seed.wrapping_add(i as u64 + 1), None)?;
        cpu_ms.push(began_cpu.elapsed().as_secs_f64() * 1e3);
        times_ms.push(began.elapsed().as_secs_f64() * 1e3);
        solved += usize::from(out.q.is_some());
        attempts += out.attempts;
        stopped_by_budget += usize::from(out.stopped_by_budget);
    }
    let n = samples.max(1) as f64;
    let mut sorted = times_ms.clone();
    sorted.sort_by(f64::total_cmp);
    let mut sorted_cpu = cpu_ms.clone();
    sorted_cpu.sort_by(f64::total_cmp);
    Ok(ProtocolReport {
        samples,
        seed,
        solved,
        success_rate: solved as f64 / n,
        mean_ms: times_ms.iter().sum::<f64>() / n,
        median_ms: quantile(&sorted, 0.5),
        p99_ms: quantile(&sorted, 0.99),
        max_ms: sorted.last().copied().unwrap_or(0.0),
        cpu_mean_ms: cpu_ms.iter().sum::<f64>() / n,
        cpu_median_ms: quantile(&sorted_cpu, 0.5),
        cpu_p99_ms: quantile(&sorted_cpu, 0.99),
        mean_attempts: attempts as f64 / n,
        stopped_by_budget,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RestartIkConfig;

    #[test]
    fn protocol_solves_the_shipped_iiwa() {
        let config = RestartIkConfig {
            time_budget_s: 10.0,
            ..RestartIkConfig::default()
        };
        let ik = RestartIk::new(sightline_robot::iiwa14::model().unwrap(), config).unwrap();
        let report = random_poses(&ik, 50, 9).unwrap();
        assert_eq!(report.samples, 50);
        assert!(report.solved >= 49, "{report:?}");
        assert!(report.median_ms <= report.p99_ms && report.p99_ms <= report.max_ms);
    }
}
