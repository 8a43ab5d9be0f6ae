//! A fixed seed gives the same numbers run to run and whatever the thread count.

use sightline_eval::{
    ControllerFactory, EvalPlan, EvalRun, RunOptions, ScriptedSweepFactory, run_plan, summarize,
};
use sightline_planner::config::UConfiguration;
use sightline_sim::{Case, ScenarioFile};

fn plan() -> EvalPlan {
    // Small images keep the test quick; the loop is the same at any resolution.
    let scenario = ScenarioFile::paper()
        .with_resolution(80, 60)
        .expect("valid resolution");
    EvalPlan {
        cases: vec![Case::Scenario1 { obstacles: 2 }, Case::Scenario2Move],
        configurations: vec![UConfiguration::All],
        seeds: vec![0, 1, 2, 3],
        ..EvalPlan::paper(scenario)
    }
}

/// The plan on `threads` threads, without a progress bar.
fn run_quietly(plan: &EvalPlan, factory: &dyn ControllerFactory, threads: usize) -> EvalRun {
    run_plan(
        plan,
        factory,
        RunOptions {
            threads,
            progress: false,
        },
    )
    .expect("runs")
}

#[test]
fn a_seed_gives_the_same_results_with_one_or_two_threads_and_run_to_run() {
    let plan = plan();
    let factory = ScriptedSweepFactory::default();
    let run = |threads| run_quietly(&plan, &factory, threads);
    let one = run(1);
    let two = run(2);
    let again = run(2);
    assert_eq!(one.tests.len(), 8);
    for ((a, b), c) in one.tests.iter().zip(&two.tests).zip(&again.tests) {
        assert_eq!(a.outcome(), b.outcome());
        assert_eq!(a.outcome(), c.outcome());
    }
    let rows = |r| summarize(r, "scripted", [80, 60], &plan.seeds).rows;
    assert_eq!(rows(&one), rows(&two));
    // And the seeds really differ from one another.
    assert_ne!(one.tests[0].records, one.tests[1].records);
}

#[test]
fn rendered_detection_gives_the_same_results_run_to_run_and_finds_the_target() {
    use sightline_eval::PlannerFactory;
    use sightline_sim::DetectionMode;
    // 320x240: the cube's tags are big enough to read from the start pose.
    let scenario = ScenarioFile::paper()
        .with_resolution(320, 240)
        .expect("valid resolution");
    // No obstacles: the target is in clear view (the geometric detection reads it in
    // every step of these seeds), so a low rate would be the detector's failure.
    let mut plan = EvalPlan {
        cases: vec![Case::Scenario1 { obstacles: 0 }],
        configurations: vec![UConfiguration::TrackOccl],
        seeds: vec![0, 1],
        ..EvalPlan::paper(scenario)
    };
    plan.sim_options.detection = DetectionMode::Rendered;
    let factory = PlannerFactory::new(None);
    let run = |threads| run_quietly(&plan, &factory, threads);
    let one = run(1);
    let two = run(2);
    for (a, b) in one.tests.iter().zip(&two.tests) {
        assert_eq!(a.outcome(), b.outcome());
        // Every record carries the detector's view beside the geometric verdict.
        assert!(a.records.iter().all(|r| r.rendered.is_some()));
        assert!(
            a.metrics.tracking_rate > 0.8,
            "seed {}: tracking {}",
            a.spec.seed,
            a.metrics.tracking_rate
        );
        // Found poses are close to the truth.
        let errors: Vec<f64> = a
            .records
            .iter()
            .filter_map(|r| r.rendered.as_ref().and_then(|d| d.position_error_m))
            .collect();
        assert!(!errors.is_empty());
        let mut sorted = errors.clone();
        sorted.sort_by(f64::total_cmp);
        assert!(
            sorted[sorted.len() / 2] < 0.02,
            "median error {}",
            sorted[sorted.len() / 2]
        );
    }
    let summary = summarize(&one, "planner", [320, 240], &plan.seeds);
    assert_eq!(summary.detection, DetectionMode::Rendered);
    assert!(summary.rows[0].detection.is_some());
    assert!(summary.stages.detector.is_some_and(|d| d.samples > 0));
}
