//! `robot fk`: forward kinematics of every link plus the tip Jacobian for the 7-joint iiwa
//! (target: at most 1 µs median), and the pieces around it.
//!
//! Run: `cargo bench -p sightline-robot --bench fk`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Isometry3;
use sightline_robot::{Capsule, iiwa14};

fn bench_fk(c: &mut Criterion) {
    let model = iiwa14::model().expect("shipped iiwa loads");
    let tip = model.tip_index();
    let q = [0.3, -0.5, 0.2, 1.1, -0.4, 0.7, 0.1];
    let mut poses = vec![Isometry3::identity(); model.num_links()];
    let mut jac = model.new_jacobian();
    let mut capsules = vec![
        Capsule {
            a: Default::default(),
            b: Default::default(),
            radius_m: 0.0,
        };
        model.num_capsules()
    ];

    let mut group = c.benchmark_group("robot fk");
    group
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    group.bench_function("fk_all + tip jacobian_from_poses (iiwa14, 7 dof)", |b| {
        b.iter(|| {
            model.fk_all(black_box(&q), &mut poses).expect("fk");
            model
                .jacobian_from_poses(&poses, tip, &mut jac)
                .expect("jacobian");
            black_box((&poses, &jac));
        })
    });
    group.bench_function("fk_all + tip jacobian from q (iiwa14, 7 dof)", |b| {
        b.iter(|| {
            model.fk_all(black_box(&q), &mut poses).expect("fk");
            model
                .jacobian(black_box(&q), tip, &mut jac)
                .expect("jacobian");
            black_box((&poses, &jac));
        })
    });
    group.bench_function("fk_all (iiwa14, 11 links)", |b| {
        b.iter(|| {
            model.fk_all(black_box(&q), &mut poses).expect("fk");
            black_box(&poses);
        })
    });
    group.bench_function("tip jacobian from q (iiwa14)", |b| {
        b.iter(|| {
            model
                .jacobian(black_box(&q), tip, &mut jac)
                .expect("jacobian");
            black_box(&jac);
        })
    });
    group.bench_function(
        "fk_all_in_world + posed capsules + min self distance (iiwa14)",
        |b| {
            b.iter(|| {
                model
                    .fk_all_in_world(black_box(&q), &mut poses)
                    .expect("fk");
                model
                    .pose_capsules(&poses, &mut capsules)
                    .expect("capsules");
                black_box(model.min_self_distance(&capsules));
            })
        },
    );
    group.finish();
}

criterion_group!(benches, bench_fk);
criterion_main!(benches);
