//! Running a plan of tests: one test per worker thread, results in plan order, identical for
//! a seed whatever the thread count (only wall-clock timings differ).

use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sightline_planner::config::UConfiguration;
use sightline_sim::metrics::{StepRecord, TestMetrics};
use sightline_sim::{Case, ScenarioFile, SimError, SimOptions, Simulation};

use crate::controller::{
    ControllerError, ControllerFactory, StepDiagnostics, StepTimings, TestSpec,
};
use crate::observer::{ObserverError, ObserverFactory};

/// Errors of an evaluation run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{case} / {configuration:?} / seed {seed}: {source}")]
    Sim {
        case: Case,
        configuration: UConfiguration,
        seed: u64,
        source: SimError,
    },
    #[error(transparent)]
    Controller(#[from] ControllerError),
    #[error("{case} / {configuration:?} / seed {seed}: {source}")]
    Observer {
        case: Case,
        configuration: UConfiguration,
        seed: u64,
        source: ObserverError,
    },
    #[error("cannot start {threads} worker threads: {message}")]
    Threads { threads: usize, message: String },
    #[error("an empty plan: no case, configuration or seed")]
    EmptyPlan,
}

/// What to run.
#[derive(Debug, Clone)]
pub struct EvalPlan {
    pub scenario: ScenarioFile,
    pub sim_options: SimOptions,
    pub cases: Vec<Case>,
    pub configurations: Vec<UConfiguration>,
    pub seeds: Vec<u64>,
}

impl EvalPlan {
    /// The paper's experiment: five cases × four configurations × seeds 0–49.
    pub fn paper(scenario: ScenarioFile) -> Self {
        EvalPlan {
            scenario,
            sim_options: SimOptions::default(),
            cases: Case::PAPER.to_vec(),
            configurations: UConfiguration::ALL.to_vec(),
            seeds: (0..50).collect(),
        }
    }

    /// Every test, case-major then configuration then seed.
    pub fn tests(&self) -> Vec<TestSpec> {
        let mut out =
            Vec::with_capacity(self.cases.len() * self.configurations.len() * self.seeds.len());
        for &case in &self.cases {
            for &configuration in &self.configurations {
                for &seed in &self.seeds {
                    out.push(TestSpec {
                        case,
                        configuration,
                        seed,
                    });
                }
            }
        }
        out
    }
}

/// Per-step wall-clock times of one test (µs): the controller's stages and the simulator's
/// rendering and encoding. Not part of any result's equality.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TestTimings {
    pub stages: Vec<StepTimings>,
    pub render_us: Vec<f64>,
    pub encode_us: Vec<f64>,
    /// The wrist camera's detection (with rendered detection: making the image and
    /// reading it), and with rendered detection the reading alone.
    pub detect_us: Vec<f64>,
    pub detector_us: Vec<f64>,
    pub wall_s: f64,
}

/// One test's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestResult {
    pub spec: TestSpec,
    pub metrics: TestMetrics,
    /// The obstacles' speeds as drawn (m/s), for the per-speed histogram.
    pub obstacle_speeds_m_per_s: Vec<f64>,
    pub records: Vec<StepRecord>,
    /// The controller's per-step diagnostics (the back-off), one per elapsed step.
    #[serde(default)]
    pub diagnostics: Vec<StepDiagnostics>,
    #[serde(skip)]
    pub timings: TestTimings,
}

impl TestResult {
    /// Everything but the wall-clock timings: what must be equal run to run.
    #[allow(clippy::type_complexity)]
    pub fn outcome(
        &self,
    ) -> (
        &TestSpec,
        &TestMetrics,
        &[f64],
        &[StepRecord],
        &[StepDiagnostics],
    ) {
        (
            &self.spec,
            &self.metrics,
            &self.obstacle_speeds_m_per_s,
            &self.records,
            &self.diagnostics,
        )
    }
}

/// Runs one test to its end.
pub fn run_test(
    plan: &EvalPlan,
    spec: &TestSpec,
    factory: &dyn ControllerFactory,
) -> Result<TestResult, EvalError> {
    run_test_observed(plan, spec, factory, None)
}

/// Runs one test to its end, watched by an observer from `observers` when given (which
/// sees every step and the result, and changes nothing).
pub fn run_test_observed(
    plan: &EvalPlan,
    spec: &TestSpec,
    factory: &dyn ControllerFactory,
    observers: Option<&dyn ObserverFactory>,
) -> Result<TestResult, EvalError> {
    let started = Instant::now();
    let sim_error = |source| EvalError::Sim {
        case: spec.case,
        configuration: spec.configuration,
        seed: spec.seed,
        source,
    };
    let observer_error = |source| EvalError::Observer {
        case: spec.case,
        configuration: spec.configuration,
        seed: spec.seed,
        source,
    };
    let mut sim = Simulation::new(
        &plan.scenario,
        spec.case,
        spec.seed,
        plan.sim_options.clone(),
    )
    .map_err(sim_error)?;
    let obstacle_speeds_m_per_s = sim
        .world()
        .obstacles
        .iter()
        .map(|o| o.nominal_speed_m_per_s)
        .collect();
    let mut controller = factory.make(spec, &sim)?;
    let mut observer = observers
        .map(|o| o.make(spec, &sim))
        .transpose()
        .map_err(observer_error)?;
    let steps = plan.scenario.timing.steps as usize;
    let mut diagnostics = Vec::with_capacity(steps);
    let mut timings = TestTimings {
        stages: Vec::with_capacity(steps),
        render_us: Vec::with_capacity(steps),
        encode_us: Vec::with_capacity(steps),
        detect_us: Vec::with_capacity(steps),
        detector_us: Vec::new(),
        wall_s: 0.0,
    };
    while !sim.finished() {
        if let Some(observer) = observer.as_mut() {
            observer.before_step(&sim).map_err(observer_error)?;
        }
        let observation = sim.observe().map_err(sim_error)?;
        let output = controller.step(observation)?;
        if let Some(observer) = observer.as_mut() {
            observer
                .after_step(observation, &output, controller.last_step())
                .map_err(observer_error)?;
        }
        let sim_timings = sim.timings();
        timings.render_us.push(sim_timings.render_us);
        timings.encode_us.push(sim_timings.encode_us);
        timings.detect_us.push(sim_timings.detect_us);
        timings.detector_us.extend(sim_timings.detector_us);
        timings.stages.push(output.timings);
        diagnostics.push(output.diagnostics);
        sim.apply(&output.command, output.report)
            .map_err(sim_error)?;
    }
    timings.wall_s = started.elapsed().as_secs_f64();
    let result = TestResult {
        spec: *spec,
        metrics: sim.metrics(),
        obstacle_speeds_m_per_s,
        records: sim.into_records(),
        diagnostics,
        timings,
    };
    if let Some(observer) = observer {
        observer.finish(&result).map_err(observer_error)?;
    }
    Ok(result)
}

/// How to run a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunOptions {
    /// Worker threads (one test each at a time); 0 = one per core.
    pub threads: usize,
    pub progress: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            threads: 0,
            progress: true,
        }
    }
}

/// Results of a whole plan, in plan order.
#[derive(Debug, Clone)]
pub struct EvalRun {
    pub tests: Vec<TestResult>,
    pub threads: usize,
    pub wall_s: f64,
}

/// Runs every test of the plan on a pool of `options.threads` workers.
pub fn run_plan(
    plan: &EvalPlan,
    factory: &dyn ControllerFactory,
    options: RunOptions,
) -> Result<EvalRun, EvalError> {
    run_plan_observed(plan, factory, options, None)
}

/// [`run_plan`], each test watched by an observer from `observers` when given.
pub fn run_plan_observed(
    plan: &EvalPlan,
    factory: &dyn ControllerFactory,
    options: RunOptions,
    observers: Option<&dyn ObserverFactory>,
) -> Result<EvalRun, EvalError> {
    let specs = plan.tests();
    if specs.is_empty() {
        return Err(EvalError::EmptyPlan);
    }
    let threads = if options.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        options.threads
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| EvalError::Threads {
            threads,
            message: e.to_string(),
        })?;
    let bar = if options.progress {
        let bar = ProgressBar::new(specs.len() as u64);
        if let Ok(style) = ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} tests, eta {eta} {msg}",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar
    } else {
        ProgressBar::hidden()
    };
    let started = Instant::now();
    // One test per task: rayon keeps the output in plan order.
    let tests: Result<Vec<TestResult>, EvalError> = pool.install(|| {
        specs
            .par_iter()
            .with_max_len(1)
            .map(|spec| {
                let result = run_test_observed(plan, spec, factory, observers);
                bar.inc(1);
                result
            })
            .collect()
    });
    bar.finish_and_clear();
    Ok(EvalRun {
        tests: tests?,
        threads,
        wall_s: started.elapsed().as_secs_f64(),
    })
}
