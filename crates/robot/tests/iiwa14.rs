//! The shipped iiwa 14: forward kinematics against an independent Denavit–Hartenberg chain,
//! Jacobians against finite differences, the camera frame, limits and self-collision.

#![allow(clippy::unwrap_used)] // test helpers: a failed fixture write is a failed test

mod common;

use common::Lcg;

use nalgebra::{Isometry3, Matrix4, Matrix6xX, Point3, Vector3, Vector6};
use sightline_robot::{RobotError, iiwa14};

/// Standard (distal) DH for the LBR iiwa 14 R820, written from the data sheet offsets:
/// d = 0.36, 0, 0.42, 0, 0.40, 0, 0.126 m; a = 0; alpha = -90, 90, 90, -90, -90, 90, 0 deg.
/// Returns the base-from-frame-i transforms for i = 0..=7 as plain 4x4 matrices.
fn dh_frames(q: &[f64]) -> Vec<Matrix4<f64>> {
    let d = [0.36, 0.0, 0.42, 0.0, 0.40, 0.0, 0.126];
    let h = std::f64::consts::FRAC_PI_2;
    let alpha = [-h, h, h, -h, -h, h, 0.0];
    let mut frames = vec![Matrix4::identity()];
    let mut t = Matrix4::identity();
    for i in 0..7 {
        let (st, ct) = q[i].sin_cos();
        let (sa, ca) = alpha[i].sin_cos();
        #[rustfmt::skip]
        let a_i = Matrix4::new(
            ct, -st * ca,  st * sa, 0.0,
            st,  ct * ca, -ct * sa, 0.0,
            0.0,      sa,       ca, d[i],
            0.0,     0.0,      0.0, 1.0,
        );
        t *= a_i;
        frames.push(t);
    }
    frames
}

fn origin(m: &Matrix4<f64>) -> Vector3<f64> {
    Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)])
}

#[test]
fn fk_agrees_with_an_independent_dh_chain_to_1e_9_m() {
    let model = iiwa14::model().unwrap();
    let mut rng = Lcg(7);
    let mut poses = vec![Isometry3::identity(); model.num_links()];
    let idx = |n: &str| model.link_index(n).unwrap();
    let (shoulder, elbow, wrist, flange) = (
        idx("iiwa_link_2"),
        idx("iiwa_link_4"),
        idx("iiwa_link_6"),
        idx("iiwa_link_ee"),
    );
    let mut worst = 0.0_f64;
    for _ in 0..2000 {
        let q = rng.q(&model);
        model.fk_all(&q, &mut poses).unwrap();
        let dh = dh_frames(&q);
        // DH frames 1, 3, 5 and 7 sit at the shoulder, elbow, wrist and flange.
        for (link, frame) in [(shoulder, 1), (elbow, 3), (wrist, 5), (flange, 7)] {
            let err = (poses[link].translation.vector - origin(&dh[frame])).norm();
            worst = worst.max(err);
        }
        // The flange orientation matches DH frame 7 (both are the base orientation at q = 0).
        let r_dh = dh[7].fixed_view::<3, 3>(0, 0).into_owned();
        let r_fk = poses[flange].rotation.to_rotation_matrix().into_inner();
        assert!(
            (r_dh - r_fk).norm() < 1e-9,
            "flange rotation differs at q = {q:?}"
        );
        // Joint axis i (in the base) is DH z_{i-1}.
        for (i, frame) in dh.iter().take(7).enumerate() {
            let link = idx(&format!("iiwa_link_{}", i + 1));
            let joint = model.links()[link].joint.as_ref().unwrap();
            let axis = poses[link].rotation * joint.axis.into_inner();
            let z_dh = frame.fixed_view::<3, 1>(0, 2).into_owned();
            assert!((axis - z_dh).norm() < 1e-9, "joint {} axis differs", i + 1);
        }
    }
    assert!(worst < 1e-9, "worst position error {worst} m");
}

#[test]
fn zero_configuration_points_straight_up_with_the_data_sheet_offsets() {
    let model = iiwa14::model().unwrap();
    let q = [0.0; 7];
    let z = |n: &str| model.fk_by_name(&q, n).unwrap().translation.vector;
    assert!((z("iiwa_link_2") - Vector3::new(0.0, 0.0, 0.36)).norm() < 1e-12);
    assert!((z("iiwa_link_4") - Vector3::new(0.0, 0.0, 0.78)).norm() < 1e-12);
    assert!((z("iiwa_link_6") - Vector3::new(0.0, 0.0, 1.18)).norm() < 1e-12);
    assert!((z("iiwa_link_ee") - Vector3::new(0.0, 0.0, 1.306)).norm() < 1e-12);
}

#[test]
fn camera_optical_frame_looks_along_the_flange_z_with_x_right_and_y_down() {
    let model = iiwa14::model().unwrap();
    assert_eq!(model.tip_link(), iiwa14::CAMERA_OPTICAL_FRAME);
    let mut rng = Lcg(3);
    for _ in 0..100 {
        let q = rng.q(&model);
        let flange = model.fk_by_name(&q, iiwa14::FLANGE_LINK).unwrap();
        let body = model.fk_by_name(&q, iiwa14::CAMERA_LINK).unwrap();
        let optical = model.base_from_tip(&q).unwrap();
        let flange_z = flange.rotation * Vector3::z();
        // z forward, along the flange's z, and the frame sits 25 mm out on the flange face.
        assert!((optical.rotation * Vector3::z() - flange_z).norm() < 1e-12);
        let offset = optical.translation.vector - flange.translation.vector;
        assert!((offset - flange_z * 0.025).norm() < 1e-12);
        // ROS optical convention against the camera body (x forward, y left, z up):
        // optical x = −body y (right), optical y = −body z (down).
        assert!((optical.rotation * Vector3::x() + body.rotation * Vector3::y()).norm() < 1e-12);
        assert!((optical.rotation * Vector3::y() + body.rotation * Vector3::z()).norm() < 1e-12);
    }
}

/// The twist error between two poses, for finite differences: (linear, angular) in the base.
fn pose_difference(after: &Isometry3<f64>, before: &Isometry3<f64>) -> Vector6<f64> {
    let linear = after.translation.vector - before.translation.vector;
    let angular = (after.rotation * before.rotation.inverse()).scaled_axis();
    Vector6::new(
        linear.x, linear.y, linear.z, angular.x, angular.y, angular.z,
    )
}

#[test]
fn jacobians_of_every_link_agree_with_central_finite_differences() {
    let model = iiwa14::model().unwrap();
    let mut rng = Lcg(11);
    let mut jac = model.new_jacobian();
    let mut from_poses = model.new_jacobian();
    let mut poses = vec![Isometry3::identity(); model.num_links()];
    let h = 1e-6;
    for _ in 0..50 {
        let q = rng.q(&model);
        model.fk_all(&q, &mut poses).unwrap();
        for link in 0..model.num_links() {
            model.jacobian(&q, link, &mut jac).unwrap();
            model
                .jacobian_from_poses(&poses, link, &mut from_poses)
                .unwrap();
            assert!((&jac - &from_poses).norm() < 1e-12);
            let mut numeric = Matrix6xX::zeros(model.dof());
            for k in 0..model.dof() {
                let (mut qp, mut qm) = (q.clone(), q.clone());
                qp[k] += h;
                qm[k] -= h;
                let d =
                    pose_difference(&model.fk(&qp, link).unwrap(), &model.fk(&qm, link).unwrap())
                        / (2.0 * h);
                numeric.set_column(k, &d);
            }
            let err = (&jac - &numeric).abs().max();
            assert!(
                err < 1e-7,
                "link {} Jacobian differs by {err}",
                model.links()[link].name
            );
        }
    }
}

#[test]
fn world_placement_moves_poses_and_rotates_jacobians() {
    let mut model = iiwa14::scenario_model().unwrap();
    let q = [0.3, -0.5, 0.2, 1.1, -0.4, 0.7, 0.1];
    let base_from_tip = model.base_from_tip(&q).unwrap();
    let mut world = vec![Isometry3::identity(); model.num_links()];
    model.fk_all_in_world(&q, &mut world).unwrap();
    let expected = iiwa14::scenario_world_from_base() * base_from_tip;
    assert!(
        (world[model.tip_index()].translation.vector - expected.translation.vector).norm() < 1e-12
    );
    assert!((world[0].translation.vector - Vector3::new(-1.0, 0.5, 0.8)).norm() < 1e-12);
    // A rotated base: the world Jacobian is the base Jacobian with rotated rows, and equals
    // the Jacobian from world-frame poses.
    let turned = Isometry3::new(Vector3::new(-1.0, 0.5, 0.8), Vector3::new(0.0, 0.0, 0.9));
    model.set_world_from_base(turned);
    model.fk_all_in_world(&q, &mut world).unwrap();
    let mut a = model.new_jacobian();
    let mut b = model.new_jacobian();
    model
        .jacobian_in_world(&q, model.tip_index(), &mut a)
        .unwrap();
    model
        .jacobian_from_poses(&world, model.tip_index(), &mut b)
        .unwrap();
    assert!((&a - &b).norm() < 1e-12);
}

#[test]
fn limits_come_from_the_data_sheet() {
    let model = iiwa14::model().unwrap();
    let deg = [170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0];
    let vel = [85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0];
    assert_eq!(model.dof(), 7);
    for (i, l) in model.joint_limits().iter().enumerate() {
        assert_eq!(l.joint, format!("iiwa_joint_{}", i + 1));
        assert!((l.upper - f64::to_radians(deg[i])).abs() < 1e-9);
        assert!((l.lower + f64::to_radians(deg[i])).abs() < 1e-9);
        assert!((l.velocity - f64::to_radians(vel[i])).abs() < 1e-9);
        assert_eq!(l.acceleration, 10.0);
    }
    let mut q = vec![0.0; 7];
    q[3] = 2.2;
    match model.check_limits(&q) {
        Err(RobotError::OutOfLimit {
            joint,
            value,
            limit,
        }) => {
            assert_eq!(joint, "iiwa_joint_4");
            assert_eq!(value, 2.2);
            assert!((limit[1] - f64::to_radians(120.0)).abs() < 1e-9);
        }
        other => panic!("expected OutOfLimit, got {other:?}"),
    }
    assert!(matches!(
        model.fk(&[0.0; 6], 3),
        Err(RobotError::WrongJointCount {
            expected: 7,
            got: 6,
            ..
        })
    ));
    assert!(matches!(
        model.fk(&[f64::NAN; 7], 3),
        Err(RobotError::NonFinite { .. })
    ));
}

#[test]
fn capsules_bound_every_link_and_the_arm_is_free_at_home() {
    let model = iiwa14::model().unwrap();
    assert!(model.collision_complete());
    for name in [
        "iiwa_link_0",
        "iiwa_link_1",
        "iiwa_link_2",
        "iiwa_link_3",
        "iiwa_link_4",
        "iiwa_link_5",
        "iiwa_link_6",
        "iiwa_link_7",
        "camera_link",
    ] {
        let range = model.link_capsule_range(model.link_index(name).unwrap());
        assert_eq!(range.len(), 1, "{name}");
        let r = model.capsules()[range.start].capsule_in_link.radius_m;
        assert!((0.015..=0.095).contains(&r), "{name} radius {r}");
    }
    let posed = model.capsules_in_world(&[0.0; 7]).unwrap();
    let min = model.min_self_distance(&posed).unwrap();
    assert!(min.distance_m > 0.0, "home pose in self-collision: {min:?}");
    // The closest pair at home is the camera body and link 5 (README): 0.1385 − 0.018 − 0.075.
    let name = |c: usize| model.links()[model.capsules()[c].link].name.as_str();
    assert_eq!(
        (name(min.capsules[0]), name(min.capsules[1])),
        ("iiwa_link_5", "camera_link")
    );
    assert!((min.distance_m - 0.0455).abs() < 1e-9, "{min:?}");
    // Folding the elbow fully (120°) brings link 3's and link 5's capsules closer.
    let folded = model
        .capsules_in_world(&[0.0, 0.0, 0.0, 2.09, 0.0, 0.0, 0.0])
        .unwrap();
    let (l3, l5) = (
        model.link_index("iiwa_link_3").unwrap(),
        model.link_index("iiwa_link_5").unwrap(),
    );
    let home_35 = model.link_link_distance(&posed, l3, l5).unwrap();
    let folded_35 = model.link_link_distance(&folded, l3, l5).unwrap();
    assert!(
        folded_35 < home_35 - 0.02,
        "home {home_35}, folded {folded_35}"
    );
    // A point on the flange axis just beyond the camera is near the camera body.
    let idx = model.link_index(iiwa14::CAMERA_LINK).unwrap();
    let d = model
        .link_point_distance(&posed, idx, &Point3::new(0.0, 0.0, 1.40))
        .unwrap();
    assert!((d - (1.40 - 1.3185 - 0.018)).abs() < 1e-9, "{d}");
}

#[test]
fn self_collision_skips_rigid_and_adjacent_links_and_configured_pairs() {
    let model = iiwa14::model().unwrap();
    let name = |c: usize| model.links()[model.capsules()[c].link].name.as_str();
    let pairs: Vec<(&str, &str)> = model
        .self_collision_pairs()
        .iter()
        .map(|&[a, b]| (name(a), name(b)))
        .collect();
    for (a, b) in [
        ("iiwa_link_0", "iiwa_link_1"),
        ("iiwa_link_3", "iiwa_link_4"),
        ("iiwa_link_5", "iiwa_link_7"),
        ("iiwa_link_7", "camera_link"),
        ("iiwa_link_6", "camera_link"),
    ] {
        assert!(
            !pairs.contains(&(a, b)) && !pairs.contains(&(b, a)),
            "{a}-{b} should be skipped"
        );
    }
    for (a, b) in [
        ("iiwa_link_0", "iiwa_link_2"),
        ("iiwa_link_3", "iiwa_link_5"),
        ("iiwa_link_5", "camera_link"),
        ("iiwa_link_1", "camera_link"),
    ] {
        assert!(
            pairs.contains(&(a, b)) || pairs.contains(&(b, a)),
            "{a}-{b} should be checked"
        );
    }
}
