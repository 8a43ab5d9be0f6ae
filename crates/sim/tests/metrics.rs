//! Each metric on a hand-built situation, through the whole lock-step loop.

use nalgebra::{Isometry3, Point3, Vector3};
use sightline_perception::DepthDecoder;
use sightline_sim::metrics::IkOutcomeKind;
use sightline_sim::{
    ArmCommand, Body, Case, ScenarioFile, Shape, SimOptions, Simulation, StepReport,
};

fn hold(ik: IkOutcomeKind) -> (ArmCommand, StepReport) {
    (ArmCommand::Hold, StepReport { ik, terms: None })
}

/// A still target (scenario 2, its obstacle removed) and an arm that holds still.
fn still_world(seed: u64) -> Simulation {
    let file = ScenarioFile::paper();
    let mut sim =
        Simulation::new(&file, Case::Scenario2Stop, seed, SimOptions::default()).expect("loads");
    sim.world_mut().clear_obstacles();
    sim
}

fn run(sim: &mut Simulation, mut controller: impl FnMut(u32) -> (ArmCommand, StepReport)) {
    while !sim.finished() {
        let step = sim.observe().expect("observe").step;
        let (command, report) = controller(step);
        sim.apply(&command, report).expect("apply");
    }
}

#[test]
fn an_obstacle_driven_into_the_arm_counts_one_collision_at_the_right_step() {
    let mut sim = still_world(0);
    let start = Point3::new(0.0, 1.1, 1.5);
    let radius = 0.1;
    let speed = 1.0;
    // The contact time from the robot crate's own point–capsule distances, sampled at 10 µs.
    let capsules = sim.arm_capsules().to_vec();
    let contact_s = (0..200_000)
        .map(|i| f64::from(i) * 1e-5)
        .find(|t| {
            let centre = start - Vector3::x() * (speed * t);
            capsules
                .iter()
                .any(|c| c.distance_to_point(&centre) <= radius)
        })
        .expect("the sphere reaches the arm");
    sim.world_mut().add_linear_obstacle(
        Body {
            shape: Shape::Sphere { radius_m: radius },
            world_from_body: Isometry3::translation(start.x, start.y, start.z),
        },
        Vector3::new(-speed, 0.0, 0.0),
    );
    run(&mut sim, |_| hold(IkOutcomeKind::Ok));
    // Checked at the end of each 10 ms substep: the first substep ending at or after contact.
    let substep = (contact_s / 0.01).ceil() as u32;
    let expected_step = (substep - 1) / 5;
    let m = sim.metrics();
    assert!(m.collided);
    assert_eq!(
        m.collision_step,
        Some(expected_step),
        "contact at {contact_s} s"
    );
    assert_eq!(m.elapsed_steps, expected_step + 1);
    assert_eq!(sim.records().iter().filter(|r| r.collided).count(), 1);
    // The test is over: no further step is accepted.
    assert!(sim.observe().is_err());
}

#[test]
fn an_obstacle_passing_by_is_no_collision_and_its_distance_is_traced() {
    let mut sim = still_world(0);
    // Passes 0.5 m in front of the camera, at the camera's height.
    sim.world_mut().add_linear_obstacle(
        Body {
            shape: Shape::Sphere { radius_m: 0.1 },
            world_from_body: Isometry3::translation(-2.0, 1.6, 1.5),
        },
        Vector3::new(1.0, 0.0, 0.0),
    );
    run(&mut sim, |_| hold(IkOutcomeKind::Ok));
    let m = sim.metrics();
    assert!(!m.collided);
    assert_eq!(m.elapsed_steps, 100);
    // Nearest approach: the sphere's surface to the camera housing, about 0.5 − 0.1 − 0.03.
    let nearest = m.min_obstacle_distance_m.expect("an obstacle");
    assert!((0.3..0.45).contains(&nearest), "{nearest}");
}

#[test]
fn tracking_rate_counts_the_steps_with_the_target_in_sight() {
    // A clear view: every step.
    let mut sim = still_world(1);
    run(&mut sim, |_| hold(IkOutcomeKind::Ok));
    assert_eq!(sim.metrics().tracked_steps, 100);
    assert!((sim.metrics().tracking_rate - 1.0).abs() < 1e-12);

    // A sphere crossing the line of sight 0.5 m ahead: the line is blocked while the centre
    // is within 0.1 m of x = −1, i.e. for t in (0.925, 1.125) s: steps 19 to 22.
    let mut sim = still_world(1);
    sim.world_mut().add_linear_obstacle(
        Body {
            shape: Shape::Sphere { radius_m: 0.1 },
            world_from_body: Isometry3::translation(-2.025, 1.6, 1.5),
        },
        Vector3::new(1.0, 0.0, 0.0),
    );
    run(&mut sim, |_| hold(IkOutcomeKind::Ok));
    let missed: Vec<u32> = sim
        .records()
        .iter()
        .filter(|r| !r.detected)
        .map(|r| r.step)
        .collect();
    assert_eq!(missed, vec![19, 20, 21, 22]);
    assert!((sim.metrics().tracking_rate - 0.96).abs() < 1e-12);
}

#[test]
fn ik_failure_rate_counts_failed_steps_over_elapsed_steps() {
    let mut sim = still_world(2);
    run(&mut sim, |step| match step % 4 {
        0 => hold(IkOutcomeKind::Unreachable),
        1 => hold(IkOutcomeKind::NotRun),
        _ => hold(IkOutcomeKind::Ok),
    });
    let m = sim.metrics();
    assert_eq!(m.ik_failures, 25);
    assert!((m.ik_failure_rate - 0.25).abs() < 1e-12);
}

#[test]
fn the_arm_follows_commands_within_its_velocity_limits_and_holds() {
    let mut sim = still_world(3);
    let q0 = sim.joint_positions().to_vec();
    let limits: Vec<f64> = sim
        .model()
        .joint_limits()
        .iter()
        .map(|l| l.velocity)
        .collect();
    // Ask joint 1 for half a radian at once.
    let mut goal = q0.clone();
    goal[0] += 0.5;
    let mut last = q0.clone();
    for _ in 0..20 {
        sim.observe().expect("observe");
        let command = ArmCommand::Move {
            positions: goal.clone(),
            velocities: None,
        };
        sim.apply(
            &command,
            StepReport {
                ik: IkOutcomeKind::Ok,
                terms: None,
            },
        )
        .expect("apply");
        let q = sim.joint_positions().to_vec();
        for i in 0..q.len() {
            assert!(
                (q[i] - last[i]).abs() <= limits[i] * 0.05 + 1e-12,
                "joint {i} too fast"
            );
        }
        last = q;
    }
    assert!((last[0] - goal[0]).abs() < 1e-6, "reached {}", last[0]);
    // Holding keeps it there.
    for _ in 0..5 {
        sim.observe().expect("observe");
        sim.apply(
            &ArmCommand::Hold,
            StepReport {
                ik: IkOutcomeKind::Unreachable,
                terms: None,
            },
        )
        .expect("apply");
    }
    assert_eq!(sim.joint_positions(), last.as_slice());
}

#[test]
fn frames_decode_to_the_rendered_depth_of_the_world() {
    let mut sim = still_world(4);
    let obs = sim.observe().expect("observe").clone();
    assert_eq!(obs.frames.len(), 2);
    let mut decoder = DepthDecoder::new().expect("decoder");
    let wrist = &obs.frames[0];
    let mut pixels = vec![0u16; wrist.intrinsics.pixel_count()];
    decoder
        .decode_into(wrist.codec, &wrist.payload, &mut pixels)
        .expect("decodes");
    // The wrist camera looks straight at the cube's −y face, 1.0 − 0.04 m away (noise ~3 mm).
    let (w, h) = (
        wrist.intrinsics.width as usize,
        wrist.intrinsics.height as usize,
    );
    let centre = f64::from(pixels[(h / 2) * w + w / 2]) * wrist.depth_scale_m;
    assert!((centre - 0.96).abs() < 0.02, "{centre}");
    // The external camera sees the floor, the pedestal and the arm.
    let external = &obs.frames[1];
    let mut pixels = vec![0u16; external.intrinsics.pixel_count()];
    decoder
        .decode_into(external.codec, &external.payload, &mut pixels)
        .expect("decodes");
    let valid = pixels.iter().filter(|&&p| p > 0).count();
    assert!(valid > pixels.len() / 2, "{valid} valid pixels");
    // Both frames carry the step's stamp and their mounts.
    assert!(obs.frames.iter().all(|f| f.stamp_ns == 0));
}

#[test]
fn a_seed_reproduces_its_observations_and_records() {
    let file = ScenarioFile::paper();
    let record = |seed| {
        let mut sim = Simulation::new(
            &file,
            Case::Scenario1 { obstacles: 2 },
            seed,
            SimOptions::default(),
        )
        .expect("loads");
        let mut payload_sizes = Vec::new();
        while !sim.finished() && sim.step() < 30 {
            let obs = sim.observe().expect("observe");
            payload_sizes.push(
                obs.frames
                    .iter()
                    .map(|f| f.payload.len())
                    .collect::<Vec<_>>(),
            );
            sim.apply(
                &ArmCommand::Hold,
                StepReport {
                    ik: IkOutcomeKind::Ok,
                    terms: None,
                },
            )
            .expect("apply");
        }
        (payload_sizes, sim.records().to_vec())
    };
    assert_eq!(record(5), record(5));
    assert_ne!(record(5).1, record(6).1);
}
