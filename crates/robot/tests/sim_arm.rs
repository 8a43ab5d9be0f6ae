//! The simulated arm on the shipped iiwa: random command streams never break a limit, the
//! arm reaches what it is sent, and a stop is a controlled deceleration.

#![allow(clippy::unwrap_used)]

mod common;

use common::Lcg;
use sightline_robot::{SimulatedArm, iiwa14};

#[test]
fn random_command_streams_never_exceed_position_velocity_or_acceleration_limits() {
    let model = iiwa14::model().unwrap();
    let limits = model.joint_limits().to_vec();
    let mut rng = Lcg(99);
    for run in 0..20 {
        let mut arm = SimulatedArm::from_model(&model, &rng.q(&model)).unwrap();
        // 1 kHz controller ticks, a new command every 50 ms (the planner's rate), some of them
        // far outside the limits, with and without a velocity, and stops at random.
        let dt = if run % 2 == 0 { 0.001 } else { 0.004 };
        for tick in 0..4000 {
            let every = (0.05 / dt) as usize;
            if tick % every == 0 {
                let roll = rng.next();
                if roll < 0.1 {
                    arm.command_stop();
                } else {
                    let target: Vec<f64> = limits
                        .iter()
                        .map(|l| l.lower * 1.3 + (l.upper - l.lower) * 1.3 * rng.next())
                        .collect();
                    let velocity: Vec<f64> = limits
                        .iter()
                        .map(|l| (rng.next() - 0.5) * 4.0 * l.velocity)
                        .collect();
                    arm.command(&target, (roll < 0.5).then_some(velocity.as_slice()))
                        .unwrap();
                }
            }
            let before = arm.velocities().to_vec();
            arm.step(dt);
            for (i, l) in limits.iter().enumerate() {
                let (x, v) = (arm.positions()[i], arm.velocities()[i]);
                assert!(
                    x >= l.lower && x <= l.upper,
                    "run {run} tick {tick}: {} at {x}",
                    l.joint
                );
                assert!(
                    v.abs() <= l.velocity * (1.0 + 1e-12),
                    "run {run} tick {tick}: {} at {v} rad/s",
                    l.joint
                );
                // At a limit it may only be arriving (at most a·dt, stopped next tick), never
                // pressing on: the position was reached by braking, not by clamping.
                if x == l.upper {
                    assert!(
                        v <= l.acceleration * dt * (1.0 + 1e-9),
                        "run {run} tick {tick}: {} pressing up at {v}",
                        l.joint
                    );
                }
                if x == l.lower {
                    assert!(
                        v >= -l.acceleration * dt * (1.0 + 1e-9),
                        "run {run} tick {tick}: {} pressing down at {v}",
                        l.joint
                    );
                }
                let a = (v - before[i]).abs() / dt;
                assert!(
                    a <= l.acceleration * (1.0 + 1e-9),
                    "run {run} tick {tick}: {} at {a} rad/s²",
                    l.joint
                );
            }
        }
    }
}

#[test]
fn the_arm_reaches_a_commanded_configuration_and_the_camera_follows() {
    let model = iiwa14::model().unwrap();
    let start = [0.0; 7];
    let goal = [0.5, -0.6, 0.3, 1.2, -0.4, 0.9, -1.0];
    let mut arm = SimulatedArm::from_model(&model, &start).unwrap();
    arm.command_position(&goal).unwrap();
    for _ in 0..3000 {
        arm.step(0.001);
    }
    for (x, g) in arm.positions().iter().zip(goal) {
        assert!((x - g).abs() < 1e-9, "{x} vs {g}");
    }
    assert!(arm.is_at_rest());
    let camera = model.base_from_tip(arm.positions()).unwrap();
    let expected = model.base_from_tip(&goal).unwrap();
    assert!((camera.translation.vector - expected.translation.vector).norm() < 1e-8);
}

#[test]
fn a_stop_from_full_speed_takes_the_braking_time_and_distance() {
    let model = iiwa14::model().unwrap();
    let mut arm = SimulatedArm::from_model(&model, &[-2.9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    arm.command_position(&[2.9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        .unwrap();
    let dt = 0.001;
    for _ in 0..1500 {
        arm.step(dt);
    }
    let v_max = model.joint_limits()[0].velocity;
    assert!(
        (arm.velocities()[0] - v_max).abs() < 1e-12,
        "cruising at {}",
        arm.velocities()[0]
    );
    let x0 = arm.positions()[0];
    arm.command_stop();
    let mut ticks = 0;
    while !arm.is_at_rest() {
        arm.step(dt);
        ticks += 1;
        assert!(ticks < 10_000);
    }
    // v / a = 0.148 s and v² / 2a = 0.110 rad at 10 rad/s², to within a tick.
    let a = model.joint_limits()[0].acceleration;
    assert!(
        ((ticks as f64) * dt - v_max / a).abs() <= 2.0 * dt,
        "{ticks} ticks"
    );
    let travelled = arm.positions()[0] - x0;
    assert!(
        (travelled - v_max * v_max / (2.0 * a)).abs() < v_max * 2.0 * dt,
        "{travelled}"
    );
}
