//! The control step on hand-built inputs: it tracks a seen target, holds without one,
//! never fuses a frame it cannot place, survives a corrupt payload, keeps the arm's own
//! points out of the map, and moves as far as it can towards a goal the IK cannot meet.

#![allow(clippy::unwrap_used)]

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use sightline_perception::{DepthCodec, PinholeIntrinsics, RangeLimits, encode};
use sightline_planner::{
    CameraMount, Command, DepthInput, FrameRejection, OptimizerConfig, Planner, PlannerConfig,
    StepIkOutcome, StepInput, StepOutput, TargetSighting, UConfiguration,
};
use sightline_robot::{RobotModel, iiwa14};

/// The scenario's initial configuration (`scenarios/paper.toml`): the camera 1 m from
/// (−1.0, 2.1, 1.5), facing it. Joint 1 is the file's 1.570796, not exactly π/2.
#[allow(clippy::approx_constant)]
const Q0: [f64; 7] = [1.570796, 0.134515, 0.0, -1.627967, 0.0, -0.191686, 0.0];
const STEP_NS: i64 = 50_000_000;

fn model() -> RobotModel {
    let mut model = iiwa14::model().unwrap();
    model.set_world_from_base(iiwa14::scenario_world_from_base());
    model
}

fn planner(configuration: UConfiguration) -> Planner {
    let config = PlannerConfig {
        optimizer: OptimizerConfig::for_configuration(configuration),
        ..PlannerConfig::default()
    };
    Planner::new(model(), config, None).unwrap()
}

fn wrist() -> CameraMount {
    CameraMount::RobotLink {
        link: iiwa14::CAMERA_OPTICAL_FRAME.into(),
        link_from_camera: Isometry3::identity(),
    }
}

fn intrinsics() -> PinholeIntrinsics {
    PinholeIntrinsics::from_horizontal_fov(160, 120, 70f64.to_radians())
}

fn range() -> RangeLimits {
    RangeLimits {
        min_m: 0.25,
        max_m: 6.0,
    }
}

/// A wall of depth `depth_m` in front of the camera, RVL-coded.
fn wall(depth_m: f64) -> Vec<u8> {
    let k = intrinsics();
    let pixels = vec![(depth_m * 1000.0) as u16; k.pixel_count()];
    encode(DepthCodec::Rvl, &pixels).unwrap()
}

fn world_from_camera(planner: &Planner, q: &[f64]) -> Isometry3<f64> {
    let model = planner.model();
    model.world_from_base() * model.fk_all_vec(q).unwrap()[model.tip_index()]
}

fn camera_from_target(planner: &Planner, target: &Point3<f64>, q: &[f64]) -> Isometry3<f64> {
    let in_camera = world_from_camera(planner, q).inverse() * target;
    Isometry3::from_parts(
        Translation3::from(in_camera.coords),
        UnitQuaternion::identity(),
    )
}

/// A wrist camera's RVL frame stamped `stamp_ns`.
fn wrist_rvl<'a>(stamp_ns: i64, payload: &'a [u8], mount: &'a CameraMount) -> DepthInput<'a> {
    DepthInput {
        camera_id: "wrist",
        stamp_ns,
        intrinsics: intrinsics(),
        depth_scale_m: 0.001,
        range: range(),
        codec: DepthCodec::Rvl,
        payload,
        mount,
    }
}

/// The first step, from [`Q0`] at stamp 0, with the wrist camera seeing `target` (a
/// geometric sighting: no reprojection error).
fn first_step_seeing(planner: &mut Planner, target: &Point3<f64>) -> StepOutput {
    let mount = wrist();
    let sighting = TargetSighting {
        stamp_ns: 0,
        camera_from_target: camera_from_target(planner, target, &Q0),
        mount: &mount,
        reprojection_error_px: None,
    };
    planner
        .step(&StepInput {
            stamp_ns: 0,
            joint_positions: &Q0,
            frames: &[],
            target: Some(sighting),
        })
        .unwrap()
}

#[test]
fn a_seen_target_is_tracked_within_the_joint_velocity_bound() {
    let mut planner = planner(UConfiguration::TrackOcclCol);
    // The target 2.5 cm above where the camera looks, 1 m away: one step of a 0.5 m/s
    // target.
    let target = Point3::new(-1.0, 2.1, 1.525);
    let out = first_step_seeing(&mut planner, &target);
    assert!(out.target_seen);
    let tracked = out.target_in_world.unwrap();
    assert!(
        (tracked - target).norm() < 1e-9,
        "target placed at {tracked}"
    );
    assert_eq!(
        out.ik,
        StepIkOutcome::Ran(sightline_ik::IkOutcome::Ok),
        "{out:?}"
    );
    let Command::Move {
        positions,
        velocities,
    } = &out.command
    else {
        panic!("expected a move, got {:?}", out.command);
    };
    let limits = planner.model().joint_limits();
    for (i, (p, v)) in positions.iter().zip(velocities).enumerate() {
        assert!(
            (p - Q0[i]).abs() <= limits[i].velocity * 0.05 + 1e-9,
            "joint {i} moved too far"
        );
        assert!(v.abs() <= limits[i].velocity + 1e-9);
    }
    // The step moved the camera towards the target's bearing: θ dropped.
    let terms = out.terms.unwrap();
    let before = {
        let world_from_camera = world_from_camera(&planner, &Q0);
        let to_target = (target - Point3::from(world_from_camera.translation.vector)).normalize();
        (world_from_camera.rotation * Vector3::z()).angle(&to_target)
    };
    assert!(
        terms.view_angle_rad < before,
        "θ {} did not drop below {before}",
        terms.view_angle_rad
    );
}

#[test]
fn without_a_target_the_arm_holds_and_no_ik_runs() {
    let mut planner = planner(UConfiguration::TrackOccl);
    let out = planner
        .step(&StepInput {
            stamp_ns: 0,
            joint_positions: &Q0,
            frames: &[],
            target: None,
        })
        .unwrap();
    assert_eq!(out.command, Command::Hold);
    assert_eq!(out.ik, StepIkOutcome::NotRun);
    assert!(out.terms.is_none());
}

#[test]
fn a_target_held_past_its_hold_time_is_dropped() {
    let config = PlannerConfig {
        optimizer: OptimizerConfig::for_configuration(UConfiguration::TrackOccl),
        target_hold_s: Some(0.2),
        ..PlannerConfig::default()
    };
    let mut planner = Planner::new(model(), config, None).unwrap();
    let mount = wrist();
    let target = Point3::new(-1.0, 2.1, 1.5);
    let sighting = TargetSighting {
        stamp_ns: 0,
        camera_from_target: camera_from_target(&planner, &target, &Q0),
        mount: &mount,
        reprojection_error_px: None,
    };
    let mut q = Q0.to_vec();
    for step in 0..8 {
        let out = planner
            .step(&StepInput {
                stamp_ns: step * STEP_NS,
                joint_positions: &q,
                frames: &[],
                target: (step == 0).then_some(sighting),
            })
            .unwrap();
        // 0.2 s of hold: steps 0..=4 track, later ones hold.
        assert_eq!(out.target_in_world.is_some(), step <= 4, "step {step}");
        if let Command::Move { positions, .. } = out.command {
            q = positions;
        }
    }
}

#[test]
fn frames_it_cannot_place_or_decode_are_rejected_not_fused() {
    let mut planner = planner(UConfiguration::TrackOcclCol);
    let mount = wrist();
    let good = wall(1.5);
    let truncated = good[..good.len() / 2].to_vec();
    let frames = [
        wrist_rvl(0, &truncated, &mount),
        // A second in the future: no joint state there, so no pose for the camera.
        wrist_rvl(1_000_000_000, &good, &mount),
        wrist_rvl(0, &good, &mount),
    ];
    let out = planner
        .step(&StepInput {
            stamp_ns: 0,
            joint_positions: &Q0,
            frames: &frames,
            target: None,
        })
        .unwrap();
    assert_eq!(out.frames_fused, 1);
    assert_eq!(out.rejected_frames.len(), 2);
    assert!(matches!(
        out.rejected_frames[0].1,
        FrameRejection::Decode(_)
    ));
    assert_eq!(
        out.rejected_frames[1].1,
        FrameRejection::NoJointStateAtStamp {
            stamp_ns: 1_000_000_000
        }
    );
    // The wall 1.5 m ahead of the wrist camera is in the map now, and the SDF sees it.
    let on_wall = world_from_camera(&planner, &Q0) * Point3::new(0.0, 0.0, 1.5);
    use sightline_robot::DistanceField;
    assert!(planner.sdf().distance_m(&on_wall) < 0.1);
    assert!(
        out.nearest_obstacle_m > 0.5,
        "the wall is ~1.5 m from the camera"
    );
}

#[test]
fn the_arm_seen_by_an_external_camera_never_enters_the_map() {
    let mut planner = planner(UConfiguration::TrackOcclCol);
    let model = planner.model().clone();
    let capsules = model.capsules_in_world(&Q0).unwrap();
    // An external camera 2 m from the elbow, looking at it: render the arm's capsules (a
    // simple ray cast of the posed capsules) into its depth image.
    let elbow = capsules[capsules.len() / 2].a;
    let eye = elbow + Vector3::new(2.0, 0.0, 0.3);
    let world_from_external = Isometry3::face_towards(&eye, &elbow, &Vector3::z());
    // face_towards points +z at the target with +y up; the optical frame has +y down.
    let world_from_external = world_from_external
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    let k = intrinsics();
    let mut pixels = vec![0u16; k.pixel_count()];
    let mut hits = 0;
    for v in 0..k.height {
        for u in 0..k.width {
            let ray = world_from_external.rotation
                * k.ray_in_camera(f64::from(u) + 0.5, f64::from(v) + 0.5);
            let ray = ray.normalize();
            let origin = Point3::from(world_from_external.translation.vector);
            // March along the ray to the first capsule surface.
            let mut t = 0.3;
            while t < 5.0 {
                let p = origin + ray * t;
                let d = capsules
                    .iter()
                    .map(|c| c.distance_to_point(&p))
                    .fold(f64::INFINITY, f64::min);
                if d < 1e-3 {
                    let z = (world_from_external.inverse() * p).z;
                    pixels[(v * k.width + u) as usize] = (z * 1000.0) as u16;
                    hits += 1;
                    break;
                }
                t += d.max(1e-3);
            }
        }
    }
    assert!(
        hits > 100,
        "the arm should fill part of the image ({hits} pixels)"
    );
    let payload = encode(DepthCodec::Raw, &pixels).unwrap();
    let mount = CameraMount::World {
        world_from_camera: world_from_external,
    };
    let frame = DepthInput {
        camera_id: "external",
        stamp_ns: 0,
        intrinsics: k,
        depth_scale_m: 0.001,
        range: range(),
        codec: DepthCodec::Raw,
        payload: &payload,
        mount: &mount,
    };
    let out = planner
        .step(&StepInput {
            stamp_ns: 0,
            joint_positions: &Q0,
            frames: &[frame],
            target: None,
        })
        .unwrap();
    assert_eq!(out.frames_fused, 1);
    assert!(
        planner.map().occupied_keys().is_empty(),
        "arm points entered the map"
    );
}

#[test]
fn a_sighting_off_the_predicted_target_is_rejected_and_the_held_target_kept() {
    let mut planner = planner(UConfiguration::TrackOccl);
    let mount = wrist();
    let target = Point3::new(-1.0, 2.1, 1.5);
    let off = Point3::new(-1.0, 2.1, 2.0);
    let q = Q0.to_vec();
    for (step, (seen, error_px)) in [
        (target, Some(0.4)),
        (target, Some(0.4)),
        // Half a metre off the prediction: rejected.
        (off, Some(0.4)),
        // Where the target is, but reprojecting badly: rejected.
        (target, Some(9.0)),
        (target, None),
    ]
    .into_iter()
    .enumerate()
    {
        let step = step as i64;
        let sighting = TargetSighting {
            stamp_ns: step * STEP_NS,
            camera_from_target: camera_from_target(&planner, &seen, &q),
            mount: &mount,
            reprojection_error_px: error_px,
        };
        let out = planner
            .step(&StepInput {
                stamp_ns: step * STEP_NS,
                joint_positions: &q,
                frames: &[],
                target: Some(sighting),
            })
            .unwrap();
        let rejected = step == 2 || step == 3;
        assert_eq!(out.target_rejected.is_some(), rejected, "step {step}");
        assert_eq!(out.target_seen, !rejected, "step {step}");
        // The tracked target stays the accepted one.
        let tracked = out.target_in_world.unwrap();
        assert!((tracked - target).norm() < 1e-6, "step {step}: {tracked}");
    }
}

/// A step whose goal no joint speed allows: with `backoff.closest` the arm moves as far as
/// its limits allow towards it (still an IK failure), without it the arm holds.
#[test]
fn an_unmet_goal_sends_the_arm_to_the_closest_configuration_or_holds() {
    let run = |closest: bool| {
        let mut config = PlannerConfig {
            optimizer: OptimizerConfig::for_configuration(UConfiguration::TrackOccl),
            ..PlannerConfig::default()
        };
        // A tenth of each joint's speed: no goal of the box's size is met in one step.
        config.ik.velocity_scale = 0.1;
        config.backoff.closest = closest;
        let mut planner = Planner::new(model(), config, None).unwrap();
        // The target well off the optical axis: Δ turns the camera as far as the box allows.
        let out = first_step_seeing(&mut planner, &target_point());
        (planner, out)
    };
    let (planner, out) = run(true);
    assert!(!out.ik.is_ok(), "the IK met a goal: {:?}", out.ik);
    assert!(out.closest_commanded);
    assert_eq!(out.step_fraction, None);
    let Command::Move { positions, .. } = &out.command else {
        panic!("expected a move, got {:?}", out.command);
    };
    let limits = planner.model().joint_limits();
    for (i, p) in positions.iter().enumerate() {
        assert!(
            (p - Q0[i]).abs() <= 0.1 * limits[i].velocity * 0.05 + 1e-9,
            "joint {i} moved {} rad, past its scaled bound",
            (p - Q0[i]).abs()
        );
    }
    // The configuration commanded lowers U: θ drops.
    let before = {
        let world_from_camera = world_from_camera(&planner, &Q0);
        let to_target =
            (target_point() - Point3::from(world_from_camera.translation.vector)).normalize();
        (world_from_camera.rotation * Vector3::z()).angle(&to_target)
    };
    let after = out.terms.unwrap().view_angle_rad;
    assert!(after < before, "θ {after} did not drop below {before}");

    let (_, out) = run(false);
    assert!(!out.ik.is_ok());
    assert!(!out.closest_commanded);
    assert_eq!(out.command, Command::Hold);
}

fn target_point() -> Point3<f64> {
    Point3::new(-0.6, 2.0, 1.8)
}

/// The prediction's settings are checked: a negative horizon or a zero baseline is refused
/// with the key's name.
#[test]
fn bad_prediction_settings_are_refused_by_name() {
    for (horizon, baseline, key) in [
        (-0.1, 0.2, "prediction_horizon_s"),
        (f64::NAN, 0.2, "prediction_horizon_s"),
        (0.4, 0.0, "prediction_baseline_s"),
    ] {
        let config = PlannerConfig {
            prediction_horizon_s: horizon,
            prediction_baseline_s: baseline,
            ..PlannerConfig::default()
        };
        let error = Planner::new(model(), config, None).unwrap_err().to_string();
        assert!(error.contains(key), "{error}");
    }
}
