//! Must show: with only F_track, a camera at 1.5 m whose optical axis is 30° off the target
//! is brought to about d_des and θ ≈ 0 within a few steps, never leaving the bounds.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a test failure

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use sightline_planner::{Optimizer, OptimizerConfig, SolverKind, apply_delta};
use sightline_robot::NoObstacles;

fn run(kind: SolverKind) -> Vec<(f64, f64)> {
    let mut config = OptimizerConfig::track_only();
    config.solver.kind = kind;
    let optimizer = Optimizer::new(config.clone()).unwrap();
    let target = Point3::new(-1.0, 2.1, 1.5);
    // 1.5 m from the target along −y, optical axis turned 30° about a tilted axis.
    let camera = Point3::new(-1.0, 0.6, 1.5);
    let at_target = UnitQuaternion::rotation_between(&Vector3::z(), &(target - camera)).unwrap();
    let off = UnitQuaternion::from_axis_angle(
        &nalgebra::Unit::new_normalize(Vector3::new(1.0, 0.0, 1.0)),
        30f64.to_radians(),
    );
    let mut pose = Isometry3::from_parts(Translation3::from(camera.coords), off * at_target);
    let mut trace = Vec::new();
    for _ in 0..20 {
        let out = optimizer
            .solve(&pose, &target, &NoObstacles::default(), None)
            .unwrap();
        for k in 0..6 {
            assert!(
                out.delta[k] >= config.lower[k] && out.delta[k] <= config.upper[k],
                "{kind:?}: Δ[{k}] = {} outside [{}, {}]",
                out.delta[k],
                config.lower[k],
                config.upper[k]
            );
        }
        assert_eq!(out.world_from_camera_goal, apply_delta(&pose, &out.delta));
        pose = out.world_from_camera_goal;
        trace.push((out.terms.distance_to_target_m, out.terms.view_angle_rad));
    }
    trace
}

#[test]
fn track_only_reaches_desired_distance_and_centres_the_target() {
    for kind in [SolverKind::Slsqp, SolverKind::Panoc] {
        let trace = run(kind);
        eprintln!("{kind:?}: (d, θ) per step {trace:.3?}");
        let (d0, theta0) = trace[0];
        assert!(
            theta0 < 30f64.to_radians(),
            "{kind:?}: the first step must turn towards the target"
        );
        assert!(d0 < 1.5);
        // θ: 30° against a 0.2 rad per-axis bound; ≈ 0 after the second step.
        let (_, theta2) = trace[1];
        assert!(
            theta2 < 0.01,
            "{kind:?}: θ after 2 steps = {theta2}, trace {trace:?}"
        );
        // d: 0.5 m at 0.05 m per step needs 10 steps; ≈ d_des after the tenth.
        let (d10, theta10) = trace[9];
        assert!(
            (d10 - 1.0).abs() < 0.01,
            "{kind:?}: d after 10 steps = {d10}, trace {trace:?}"
        );
        assert!(theta10 < 0.01);
        // And it stays there.
        for (d, theta) in &trace[9..] {
            assert!(
                (d - 1.0).abs() < 0.01 && *theta < 0.01,
                "{kind:?}: {trace:?}"
            );
        }
    }
}
