//! An observer sees every step of a test (the world before it, the observation and the
//! answer after it) and the result, and changes nothing: a plan run with observers gives
//! the outcome it gives without.

#![allow(clippy::unwrap_used)] // test code: a failure is a failed test

use std::sync::Mutex;

use sightline_eval::{
    ControlOutput, EvalPlan, ObserverError, ObserverFactory, RunOptions, ScriptedSweepFactory,
    TestObserver, TestResult, TestSpec, run_plan, run_plan_observed,
};
use sightline_planner::StepOutput;
use sightline_planner::config::UConfiguration;
use sightline_sim::{Case, Observation, ScenarioFile, Simulation};

#[derive(Default)]
struct Seen {
    /// Per finished test: (spec, steps before, steps after, the result's elapsed steps).
    tests: Vec<(TestSpec, u32, u32, u32)>,
}

struct Counting<'a> {
    spec: TestSpec,
    before: u32,
    after: u32,
    /// The step `before_step` saw, which the next observation must carry.
    expected_step: Option<u32>,
    seen: &'a Mutex<Seen>,
}

impl TestObserver for Counting<'_> {
    fn before_step(&mut self, sim: &Simulation) -> Result<(), ObserverError> {
        self.before += 1;
        self.expected_step = Some(sim.step());
        Ok(())
    }

    fn after_step(
        &mut self,
        observation: &Observation,
        _output: &ControlOutput,
        planner_step: Option<&StepOutput>,
    ) -> Result<(), ObserverError> {
        assert_eq!(self.expected_step.take(), Some(observation.step));
        assert!(planner_step.is_none(), "the scripted sweep is no planner");
        self.after += 1;
        Ok(())
    }

    fn finish(self: Box<Self>, result: &TestResult) -> Result<(), ObserverError> {
        self.seen.lock().unwrap().tests.push((
            self.spec,
            self.before,
            self.after,
            result.metrics.elapsed_steps,
        ));
        Ok(())
    }
}

struct Factory(&'static Mutex<Seen>);

impl ObserverFactory for Factory {
    fn make(
        &self,
        spec: &TestSpec,
        _sim: &Simulation,
    ) -> Result<Box<dyn TestObserver>, ObserverError> {
        Ok(Box::new(Counting {
            spec: *spec,
            before: 0,
            after: 0,
            expected_step: None,
            seen: self.0,
        }))
    }
}

/// Fails at the third step of every test.
struct Failing;

impl TestObserver for Failing {
    fn before_step(&mut self, sim: &Simulation) -> Result<(), ObserverError> {
        if sim.step() == 2 {
            return Err(ObserverError::new("disk full"));
        }
        Ok(())
    }

    fn after_step(
        &mut self,
        _: &Observation,
        _: &ControlOutput,
        _: Option<&StepOutput>,
    ) -> Result<(), ObserverError> {
        Ok(())
    }

    fn finish(self: Box<Self>, _: &TestResult) -> Result<(), ObserverError> {
        Ok(())
    }
}

impl ObserverFactory for Failing {
    fn make(&self, _: &TestSpec, _: &Simulation) -> Result<Box<dyn TestObserver>, ObserverError> {
        Ok(Box::new(Failing))
    }
}

fn plan() -> EvalPlan {
    let mut scenario = ScenarioFile::paper()
        .with_resolution(40, 30)
        .expect("valid resolution");
    scenario.timing.steps = 20;
    EvalPlan {
        cases: vec![Case::Scenario1 { obstacles: 2 }],
        configurations: vec![UConfiguration::All],
        seeds: vec![0, 1, 2],
        ..EvalPlan::paper(scenario)
    }
}

#[test]
fn an_observer_sees_every_step_and_the_result_and_changes_nothing() {
    static SEEN: Mutex<Seen> = Mutex::new(Seen { tests: Vec::new() });
    let plan = plan();
    let factory = ScriptedSweepFactory::default();
    let options = RunOptions {
        threads: 2,
        progress: false,
    };
    let plain = run_plan(&plan, &factory, options).expect("runs");
    let observed =
        run_plan_observed(&plan, &factory, options, Some(&Factory(&SEEN))).expect("runs");
    for (a, b) in plain.tests.iter().zip(&observed.tests) {
        assert_eq!(a.outcome(), b.outcome());
    }
    let mut seen = SEEN.lock().unwrap().tests.clone();
    seen.sort_by_key(|(spec, ..)| spec.seed);
    assert_eq!(seen.len(), 3);
    for ((spec, before, after, elapsed), test) in seen.iter().zip(&observed.tests) {
        assert_eq!(*spec, test.spec);
        assert_eq!(*before, *elapsed);
        assert_eq!(*after, *elapsed);
        assert_eq!(*elapsed, test.metrics.elapsed_steps);
    }
}

#[test]
fn an_observer_that_fails_stops_the_run_with_the_test_and_its_reason() {
    let plan = plan();
    let error = run_plan_observed(
        &plan,
        &ScriptedSweepFactory::default(),
        RunOptions {
            threads: 1,
            progress: false,
        },
        Some(&Failing),
    )
    .unwrap_err()
    .to_string();
    assert!(error.contains("disk full"), "{error}");
    assert!(error.contains("seed"), "{error}");
}
