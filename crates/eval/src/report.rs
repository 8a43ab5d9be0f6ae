//! Tables I and II in the paper's layout beside the paper's numbers, stage timings
//! (median and p99), and the JSON summary.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use sightline_planner::config::UConfiguration;
use sightline_sim::{Case, DetectionMode};

use crate::run::{EvalRun, TestResult};

/// The four numbers of one row of Tables I and II.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RowNumbers {
    /// Tests that ended in a collision (of the row's tests).
    pub collision_failures: u32,
    /// Average elapsed steps.
    pub elapsed_steps: f64,
    /// Average over tests of each test's IK failure rate over its elapsed steps.
    pub ik_failure_rate: f64,
    /// Average over tests of each test's tracking rate over its elapsed steps.
    pub tracking_rate: f64,
}

/// The paper's Tables I and II (50 tests per row).
pub fn paper_numbers(case: Case, configuration: UConfiguration) -> Option<RowNumbers> {
    use UConfiguration::{All, TrackOccl, TrackOcclCol, TrackOcclReach};
    let row = |f: u32, e: f64, ik: f64, tr: f64| RowNumbers {
        collision_failures: f,
        elapsed_steps: e,
        ik_failure_rate: ik,
        tracking_rate: tr,
    };
    Some(match (case, configuration) {
        (Case::Scenario1 { obstacles: 0 }, TrackOccl) => row(0, 100.0, 0.44, 0.82),
        (Case::Scenario1 { obstacles: 0 }, TrackOcclCol) => row(0, 100.0, 0.41, 0.83),
        (Case::Scenario1 { obstacles: 0 }, TrackOcclReach) => row(0, 100.0, 0.04, 0.98),
        (Case::Scenario1 { obstacles: 0 }, All) => row(0, 100.0, 0.06, 0.97),
        (Case::Scenario1 { obstacles: 1 }, TrackOccl) => row(41, 40.6, 0.32, 0.90),
        (Case::Scenario1 { obstacles: 1 }, TrackOcclCol) => row(33, 53.7, 0.67, 0.88),
        (Case::Scenario1 { obstacles: 1 }, TrackOcclReach) => row(43, 40.2, 0.05, 0.95),
        (Case::Scenario1 { obstacles: 1 }, All) => row(9, 90.2, 0.17, 0.93),
        (Case::Scenario1 { obstacles: 2 }, TrackOccl) => row(47, 39.6, 0.36, 0.91),
        (Case::Scenario1 { obstacles: 2 }, TrackOcclCol) => row(30, 62.4, 0.64, 0.88),
        (Case::Scenario1 { obstacles: 2 }, TrackOcclReach) => row(45, 44.2, 0.04, 0.93),
        (Case::Scenario1 { obstacles: 2 }, All) => row(12, 92.1, 0.16, 0.91),
        (Case::Scenario2Stop, TrackOccl) => row(3, 95.4, 0.74, 0.50),
        (Case::Scenario2Stop, TrackOcclCol) => row(0, 100.0, 0.86, 0.77),
        (Case::Scenario2Stop, TrackOcclReach) => row(0, 100.0, 0.10, 0.77),
        (Case::Scenario2Stop, All) => row(0, 100.0, 0.06, 0.90),
        (Case::Scenario2Move, TrackOccl) => row(6, 90.9, 0.55, 0.71),
        (Case::Scenario2Move, TrackOcclCol) => row(1, 98.7, 0.72, 0.69),
        (Case::Scenario2Move, TrackOcclReach) => row(0, 100.0, 0.11, 0.89),
        (Case::Scenario2Move, All) => row(0, 100.0, 0.25, 0.90),
        _ => return None,
    })
}

/// One row: a case and a configuration over its seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub case: String,
    pub configuration: UConfiguration,
    pub label: String,
    pub tests: u32,
    pub ours: RowNumbers,
    pub paper: Option<RowNumbers>,
    /// Collision failures by the drawn speed of the nearest obstacle at the collision,
    /// in bins of 0.1 m/s from 0.8 m/s (scenario 1's Fig. 7).
    pub failures_by_speed: Vec<u32>,
    #[serde(default)]
    pub diagnostics: RowDiagnostics,
    /// With rendered detection: what the detector found against the geometric verdict.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detection: Option<RowDetection>,
}

/// Rendered detection in one row (averages over tests of per-test shares of the elapsed
/// steps, like the tracking rate; errors over every found step of the row).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RowDetection {
    /// Steps in which the geometric detection would have read a marker.
    pub geometric_visible_rate: f64,
    /// Steps the detector found the target (the row's tracking rate).
    pub found_rate: f64,
    /// Steps geometrically readable that the detector missed.
    pub missed_visible_rate: f64,
    /// Steps the detector found that geometry calls unreadable (a face past 60°, or a
    /// face partly hidden whose centre is blocked).
    pub found_not_visible_rate: f64,
    /// Found steps' distance from the found to the true target centre: median, p95 (m),
    /// and the share above 5 cm.
    pub position_error_median_m: f64,
    pub position_error_p95_m: f64,
    pub position_error_over_5cm: f64,
    /// Found steps' reprojection error: median (px).
    pub reprojection_error_median_px: f64,
}

/// Of every step the geometric detection calls readable, the share the detector found,
/// by one quantity's bins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FoundByBin {
    pub label: String,
    pub steps: u32,
    pub found: u32,
}

/// Where the rendered detection fails: found shares of the geometrically readable steps by
/// distance, by the best face's angle and by motion.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DetectionBreakdown {
    pub by_distance: Vec<FoundByBin>,
    pub by_face_angle: Vec<FoundByBin>,
    pub by_camera_turn: Vec<FoundByBin>,
    pub by_relative_speed: Vec<FoundByBin>,
}

/// How often the back-off acted in a row (averages over tests of per-test shares of the
/// elapsed steps, like the IK failure rate).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RowDiagnostics {
    /// Steps whose IK failed the optimiser's full step Δ (where the paper's planner
    /// would have held); the IK failure rate is this less the steps the back-off rescued.
    pub full_step_ik_failure_rate: f64,
    /// Steps that commanded a fraction of Δ below 1.
    pub backed_off_rate: f64,
    /// Steps whose IK met no goal and that sent the arm to the closest configuration the
    /// IK reached (counted as IK failures).
    #[serde(default)]
    pub closest_rate: f64,
    /// Steps whose sighting the planner's target gate turned away.
    #[serde(default)]
    pub target_rejected_rate: f64,
    /// Why the target was missed, as shares of the elapsed steps (the tracking rate is one
    /// less their sum, with the lost frames and the image detector's own misses).
    #[serde(default)]
    pub misses: MissShares,
}

/// The steps the wrist camera missed the target, by cause (shares of the elapsed steps,
/// averaged over tests like the tracking rate).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MissShares {
    /// Every readable face hidden behind an obstacle, the arm or the pedestal.
    pub occluded: f64,
    /// Outside the image (or behind the camera).
    pub out_of_view: f64,
    /// No face within the detection's angle.
    pub not_facing: f64,
    /// Nearer or farther than the camera's range.
    pub out_of_range: f64,
    /// Lost frames, and the image detector's misses and refusals.
    pub other: f64,
}

/// How the run's method was set, for the record (`--json` and the printed header).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MethodSettings {
    /// The back-off's fractions after the full step; `None`: off (the paper's hold).
    pub backoff_fractions: Option<Vec<f64>>,
    /// `position` (V(p), the paper's) or `pose` (V(p, R)); `None` without a map.
    pub reach_mode: Option<String>,
    /// How commands reach the simulated arm (`ramp`, `target`).
    pub command_mode: Option<String>,
    /// The arm's start joints (the scenario file's).
    pub initial_joints_rad: Vec<f64>,
    /// What F_occl's d_Λ is inside an obstacle (`lateral`, `field`); `None` when unset.
    #[serde(default)]
    pub occlusion_penetration: Option<String>,
    /// When no fraction of Δ is met, the arm goes to the IK's closest configuration.
    #[serde(default)]
    pub closest: bool,
    /// How far ahead the optimiser's distance field is predicted, seconds (0: now).
    #[serde(default)]
    pub prediction_horizon_s: f64,
}

impl MethodSettings {
    /// One line for the printed header.
    pub fn describe(&self) -> String {
        let backoff = match &self.backoff_fractions {
            Some(f) => format!(
                "back-off on (1, {})",
                f.iter()
                    .map(|v| format!("{v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            None => "back-off off (the paper's hold)".to_owned(),
        };
        let backoff = match (&self.backoff_fractions, self.closest) {
            (Some(_), true) => format!("{backoff}, then the IK's closest configuration"),
            (Some(_), false) => format!("{backoff}, then hold"),
            (None, _) => backoff,
        };
        let reach = match self.reach_mode.as_deref() {
            Some("pose") => "F_reach reads V(p, R)",
            Some(_) => "F_reach reads V(p)",
            None => "no reachability map",
        };
        format!(
            "{backoff}; {reach}; occlusion penetration: {}; field predicted {} s ahead; commands: {}; start joints [{}]",
            self.occlusion_penetration.as_deref().unwrap_or("-"),
            self.prediction_horizon_s,
            self.command_mode.as_deref().unwrap_or("-"),
            self.initial_joints_rad
                .iter()
                .map(|v| format!("{v:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

/// Median and p99 of one stage over every step (µs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageStats {
    pub median_us: f64,
    pub p99_us: f64,
    pub samples: usize,
}

/// Every stage's statistics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stages {
    pub decode: StageStats,
    pub fusion: StageStats,
    pub sdf: StageStats,
    pub optimize: StageStats,
    pub ik: StageStats,
    pub step: StageStats,
    /// The simulator's own work per step: rendering and encoding both cameras.
    pub sim_render: StageStats,
    pub sim_encode: StageStats,
    /// The wrist camera's detection per step: with rendered detection, making the image
    /// and reading it; and the reading alone (AprilTag, corners, pose, fusion).
    #[serde(default)]
    pub sim_detect: StageStats,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detector: Option<StageStats>,
}

/// The whole evaluation's numbers, as `--json` writes them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub controller: String,
    pub resolution: [u32; 2],
    pub seeds: Vec<u64>,
    pub threads: usize,
    pub wall_s: f64,
    pub rows: Vec<Row>,
    pub stages: Stages,
    #[serde(default)]
    pub method: MethodSettings,
    /// How the wrist camera's detection was made.
    #[serde(default)]
    pub detection: DetectionMode,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detection_breakdown: Option<DetectionBreakdown>,
    /// Every test's metrics, in plan order (what the rows average).
    #[serde(default)]
    pub tests: Vec<TestLine>,
}

/// One test's four metrics, for per-seed analysis of a row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestLine {
    pub case: String,
    pub configuration: UConfiguration,
    pub seed: u64,
    pub metrics: sightline_sim::TestMetrics,
}

pub use sightline_robot::stats::quantile;

fn stats(mut values: Vec<f64>) -> StageStats {
    values.retain(|v| v.is_finite());
    values.sort_by(f64::total_cmp);
    StageStats {
        median_us: quantile(&values, 0.5),
        p99_us: quantile(&values, 0.99),
        samples: values.len(),
    }
}

/// The row's numbers from its tests.
pub fn row_numbers(tests: &[&TestResult]) -> RowNumbers {
    RowNumbers {
        collision_failures: tests.iter().filter(|t| t.metrics.collided).count() as u32,
        elapsed_steps: mean_over(tests, |t| f64::from(t.metrics.elapsed_steps)),
        ik_failure_rate: mean_over(tests, |t| t.metrics.ik_failure_rate),
        tracking_rate: mean_over(tests, |t| t.metrics.tracking_rate),
    }
}

/// The mean of `f` over a row's tests (0 for no tests).
fn mean_over(tests: &[&TestResult], f: impl Fn(&TestResult) -> f64) -> f64 {
    tests.iter().map(|t| f(t)).sum::<f64>() / tests.len().max(1) as f64
}

/// The share of `items` for which `f` holds (0 for none).
fn share_of<T>(items: &[T], f: impl Fn(&T) -> bool) -> f64 {
    items.iter().filter(|i| f(i)).count() as f64 / items.len().max(1) as f64
}

/// The row's back-off figures from its tests.
pub fn row_diagnostics(tests: &[&TestResult]) -> RowDiagnostics {
    let share =
        |f: fn(&crate::StepDiagnostics) -> bool| mean_over(tests, |t| share_of(&t.diagnostics, f));
    RowDiagnostics {
        full_step_ik_failure_rate: share(|d| d.full_step_ik_failed),
        backed_off_rate: share(|d| d.step_fraction.is_some_and(|f| f < 1.0)),
        closest_rate: share(|d| d.closest_commanded),
        target_rejected_rate: share(|d| d.target_rejected),
        misses: miss_shares(tests),
    }
}

/// The row's misses by cause.
fn miss_shares(tests: &[&TestResult]) -> MissShares {
    use sightline_sim::detect::Miss;
    let share =
        |f: fn(Miss) -> bool| mean_over(tests, |t| share_of(&t.records, |r| r.miss.is_some_and(f)));
    MissShares {
        occluded: share(|m| m == Miss::Occluded),
        out_of_view: share(|m| m == Miss::OutOfView),
        not_facing: share(|m| m == Miss::NotFacing),
        out_of_range: share(|m| m == Miss::OutOfRange),
        other: share(|m| matches!(m, Miss::NoFrame | Miss::NotDetected | Miss::BadInput)),
    }
}

/// The row's rendered-detection figures, `None` when its tests ran geometric detection.
pub fn row_detection(tests: &[&TestResult]) -> Option<RowDetection> {
    if !tests
        .iter()
        .any(|t| t.records.iter().any(|r| r.rendered.is_some()))
    {
        return None;
    }
    let share = |f: fn(&sightline_sim::StepRecord, &sightline_sim::RenderedStep) -> bool| {
        mean_over(tests, |t| {
            share_of(&t.records, |r| r.rendered.as_ref().is_some_and(|d| f(r, d)))
        })
    };
    let found_steps = || {
        tests
            .iter()
            .flat_map(|t| t.records.iter())
            .filter_map(|r| r.rendered.as_ref())
    };
    let mut position: Vec<f64> = found_steps().filter_map(|d| d.position_error_m).collect();
    position.sort_by(f64::total_cmp);
    let mut reprojection: Vec<f64> = found_steps()
        .filter_map(|d| d.reprojection_error_px)
        .collect();
    reprojection.sort_by(f64::total_cmp);
    Some(RowDetection {
        geometric_visible_rate: share(|_, d| d.geometric_visible),
        found_rate: share(|r, _| r.detected),
        missed_visible_rate: share(|r, d| d.geometric_visible && !r.detected),
        found_not_visible_rate: share(|r, d| !d.geometric_visible && r.detected),
        position_error_median_m: quantile(&position, 0.5),
        position_error_p95_m: quantile(&position, 0.95),
        position_error_over_5cm: share_of(&position, |&e| e > 0.05),
        reprojection_error_median_px: quantile(&reprojection, 0.5),
    })
}

/// Found shares of the geometrically readable steps of every test, by bins.
pub fn detection_breakdown(run: &EvalRun) -> Option<DetectionBreakdown> {
    let steps: Vec<(&sightline_sim::StepRecord, &sightline_sim::RenderedStep)> = run
        .tests
        .iter()
        .flat_map(|t| t.records.iter())
        .filter_map(|r| r.rendered.as_ref().map(|d| (r, d)))
        .filter(|(_, d)| d.geometric_visible)
        .collect();
    if steps.is_empty() {
        return None;
    }
    let bins =
        |edges: &[f64],
         unit: &str,
         value: &dyn Fn(&sightline_sim::StepRecord, &sightline_sim::RenderedStep) -> f64| {
            let mut out: Vec<FoundByBin> = (0..=edges.len())
                .map(|i| FoundByBin {
                    label: match i {
                        0 => format!("< {}{unit}", edges[0]),
                        i if i == edges.len() => format!(">= {}{unit}", edges[i - 1]),
                        i => format!("{}-{}{unit}", edges[i - 1], edges[i]),
                    },
                    steps: 0,
                    found: 0,
                })
                .collect();
            for (r, d) in &steps {
                let v = value(r, d);
                let i = edges.iter().take_while(|&&e| v >= e).count();
                out[i].steps += 1;
                out[i].found += u32::from(r.detected);
            }
            out
        };
    Some(DetectionBreakdown {
        by_distance: bins(&[0.5, 0.75, 1.0, 1.25, 1.5], " m", &|r, _| {
            r.target_distance_m
        }),
        by_face_angle: bins(&[20.0, 35.0, 45.0, 55.0], "°", &|_, d| {
            d.best_face_angle_deg
        }),
        by_camera_turn: bins(&[0.25, 0.5, 1.0, 2.0], " rad/s", &|_, d| {
            d.camera_turn_rad_per_s
        }),
        by_relative_speed: bins(&[0.25, 0.5, 1.0, 2.0], " m/s", &|_, d| {
            d.relative_speed_m_per_s
        }),
    })
}

fn failures_by_speed(tests: &[&TestResult]) -> Vec<u32> {
    let mut bins = vec![0u32; 4];
    for t in tests.iter().filter(|t| t.metrics.collided) {
        let speed = t
            .records
            .last()
            .and_then(|r| r.nearest_obstacle_id)
            .and_then(|id| t.obstacle_speeds_m_per_s.get(id as usize).copied());
        if let Some(speed) = speed {
            let bin = (((speed - 0.8) / 0.1).floor().max(0.0) as usize).min(bins.len() - 1);
            bins[bin] += 1;
        }
    }
    bins
}

/// Aggregates a run into rows (plan order of cases and configurations) and stage times.
pub fn summarize(run: &EvalRun, controller: &str, resolution: [u32; 2], seeds: &[u64]) -> Summary {
    let mut keys: Vec<(Case, UConfiguration)> = Vec::new();
    for t in &run.tests {
        let key = (t.spec.case, t.spec.configuration);
        if !keys.contains(&key) {
            keys.push(key);
        }
    }
    let rows = keys
        .iter()
        .map(|&(case, configuration)| {
            let tests: Vec<&TestResult> = run
                .tests
                .iter()
                .filter(|t| t.spec.case == case && t.spec.configuration == configuration)
                .collect();
            Row {
                case: case.name(),
                configuration,
                label: configuration.label().to_owned(),
                tests: tests.len() as u32,
                ours: row_numbers(&tests),
                paper: paper_numbers(case, configuration),
                failures_by_speed: failures_by_speed(&tests),
                diagnostics: row_diagnostics(&tests),
                detection: row_detection(&tests),
            }
        })
        .collect();
    let all = |f: &dyn Fn(&TestResult) -> Vec<f64>| stats(run.tests.iter().flat_map(f).collect());
    let stages = Stages {
        decode: all(&|t| t.timings.stages.iter().map(|s| s.decode_us).collect()),
        fusion: all(&|t| t.timings.stages.iter().map(|s| s.fusion_us).collect()),
        sdf: all(&|t| t.timings.stages.iter().map(|s| s.sdf_us).collect()),
        optimize: all(&|t| t.timings.stages.iter().map(|s| s.optimize_us).collect()),
        ik: all(&|t| t.timings.stages.iter().map(|s| s.ik_us).collect()),
        step: all(&|t| t.timings.stages.iter().map(|s| s.total_us).collect()),
        sim_render: all(&|t| t.timings.render_us.clone()),
        sim_encode: all(&|t| t.timings.encode_us.clone()),
        sim_detect: all(&|t| t.timings.detect_us.clone()),
        detector: run
            .tests
            .iter()
            .any(|t| !t.timings.detector_us.is_empty())
            .then(|| all(&|t| t.timings.detector_us.clone())),
    };
    let detection_breakdown = detection_breakdown(run);
    Summary {
        controller: controller.to_owned(),
        resolution,
        seeds: seeds.to_vec(),
        threads: run.threads,
        wall_s: run.wall_s,
        rows,
        stages,
        method: MethodSettings::default(),
        detection: if detection_breakdown.is_some() {
            DetectionMode::Rendered
        } else {
            DetectionMode::Geometric
        },
        detection_breakdown,
        tests: run
            .tests
            .iter()
            .map(|t| TestLine {
                case: t.spec.case.name(),
                configuration: t.spec.configuration,
                seed: t.spec.seed,
                metrics: t.metrics.clone(),
            })
            .collect(),
    }
}

fn cell_f(ours: f64, paper: Option<f64>, decimals: usize) -> String {
    match paper {
        Some(p) => format!("{ours:>6.decimals$} ({p:>5.decimals$})"),
        None => format!("{ours:>6.decimals$} (    -)"),
    }
}

/// Tables I and II as text, each row "ours (paper)".
pub fn format_tables(summary: &Summary) -> String {
    let mut out = String::new();
    if !summary.method.initial_joints_rad.is_empty() {
        let _ = writeln!(out, "Method: {}\n", summary.method.describe());
    }
    type Table<'a> = (&'a str, &'a str, fn(&str) -> bool);
    let tables: [Table<'_>; 2] = [
        (
            "Table I: scenario 1, obstacles passing between arm and target",
            "# obst",
            |c| c.starts_with("s1-"),
        ),
        (
            "Table II: scenario 2, an obstacle stops in the line of sight",
            "T",
            |c| c.starts_with("s2-"),
        ),
    ];
    for (title, first, belongs) in tables {
        let rows: Vec<&Row> = summary.rows.iter().filter(|r| belongs(&r.case)).collect();
        if rows.is_empty() {
            continue;
        }
        let _ = writeln!(
            out,
            "{title} ({} controller; ours, the paper's in brackets)",
            summary.controller
        );
        let _ = writeln!(
            out,
            "{first:<7}| {:<35}| {:>16} | {:>16} | {:>16} | {:>16}",
            "U", "collision fails", "elapsed steps", "IK failure rate", "tracking rate"
        );
        let _ = writeln!(out, "{}", "-".repeat(120));
        let mut last_case = String::new();
        for row in rows {
            let case_cell = if row.case == last_case {
                String::new()
            } else {
                match row.case.as_str() {
                    "s2-stop" => "Stop".to_owned(),
                    "s2-move" => "Move".to_owned(),
                    c => c.trim_start_matches("s1-").to_owned(),
                }
            };
            last_case = row.case.clone();
            let p = row.paper;
            let fails = match p {
                Some(p) => format!(
                    "{:>3}/{:<3} ({:>4})",
                    row.ours.collision_failures, row.tests, p.collision_failures
                ),
                None => format!("{:>3}/{:<3} (   -)", row.ours.collision_failures, row.tests),
            };
            let _ = writeln!(
                out,
                "{case_cell:<7}| {:<35}| {fails:>16} | {:>16} | {:>16} | {:>16}",
                row.label,
                cell_f(row.ours.elapsed_steps, p.map(|p| p.elapsed_steps), 1),
                cell_f(row.ours.ik_failure_rate, p.map(|p| p.ik_failure_rate), 2),
                cell_f(row.ours.tracking_rate, p.map(|p| p.tracking_rate), 2),
            );
        }
        out.push('\n');
    }
    out
}

/// The back-off's figures per row: the IK failure rate on the full step, and the share of
/// steps that commanded a fraction of it; and why the target was missed. Empty when no row
/// ran an IK.
pub fn format_diagnostics(summary: &Summary) -> String {
    let mut out = String::new();
    if summary
        .rows
        .iter()
        .all(|r| r.diagnostics == RowDiagnostics::default())
    {
        return out;
    }
    let _ = writeln!(
        out,
        "Back-off and misses per row (IK failure rate on the optimiser's full step; share of steps backed off; IK failure; share of failed steps sent to the IK's closest configuration; the target missed, by cause, as shares of the elapsed steps)"
    );
    let _ = writeln!(
        out,
        "{:<8}| {:<35}| {:>14} | {:>14} | {:>12} | {:>12} | {:>14} | misses: {:>8} {:>8} {:>8} {:>8} {:>8}",
        "case",
        "U",
        "full-step IK",
        "backed off",
        "IK failure",
        "closest",
        "gate rejected",
        "occluded",
        "out view",
        "facing",
        "range",
        "other"
    );
    for r in &summary.rows {
        let _ = writeln!(
            out,
            "{:<8}| {:<35}| {:>14.2} | {:>14.2} | {:>12.3} | {:>12.3} | {:>14.3} |         {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
            r.case,
            r.label,
            r.diagnostics.full_step_ik_failure_rate,
            r.diagnostics.backed_off_rate,
            r.ours.ik_failure_rate,
            r.diagnostics.closest_rate,
            r.diagnostics.target_rejected_rate,
            r.diagnostics.misses.occluded,
            r.diagnostics.misses.out_of_view,
            r.diagnostics.misses.not_facing,
            r.diagnostics.misses.out_of_range,
            r.diagnostics.misses.other
        );
    }
    out.push('\n');
    out
}

/// Rendered detection per row and where it fails. Empty with geometric detection.
pub fn format_detection(summary: &Summary) -> String {
    let mut out = String::new();
    if summary.rows.iter().all(|r| r.detection.is_none()) {
        return out;
    }
    let _ = writeln!(
        out,
        "Rendered detection per row (shares of steps; errors of found poses)"
    );
    let _ = writeln!(
        out,
        "{:<8}| {:<35}| {:>8} | {:>8} | {:>8} | {:>8} | {:>9} | {:>9} | {:>7} | {:>8}",
        "case",
        "U",
        "readable",
        "found",
        "missed",
        "extra",
        "pos med",
        "pos p95",
        ">5 cm",
        "reproj"
    );
    for r in &summary.rows {
        let Some(d) = r.detection else { continue };
        let _ = writeln!(
            out,
            "{:<8}| {:<35}| {:>8.3} | {:>8.3} | {:>8.3} | {:>8.3} | {:>7.1}mm | {:>7.1}mm | {:>7.3} | {:>6.2}px",
            r.case,
            r.label,
            d.geometric_visible_rate,
            d.found_rate,
            d.missed_visible_rate,
            d.found_not_visible_rate,
            d.position_error_median_m * 1e3,
            d.position_error_p95_m * 1e3,
            d.position_error_over_5cm,
            d.reprojection_error_median_px
        );
    }
    if let Some(b) = &summary.detection_breakdown {
        let _ = writeln!(
            out,
            "\nFound / geometrically readable steps, by one quantity at a time"
        );
        for (title, bins) in [
            ("distance", &b.by_distance),
            ("best face angle", &b.by_face_angle),
            ("camera turn rate", &b.by_camera_turn),
            ("target speed rel. camera", &b.by_relative_speed),
        ] {
            let cells: Vec<String> = bins
                .iter()
                .map(|bin| {
                    format!(
                        "{}: {}/{} ({:.2})",
                        bin.label,
                        bin.found,
                        bin.steps,
                        f64::from(bin.found) / f64::from(bin.steps.max(1))
                    )
                })
                .collect();
            let _ = writeln!(out, "  {title:<26}{}", cells.join(", "));
        }
    }
    out.push('\n');
    out
}

/// The stage timing table.
pub fn format_stages(summary: &Summary) -> String {
    let s = &summary.stages;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Stage times per step ({} controller, {}x{} cameras, {} threads, {:.0} s wall)",
        summary.controller,
        summary.resolution[0],
        summary.resolution[1],
        summary.threads,
        summary.wall_s
    );
    let _ = writeln!(out, "{:<28}{:>12}{:>12}", "stage", "median ms", "p99 ms");
    for (name, st) in [
        ("decode", s.decode),
        ("fusion", s.fusion),
        ("SDF", s.sdf),
        ("optimisation", s.optimize),
        ("IK", s.ik),
        ("whole step", s.step),
        ("sim: render both cameras", s.sim_render),
        ("sim: encode both cameras", s.sim_encode),
        ("sim: wrist detection", s.sim_detect),
    ]
    .into_iter()
    .chain(s.detector.map(|d| ("  of which AprilTag+pose", d)))
    {
        let _ = writeln!(
            out,
            "{name:<28}{:>12.3}{:>12.3}",
            st.median_us / 1e3,
            st.p99_us / 1e3
        );
    }
    out
}
