//! The planner's control step runs behind the seam: it sees the frames and the detection,
//! runs its IK, and moves the arm.

use sightline_eval::{EvalPlan, PlannerFactory, TestSpec, run_test};
use sightline_planner::config::UConfiguration;
use sightline_sim::metrics::IkOutcomeKind;
use sightline_sim::{Case, ScenarioFile};

#[test]
fn the_planner_steps_the_arm_through_a_test() {
    let scenario = ScenarioFile::paper()
        .with_resolution(80, 60)
        .expect("valid resolution");
    let plan = EvalPlan::paper(scenario);
    let spec = TestSpec {
        case: Case::Scenario1 { obstacles: 0 },
        configuration: UConfiguration::TrackOccl,
        seed: 0,
    };
    let result = run_test(&plan, &spec, &PlannerFactory::new(None)).expect("runs");
    assert_eq!(result.metrics.elapsed_steps, 100);
    let ran = result
        .records
        .iter()
        .filter(|r| r.ik != IkOutcomeKind::NotRun)
        .count();
    assert!(ran > 50, "the IK ran in {ran} steps");
    assert!(result.records.iter().any(|r| r.terms.is_some()));
    // Every step reported its stage times.
    assert!(result.timings.stages.iter().all(|t| t.total_us > 0.0));
}

#[test]
fn f_reach_without_a_map_is_a_clear_error() {
    let scenario = ScenarioFile::paper()
        .with_resolution(80, 60)
        .expect("valid resolution");
    let plan = EvalPlan::paper(scenario);
    let spec = TestSpec {
        case: Case::Scenario2Stop,
        configuration: UConfiguration::All,
        seed: 0,
    };
    let error = run_test(&plan, &spec, &PlannerFactory::new(None)).expect_err("needs a map");
    assert!(error.to_string().contains("reachability"), "{error}");
}
