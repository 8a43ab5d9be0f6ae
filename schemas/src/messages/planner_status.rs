use flatbuffers::FlatBufferBuilder;
use nalgebra::Isometry3;

use super::{WireMessage, wire_enum};
use crate::error::WireError;
use crate::fb;
use crate::types::Header;
use crate::validate::{self, Check, pose_to_fb};

wire_enum! {
    /// What the IK made of the step's goal pose.
    IkOutcome => fb::IkOutcome {
        Ok,
        Unreachable,
        Collision,
        JointLimit,
        DidNotConverge,
        /// No IK ran this step.
        NotRun,
    }
}

/// Time each stage of one control step took, in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StageTimings {
    pub decode_us: f32,
    pub fusion_us: f32,
    pub sdf_us: f32,
    pub optimize_us: f32,
    pub ik_us: f32,
    pub total_us: f32,
}

/// The objective's terms at the chosen pose, and the quantities behind them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObjectiveTerms {
    pub f_track: f64,
    pub f_occl: f64,
    pub f_col: f64,
    pub f_reach: f64,
    pub total: f64,
    pub target_distance_m: f64,
    pub target_angle_rad: f64,
    pub occlusion_distance_m: f64,
    pub collision_distance_m: f64,
    pub reachability: f64,
}

/// What one planner step did.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerStatus {
    pub header: Header,
    pub planner_id: String,
    pub step: u64,
    pub timings: StageTimings,
    pub terms: ObjectiveTerms,
    pub ik_outcome: IkOutcome,
    pub target_seen: bool,
    pub nearest_obstacle_m: f64,
    pub frames_fused: u32,
    pub newest_frame_age_ms: f32,
    /// The camera pose the step's command reaches; `None` when the step set no goal (and
    /// in buffers from before the field existed).
    pub world_from_camera_goal: Option<Isometry3<f64>>,
    /// The planner's target estimate; `None` when it has none. The planner tracks the
    /// target's position only, so the rotation is the identity.
    pub world_from_target: Option<Isometry3<f64>>,
}

impl WireMessage for PlannerStatus {
    const NAME: &'static str = "PlannerStatus";
    const IDENTIFIER: &'static str = fb::PLANNER_STATUS_IDENTIFIER;
    const MAX_BYTES: usize = 64 << 10;

    fn write(&self, fbb: &mut FlatBufferBuilder<'_>) {
        let header = self.header.write(fbb);
        let planner_id = fbb.create_string(&self.planner_id);
        let t = &self.timings;
        let timings = fb::StageTimings::new(
            t.decode_us,
            t.fusion_us,
            t.sdf_us,
            t.optimize_us,
            t.ik_us,
            t.total_us,
        );
        let o = &self.terms;
        let terms = fb::ObjectiveTerms::create(
            fbb,
            &fb::ObjectiveTermsArgs {
                f_track: o.f_track,
                f_occl: o.f_occl,
                f_col: o.f_col,
                f_reach: o.f_reach,
                total: o.total,
                target_distance_m: o.target_distance_m,
                target_angle_rad: o.target_angle_rad,
                occlusion_distance_m: o.occlusion_distance_m,
                collision_distance_m: o.collision_distance_m,
                reachability: o.reachability,
            },
        );
        let goal = self.world_from_camera_goal.as_ref().map(pose_to_fb);
        let target = self.world_from_target.as_ref().map(pose_to_fb);
        let root = fb::PlannerStatus::create(
            fbb,
            &fb::PlannerStatusArgs {
                header: Some(header),
                planner_id: Some(planner_id),
                step: self.step,
                timings: Some(&timings),
                terms: Some(terms),
                ik_outcome: self.ik_outcome.to_fb(),
                target_seen: self.target_seen,
                nearest_obstacle_m: self.nearest_obstacle_m,
                frames_fused: self.frames_fused,
                newest_frame_age_ms: self.newest_frame_age_ms,
                world_from_camera_goal: goal.as_ref(),
                world_from_target: target.as_ref(),
            },
        );
        fb::finish_planner_status_buffer(fbb, root);
    }

    fn decode(buf: &[u8]) -> Result<Self, WireError> {
        let check = Check {
            message: Self::NAME,
        };
        let m = validate::root::<fb::PlannerStatus>(
            Self::NAME,
            Self::IDENTIFIER,
            Self::MAX_BYTES,
            buf,
        )?;
        let t = check.required("timings", m.timings())?;
        let timings = StageTimings {
            decode_us: check.non_negative_f32("timings.decode_us", t.decode_us())?,
            fusion_us: check.non_negative_f32("timings.fusion_us", t.fusion_us())?,
            sdf_us: check.non_negative_f32("timings.sdf_us", t.sdf_us())?,
            optimize_us: check.non_negative_f32("timings.optimize_us", t.optimize_us())?,
            ik_us: check.non_negative_f32("timings.ik_us", t.ik_us())?,
            total_us: check.non_negative_f32("timings.total_us", t.total_us())?,
        };
        let o = check.required("terms", m.terms())?;
        let terms = ObjectiveTerms {
            f_track: check.finite("terms.f_track", o.f_track())?,
            f_occl: check.finite("terms.f_occl", o.f_occl())?,
            f_col: check.finite("terms.f_col", o.f_col())?,
            f_reach: check.finite("terms.f_reach", o.f_reach())?,
            total: check.finite("terms.total", o.total())?,
            target_distance_m: check.finite("terms.target_distance_m", o.target_distance_m())?,
            target_angle_rad: check.finite("terms.target_angle_rad", o.target_angle_rad())?,
            occlusion_distance_m: check
                .finite("terms.occlusion_distance_m", o.occlusion_distance_m())?,
            collision_distance_m: check
                .finite("terms.collision_distance_m", o.collision_distance_m())?,
            reachability: check.finite("terms.reachability", o.reachability())?,
        };
        Ok(Self {
            header: Header::read(check, m.header())?,
            planner_id: check.id("planner_id", m.planner_id())?,
            step: m.step(),
            timings,
            terms,
            ik_outcome: IkOutcome::from_fb(check, "ik_outcome", m.ik_outcome())?,
            target_seen: m.target_seen(),
            nearest_obstacle_m: check.finite("nearest_obstacle_m", m.nearest_obstacle_m())?,
            frames_fused: m.frames_fused(),
            newest_frame_age_ms: check
                .non_negative_f32("newest_frame_age_ms", m.newest_frame_age_ms())?,
            world_from_camera_goal: m
                .world_from_camera_goal()
                .map(|pose| check.pose("world_from_camera_goal", pose))
                .transpose()?,
            world_from_target: m
                .world_from_target()
                .map(|pose| check.pose("world_from_target", pose))
                .transpose()?,
        })
    }
}
