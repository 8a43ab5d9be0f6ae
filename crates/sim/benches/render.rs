//! Depth rendering of the scenario's world with the real arm (scenario 1, two obstacles,
//! 1.5 s into seed 3 so both are near the line of sight): each camera at 640×480 and
//! 320×240 with noise, and the whole observation (both cameras rendered and RVL-encoded,
//! detection, joint state).
//!
//! `cargo bench -p sightline-sim --bench render`

use criterion::{Criterion, criterion_group, criterion_main};
use sightline_sim::metrics::IkOutcomeKind;
use sightline_sim::{ArmCommand, Case, ScenarioFile, SimOptions, Simulation, StepReport};

fn scene(width: u32, height: u32) -> Simulation {
    let file = ScenarioFile::paper()
        .with_resolution(width, height)
        .expect("valid resolution");
    let mut sim = Simulation::new(
        &file,
        Case::Scenario1 { obstacles: 2 },
        3,
        SimOptions::default(),
    )
    .expect("scenario loads");
    let hold = StepReport {
        ik: IkOutcomeKind::NotRun,
        terms: None,
    };
    for _ in 0..30 {
        sim.apply(&ArmCommand::Hold, hold).expect("steps");
    }
    sim
}

fn bench_render(c: &mut Criterion) {
    for (width, height) in [(640, 480), (320, 240)] {
        let mut sim = scene(width, height);
        for (camera, name) in [(0, "wrist"), (1, "external")] {
            c.bench_function(&format!("render_{name}_{width}x{height}"), |b| {
                b.iter(|| {
                    sim.render_camera(camera);
                })
            });
        }
        c.bench_function(&format!("observe_both_cameras_rvl_{width}x{height}"), |b| {
            b.iter(|| {
                let obs = sim.observe().expect("observes");
                obs.frames.len()
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench_render
}
criterion_main!(benches);
