//! A fixed seed gives the same numbers run to run and whatever the thread count.

use sightline_eval::{EvalPlan, RunOptions, ScriptedSweepFactory, run_plan, summarize};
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

#[test]
fn a_seed_gives_the_same_results_with_one_or_two_threads_and_run_to_run() {
    let plan = plan();
    let factory = ScriptedSweepFactory::default();
    let run = |threads| {
        run_plan(
            &plan,
            &factory,
            RunOptions {
                threads,
                progress: false,
            },
        )
        .expect("runs")
    };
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
