//! Lock-step evaluation: reproduces the paper's Tables I and II.
//!
//! - [`controller`]: the seam ([`Controller`], [`ControllerFactory`]) and two baseline
//!   controllers (hold still, scripted sweep).
//! - [`planner`]: the planner's control step behind the seam ([`PlannerFactory`]).
//! - [`run`]: a plan of tests (cases × configurations × seeds) run on a thread pool, one test
//!   per worker, deterministic for a seed whatever the thread count.
//! - [`observer`]: watching a test without changing it ([`TestObserver`]: a recording).
//! - [`report`]: Tables I and II beside the paper's numbers, stage times, the JSON summary.
//! - [`svg`]: the plots `--report` writes.

pub mod controller;
pub mod observer;
pub mod planner;
pub mod report;
pub mod run;
pub mod start;
pub mod svg;

use std::path::{Path, PathBuf};

pub use controller::{
    ControlOutput, Controller, ControllerError, ControllerFactory, HoldStill, HoldStillFactory,
    ScriptedSweep, ScriptedSweepFactory, StepDiagnostics, StepTimings, TestSpec,
};
pub use observer::{ObserverError, ObserverFactory, TestObserver};
pub use planner::{
    CommandMode, PlannerController, PlannerFactory, ReachProvider, load_reach_map, reach_provider,
};
pub use report::{
    DetectionBreakdown, FoundByBin, MethodSettings, MissShares, Row, RowDetection, RowDiagnostics,
    RowNumbers, Summary, TestLine, format_detection, format_diagnostics, format_stages,
    format_tables, paper_numbers, quantile, summarize,
};
pub use run::{
    EvalError, EvalPlan, EvalRun, RunOptions, TestResult, run_plan, run_plan_observed, run_test,
    run_test_observed,
};

/// Errors writing a report.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {source}")]
pub struct ReportError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

/// The test whose trace the report plots: the first test of the paper's method with
/// obstacles, else the first with obstacles, else the first test.
pub fn trace_test(run: &EvalRun) -> Option<&TestResult> {
    use sightline_planner::config::UConfiguration;
    run.tests
        .iter()
        .find(|t| {
            t.spec.configuration == UConfiguration::All
                && !t.obstacle_speeds_m_per_s.is_empty()
                && t.records.iter().any(|r| r.nearest_obstacle_m.is_some())
        })
        .or_else(|| {
            run.tests
                .iter()
                .find(|t| t.records.iter().any(|r| r.nearest_obstacle_m.is_some()))
        })
        .or_else(|| run.tests.first())
}

/// Writes the SVG plots and the summary JSON into `dir`; returns the files written.
pub fn write_report(
    dir: &Path,
    summary: &Summary,
    run: &EvalRun,
    duration_s: f64,
) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError {
        path: dir.to_owned(),
        source,
    })?;
    let mut files = vec![
        (
            "tracking_rate.svg",
            svg::rows_bar_chart(
                "Tracking rate per configuration of U",
                "tracking rate",
                summary,
                |r, _| r.tracking_rate,
            ),
        ),
        (
            "ik_failure_rate.svg",
            svg::rows_bar_chart(
                "IK failure rate per configuration of U",
                "IK failure rate",
                summary,
                |r, _| r.ik_failure_rate,
            ),
        ),
        (
            "collision_failures.svg",
            svg::rows_bar_chart(
                "Share of tests failed by collision per configuration of U",
                "failures / tests",
                summary,
                |r, tests| f64::from(r.collision_failures) / f64::from(tests.max(1)),
            ),
        ),
    ];
    if let Some(test) = trace_test(run) {
        let title = format!(
            "Trace: {} / {} / seed {}",
            test.spec.case,
            test.spec.configuration.label(),
            test.spec.seed
        );
        files.push((
            "trace.svg",
            svg::trace_plot(&title, &test.records, duration_s),
        ));
    }
    let mut written = Vec::new();
    for (name, text) in files {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(|source| ReportError {
            path: path.clone(),
            source,
        })?;
        written.push(path);
    }
    Ok(written)
}
