//! Lock-step recordings: `sightline eval --record DIR` writes one MCAP per test, and
//! `sightline replay FILE --lockstep` re-runs the planner on one and compares its commands
//! with the recorded ones, bit for bit.
//!
//! A test's recording ([`EvalRecordings`], an observer of the evaluation's loop: it sees
//! each step's observation and answer and changes neither) holds, per step, stamped with
//! the step's time:
//!
//! | key | message |
//! |---|---|
//! | `sightline/camera/<id>/depth` | `DepthFrame`, every frame of the step |
//! | `sightline/camera/<id>/info` | `CameraInfo`, at a camera's first frame (its mount) |
//! | `sightline/camera/<wrist>/markers` | `MarkerDetections`, the wrist camera's detection |
//! | `sightline/robot/iiwa/state` | `JointState`, the measured joints |
//! | `sightline/robot/iiwa/command` | `JointCommand`, the controller's command (none when it held) |
//! | `sightline/planner/eval/status` | `PlannerStatus`, the planner's step |
//! | `sightline/sim/world` | `WorldState`, the simulator's ground truth at the step's start |
//! | `sightline/eval/step` | JSON ([`STEP_SCHEMA`]): the step's report and what the wire messages do not carry exactly |
//!
//! and the channels for people. Its metadata record [`TEST_METADATA`] holds everything that
//! rebuilds the planner (the scenario as run, the case, configuration and seed, the planner's
//! configuration, the command mode, the reachability query), and [`RESULT_METADATA`] the
//! test's outcome.
//!
//! The replay rebuilds each step's observation from the recorded messages: the frames from
//! their `DepthFrame`s (payloads, stamps, intrinsics) with the mounts of their `CameraInfo`,
//! the detection from `MarkerDetections`, the joints from `JointState`. What the wire rounds
//! (a `DepthFrame`'s range limits are `float`) or does not carry (the fused detection's
//! reprojection error) comes from the step's JSON, as exact decimals. It steps the rebuilt
//! planner, makes the command into a `JointCommand` exactly as the recording did, and
//! compares the bytes.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anyhow::{Context as _, anyhow, bail};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use sightline_eval::{
    CommandMode, ControlOutput, ControllerFactory, ObserverError, ObserverFactory, PlannerFactory,
    TestObserver, TestResult, TestSpec, load_reach_map, reach_provider,
};
use sightline_perception::{DepthCodec, PinholeIntrinsics, RangeLimits};
use sightline_planner::config::UConfiguration;
use sightline_planner::{PlannerConfig, RealTimeConfig, StepOutput};
use sightline_reach::{Progress, ReachMode, ReachQueryConfig};
use sightline_robot::CameraMount;
use sightline_schemas::{
    BridgeMode, CameraInfo, DepthFrame, Header, JointCommand, JointState as WireJoints, Keys,
    MarkerDetections, WireMessage,
};
use sightline_sim::detect::{Detection, DetectionMode, Miss};
use sightline_sim::metrics::{IkOutcomeKind, TermValues};
use sightline_sim::simulation::{CameraDetection, EncodedFrame, JointState};
use sightline_sim::{ArmCommand, Case, Observation, ScenarioFile, SimOptions, Simulation};
use sightline_view::record::{RecordOptions, RecordSummary, Recorder};
use sightline_view::replay::{RecordedSchema, Recording};
use sightline_view::scene::SceneOptions;
use sightline_wire::sim::{marker_report, world_state_from_world};
use sightline_wire::{
    CameraDescription, WORLD_FRAME, codec_from_wire, codec_to_wire, intrinsics_from_wire,
    intrinsics_to_wire, mount_from_wire,
};

/// The metadata record that rebuilds a test's planner.
pub const TEST_METADATA: &str = "sightline.test";
/// The metadata record of the test's outcome.
pub const RESULT_METADATA: &str = "sightline.result";
/// The version of [`TEST_METADATA`]'s layout.
pub const FORMAT: &str = "sightline.test/1";
/// The robot and planner ids of the recorded keys.
pub const ROBOT_ID: &str = "iiwa";
pub const PLANNER_ID: &str = "eval";
/// The topic of the per-step JSON.
pub const STEP_TOPIC: &str = "sightline/eval/step";
/// The per-step JSON's schema name.
pub const STEP_SCHEMA_NAME: &str = "sightline.eval.Step";

/// The per-step JSON's schema (JSON Schema).
pub const STEP_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "sightline.eval.Step",
  "description": "One lock-step step: the controller's report, and what the wire messages do not carry exactly (strings: exact decimals of f64, as Rust prints them).",
  "type": "object",
  "properties": {
    "step": {"type": "integer"},
    "stamp_ns": {"type": "integer"},
    "command": {"enum": ["move", "hold"]},
    "ik": {"type": "string"},
    "terms": {"type": ["object", "null"], "properties": {
      "f_track": {"type": "number"}, "f_occl": {"type": "number"}, "f_col": {"type": "number"},
      "f_reach": {"type": "number"}, "total": {"type": "number"}}},
    "step_fraction": {"type": ["number", "null"]},
    "full_step_ik_failed": {"type": "boolean"},
    "closest_commanded": {"type": "boolean"},
    "target_rejected": {"type": "boolean"},
    "ik_attempts": {"type": "integer"},
    "frames": {"type": "array", "items": {"type": "object", "properties": {
      "camera_id": {"type": "string"}, "stamp_ns": {"type": "integer"}, "seq": {"type": "integer"},
      "min_range_m": {"type": "string"}, "max_range_m": {"type": "string"}}}},
    "detection": {"type": "object", "properties": {
      "camera_id": {"type": "string"}, "stamp_ns": {"type": "integer"},
      "target_found": {"type": "boolean"}, "faces_seen": {"type": "integer"},
      "miss": {"type": ["string", "null"]}, "reprojection_error_px": {"type": ["string", "null"]}}}
  },
  "required": ["step", "stamp_ns", "command", "frames", "detection"]
}"#;

/// An f64 as an exact decimal (Rust prints the shortest one that reads back to the same
/// bits).
fn exact(x: f64) -> String {
    format!("{x:?}")
}

fn from_exact(field: &str, text: &str) -> anyhow::Result<f64> {
    text.parse::<f64>()
        .with_context(|| format!("{field} {text:?} is not a number"))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct StepFrame {
    camera_id: String,
    stamp_ns: i64,
    seq: u64,
    min_range_m: String,
    max_range_m: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct StepDetection {
    camera_id: String,
    stamp_ns: i64,
    target_found: bool,
    faces_seen: u8,
    miss: Option<Miss>,
    reprojection_error_px: Option<String>,
}

/// One step's JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct StepLine {
    step: u32,
    stamp_ns: i64,
    command: String,
    ik: IkOutcomeKind,
    terms: Option<TermValues>,
    step_fraction: Option<f64>,
    full_step_ik_failed: bool,
    closest_commanded: bool,
    target_rejected: bool,
    ik_attempts: u32,
    frames: Vec<StepFrame>,
    detection: StepDetection,
}

/// How the test was run, beyond its spec: what [`TEST_METADATA`] holds.
#[derive(Debug, Clone)]
pub struct RecordingSetup {
    /// Where the scenario came from (a path, or the shipped one).
    pub scenario_source: String,
    /// The scenario as run (overrides and resolution applied).
    pub scenario: ScenarioFile,
    pub sim_options: SimOptions,
    /// The controller factory's name.
    pub controller: String,
    /// The planner's setup (`None` for another controller).
    pub planner: Option<PlannerSetup>,
}

/// Everything [`PlannerFactory`] is made of, but the reachability map itself.
#[derive(Debug, Clone)]
pub struct PlannerSetup {
    /// The factory's configuration (each test sets its step and configuration of U).
    pub config: PlannerConfig,
    pub command_mode: CommandMode,
    /// The query F_reach makes, and the map file (`None`: the cached map of the chain).
    pub reach_mode: Option<ReachMode>,
    pub reach_map: Option<PathBuf>,
}

fn configuration_name(c: UConfiguration) -> &'static str {
    match c {
        UConfiguration::TrackOccl => "track_occl",
        UConfiguration::TrackOcclCol => "track_occl_col",
        UConfiguration::TrackOcclReach => "track_occl_reach",
        UConfiguration::All => "all",
    }
}

fn command_mode_name(m: CommandMode) -> &'static str {
    match m {
        CommandMode::Ramp => "ramp",
        CommandMode::Target => "target",
    }
}

fn reach_mode_name(m: ReachMode) -> &'static str {
    match m {
        ReachMode::Position => "position",
        ReachMode::Pose => "pose",
    }
}

/// A test's recording's file name: `s1-1_all_seed007.mcap`.
pub fn file_name(spec: &TestSpec) -> String {
    format!(
        "{}_{}_seed{:03}.mcap",
        spec.case.name(),
        configuration_name(spec.configuration),
        spec.seed
    )
}

impl RecordingSetup {
    /// Checks that the setup reads back exactly from its metadata (TOML keeps every f64).
    pub fn check(&self) -> anyhow::Result<()> {
        let map = self.metadata(&TestSpec {
            case: Case::Scenario1 { obstacles: 0 },
            configuration: UConfiguration::All,
            seed: 0,
        })?;
        let back = TestMetadata::parse(&map)?;
        if back.scenario != self.scenario {
            bail!("the scenario does not read back from TOML as it was");
        }
        if let Some(p) = &self.planner
            && back.planner.as_ref().map(|b| &b.config) != Some(&p.config)
        {
            bail!("the planner's configuration does not read back from TOML as it was");
        }
        Ok(())
    }

    /// [`TEST_METADATA`] for `spec`.
    pub fn metadata(&self, spec: &TestSpec) -> anyhow::Result<BTreeMap<String, String>> {
        let mut map = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            map.insert(k.to_owned(), v);
        };
        put("format", FORMAT.to_owned());
        put("sightline_version", env!("CARGO_PKG_VERSION").to_owned());
        put("case", spec.case.name());
        put(
            "configuration",
            configuration_name(spec.configuration).to_owned(),
        );
        put("seed", spec.seed.to_string());
        put("controller", self.controller.clone());
        put("scenario", self.scenario_source.clone());
        put(
            "scenario_toml",
            toml::to_string(&self.scenario).context("the scenario as TOML")?,
        );
        let w = &self.scenario.wrist_camera;
        put("resolution", format!("{}x{}", w.width_px, w.height_px));
        put("steps", self.scenario.timing.steps.to_string());
        put("step_s", exact(self.scenario.timing.step_s));
        put("codec", self.sim_options.codec.name().to_owned());
        put("detection", self.sim_options.detection.to_string());
        put("camera_dropout", exact(self.sim_options.camera_dropout));
        put("prefix", Keys::DEFAULT_PREFIX.to_owned());
        put("robot_id", ROBOT_ID.to_owned());
        put("planner_id", PLANNER_ID.to_owned());
        if let Some(p) = &self.planner {
            put(
                "planner_toml",
                toml::to_string(&p.config).context("the planner's configuration as TOML")?,
            );
            put("command_mode", command_mode_name(p.command_mode).to_owned());
            put(
                "reach_mode",
                p.reach_mode.map(reach_mode_name).unwrap_or("").to_owned(),
            );
            put(
                "reach_map",
                p.reach_map
                    .as_ref()
                    .map(|p| p.display().to_string())
                    .unwrap_or_default(),
            );
        }
        Ok(map)
    }
}

/// [`TEST_METADATA`] read back.
#[derive(Debug, Clone)]
pub struct TestMetadata {
    pub spec: TestSpec,
    pub controller: String,
    pub scenario: ScenarioFile,
    pub sim_options: SimOptions,
    pub planner: Option<PlannerSetup>,
}

impl TestMetadata {
    pub fn parse(map: &BTreeMap<String, String>) -> anyhow::Result<Self> {
        let get = |k: &str| {
            map.get(k)
                .map(String::as_str)
                .ok_or_else(|| anyhow!("{TEST_METADATA} has no {k:?}"))
        };
        let format = get("format")?;
        if format != FORMAT {
            bail!("{TEST_METADATA} is format {format:?}; this build reads {FORMAT:?}");
        }
        let case = Case::parse(get("case")?).map_err(|e| anyhow!("case: {e}"))?;
        let configuration = match get("configuration")? {
            "track_occl" => UConfiguration::TrackOccl,
            "track_occl_col" => UConfiguration::TrackOcclCol,
            "track_occl_reach" => UConfiguration::TrackOcclReach,
            "all" => UConfiguration::All,
            other => bail!("configuration {other:?} is none of the four"),
        };
        let seed: u64 = get("seed")?.parse().context("seed")?;
        let scenario = ScenarioFile::from_toml(get("scenario_toml")?, "the recorded scenario")
            .map_err(|e| anyhow!("{e}"))?;
        let codec: DepthCodec = get("codec")?.parse().map_err(|e| anyhow!("codec: {e}"))?;
        let detection: DetectionMode = get("detection")?
            .parse()
            .map_err(|e: String| anyhow!("detection: {e}"))?;
        let camera_dropout = from_exact("camera_dropout", get("camera_dropout")?)?;
        let controller = get("controller")?.to_owned();
        let planner = match map.get("planner_toml") {
            None => None,
            Some(text) => {
                let config: PlannerConfig =
                    toml::from_str(text).context("the recorded planner configuration")?;
                let command_mode = match get("command_mode")? {
                    "ramp" => CommandMode::Ramp,
                    "target" => CommandMode::Target,
                    other => bail!("command mode {other:?} is neither ramp nor target"),
                };
                let reach_mode = match get("reach_mode")? {
                    "" => None,
                    "position" => Some(ReachMode::Position),
                    "pose" => Some(ReachMode::Pose),
                    other => bail!("reach mode {other:?} is neither position nor pose"),
                };
                let reach_map = match get("reach_map")? {
                    "" => None,
                    path => Some(PathBuf::from(path)),
                };
                Some(PlannerSetup {
                    config,
                    command_mode,
                    reach_mode,
                    reach_map,
                })
            }
        };
        Ok(Self {
            spec: TestSpec {
                case,
                configuration,
                seed,
            },
            controller,
            scenario,
            sim_options: SimOptions {
                codec,
                camera_dropout,
                detection,
            },
            planner,
        })
    }
}

/// The keys of a lock-step recording.
#[derive(Debug, Clone)]
struct StepKeys {
    keys: Keys,
    state: String,
    command: String,
    status: String,
    world: String,
}

impl StepKeys {
    fn new() -> anyhow::Result<Self> {
        let keys = Keys::default();
        Ok(Self {
            state: keys.robot_state(ROBOT_ID)?,
            command: keys.robot_command(ROBOT_ID)?,
            status: keys.planner_status(PLANNER_ID)?,
            world: keys.world_state(),
            keys,
        })
    }
}

/// The `JointCommand` of a step's command (`None`: the arm holds), as the recording writes
/// it and the replay compares it.
fn command_message(
    observation: &Observation,
    command: &ArmCommand,
    planner_step: Option<&StepOutput>,
    base_link: &str,
    validity_ns: i64,
) -> Option<JointCommand> {
    let ArmCommand::Move {
        positions,
        velocities,
    } = command
    else {
        return None;
    };
    let step = planner_step.map_or(u64::from(observation.step), |s| s.step);
    Some(JointCommand {
        header: Header::new(observation.stamp_ns, u64::from(observation.step), base_link),
        planner_id: PLANNER_ID.to_owned(),
        joint_names: observation.joints.names.clone(),
        positions: positions.clone(),
        velocities: velocities
            .clone()
            .unwrap_or_else(|| vec![0.0; positions.len()]),
        valid_until_ns: observation.stamp_ns.saturating_add(validity_ns),
        step,
        newest_frame_stamp_ns: observation
            .frames
            .iter()
            .map(|f| f.stamp_ns)
            .max()
            .unwrap_or(0),
    })
}

fn depth_message(frame: &EncodedFrame) -> DepthFrame {
    DepthFrame {
        header: Header::new(frame.stamp_ns, frame.seq, frame.camera_id.as_str()),
        camera_id: frame.camera_id.clone(),
        intrinsics: intrinsics_to_wire(&frame.intrinsics),
        depth_scale_m: frame.depth_scale_m,
        codec: codec_to_wire(frame.codec),
        payload: frame.payload.clone(),
        min_range_m: frame.range.min_m as f32,
        max_range_m: frame.range.max_m as f32,
    }
}

/// What happened to one test's recording.
#[derive(Debug, Clone)]
pub struct RecordedTest {
    pub path: PathBuf,
    /// The test failed (a collision or an IK failure).
    pub failed: bool,
    /// The file was kept (every test, or with `--record-failures` the failed ones).
    pub kept: bool,
    pub summary: RecordSummary,
}

/// Records every test of an evaluation into `dir` (one MCAP per test, [`file_name`]),
/// keeping only the failed ones when `failures_only`.
pub struct EvalRecordings {
    dir: PathBuf,
    failures_only: bool,
    setup: RecordingSetup,
    people_channels: bool,
    recorded: Arc<Mutex<Vec<RecordedTest>>>,
}

impl EvalRecordings {
    pub fn new(dir: &Path, failures_only: bool, setup: RecordingSetup) -> anyhow::Result<Self> {
        setup.check()?;
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(Self {
            dir: dir.to_owned(),
            failures_only,
            setup,
            people_channels: true,
            recorded: Arc::new(Mutex::new(Vec::new())),
        })
    }

    /// Leaves the channels for people out (the wire channels and the step JSON only).
    pub fn without_people_channels(mut self) -> Self {
        self.people_channels = false;
        self
    }

    /// Every test recorded so far, in the order they finished.
    pub fn recorded(&self) -> Vec<RecordedTest> {
        let mut out = self
            .recorded
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        out.sort_by_key(|t| t.path.clone());
        out
    }
}

impl ObserverFactory for EvalRecordings {
    fn make(
        &self,
        spec: &TestSpec,
        sim: &Simulation,
    ) -> Result<Box<dyn TestObserver>, ObserverError> {
        let path = self.dir.join(file_name(spec));
        let error = |e: &dyn std::fmt::Display| {
            ObserverError::new(format!("recording {}: {e}", path.display()))
        };
        let options = RecordOptions {
            people_channels: self.people_channels.then(|| {
                (
                    Arc::new(sim.model().clone()),
                    SceneOptions {
                        // Every step's scene: a lock-step recording is studied step by step.
                        scene_rate_hz: 1.0 / sim.scenario().timing.step_s,
                        ..SceneOptions::default()
                    },
                )
            }),
            // The evaluation's workers already take every core.
            compression_threads: Some(0),
            skip_verification: false,
        };
        let mut recorder = Recorder::create(&path, options).map_err(|e| error(&e))?;
        let metadata = self.setup.metadata(spec).map_err(|e| error(&e))?;
        recorder
            .metadata(TEST_METADATA, metadata)
            .map_err(|e| error(&e))?;
        let keys = StepKeys::new().map_err(|e| error(&e))?;
        let step_s = sim.scenario().timing.step_s;
        Ok(Box::new(TestRecording {
            writer: StepWriter {
                recorder,
                keys,
                base_link: sim.model().base_link().to_owned(),
                validity_ns: RealTimeConfig::defaults(step_s).command_validity_ns(),
                rate_hz: 1.0 / step_s,
                target_edge_m: sim.scenario().target.edge_m,
                cameras_with_info: BTreeSet::new(),
                wrist_intrinsics: None,
                step_schema: RecordedSchema {
                    name: STEP_SCHEMA_NAME.to_owned(),
                    encoding: "jsonschema".to_owned(),
                    data: STEP_SCHEMA.as_bytes().to_vec(),
                },
            },
            path,
            case_name: spec.case.name(),
            seed: spec.seed,
            world: None,
            failures_only: self.failures_only,
            recorded: Arc::clone(&self.recorded),
        }))
    }
}

/// Writes a step's messages.
struct StepWriter {
    recorder: Recorder,
    keys: StepKeys,
    base_link: String,
    validity_ns: i64,
    rate_hz: f64,
    target_edge_m: f64,
    cameras_with_info: BTreeSet<String>,
    wrist_intrinsics: Option<PinholeIntrinsics>,
    step_schema: RecordedSchema,
}

impl StepWriter {
    fn log(&mut self, key: &str, bytes: &[u8], at: u64) -> anyhow::Result<()> {
        self.recorder
            .ingest(key, bytes, at)
            .with_context(|| format!("recording {key}"))
    }

    fn step(
        &mut self,
        observation: &Observation,
        output: &ControlOutput,
        planner_step: Option<&StepOutput>,
        world: Option<Vec<u8>>,
    ) -> anyhow::Result<()> {
        let at = u64::try_from(observation.stamp_ns)
            .map_err(|_| anyhow!("step {} is stamped before 1970", observation.step))?;
        let seq = u64::from(observation.step);
        if let Some(world) = world {
            let key = self.keys.world.clone();
            self.log(&key, &world, at)?;
        }
        for frame in &observation.frames {
            if self.cameras_with_info.insert(frame.camera_id.clone()) {
                let info = CameraDescription {
                    intrinsics: frame.intrinsics,
                    depth_scale_m: frame.depth_scale_m,
                    range: frame.range,
                    mount: frame.mount.clone(),
                    distortion_model: "none".into(),
                    distortion: Vec::new(),
                    rate_hz: self.rate_hz,
                }
                .camera_info(
                    Header::new(frame.stamp_ns, 0, WORLD_FRAME),
                    &frame.camera_id,
                );
                let key = self.keys.keys.camera_info(&frame.camera_id)?;
                self.log(&key, &info.encode(), at)?;
            }
            if frame.camera_id == observation.detection.camera_id {
                self.wrist_intrinsics = Some(frame.intrinsics);
            }
            let key = self.keys.keys.camera_depth(&frame.camera_id)?;
            self.log(&key, &depth_message(frame).encode(), at)?;
        }
        let d = &observation.detection;
        let header = Header::new(d.stamp_ns, seq, d.camera_id.as_str());
        let markers = match &self.wrist_intrinsics {
            Some(k) => marker_report(&d.detection, k, self.target_edge_m).to_message(
                header,
                &d.camera_id,
                0.0,
            ),
            None => MarkerDetections {
                header,
                camera_id: d.camera_id.clone(),
                markers: Vec::new(),
                camera_from_target: d
                    .detection
                    .target_found
                    .then_some(d.detection.camera_from_target),
                detect_us: 0.0,
            },
        };
        let key = self.keys.keys.camera_markers(&d.camera_id)?;
        self.log(&key, &markers.encode(), at)?;
        let j = &observation.joints;
        let state = WireJoints {
            header: Header::new(j.stamp_ns, seq, self.base_link.as_str()),
            robot_id: ROBOT_ID.to_owned(),
            joint_names: j.names.clone(),
            positions: j.positions.clone(),
            velocities: j.velocities.clone(),
            mode: BridgeMode::Running,
            fault_reason: String::new(),
            last_command_seq: 0,
            commands_accepted: 0,
            commands_dropped: 0,
        };
        let key = self.keys.state.clone();
        self.log(&key, &state.encode(), at)?;
        if let Some(command) = command_message(
            observation,
            &output.command,
            planner_step,
            &self.base_link,
            self.validity_ns,
        ) {
            let key = self.keys.command.clone();
            self.log(&key, &command.encode(), at)?;
        }
        if let Some(out) = planner_step {
            let key = self.keys.status.clone();
            self.log(
                &key,
                &planner_service::service::status_of(
                    PLANNER_ID,
                    seq,
                    observation.stamp_ns,
                    out,
                    0.0,
                )
                .encode(),
                at,
            )?;
        }
        let line = step_line(observation, output);
        let json = serde_json::to_vec(&line).context("the step as JSON")?;
        self.recorder
            .log_raw(STEP_TOPIC, "json", Some(&self.step_schema), &json, at)
            .context("recording the step")?;
        Ok(())
    }
}

fn step_line(observation: &Observation, output: &ControlOutput) -> StepLine {
    let d = &observation.detection;
    StepLine {
        step: observation.step,
        stamp_ns: observation.stamp_ns,
        command: match output.command {
            ArmCommand::Move { .. } => "move",
            ArmCommand::Hold => "hold",
        }
        .to_owned(),
        ik: output.report.ik,
        terms: output.report.terms,
        step_fraction: output.diagnostics.step_fraction,
        full_step_ik_failed: output.diagnostics.full_step_ik_failed,
        closest_commanded: output.diagnostics.closest_commanded,
        target_rejected: output.diagnostics.target_rejected,
        ik_attempts: output.diagnostics.ik_attempts,
        frames: observation
            .frames
            .iter()
            .map(|f| StepFrame {
                camera_id: f.camera_id.clone(),
                stamp_ns: f.stamp_ns,
                seq: f.seq,
                min_range_m: exact(f.range.min_m),
                max_range_m: exact(f.range.max_m),
            })
            .collect(),
        detection: StepDetection {
            camera_id: d.camera_id.clone(),
            stamp_ns: d.stamp_ns,
            target_found: d.detection.target_found,
            faces_seen: d.detection.faces_seen,
            miss: d.detection.miss,
            reprojection_error_px: d.detection.reprojection_error_px.map(exact),
        },
    }
}

/// One test's recording.
struct TestRecording {
    writer: StepWriter,
    path: PathBuf,
    case_name: String,
    seed: u64,
    /// The step's world state, encoded at its start.
    world: Option<sightline_schemas::WorldState>,
    failures_only: bool,
    recorded: Arc<Mutex<Vec<RecordedTest>>>,
}

impl TestRecording {
    fn error(&self, e: impl std::fmt::Display) -> ObserverError {
        ObserverError::new(format!("recording {}: {e:#}", self.path.display()))
    }
}

impl TestObserver for TestRecording {
    fn before_step(&mut self, sim: &Simulation) -> Result<(), ObserverError> {
        // Stamped with the step's time when the step is written.
        self.world = Some(world_state_from_world(
            sim.world(),
            Header::new(0, u64::from(sim.step()), WORLD_FRAME),
            &self.case_name,
            self.seed,
            u64::from(sim.step()),
        ));
        Ok(())
    }

    fn after_step(
        &mut self,
        observation: &Observation,
        output: &ControlOutput,
        planner_step: Option<&StepOutput>,
    ) -> Result<(), ObserverError> {
        let world = self.world.take().map(|mut w| {
            w.header.stamp_ns = observation.stamp_ns;
            w.encode()
        });
        let result = self.writer.step(observation, output, planner_step, world);
        result.map_err(|e| self.error(e))
    }

    fn finish(self: Box<Self>, result: &TestResult) -> Result<(), ObserverError> {
        let this = *self;
        let m = &result.metrics;
        let failed = m.collided || m.ik_failures > 0;
        let outcome = BTreeMap::from([
            ("failed".to_owned(), failed.to_string()),
            ("collided".to_owned(), m.collided.to_string()),
            (
                "collision_step".to_owned(),
                m.collision_step.map(|s| s.to_string()).unwrap_or_default(),
            ),
            ("elapsed_steps".to_owned(), m.elapsed_steps.to_string()),
            ("ik_failures".to_owned(), m.ik_failures.to_string()),
            ("tracked_steps".to_owned(), m.tracked_steps.to_string()),
            ("tracking_rate".to_owned(), exact(m.tracking_rate)),
            ("ik_failure_rate".to_owned(), exact(m.ik_failure_rate)),
            (
                "min_obstacle_distance_m".to_owned(),
                m.min_obstacle_distance_m.map(exact).unwrap_or_default(),
            ),
        ]);
        let path = this.path.clone();
        let error = |e: &dyn std::fmt::Display| {
            ObserverError::new(format!("recording {}: {e}", path.display()))
        };
        let mut recorder = this.writer.recorder;
        recorder
            .metadata(RESULT_METADATA, outcome)
            .map_err(|e| error(&e))?;
        let summary = recorder.close().map_err(|e| error(&e))?;
        let kept = failed || !this.failures_only;
        if !kept {
            std::fs::remove_file(&path).map_err(|e| error(&e))?;
        }
        this.recorded
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(RecordedTest {
                path,
                failed,
                kept,
                summary,
            });
        Ok(())
    }
}

/// The outcome of a lock-step replay.
#[derive(Debug, Clone, PartialEq)]
pub struct LockstepReport {
    pub spec: TestSpec,
    pub steps: u64,
    /// Steps whose command (or hold) is bit for bit the recorded one.
    pub identical: u64,
    /// The first step that differs, and how.
    pub first_mismatch: Option<String>,
}

impl std::fmt::Display for LockstepReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} / {} / seed {}: {} steps, {} commands identical",
            self.spec.case,
            configuration_name(self.spec.configuration),
            self.spec.seed,
            self.steps,
            self.identical
        )?;
        if let Some(m) = &self.first_mismatch {
            write!(f, "; first mismatch: {m}")?;
        }
        Ok(())
    }
}

/// One step's recorded messages.
#[derive(Default)]
struct StepMessages {
    line: Option<StepLine>,
    depth: HashMap<String, DepthFrame>,
    markers: Option<MarkerDetections>,
    joints: Option<WireJoints>,
    command: Option<Vec<u8>>,
}

/// The planner's reachability provider as the evaluation made it, when the configuration
/// needs one.
fn reach_for(
    setup: &PlannerSetup,
    spec: &TestSpec,
    sim: &Simulation,
) -> anyhow::Result<Option<sightline_eval::ReachProvider>> {
    let needs = matches!(
        spec.configuration,
        UConfiguration::TrackOcclReach | UConfiguration::All
    );
    if !needs {
        return Ok(None);
    }
    let mode = setup
        .reach_mode
        .ok_or_else(|| anyhow!("the configuration needs F_reach and no reach mode was recorded"))?;
    let text = crate::eval::urdf_text(sim.scenario())?;
    let map = load_reach_map(
        sim.model(),
        &text,
        setup.reach_map.as_deref(),
        Progress::Hidden,
    )
    .context("the reachability map")?;
    Ok(Some(reach_provider(
        map,
        *sim.model().world_from_base(),
        ReachQueryConfig {
            mode,
            kernel_radius_rad: None,
        },
    )))
}

/// Re-runs the planner of a lock-step recording on its recorded observations and compares
/// its commands with the recorded ones.
pub fn replay(recording: &Recording) -> anyhow::Result<LockstepReport> {
    let map = recording
        .metadata_named(TEST_METADATA)?
        .ok_or_else(|| {
            anyhow!(
                "{} has no {TEST_METADATA} metadata: not a lock-step recording (`sightline eval --record`)",
                recording.path().display()
            )
        })?
        .map;
    let meta = TestMetadata::parse(&map)?;
    let Some(setup) = meta.planner.clone() else {
        bail!(
            "recorded with the {:?} controller: --lockstep re-runs the planner",
            meta.controller
        );
    };
    let spec = meta.spec;
    let sim = Simulation::new(
        &meta.scenario,
        spec.case,
        spec.seed,
        meta.sim_options.clone(),
    )
    .map_err(|e| anyhow!("the recorded test's simulation: {e}"))?;
    let factory = PlannerFactory {
        config: setup.config.clone(),
        reach: reach_for(&setup, &spec, &sim)?,
        command_mode: setup.command_mode,
    };
    let mut controller = factory.make(&spec, &sim)?;
    let keys = StepKeys::new()?;
    let base_link = sim.model().base_link().to_owned();
    let validity_ns = RealTimeConfig::defaults(meta.scenario.timing.step_s).command_validity_ns();
    let mut mounts: HashMap<String, CameraMount> = HashMap::new();
    let mut report = LockstepReport {
        spec,
        steps: 0,
        identical: 0,
        first_mismatch: None,
    };
    let mut current: Option<(u64, StepMessages)> = None;
    let mut finish = |at: u64,
                      step: StepMessages,
                      mounts: &HashMap<String, CameraMount>,
                      report: &mut LockstepReport|
     -> anyhow::Result<()> {
        let Some(line) = step.line.as_ref() else {
            return Ok(());
        };
        let observation = observation_of(&step, line, mounts)
            .with_context(|| format!("rebuilding step {} (log time {at} ns)", line.step))?;
        let output = controller.step(&observation)?;
        let replayed = command_message(
            &observation,
            &output.command,
            controller.last_step(),
            &base_link,
            validity_ns,
        )
        .map(|c| c.encode());
        report.steps += 1;
        if let Some(why) = compare(line, step.command.as_deref(), replayed.as_deref()) {
            if report.first_mismatch.is_none() {
                report.first_mismatch = Some(format!("step {}: {why}", line.step));
            }
        } else {
            report.identical += 1;
        }
        Ok(())
    };
    for message in recording.messages() {
        let message = message?;
        if current
            .as_ref()
            .is_some_and(|(at, _)| *at != message.log_time_ns)
            && let Some((at, step)) = current.take()
        {
            finish(at, step, &mounts, &mut report)?;
        }
        let (_, step) =
            current.get_or_insert_with(|| (message.log_time_ns, StepMessages::default()));
        let topic = message.topic.as_str();
        let decode_error = |e: sightline_schemas::WireError| anyhow!("{topic}: {e}");
        if topic == STEP_TOPIC {
            step.line = Some(
                serde_json::from_slice(&message.data)
                    .with_context(|| format!("{STEP_TOPIC} at {} ns", message.log_time_ns))?,
            );
        } else if topic == keys.state {
            step.joints = Some(WireJoints::decode(&message.data).map_err(decode_error)?);
        } else if topic == keys.command {
            step.command = Some(message.data.clone());
        } else if let Some(camera) = keys.keys.camera_id_of(topic) {
            if keys.keys.camera_info(camera).is_ok_and(|k| k == topic) {
                let info = CameraInfo::decode(&message.data).map_err(decode_error)?;
                mounts.insert(camera.to_owned(), mount_from_wire(&info.mount));
            } else if keys.keys.camera_depth(camera).is_ok_and(|k| k == topic) {
                let frame = DepthFrame::decode(&message.data).map_err(decode_error)?;
                step.depth.insert(camera.to_owned(), frame);
            } else if keys.keys.camera_markers(camera).is_ok_and(|k| k == topic) {
                step.markers = Some(MarkerDetections::decode(&message.data).map_err(decode_error)?);
            }
        }
    }
    if let Some((at, step)) = current.take() {
        finish(at, step, &mounts, &mut report)?;
    }
    if report.steps == 0 {
        bail!(
            "{} has no recorded steps ({STEP_TOPIC})",
            recording.path().display()
        );
    }
    Ok(report)
}

/// Rebuilds a step's observation from its messages.
fn observation_of(
    step: &StepMessages,
    line: &StepLine,
    mounts: &HashMap<String, CameraMount>,
) -> anyhow::Result<Observation> {
    let mut frames = Vec::with_capacity(line.frames.len());
    for f in &line.frames {
        let depth = step
            .depth
            .get(&f.camera_id)
            .ok_or_else(|| anyhow!("no DepthFrame of camera {:?}", f.camera_id))?;
        let mount = mounts
            .get(&f.camera_id)
            .ok_or_else(|| anyhow!("no CameraInfo of camera {:?} before its frame", f.camera_id))?;
        if depth.header.stamp_ns != f.stamp_ns || depth.header.seq != f.seq {
            bail!(
                "camera {:?}'s DepthFrame (stamp {}, seq {}) is not the step's (stamp {}, seq {})",
                f.camera_id,
                depth.header.stamp_ns,
                depth.header.seq,
                f.stamp_ns,
                f.seq
            );
        }
        frames.push(EncodedFrame {
            camera_id: depth.camera_id.clone(),
            stamp_ns: depth.header.stamp_ns,
            seq: depth.header.seq,
            intrinsics: intrinsics_from_wire(&depth.intrinsics),
            depth_scale_m: depth.depth_scale_m,
            range: RangeLimits {
                min_m: from_exact("min_range_m", &f.min_range_m)?,
                max_m: from_exact("max_range_m", &f.max_range_m)?,
            },
            codec: codec_from_wire(depth.codec),
            payload: depth.payload.clone(),
            mount: mount.clone(),
        });
    }
    let markers = step
        .markers
        .as_ref()
        .ok_or_else(|| anyhow!("no MarkerDetections"))?;
    let d = &line.detection;
    if markers.camera_from_target.is_some() != d.target_found {
        bail!(
            "the MarkerDetections {} the target, the step says it was {}",
            if markers.camera_from_target.is_some() {
                "find"
            } else {
                "do not find"
            },
            if d.target_found { "found" } else { "not found" }
        );
    }
    let detection = Detection {
        target_found: d.target_found,
        camera_from_target: markers
            .camera_from_target
            .unwrap_or_else(Isometry3::identity),
        faces_seen: d.faces_seen,
        miss: d.miss,
        tags: Vec::new(),
        reprojection_error_px: d
            .reprojection_error_px
            .as_deref()
            .map(|t| from_exact("reprojection_error_px", t))
            .transpose()?,
    };
    let joints = step
        .joints
        .as_ref()
        .ok_or_else(|| anyhow!("no JointState"))?;
    Ok(Observation {
        step: line.step,
        stamp_ns: line.stamp_ns,
        frames,
        detection: CameraDetection {
            camera_id: markers.camera_id.clone(),
            stamp_ns: markers.header.stamp_ns,
            detection,
        },
        joints: JointState {
            stamp_ns: joints.header.stamp_ns,
            names: joints.joint_names.clone(),
            positions: joints.positions.clone(),
            velocities: joints.velocities.clone(),
        },
    })
}

/// Why a replayed step's command is not the recorded one (`None`: bit for bit the same).
fn compare(line: &StepLine, recorded: Option<&[u8]>, replayed: Option<&[u8]>) -> Option<String> {
    match (recorded, replayed) {
        (None, None) if line.command == "hold" => None,
        (None, None) => Some(format!(
            "the step says {:?} and no command was recorded",
            line.command
        )),
        (Some(_), None) => Some("recorded a command, the replay holds".to_owned()),
        (None, Some(_)) => Some("recorded a hold, the replay commands".to_owned()),
        (Some(a), Some(b)) if a == b => None,
        (Some(a), Some(b)) => Some(describe_difference(a, b)),
    }
}

/// Which field of two `JointCommand`s differs, with the values' bits.
fn describe_difference(recorded: &[u8], replayed: &[u8]) -> String {
    let (Ok(a), Ok(b)) = (
        JointCommand::decode(recorded),
        JointCommand::decode(replayed),
    ) else {
        return format!(
            "the commands' bytes differ ({} and {} bytes; the recorded one does not decode)",
            recorded.len(),
            replayed.len()
        );
    };
    for (what, x, y) in [
        ("positions", &a.positions, &b.positions),
        ("velocities", &a.velocities, &b.velocities),
    ] {
        if x.len() != y.len() {
            return format!("{what}: {} values recorded, {} replayed", x.len(), y.len());
        }
        for (i, (p, q)) in x.iter().zip(y).enumerate() {
            if p.to_bits() != q.to_bits() {
                let name = a.joint_names.get(i).map_or("?", String::as_str);
                return format!(
                    "{what}[{i}] ({name}): recorded {p:?} ({:#018x}), replayed {q:?} ({:#018x})",
                    p.to_bits(),
                    q.to_bits()
                );
            }
        }
    }
    format!("the commands differ outside the joint values: recorded {a:?}, replayed {b:?}")
}
