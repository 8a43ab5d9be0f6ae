//! The channels for people: what Sightline's wire traffic looks like in Foxglove's
//! well-known schemas.
//!
//! A [`Scene`] takes every wire message ([`Scene::ingest`]: a Zenoh key, the FlatBuffers
//! bytes and the time it was received or recorded) and keeps the latest joint state, world
//! state, planner status, occupancy map and each camera's `CameraInfo`. From them it logs,
//! on its `foxglove::Context`:
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/sightline/tf` | `foxglove.FrameTransforms` | `world` → the arm's base, every model link from its URDF parent (forward kinematics of the latest joint state), each camera's frame `camera/<id>` from its mount |
//! | `/sightline/scene` | `foxglove.SceneUpdate` | entities `arm`, `map`, `view_cone`, `target`, `camera_goal`, `people` (below), in the `world` frame |
//! | `/sightline/camera/<id>/depth` | `foxglove.RawImage` | the decoded depth image, `16UC1` in millimetres, frame `camera/<id>` |
//! | `/sightline/terms` | JSON, [`TERMS_SCHEMA`] | the objective's four terms, their total and what is behind them, one message per planner status |
//!
//! The scene's entities:
//!
//! - `arm`: the collision model (each capsule a cylinder and two spheres) posed by forward
//!   kinematics of the latest joint state;
//! - `map`: the planner's occupied voxels (its `OccupancyMap`), one cube each, at most
//!   [`SceneOptions::map_max_cubes`], coloured by height;
//! - `view_cone`: the view cone Λ as the planner's occlusion term takes it (apex at the
//!   camera, the model's tip; base disk of radius [`SceneOptions::cone_base_radius_m`] at the
//!   target, perpendicular to the axis), translucent;
//! - `target`: the true target of a simulated run (`WorldState`, green) and the planner's
//!   estimate (`PlannerStatus.world_from_target`, magenta, translucent);
//! - `camera_goal`: the step's goal camera pose, an arrow along its optical axis and its axes;
//! - `people`: the simulator's obstacles, by shape.
//!
//! Rates are a function of the inputs only (deterministic): the frame transforms and the
//! scene are logged at most [`SceneOptions::scene_rate_hz`] per second of log time, each
//! camera's image at most [`SceneOptions::image_rate_hz`]; log times a little out of order
//! (inputs stamped by different senders' clocks) do not make more ticks, and a jump back of
//! more than a second (a replay started over) starts the schedule again. Every tick logs every entity
//! except the map, which is logged when a new one has arrived, and again every
//! [`SceneOptions::map_refresh_s`] (for viewers that join late). Every message logged is
//! stamped with the log time of the input that made it due, so the transforms and the
//! scene of one tick share a stamp.
//!
//! A channel nobody listens to (no sink subscribed) is not built, so a live view with no
//! client costs the decoding and the bookkeeping only.
//!
//! A message that cannot be used is counted in [`SceneStats::rejected`] by
//! [`Rejection`] and reported as an error; nothing on the wire makes the scene panic.

use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::PI;
use std::sync::Arc;

use foxglove::bytes::{BufMut, Bytes};
use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms,
    KeyValuePair, LinePrimitive, Point3 as FgPoint3, Pose, Quaternion, RawImage, SceneEntity,
    SceneUpdate, SpherePrimitive, Timestamp, TriangleListPrimitive, Vector3 as FgVector3,
    line_primitive,
};
use foxglove::{Channel, Context, Encode, Schema};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;
use sightline_perception::DepthDecoder;
use sightline_robot::fit::perpendicular_basis;
use sightline_robot::{Capsule, RobotModel};
use sightline_schemas::{
    AnyMessage, CameraInfo, DepthFrame, JointState, MountKind, ObjectiveTerms, Obstacle,
    OccupancyMap, PlannerStatus, ShapeKind, WireError, WorldState,
};
use sightline_wire::WORLD_FRAME;
use sightline_wire::fb::{codec_from_wire, joints_in_order};

use crate::ViewError;

/// The frame transforms of the arm and the cameras.
pub const TF_TOPIC: &str = "/sightline/tf";
/// The 3D scene.
pub const SCENE_TOPIC: &str = "/sightline/scene";
/// The objective terms, as plottable JSON.
pub const TERMS_TOPIC: &str = "/sightline/terms";
/// The schema name of [`TERMS_TOPIC`]'s messages.
pub const TERMS_SCHEMA_NAME: &str = "sightline.view.ObjectiveTerms";

/// The JSON schema of the messages on [`TERMS_TOPIC`] (schema encoding `jsonschema`).
pub const TERMS_SCHEMA: &str = r#"{
  "title": "sightline.view.ObjectiveTerms",
  "description": "One planner step's objective terms at the chosen pose (the paper's Section IV-B) and the quantities behind them, from the planner's PlannerStatus.",
  "type": "object",
  "properties": {
    "header": {
      "type": "object",
      "properties": {
        "stamp": {
          "type": "object",
          "description": "The planner's stamp of the step",
          "properties": { "sec": { "type": "integer" }, "nsec": { "type": "integer" } }
        },
        "frame_id": { "type": "string" }
      }
    },
    "planner_id": { "type": "string" },
    "step": { "type": "integer" },
    "f_track": { "type": "number", "description": "F_track, the tracking term" },
    "f_occl": { "type": "number", "description": "F_occl, the occlusion term" },
    "f_col": { "type": "number", "description": "F_col, the collision term" },
    "f_reach": { "type": "number", "description": "F_reach, the reachability term" },
    "total": { "type": "number", "description": "The objective: the sum of the terms in use" },
    "target_distance_m": { "type": "number" },
    "target_angle_rad": { "type": "number" },
    "occlusion_distance_m": { "type": "number", "description": "d_Λ, the view cone's signed distance to the map" },
    "collision_distance_m": { "type": "number" },
    "reachability": { "type": "number" },
    "nearest_obstacle_m": { "type": "number" },
    "target_seen": { "type": "boolean" },
    "ik_outcome": { "type": "string" },
    "step_total_us": { "type": "number", "description": "The step's time, microseconds" }
  }
}"#;

/// The topic of camera `camera_id`'s depth images.
pub fn depth_topic(camera_id: &str) -> String {
    format!("/sightline/camera/{camera_id}/depth")
}

/// The frame of camera `camera_id` (its optical frame: z forward, x right, y down).
pub fn camera_frame(camera_id: &str) -> String {
    format!("camera/{camera_id}")
}

/// The ids of the scene's entities.
pub mod entity {
    pub const ARM: &str = "arm";
    pub const MAP: &str = "map";
    pub const VIEW_CONE: &str = "view_cone";
    pub const TARGET: &str = "target";
    pub const CAMERA_GOAL: &str = "camera_goal";
    pub const PEOPLE: &str = "people";
}

/// How often and how much a [`Scene`] logs.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneOptions {
    /// Most frame transforms and scene updates per second of log time (10 by default).
    /// Zero, negative or not finite: one per message.
    pub scene_rate_hz: f64,
    /// Most depth images per camera per second of log time (5 by default). Zero, negative or
    /// not finite: every frame.
    pub image_rate_hz: f64,
    /// Most voxels of the map drawn (cubes in the `map` entity); the rest are counted in
    /// [`SceneStats::map_voxels_not_drawn`]. 30 000 by default.
    pub map_max_cubes: usize,
    /// The map is logged again after this many seconds of log time without a new one, for
    /// viewers that join late (2 s by default).
    pub map_refresh_s: f64,
    /// The view cone's base radius at the target (m): the planner's
    /// `occlusion.cone_base_radius_m`, 0.05 by default as there.
    pub cone_base_radius_m: f64,
}

impl Default for SceneOptions {
    fn default() -> Self {
        Self {
            scene_rate_hz: 10.0,
            image_rate_hz: 5.0,
            map_max_cubes: 30_000,
            map_refresh_s: 2.0,
            cone_base_radius_m: 0.05,
        }
    }
}

/// Why a message was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Rejection {
    /// Not a Sightline message (unknown file identifier).
    NotSightline,
    /// Larger than its type allows.
    TooLarge,
    /// Refused by the FlatBuffers verifier.
    Malformed,
    /// Well-formed but with a value out of bounds.
    Invalid,
    /// A joint state that lacks one of the model's joints.
    JointsDoNotFit,
    /// Forward kinematics refused the joint values.
    Kinematics,
    /// A depth payload that does not decode.
    DepthDoesNotDecode,
}

impl Rejection {
    pub fn name(self) -> &'static str {
        match self {
            Self::NotSightline => "not a Sightline message",
            Self::TooLarge => "too large",
            Self::Malformed => "malformed",
            Self::Invalid => "invalid",
            Self::JointsDoNotFit => "joint state does not fit the model",
            Self::Kinematics => "forward kinematics failed",
            Self::DepthDoesNotDecode => "depth payload does not decode",
        }
    }

    fn of_wire(error: &WireError) -> Self {
        match error {
            WireError::WrongIdentifier { .. } => Self::NotSightline,
            WireError::TooLarge { .. } => Self::TooLarge,
            WireError::Verify { .. } => Self::Malformed,
            WireError::Invalid { .. } => Self::Invalid,
        }
    }
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a [`Scene`] has done.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneStats {
    /// Messages decoded, by type name.
    pub messages: BTreeMap<&'static str, u64>,
    /// Messages not used, by reason.
    pub rejected: BTreeMap<Rejection, u64>,
    /// The last rejection, with its context.
    pub last_rejection: Option<String>,
    /// Scene updates logged.
    pub scenes: u64,
    /// Frame-transform messages logged.
    pub transforms: u64,
    /// Depth images logged.
    pub images: u64,
    /// Depth frames passed over by the image rate.
    pub images_held: u64,
    /// Objective-term messages logged.
    pub terms: u64,
    /// Map messages drawn, and the voxels of the latest map not drawn (the map's own cut,
    /// `occupied_total` beyond its list, plus [`SceneOptions::map_max_cubes`]' cut).
    pub maps_drawn: u64,
    pub map_voxels_not_drawn: u64,
}

impl SceneStats {
    /// Every message not used.
    pub fn rejected_total(&self) -> u64 {
        self.rejected.values().sum()
    }
}

/// The objective terms as a JSON message (see [`TERMS_SCHEMA`]).
#[derive(Debug, Clone, Serialize)]
struct TermsSample {
    header: JsonHeader,
    planner_id: String,
    step: u64,
    f_track: f64,
    f_occl: f64,
    f_col: f64,
    f_reach: f64,
    total: f64,
    target_distance_m: f64,
    target_angle_rad: f64,
    occlusion_distance_m: f64,
    collision_distance_m: f64,
    reachability: f64,
    nearest_obstacle_m: f64,
    target_seen: bool,
    ik_outcome: &'static str,
    step_total_us: f32,
}

#[derive(Debug, Clone, Serialize)]
struct JsonHeader {
    stamp: JsonTime,
    frame_id: String,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct JsonTime {
    sec: u32,
    nsec: u32,
}

impl TermsSample {
    fn of(status: &PlannerStatus) -> Self {
        let ObjectiveTerms {
            f_track,
            f_occl,
            f_col,
            f_reach,
            total,
            target_distance_m,
            target_angle_rad,
            occlusion_distance_m,
            collision_distance_m,
            reachability,
        } = status.terms;
        let stamp = u64::try_from(status.header.stamp_ns).unwrap_or(0);
        Self {
            header: JsonHeader {
                stamp: JsonTime {
                    sec: u32::try_from(stamp / 1_000_000_000).unwrap_or(u32::MAX),
                    nsec: (stamp % 1_000_000_000) as u32,
                },
                frame_id: status.header.frame_id.clone(),
            },
            planner_id: status.planner_id.clone(),
            step: status.step,
            f_track,
            f_occl,
            f_col,
            f_reach,
            total,
            target_distance_m,
            target_angle_rad,
            occlusion_distance_m,
            collision_distance_m,
            reachability,
            nearest_obstacle_m: status.nearest_obstacle_m,
            target_seen: status.target_seen,
            ik_outcome: status.ik_outcome.name(),
            step_total_us: status.timings.total_us,
        }
    }
}

impl Encode for TermsSample {
    type Error = serde_json::Error;

    fn get_schema() -> Option<Schema> {
        Some(Schema::new(
            TERMS_SCHEMA_NAME,
            "jsonschema",
            TERMS_SCHEMA.as_bytes(),
        ))
    }

    fn get_message_encoding() -> String {
        "json".to_owned()
    }

    fn encode(&self, buf: &mut impl BufMut) -> Result<(), Self::Error> {
        serde_json::to_writer(buf.writer(), self)
    }

    fn encoded_len(&self) -> Option<usize> {
        Some(768)
    }
}

/// Each rate as a period in nanoseconds of log time (0: every message).
fn period_ns(rate_hz: f64) -> u64 {
    if rate_hz.is_finite() && rate_hz > 0.0 {
        (1e9 / rate_hz).round() as u64
    } else {
        0
    }
}

/// How far the log time must go back to count as starting over (a replay from the start,
/// a new recording) rather than the jitter of inputs stamped by different senders' clocks.
const START_OVER_NS: u64 = 1_000_000_000;

/// Whether something last done at `last` is due again at `now`: never done, a period
/// passed, or the log time went back more than [`START_OVER_NS`].
fn due(last: Option<u64>, now: u64, period: u64) -> bool {
    match last {
        None => true,
        Some(last) if now >= last => now - last >= period,
        Some(last) => last - now > START_OVER_NS,
    }
}

/// The latest of everything, and the channels it is logged on.
pub struct Scene {
    ctx: Arc<Context>,
    model: Arc<RobotModel>,
    dof_names: Vec<String>,
    options: SceneOptions,
    scene_period_ns: u64,
    image_period_ns: u64,
    map_refresh_ns: u64,

    tf_channel: Channel<FrameTransforms>,
    scene_channel: Channel<SceneUpdate>,
    terms_channel: Channel<TermsSample>,
    depth_channels: BTreeMap<String, Channel<RawImage>>,

    /// World poses of the model's links at the latest joint state.
    world_from_links: Option<Vec<Isometry3<f64>>>,
    fk_scratch: Vec<Isometry3<f64>>,
    capsules: Vec<Capsule>,
    world: Option<WorldState>,
    status: Option<PlannerStatus>,
    cameras: BTreeMap<String, CameraInfo>,
    /// Cameras that sent depth frames.
    depth_cameras: BTreeSet<String>,
    map: Option<OccupancyMap>,
    map_pending: bool,
    map_logged_ns: Option<u64>,

    last_tick_ns: Option<u64>,
    last_image_ns: BTreeMap<String, u64>,
    decoder: Option<DepthDecoder>,
    pixels: Vec<u16>,

    stats: SceneStats,
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scene")
            .field("robot", &self.model.robot_name())
            .field("options", &self.options)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Scene {
    /// A scene of `model` (placed in the world: its `world_from_base`) logging on `ctx`. The
    /// transform, scene and terms channels are created at once; a camera's image channel at
    /// its first depth frame.
    pub fn new(ctx: &Arc<Context>, model: Arc<RobotModel>, options: SceneOptions) -> Self {
        Self {
            ctx: ctx.clone(),
            dof_names: model.dof_names(),
            scene_period_ns: period_ns(options.scene_rate_hz),
            image_period_ns: period_ns(options.image_rate_hz),
            map_refresh_ns: if options.map_refresh_s.is_finite() && options.map_refresh_s > 0.0 {
                (options.map_refresh_s * 1e9).round() as u64
            } else {
                0
            },
            options,
            tf_channel: ctx.channel_builder(TF_TOPIC).build(),
            scene_channel: ctx.channel_builder(SCENE_TOPIC).build(),
            terms_channel: ctx.channel_builder(TERMS_TOPIC).build(),
            depth_channels: BTreeMap::new(),
            world_from_links: None,
            fk_scratch: Vec::new(),
            capsules: Vec::with_capacity(model.num_capsules()),
            model,
            world: None,
            status: None,
            cameras: BTreeMap::new(),
            depth_cameras: BTreeSet::new(),
            map: None,
            map_pending: false,
            map_logged_ns: None,
            last_tick_ns: None,
            last_image_ns: BTreeMap::new(),
            decoder: None,
            pixels: Vec::new(),
            stats: SceneStats::default(),
        }
    }

    pub fn options(&self) -> &SceneOptions {
        &self.options
    }

    pub fn stats(&self) -> &SceneStats {
        &self.stats
    }

    pub fn model(&self) -> &Arc<RobotModel> {
        &self.model
    }

    /// Cameras that sent depth frames but no `CameraInfo` yet (a live view asks them: an
    /// edge camera answers its info as a query, it does not publish it).
    pub fn cameras_without_info(&self) -> Vec<String> {
        self.depth_cameras
            .iter()
            .filter(|id| !self.cameras.contains_key(*id))
            .cloned()
            .collect()
    }

    /// Takes one wire message received on `key` at `log_time_ns` (ns since the Unix epoch),
    /// logs what it makes due, and says why it could not be used (it is counted in
    /// [`SceneStats::rejected`] either way).
    pub fn ingest(&mut self, key: &str, payload: &[u8], log_time_ns: u64) -> Result<(), ViewError> {
        let result = self.take(key, payload, log_time_ns);
        if due(self.last_tick_ns, log_time_ns, self.scene_period_ns) {
            self.publish(log_time_ns);
        }
        result
    }

    /// Logs the frame transforms and the scene now, stamped `log_time_ns`, whatever the rate
    /// (the end of a recording, a test); the next tick is a period after it.
    pub fn publish(&mut self, log_time_ns: u64) {
        self.last_tick_ns = Some(log_time_ns);
        if self.tf_channel.has_sinks() {
            let transforms = self.transforms(log_time_ns);
            self.tf_channel.log_with_time(&transforms, log_time_ns);
            self.stats.transforms += 1;
        }
        if self.scene_channel.has_sinks() {
            let update = self.scene_update(log_time_ns);
            self.scene_channel.log_with_time(&update, log_time_ns);
            self.stats.scenes += 1;
        }
    }

    fn reject(&mut self, key: &str, why: Rejection, error: ViewError) -> Result<(), ViewError> {
        *self.stats.rejected.entry(why).or_default() += 1;
        self.stats.last_rejection = Some(format!("{key}: {why}: {error}"));
        Err(error)
    }

    fn take(&mut self, key: &str, payload: &[u8], log_time_ns: u64) -> Result<(), ViewError> {
        let message = match AnyMessage::decode(payload) {
            Ok(message) => message,
            Err(source) => {
                let why = Rejection::of_wire(&source);
                return self.reject(
                    key,
                    why,
                    ViewError::Wire {
                        key: key.to_owned(),
                        source,
                    },
                );
            }
        };
        *self.stats.messages.entry(message.type_name()).or_default() += 1;
        match message {
            AnyMessage::JointState(state) => self.on_joint_state(key, &state),
            AnyMessage::WorldState(world) => {
                self.world = Some(world);
                Ok(())
            }
            AnyMessage::PlannerStatus(status) => {
                if self.terms_channel.has_sinks() {
                    self.terms_channel
                        .log_with_time(&TermsSample::of(&status), log_time_ns);
                    self.stats.terms += 1;
                }
                self.status = Some(status);
                Ok(())
            }
            AnyMessage::CameraInfo(info) => {
                self.cameras.insert(info.camera_id.clone(), info);
                Ok(())
            }
            AnyMessage::OccupancyMap(map) => {
                self.map = Some(map);
                self.map_pending = true;
                Ok(())
            }
            AnyMessage::DepthFrame(frame) => self.on_depth(key, &frame, log_time_ns),
            AnyMessage::MarkerDetections(_) | AnyMessage::JointCommand(_) => Ok(()),
        }
    }

    fn on_joint_state(&mut self, key: &str, state: &JointState) -> Result<(), ViewError> {
        let joints = match joints_in_order(state, &self.dof_names) {
            Ok(joints) => joints,
            Err(e) => {
                return self.reject(
                    key,
                    Rejection::JointsDoNotFit,
                    ViewError::Other(format!("{key}: {e}")),
                );
            }
        };
        let mut poses = std::mem::take(&mut self.fk_scratch);
        poses.resize(self.model.num_links(), Isometry3::identity());
        let posed = self
            .model
            .fk_all_in_world(&joints.positions, &mut poses)
            .and_then(|()| self.model.pose_capsules_into(&poses, &mut self.capsules));
        if let Err(e) = posed {
            self.fk_scratch = poses;
            return self.reject(
                key,
                Rejection::Kinematics,
                ViewError::Other(format!("{key}: forward kinematics: {e}")),
            );
        }
        if let Some(old) = self.world_from_links.replace(poses) {
            self.fk_scratch = old;
        }
        Ok(())
    }

    fn on_depth(
        &mut self,
        key: &str,
        frame: &DepthFrame,
        log_time_ns: u64,
    ) -> Result<(), ViewError> {
        let id = &frame.camera_id;
        if !self.depth_cameras.contains(id) {
            self.depth_cameras.insert(id.clone());
        }
        if !due(
            self.last_image_ns.get(id).copied(),
            log_time_ns,
            self.image_period_ns,
        ) {
            self.stats.images_held += 1;
            return Ok(());
        }
        self.last_image_ns.insert(id.clone(), log_time_ns);
        let ctx = &self.ctx;
        let channel = self
            .depth_channels
            .entry(id.clone())
            .or_insert_with(|| ctx.channel_builder(depth_topic(id)).build());
        if !channel.has_sinks() {
            return Ok(());
        }
        let decoded = decode_depth(&mut self.decoder, &mut self.pixels, frame);
        let image = match decoded {
            Ok(()) => depth_image(frame, &self.pixels, log_time_ns),
            Err(e) => {
                return self.reject(
                    key,
                    Rejection::DepthDoesNotDecode,
                    ViewError::Other(format!("{key}: camera {id}: {e}")),
                );
            }
        };
        channel.log_with_time(&image, log_time_ns);
        self.stats.images += 1;
        Ok(())
    }

    /// `world` → base, every link from its parent, every known camera from its mount.
    fn transforms(&self, now: u64) -> FrameTransforms {
        let stamp = Some(timestamp(now));
        let transform =
            |parent: &str, child: &str, parent_from_child: &Isometry3<f64>| FrameTransform {
                timestamp: stamp,
                parent_frame_id: parent.to_owned(),
                child_frame_id: child.to_owned(),
                translation: Some(vector(&parent_from_child.translation.vector)),
                rotation: Some(quaternion(&parent_from_child.rotation)),
            };
        let links = self.model.links();
        let mut transforms = Vec::with_capacity(links.len() + self.cameras.len() + 1);
        transforms.push(transform(
            WORLD_FRAME,
            self.model.base_link(),
            self.model.world_from_base(),
        ));
        if let Some(poses) = &self.world_from_links {
            for (link, world_from_link) in links.iter().zip(poses).skip(1) {
                let Some(parent) = link.parent else { continue };
                let (Some(parent_link), Some(world_from_parent)) =
                    (links.get(parent), poses.get(parent))
                else {
                    continue;
                };
                transforms.push(transform(
                    &parent_link.name,
                    &link.name,
                    &(world_from_parent.inverse() * world_from_link),
                ));
            }
        }
        for (id, info) in &self.cameras {
            let parent = match info.mount.kind {
                MountKind::World => WORLD_FRAME,
                MountKind::RobotLink => info.mount.parent_frame.as_str(),
            };
            transforms.push(transform(
                parent,
                &camera_frame(id),
                &info.mount.parent_from_camera,
            ));
        }
        FrameTransforms { transforms }
    }

    fn scene_update(&mut self, now: u64) -> SceneUpdate {
        let mut entities = vec![
            self.arm_entity(now),
            self.view_cone_entity(now),
            self.target_entity(now),
            self.camera_goal_entity(now),
            self.people_entity(now),
        ];
        let map_due = self.map_pending
            || (self.map.is_some() && due(self.map_logged_ns, now, self.map_refresh_ns));
        if map_due && let Some(map) = self.map_entity(now) {
            entities.push(map);
            self.map_pending = false;
            self.map_logged_ns = Some(now);
            self.stats.maps_drawn += 1;
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    fn arm_entity(&self, now: u64) -> SceneEntity {
        let mut e = entity(entity::ARM, now);
        if self.world_from_links.is_some() {
            let colour = rgba(1.0, 0.55, 0.1, 0.9);
            for capsule in &self.capsules {
                capsule_primitives(&mut e, capsule, colour);
            }
        }
        e
    }

    fn map_entity(&mut self, now: u64) -> Option<SceneEntity> {
        let map = self.map.as_ref()?;
        let mut e = entity(entity::MAP, now);
        if !map.header.frame_id.is_empty() {
            e.frame_id = map.header.frame_id.clone();
        }
        let shown = map.occupied.len().min(self.options.map_max_cubes);
        let size = Some(FgVector3 {
            x: map.voxel_size_m,
            y: map.voxel_size_m,
            z: map.voxel_size_m,
        });
        let top = f64::from(map.dims[2].saturating_sub(1).max(1));
        e.cubes = map.occupied[..shown]
            .iter()
            .map(|v| CubePrimitive {
                pose: Some(Pose {
                    position: Some(point_as_vector(&map.voxel_centre(*v))),
                    orientation: Some(IDENTITY),
                }),
                size,
                color: Some(height_colour(f64::from(v.z) / top)),
            })
            .collect();
        let total = u64::from(map.occupied_total).max(map.occupied.len() as u64);
        self.stats.map_voxels_not_drawn = total - shown as u64;
        e.metadata = vec![
            key_value("planner_id", &map.planner_id),
            key_value("voxel_size_m", &map.voxel_size_m.to_string()),
            key_value("occupied_total", &total.to_string()),
            key_value("drawn", &shown.to_string()),
        ];
        Some(e)
    }

    /// The camera (the model's tip) and the target the view cone is drawn between: the
    /// planner's estimate if it has one, else the true target.
    fn cone_ends(&self) -> Option<(Point3<f64>, Point3<f64>)> {
        let camera = self
            .world_from_links
            .as_ref()?
            .get(self.model.tip_index())?;
        let target = self
            .status
            .as_ref()
            .and_then(|s| s.world_from_target)
            .or_else(|| self.world.as_ref().map(|w| w.world_from_target))?;
        Some((
            Point3::from(camera.translation.vector),
            Point3::from(target.translation.vector),
        ))
    }

    fn view_cone_entity(&self, now: u64) -> SceneEntity {
        let mut e = entity(entity::VIEW_CONE, now);
        if let Some((apex, target)) = self.cone_ends()
            && let Some((triangles, rim)) =
                view_cone(&apex, &target, self.options.cone_base_radius_m)
        {
            e.triangles.push(triangles);
            e.lines.push(rim);
            e.lines.push(LinePrimitive {
                r#type: line_primitive::Type::LineList as i32,
                pose: Some(identity_pose()),
                thickness: 2.0,
                scale_invariant: true,
                points: vec![point(&apex), point(&target)],
                color: Some(rgba(0.2, 0.8, 1.0, 0.9)),
                ..Default::default()
            });
        }
        e
    }

    fn target_entity(&self, now: u64) -> SceneEntity {
        let mut e = entity(entity::TARGET, now);
        let size_m = self.world.as_ref().map_or(0.06, |w| w.target_size_m);
        let cube = |pose: &Isometry3<f64>, colour: Color| CubePrimitive {
            pose: Some(pose_of(pose)),
            size: Some(FgVector3 {
                x: size_m,
                y: size_m,
                z: size_m,
            }),
            color: Some(colour),
        };
        if let Some(world) = &self.world {
            e.cubes
                .push(cube(&world.world_from_target, rgba(0.1, 0.85, 0.2, 0.9)));
            e.metadata.push(key_value("true", "green"));
        }
        if let Some(estimate) = self.status.as_ref().and_then(|s| s.world_from_target) {
            e.cubes.push(cube(&estimate, rgba(0.9, 0.2, 0.9, 0.5)));
            e.metadata.push(key_value("estimate", "magenta"));
        }
        e
    }

    fn camera_goal_entity(&self, now: u64) -> SceneEntity {
        let mut e = entity(entity::CAMERA_GOAL, now);
        let Some(goal) = self.status.as_ref().and_then(|s| s.world_from_camera_goal) else {
            return e;
        };
        // An arrow points along its local x; the camera looks along its z.
        let x_to_z = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -PI / 2.0);
        e.arrows.push(ArrowPrimitive {
            pose: Some(pose_of(&Isometry3::from_parts(
                goal.translation,
                goal.rotation * x_to_z,
            ))),
            shaft_length: 0.12,
            shaft_diameter: 0.01,
            head_length: 0.04,
            head_diameter: 0.025,
            color: Some(rgba(1.0, 0.85, 0.1, 0.9)),
        });
        let axis_m = 0.08;
        let origin = point(&Point3::origin());
        e.lines.push(LinePrimitive {
            r#type: line_primitive::Type::LineList as i32,
            pose: Some(pose_of(&goal)),
            thickness: 3.0,
            scale_invariant: true,
            points: vec![
                origin,
                point(&Point3::new(axis_m, 0.0, 0.0)),
                origin,
                point(&Point3::new(0.0, axis_m, 0.0)),
                origin,
                point(&Point3::new(0.0, 0.0, axis_m)),
            ],
            colors: vec![
                rgba(1.0, 0.0, 0.0, 1.0),
                rgba(1.0, 0.0, 0.0, 1.0),
                rgba(0.0, 1.0, 0.0, 1.0),
                rgba(0.0, 1.0, 0.0, 1.0),
                rgba(0.0, 0.0, 1.0, 1.0),
                rgba(0.0, 0.0, 1.0, 1.0),
            ],
            ..Default::default()
        });
        e
    }

    fn people_entity(&self, now: u64) -> SceneEntity {
        let mut e = entity(entity::PEOPLE, now);
        if let Some(world) = &self.world {
            for obstacle in &world.obstacles {
                obstacle_primitives(&mut e, obstacle, rgba(0.55, 0.6, 0.95, 0.75));
            }
        }
        e
    }
}

/// Decodes `frame` into `pixels` (sized to the frame), with a decoder made on first use.
fn decode_depth(
    decoder: &mut Option<DepthDecoder>,
    pixels: &mut Vec<u16>,
    frame: &DepthFrame,
) -> Result<(), sightline_perception::CodecError> {
    let decoder = match decoder {
        Some(decoder) => decoder,
        None => decoder.insert(DepthDecoder::new()?),
    };
    pixels.clear();
    pixels.resize(frame.intrinsics.pixel_count(), 0);
    decoder.decode_into(codec_from_wire(frame.codec), &frame.payload, pixels)
}

/// A decoded frame as a `16UC1` image in millimetres (a pixel beyond 65.535 m saturates;
/// 0 stays "no depth").
fn depth_image(frame: &DepthFrame, pixels: &[u16], now: u64) -> RawImage {
    let mut data = Vec::with_capacity(2 * pixels.len());
    let mm_per_unit = frame.depth_scale_m * 1000.0;
    if (mm_per_unit - 1.0).abs() < 1e-9 {
        for p in pixels {
            data.extend_from_slice(&p.to_le_bytes());
        }
    } else {
        for p in pixels {
            let mm = (f64::from(*p) * mm_per_unit)
                .round()
                .min(f64::from(u16::MAX)) as u16;
            data.extend_from_slice(&mm.to_le_bytes());
        }
    }
    RawImage {
        timestamp: Some(timestamp(now)),
        frame_id: camera_frame(&frame.camera_id),
        width: frame.intrinsics.width,
        height: frame.intrinsics.height,
        encoding: "16UC1".to_owned(),
        step: 2 * frame.intrinsics.width,
        data: Bytes::from(data),
    }
}

/// Segments of the cone's base circle.
const CONE_SEGMENTS: usize = 32;

/// The view cone from `apex` to a disk of `radius_m` at `target`, perpendicular to the
/// axis: its side and base as triangles, and its rim as a line loop. `None` when the two
/// ends coincide.
fn view_cone(
    apex: &Point3<f64>,
    target: &Point3<f64>,
    radius_m: f64,
) -> Option<(TriangleListPrimitive, LinePrimitive)> {
    let axis = target - apex;
    let length = axis.norm();
    if length <= 1e-6 || !length.is_finite() {
        return None;
    }
    let (u, v) = perpendicular_basis(&(axis / length));
    let radius = radius_m.max(0.0);
    let rim: Vec<Point3<f64>> = (0..CONE_SEGMENTS)
        .map(|i| {
            let a = 2.0 * PI * i as f64 / CONE_SEGMENTS as f64;
            target + (u * a.cos() + v * a.sin()) * radius
        })
        .collect();
    // Points: apex, target (the base's centre), then the rim.
    let mut points = vec![point(apex), point(target)];
    points.extend(rim.iter().map(point));
    let mut indices = Vec::with_capacity(6 * CONE_SEGMENTS);
    for i in 0..CONE_SEGMENTS as u32 {
        let (a, b) = (2 + i, 2 + (i + 1) % CONE_SEGMENTS as u32);
        indices.extend_from_slice(&[0, a, b, 1, b, a]);
    }
    let triangles = TriangleListPrimitive {
        pose: Some(identity_pose()),
        points,
        color: Some(rgba(0.2, 0.8, 1.0, 0.25)),
        colors: Vec::new(),
        indices,
    };
    let rim_line = LinePrimitive {
        r#type: line_primitive::Type::LineLoop as i32,
        pose: Some(identity_pose()),
        thickness: 2.0,
        scale_invariant: true,
        points: rim.iter().map(point).collect(),
        color: Some(rgba(0.2, 0.8, 1.0, 0.9)),
        ..Default::default()
    };
    Some((triangles, rim_line))
}

/// A capsule as a cylinder between its end points and a sphere at each.
fn capsule_primitives(e: &mut SceneEntity, capsule: &Capsule, colour: Color) {
    let diameter = 2.0 * capsule.radius_m;
    let ball = FgVector3 {
        x: diameter,
        y: diameter,
        z: diameter,
    };
    for end in [&capsule.a, &capsule.b] {
        e.spheres.push(SpherePrimitive {
            pose: Some(Pose {
                position: Some(point_as_vector(end)),
                orientation: Some(IDENTITY),
            }),
            size: Some(ball),
            color: Some(colour),
        });
    }
    let axis = capsule.b - capsule.a;
    let length = axis.norm();
    if length > 1e-9 {
        let rotation = UnitQuaternion::rotation_between(&Vector3::z(), &axis)
            .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI));
        let centre = capsule.a + axis * 0.5;
        e.cylinders.push(CylinderPrimitive {
            pose: Some(pose_of(&Isometry3::from_parts(
                Translation3::from(centre.coords),
                rotation,
            ))),
            size: Some(FgVector3 {
                x: diameter,
                y: diameter,
                z: length,
            }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(colour),
        });
    }
}

/// An obstacle by its shape (see [`ShapeKind`] for what its size means).
fn obstacle_primitives(e: &mut SceneEntity, obstacle: &Obstacle, colour: Color) {
    let s = &obstacle.size;
    let pose = &obstacle.world_from_obstacle;
    match obstacle.shape {
        ShapeKind::Sphere => e.spheres.push(SpherePrimitive {
            pose: Some(pose_of(pose)),
            size: Some(FgVector3 {
                x: 2.0 * s.x,
                y: 2.0 * s.x,
                z: 2.0 * s.x,
            }),
            color: Some(colour),
        }),
        ShapeKind::Capsule => {
            let half = Vector3::new(0.0, 0.0, s.y);
            let capsule = Capsule {
                a: pose * Point3::from(-half),
                b: pose * Point3::from(half),
                radius_m: s.x,
            };
            capsule_primitives(e, &capsule, colour);
        }
        ShapeKind::Box => e.cubes.push(CubePrimitive {
            pose: Some(pose_of(pose)),
            size: Some(FgVector3 {
                x: 2.0 * s.x,
                y: 2.0 * s.y,
                z: 2.0 * s.z,
            }),
            color: Some(colour),
        }),
        ShapeKind::Cylinder => e.cylinders.push(CylinderPrimitive {
            pose: Some(pose_of(pose)),
            size: Some(FgVector3 {
                x: 2.0 * s.x,
                y: 2.0 * s.x,
                z: 2.0 * s.y,
            }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(colour),
        }),
    }
}

fn entity(id: &str, now: u64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(now)),
        frame_id: WORLD_FRAME.to_owned(),
        id: id.to_owned(),
        ..Default::default()
    }
}

fn key_value(key: &str, value: &str) -> KeyValuePair {
    KeyValuePair {
        key: key.to_owned(),
        value: value.to_owned(),
    }
}

/// ns since the Unix epoch as a Foxglove timestamp (saturating past 2106).
fn timestamp(ns: u64) -> Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

const IDENTITY: Quaternion = Quaternion {
    x: 0.0,
    y: 0.0,
    z: 0.0,
    w: 1.0,
};

fn identity_pose() -> Pose {
    Pose {
        position: Some(FgVector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }),
        orientation: Some(IDENTITY),
    }
}

fn vector(v: &Vector3<f64>) -> FgVector3 {
    FgVector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn point_as_vector(p: &Point3<f64>) -> FgVector3 {
    vector(&p.coords)
}

fn point(p: &Point3<f64>) -> FgPoint3 {
    FgPoint3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn pose_of(iso: &Isometry3<f64>) -> Pose {
    Pose {
        position: Some(vector(&iso.translation.vector)),
        orientation: Some(quaternion(&iso.rotation)),
    }
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// Blue (low) through green and yellow to red (high), for `t` in [0, 1].
fn height_colour(t: f64) -> Color {
    let t = t.clamp(0.0, 1.0);
    let (r, g, b) = if t < 1.0 / 3.0 {
        let s = 3.0 * t;
        (0.1, 0.3 + 0.6 * s, 0.9 - 0.5 * s)
    } else if t < 2.0 / 3.0 {
        let s = 3.0 * t - 1.0;
        (0.1 + 0.85 * s, 0.9, 0.4 - 0.3 * s)
    } else {
        let s = 3.0 * t - 2.0;
        (0.95, 0.9 - 0.7 * s, 0.1)
    };
    rgba(r, g, b, 0.85)
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use foxglove::{Decode, Metadata, RawChannel, Sink, SinkId};
    use nalgebra::Translation3;
    use sightline_perception::DepthCodec as Codec;
    use sightline_robot::iiwa14;
    use sightline_schemas::{
        CameraMount, DepthCodec, Header, IkOutcome, Intrinsics, StageTimings, Voxel, WireMessage,
    };

    use super::*;

    /// Every message logged on the context, in order: (topic, bytes, log time).
    struct Capture {
        id: SinkId,
        logged: Mutex<Vec<(String, Vec<u8>, u64)>>,
    }

    impl Capture {
        fn on(ctx: &Arc<Context>) -> Arc<Self> {
            let capture = Arc::new(Self {
                id: SinkId::next(),
                logged: Mutex::new(Vec::new()),
            });
            ctx.add_sink(capture.clone());
            capture
        }

        fn on_topic(&self, topic: &str) -> Vec<(Vec<u8>, u64)> {
            self.logged
                .lock()
                .unwrap()
                .iter()
                .filter(|(t, _, _)| t == topic)
                .map(|(_, bytes, time)| (bytes.clone(), *time))
                .collect()
        }

        fn scenes(&self) -> Vec<SceneUpdate> {
            self.on_topic(SCENE_TOPIC)
                .iter()
                .map(|(bytes, _)| SceneUpdate::decode(&bytes[..]).unwrap())
                .collect()
        }

        fn transforms(&self) -> Vec<FrameTransforms> {
            self.on_topic(TF_TOPIC)
                .iter()
                .map(|(bytes, _)| FrameTransforms::decode(&bytes[..]).unwrap())
                .collect()
        }
    }

    impl Sink for Capture {
        fn id(&self) -> SinkId {
            self.id
        }

        fn log(
            &self,
            channel: &RawChannel,
            msg: &[u8],
            metadata: &Metadata,
        ) -> Result<(), foxglove::FoxgloveError> {
            self.logged.lock().unwrap().push((
                channel.topic().to_owned(),
                msg.to_vec(),
                metadata.log_time,
            ));
            Ok(())
        }
    }

    const T0: u64 = 1_700_000_000_000_000_000;
    const MS: u64 = 1_000_000;

    fn model() -> Arc<RobotModel> {
        Arc::new(iiwa14::scenario_model().unwrap())
    }

    fn setup(options: SceneOptions) -> (Scene, Arc<Capture>, Arc<RobotModel>) {
        let ctx = Context::new();
        let model = model();
        let scene = Scene::new(&ctx, model.clone(), options);
        let capture = Capture::on(&ctx);
        (scene, capture, model)
    }

    fn q() -> Vec<f64> {
        vec![0.3, -0.5, 0.2, -1.4, 0.1, 0.9, -0.4]
    }

    fn joint_state(model: &RobotModel, q: &[f64]) -> Vec<u8> {
        // The names in another order than the model's: the scene orders them.
        let mut names = model.dof_names();
        let mut positions = q.to_vec();
        names.reverse();
        positions.reverse();
        JointState::at_rest(Header::new(1, 1, "iiwa_link_0"), "iiwa", names, positions).encode()
    }

    fn occupancy_map(voxels: usize) -> OccupancyMap {
        OccupancyMap {
            header: Header::new(1, 1, WORLD_FRAME),
            planner_id: "p".into(),
            voxel_size_m: 0.04,
            origin: Vector3::new(-2.0, -2.0, 0.0),
            dims: [100, 100, 50],
            occupied: (0..voxels)
                .map(|i| Voxel::new((i % 100) as u16, (i / 100) as u16, (i % 50) as u16))
                .collect(),
            occupied_total: voxels as u32 + 7,
        }
    }

    fn world_state() -> WorldState {
        let obstacle = |id, shape, size: Vector3<f64>| Obstacle {
            id,
            shape,
            size,
            world_from_obstacle: Isometry3::translation(0.5 * f64::from(id), 1.0, 0.9),
            linear_velocity_m_per_s: Vector3::zeros(),
        };
        WorldState {
            header: Header::new(1, 1, WORLD_FRAME),
            scenario: "s1".into(),
            seed: 0,
            step: 3,
            world_from_target: Isometry3::translation(0.4, 0.5, 1.1),
            target_velocity_m_per_s: Vector3::zeros(),
            target_size_m: 0.08,
            obstacles: vec![
                obstacle(1, ShapeKind::Sphere, Vector3::new(0.2, 0.0, 0.0)),
                obstacle(2, ShapeKind::Capsule, Vector3::new(0.2, 0.5, 0.0)),
                obstacle(3, ShapeKind::Box, Vector3::new(0.1, 0.2, 0.3)),
                obstacle(4, ShapeKind::Cylinder, Vector3::new(0.25, 0.8, 0.0)),
            ],
        }
    }

    fn planner_status(goal: bool) -> PlannerStatus {
        PlannerStatus {
            header: Header::new(1_700_000_000_250_000_000, 9, WORLD_FRAME),
            planner_id: "p".into(),
            step: 42,
            timings: StageTimings {
                total_us: 1234.0,
                ..StageTimings::default()
            },
            terms: ObjectiveTerms {
                f_track: 0.25,
                f_occl: 0.5,
                f_col: 0.125,
                f_reach: 0.0625,
                total: 0.9375,
                target_distance_m: 1.02,
                target_angle_rad: 0.1,
                occlusion_distance_m: 0.3,
                collision_distance_m: 0.4,
                reachability: 0.7,
            },
            ik_outcome: IkOutcome::Ok,
            target_seen: true,
            nearest_obstacle_m: 0.35,
            frames_fused: 2,
            newest_frame_age_ms: 12.0,
            world_from_camera_goal: goal.then(|| Isometry3::translation(0.1, 0.4, 1.3)),
            world_from_target: goal.then(|| Isometry3::translation(0.42, 0.5, 1.1)),
        }
    }

    fn camera_info(id: &str, mount: CameraMount) -> CameraInfo {
        CameraInfo {
            header: Header::new(1, 1, "camera_optical_frame"),
            camera_id: id.into(),
            intrinsics: Intrinsics {
                width: 8,
                height: 6,
                fx: 5.0,
                fy: 5.0,
                cx: 4.0,
                cy: 3.0,
            },
            distortion_model: String::new(),
            distortion: Vec::new(),
            depth_scale_m: 0.001,
            min_range_m: 0.1,
            max_range_m: 5.0,
            rate_hz: 30.0,
            mount,
        }
    }

    fn depth_frame(id: &str, pixels: &[u16], scale_m: f64) -> Vec<u8> {
        DepthFrame {
            header: Header::new(1, 1, "camera_optical_frame"),
            camera_id: id.into(),
            intrinsics: camera_info(id, wrist_mount()).intrinsics,
            depth_scale_m: scale_m,
            codec: DepthCodec::Rvl,
            payload: sightline_perception::encode(Codec::Rvl, pixels).unwrap(),
            min_range_m: 0.1,
            max_range_m: 5.0,
        }
        .encode()
    }

    fn wrist_mount() -> CameraMount {
        CameraMount {
            kind: MountKind::RobotLink,
            parent_frame: iiwa14::CAMERA_OPTICAL_FRAME.into(),
            parent_from_camera: Isometry3::translation(0.0, 0.0, 0.01),
        }
    }

    fn entity_named<'a>(update: &'a SceneUpdate, id: &str) -> Option<&'a SceneEntity> {
        update.entities.iter().find(|e| e.id == id)
    }

    fn iso(t: &FrameTransform) -> Isometry3<f64> {
        let v = t.translation.unwrap();
        let r = t.rotation.unwrap();
        Isometry3::from_parts(
            Translation3::new(v.x, v.y, v.z),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z)),
        )
    }

    #[test]
    fn the_scene_has_the_arm_posed_by_fk_and_the_map_as_cubes() {
        let (mut scene, capture, model) = setup(SceneOptions::default());
        scene
            .ingest("sightline/planner/p/map", &occupancy_map(50).encode(), T0)
            .unwrap();
        scene
            .ingest(
                "sightline/robot/iiwa/state",
                &joint_state(&model, &q()),
                T0 + 100 * MS,
            )
            .unwrap();
        let scenes = capture.scenes();
        assert_eq!(scenes.len(), 2, "one tick per 100 ms of log time");
        let last = scenes.last().unwrap();
        let arm = entity_named(last, entity::ARM).expect("the arm");
        let capsules = model.capsules_in_world(&q()).unwrap();
        assert_eq!(arm.spheres.len(), 2 * capsules.len());
        let long = capsules
            .iter()
            .filter(|c| (c.b - c.a).norm() > 1e-9)
            .count();
        assert_eq!(arm.cylinders.len(), long);
        assert_eq!(arm.frame_id, WORLD_FRAME);
        // Each capsule's end spheres sit where FK puts them.
        for (c, pair) in capsules.iter().zip(arm.spheres.chunks(2)) {
            let at = |s: &SpherePrimitive| {
                let p = s.pose.unwrap().position.unwrap();
                Point3::new(p.x, p.y, p.z)
            };
            assert!((at(&pair[0]) - c.a).norm() < 1e-9);
            assert!((at(&pair[1]) - c.b).norm() < 1e-9);
            assert!((pair[0].size.unwrap().x - 2.0 * c.radius_m).abs() < 1e-12);
        }
        // The map went out with the first tick (it was new), not again within the refresh.
        let first_map = entity_named(&scenes[0], entity::MAP).expect("the map");
        assert!(entity_named(last, entity::MAP).is_none());
        let map = occupancy_map(50);
        assert_eq!(first_map.cubes.len(), 50);
        for (cube, voxel) in first_map.cubes.iter().zip(&map.occupied) {
            let p = cube.pose.unwrap().position.unwrap();
            let want = map.voxel_centre(*voxel);
            assert!((Point3::new(p.x, p.y, p.z) - want).norm() < 1e-12);
            assert_eq!(cube.size.unwrap().x, 0.04);
        }
        assert_eq!(scene.stats().maps_drawn, 1);
        assert_eq!(scene.stats().map_voxels_not_drawn, 7);
        assert_eq!(scene.stats().messages.get("OccupancyMap"), Some(&1));
        assert_eq!(scene.stats().rejected_total(), 0);
    }

    #[test]
    fn the_map_is_cut_to_its_cube_limit_and_refreshed() {
        let options = SceneOptions {
            map_max_cubes: 10,
            map_refresh_s: 1.0,
            ..SceneOptions::default()
        };
        let (mut scene, capture, _) = setup(options);
        scene.ingest("m", &occupancy_map(50).encode(), T0).unwrap();
        // A tick every 100 ms for 2.5 s: the map at 0, 1 s and 2 s.
        for i in 1..=25 {
            scene
                .ingest("w", &world_state().encode(), T0 + i * 100 * MS)
                .unwrap();
        }
        let with_map: Vec<_> = capture
            .scenes()
            .iter()
            .filter_map(|s| entity_named(s, entity::MAP).map(|m| m.cubes.len()))
            .collect();
        assert_eq!(with_map, vec![10, 10, 10]);
        assert_eq!(scene.stats().map_voxels_not_drawn, 57 - 10);
    }

    #[test]
    fn the_frames_compose_to_the_robot_s_forward_kinematics() {
        let (mut scene, capture, model) = setup(SceneOptions::default());
        scene
            .ingest("c", &camera_info("wrist", wrist_mount()).encode(), T0)
            .unwrap();
        let fixed = CameraMount {
            kind: MountKind::World,
            parent_frame: WORLD_FRAME.into(),
            parent_from_camera: Isometry3::translation(1.0, 2.0, 3.0),
        };
        scene
            .ingest("c", &camera_info("scene", fixed).encode(), T0 + MS)
            .unwrap();
        scene
            .ingest("s", &joint_state(&model, &q()), T0 + 2 * MS)
            .unwrap();
        scene.publish(T0 + 3 * MS);
        let tf = capture.transforms().pop().unwrap();
        let by_child: BTreeMap<&str, &FrameTransform> = tf
            .transforms
            .iter()
            .map(|t| (t.child_frame_id.as_str(), t))
            .collect();
        assert_eq!(by_child.len(), tf.transforms.len(), "one parent per frame");
        let world_from = |frame: &str| {
            let mut pose = Isometry3::identity();
            let mut at = frame;
            while at != WORLD_FRAME {
                let t = by_child[at];
                pose = iso(t) * pose;
                at = &t.parent_frame_id;
            }
            pose
        };
        let mut want = vec![Isometry3::identity(); model.num_links()];
        model.fk_all_in_world(&q(), &mut want).unwrap();
        for (link, want) in model.links().iter().zip(&want) {
            let got = world_from(&link.name);
            assert!(
                (got.translation.vector - want.translation.vector).norm() < 1e-9,
                "{}",
                link.name
            );
            assert!(
                got.rotation.angle_to(&want.rotation) < 1e-9,
                "{}",
                link.name
            );
        }
        let tip = want[model.tip_index()];
        let wrist = world_from(&camera_frame("wrist"));
        let want_wrist = tip * Isometry3::translation(0.0, 0.0, 0.01);
        assert!((wrist.translation.vector - want_wrist.translation.vector).norm() < 1e-9);
        let fixed = world_from(&camera_frame("scene"));
        assert!((fixed.translation.vector - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        assert_eq!(tf.transforms[0].timestamp, Some(timestamp(T0 + 3 * MS)));
    }

    #[test]
    fn the_scene_rate_follows_the_log_times() {
        let (mut scene, capture, model) = setup(SceneOptions::default());
        let state = joint_state(&model, &q());
        for i in 0..100 {
            scene.ingest("s", &state, T0 + i * 10 * MS).unwrap();
        }
        let times: Vec<u64> = capture
            .on_topic(SCENE_TOPIC)
            .iter()
            .map(|(_, t)| *t)
            .collect();
        let want: Vec<u64> = (0..10).map(|i| T0 + i * 100 * MS).collect();
        assert_eq!(times, want);
        assert_eq!(capture.on_topic(TF_TOPIC).len(), 10);
        // Inputs stamped a little out of order (senders' clocks) do not tick more often.
        for i in 0..10 {
            let jitter = if i % 2 == 0 { 0 } else { 30 * MS };
            scene
                .ingest("s", &state, T0 + 1000 * MS + i * 10 * MS - jitter)
                .unwrap();
        }
        assert_eq!(capture.on_topic(SCENE_TOPIC).len(), 11);
        // A log time that goes back more than a second (a replay from the start) ticks at once.
        scene.ingest("s", &state, T0 - 100 * MS).unwrap();
        assert_eq!(capture.on_topic(SCENE_TOPIC).len(), 12);
    }

    #[test]
    fn what_does_not_decode_or_fit_is_counted_not_fatal() {
        let (mut scene, _capture, model) = setup(SceneOptions::default());
        assert!(scene.ingest("k", b"not a flatbuffer at all", T0).is_err());
        assert!(scene.ingest("k", &[], T0).is_err());
        let mut truncated = joint_state(&model, &q());
        truncated.truncate(truncated.len() / 2);
        assert!(scene.ingest("k", &truncated, T0).is_err());
        let other_robot = JointState::at_rest(
            Header::new(1, 1, "base"),
            "other",
            vec!["a".into()],
            vec![0.0],
        )
        .encode();
        let e = scene.ingest("sightline/robot/other/state", &other_robot, T0);
        assert!(
            e.unwrap_err()
                .to_string()
                .contains("sightline/robot/other/state")
        );
        let stats = scene.stats();
        assert_eq!(stats.rejected_total(), 4);
        assert_eq!(stats.rejected.get(&Rejection::NotSightline), Some(&2));
        assert_eq!(stats.rejected.get(&Rejection::JointsDoNotFit), Some(&1));
        assert!(stats.last_rejection.as_deref().unwrap().contains("other"));
        // The scene goes on.
        scene
            .ingest("k", &joint_state(&model, &q()), T0 + MS)
            .unwrap();
    }

    #[test]
    fn depth_images_are_decoded_to_millimetres_at_their_rate() {
        let (mut scene, capture, _) = setup(SceneOptions::default());
        let pixels: Vec<u16> = (0..48)
            .map(|i| if i % 7 == 0 { 0 } else { 500 + i })
            .collect();
        for i in 0..20 {
            scene
                .ingest("d", &depth_frame("wrist", &pixels, 0.001), T0 + i * 50 * MS)
                .unwrap();
        }
        let images = capture.on_topic(&depth_topic("wrist"));
        assert_eq!(images.len(), 5, "5 Hz over 1 s");
        assert_eq!(scene.stats().images_held, 15);
        let image = RawImage::decode(&images[0].0[..]).unwrap();
        assert_eq!((image.width, image.height, image.step), (8, 6, 16));
        assert_eq!(image.encoding, "16UC1");
        assert_eq!(image.frame_id, "camera/wrist");
        let got: Vec<u16> = image
            .data
            .chunks(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
            .collect();
        assert_eq!(got, pixels);
        assert_eq!(scene.cameras_without_info(), vec!["wrist".to_owned()]);
        // Another scale is converted to millimetres.
        scene
            .ingest("d", &depth_frame("scene", &pixels, 0.000_25), T0)
            .unwrap();
        let image = RawImage::decode(&capture.on_topic(&depth_topic("scene"))[0].0[..]).unwrap();
        let got: Vec<u16> = image
            .data
            .chunks(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
            .collect();
        let want: Vec<u16> = pixels
            .iter()
            .map(|p| (f64::from(*p) * 0.25).round() as u16)
            .collect();
        assert_eq!(got, want);
        // A payload that does not decode is counted.
        let mut bad = DepthFrame::decode(&depth_frame("wrist", &pixels, 0.001)).unwrap();
        bad.payload.truncate(3);
        assert!(scene.ingest("d", &bad.encode(), T0 + 10_000 * MS).is_err());
        assert_eq!(
            scene.stats().rejected.get(&Rejection::DepthDoesNotDecode),
            Some(&1)
        );
    }

    #[test]
    fn the_terms_are_json_with_their_schema() {
        let (mut scene, capture, _) = setup(SceneOptions::default());
        scene
            .ingest("p", &planner_status(true).encode(), T0)
            .unwrap();
        let terms = capture.on_topic(TERMS_TOPIC);
        assert_eq!(terms.len(), 1);
        let json: serde_json::Value = serde_json::from_slice(&terms[0].0).unwrap();
        assert_eq!(json["f_track"], 0.25);
        assert_eq!(json["f_occl"], 0.5);
        assert_eq!(json["f_col"], 0.125);
        assert_eq!(json["f_reach"], 0.0625);
        assert_eq!(json["total"], 0.9375);
        assert_eq!(json["target_distance_m"], 1.02);
        assert_eq!(json["ik_outcome"], "Ok");
        assert_eq!(json["header"]["stamp"]["sec"], 1_700_000_000);
        assert_eq!(json["header"]["stamp"]["nsec"], 250_000_000);
        let schema: serde_json::Value = serde_json::from_str(TERMS_SCHEMA).unwrap();
        let properties = schema["properties"].as_object().unwrap();
        for key in json.as_object().unwrap().keys() {
            assert!(properties.contains_key(key), "{key} is in the schema");
        }
        let channel = scene.ctx.get_channel_by_topic(TERMS_TOPIC).unwrap();
        assert_eq!(channel.message_encoding(), "json");
        assert_eq!(channel.schema().unwrap().encoding, "jsonschema");
        assert_eq!(channel.schema().unwrap().name, TERMS_SCHEMA_NAME);
    }

    #[test]
    fn the_cone_targets_goal_and_people_are_drawn() {
        let (mut scene, capture, model) = setup(SceneOptions::default());
        scene.ingest("w", &world_state().encode(), T0).unwrap();
        scene
            .ingest("p", &planner_status(true).encode(), T0)
            .unwrap();
        scene.ingest("s", &joint_state(&model, &q()), T0).unwrap();
        scene.publish(T0 + MS);
        let update = capture.scenes().pop().unwrap();

        let cone = entity_named(&update, entity::VIEW_CONE).unwrap();
        let triangles = &cone.triangles[0];
        assert_eq!(triangles.indices.len(), 6 * CONE_SEGMENTS);
        let apex = triangles.points[0];
        let tip = model.fk(&q(), model.tip_index()).unwrap();
        let tip = model.world_from_base() * tip;
        assert!((apex.x - tip.translation.x).abs() < 1e-9);
        // The cone ends at the planner's estimate, with the base radius asked for.
        let centre = triangles.points[1];
        assert!((centre.x - 0.42).abs() < 1e-12);
        let rim = triangles.points[2];
        let r =
            ((rim.x - centre.x).powi(2) + (rim.y - centre.y).powi(2) + (rim.z - centre.z).powi(2))
                .sqrt();
        assert!((r - 0.05).abs() < 1e-9);
        assert!(triangles.color.unwrap().a < 0.5, "translucent");

        let target = entity_named(&update, entity::TARGET).unwrap();
        assert_eq!(target.cubes.len(), 2, "the true target and the estimate");
        assert_ne!(target.cubes[0].color, target.cubes[1].color);
        assert_eq!(target.cubes[0].size.unwrap().x, 0.08);

        let goal = entity_named(&update, entity::CAMERA_GOAL).unwrap();
        assert_eq!(goal.arrows.len(), 1);
        // The arrow points along the goal's optical axis (z; here the world's z).
        let o = goal.arrows[0].pose.unwrap().orientation.unwrap();
        let o = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(o.w, o.x, o.y, o.z));
        assert!((o * Vector3::x() - Vector3::z()).norm() < 1e-9);

        let people = entity_named(&update, entity::PEOPLE).unwrap();
        // A sphere; a capsule (a cylinder, two spheres); a box; a cylinder.
        assert_eq!(people.spheres.len(), 3);
        assert_eq!(people.cylinders.len(), 2);
        assert_eq!(people.cubes.len(), 1);
        assert_eq!(people.cubes[0].size.unwrap().z, 0.6);

        // Without a goal or an estimate, they are emptied (and the cone aims at the truth).
        scene
            .ingest("p", &planner_status(false).encode(), T0 + 2 * MS)
            .unwrap();
        scene.publish(T0 + 3 * MS);
        let update = capture.scenes().pop().unwrap();
        assert!(
            entity_named(&update, entity::CAMERA_GOAL)
                .unwrap()
                .arrows
                .is_empty()
        );
        assert_eq!(
            entity_named(&update, entity::TARGET).unwrap().cubes.len(),
            1
        );
        let centre = entity_named(&update, entity::VIEW_CONE).unwrap().triangles[0].points[1];
        assert!((centre.x - 0.4).abs() < 1e-12);
    }

    #[test]
    fn nothing_is_built_for_channels_nobody_watches() {
        let ctx = Context::new();
        let model = model();
        let mut scene = Scene::new(&ctx, model.clone(), SceneOptions::default());
        scene.ingest("m", &occupancy_map(5).encode(), T0).unwrap();
        scene
            .ingest("s", &joint_state(&model, &q()), T0 + 200 * MS)
            .unwrap();
        assert_eq!(scene.stats().scenes, 0);
        assert_eq!(scene.stats().maps_drawn, 0);
        // A viewer that arrives later still gets the map at the next tick.
        let capture = Capture::on(&ctx);
        scene
            .ingest("s", &joint_state(&model, &q()), T0 + 400 * MS)
            .unwrap();
        let update = capture.scenes().pop().unwrap();
        assert_eq!(entity_named(&update, entity::MAP).unwrap().cubes.len(), 5);
    }
}
