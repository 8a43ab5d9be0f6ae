//! `robot fk`: forward kinematics of every link plus the tip Jacobian for the 7-joint iiwa
//! (target: at most 1 µs median), and the pieces around it.
//!
//! Run: `cargo bench -p sightline-robot --bench fk`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use sightline_robot::Capsule;

mod workload;

fn bench_fk(c: &mut Criterion) {
    let mut w = workload::IiwaFk::new();
    let mut capsules = vec![
        Capsule {
            a: Default::default(),
            b: Default::default(),
            radius_m: 0.0,
        };
        w.model.num_capsules()
    ];

    let mut group = c.benchmark_group("robot fk");
    group
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    group.bench_function("fk_all + tip jacobian_from_poses (iiwa14, 7 dof)", |b| {
        b.iter(|| w.fk_all_and_tip_jacobian())
    });
    group.bench_function("fk_all + tip jacobian from q (iiwa14, 7 dof)", |b| {
        b.iter(|| {
            w.fk_all();
            w.model
                .jacobian(black_box(&w.q), w.tip, &mut w.jac)
                .expect("jacobian");
            black_box(&w.jac);
        })
    });
    group.bench_function("fk_all (iiwa14, 11 links)", |b| b.iter(|| w.fk_all()));
    group.bench_function("tip jacobian from q (iiwa14)", |b| {
        b.iter(|| {
            w.model
                .jacobian(black_box(&w.q), w.tip, &mut w.jac)
                .expect("jacobian");
            black_box(&w.jac);
        })
    });
    group.bench_function(
        "fk_all_in_world + posed capsules + min self distance (iiwa14)",
        |b| {
            b.iter(|| {
                w.model
                    .fk_all_in_world(black_box(&w.q), &mut w.poses)
                    .expect("fk");
                w.model
                    .pose_capsules(&w.poses, &mut capsules)
                    .expect("capsules");
                black_box(w.model.min_self_distance(&capsules));
            })
        },
    );
    group.finish();
}

criterion_group!(benches, bench_fk);
criterion_main!(benches);
