//! The ROS 2 CDR path's cost: a 640×480 `16UC1` depth image from a camera driver's
//! `sensor_msgs/Image` payload to Sightline's `DepthImage` (the CDR decode and the
//! conversion, together and apart) and back to a payload, as edge-camera `--source ros2` and
//! `sightline ros2 sim-camera` do per frame; a 7-joint one-point `JointTrajectory` encoded
//! and a 7-joint `JointState` decoded, as robot-bridge `--backend ros2` does per tick.
//! The image is the synthetic room seen by the external camera (Kinect-like noise, 1 %
//! dropout), as in `sightline-perception`'s codec bench.
//! Run: `cargo bench -p sightline-wire --bench ros2`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sightline_perception::synthetic::{self, RenderOptions};
use sightline_wire::ros2::depth::{depth_from_ros, depth_to_ros};
use sightline_wire::ros2::joints::{JointOrder, trajectory_to};
use sightline_wire::ros2::msg::{Header, Image, JointState, JointTrajectory, Time};
use sightline_wire::ros2::{decode, encode, encode_into};

fn header(frame_id: &str) -> Header {
    Header {
        stamp: Time::from_ns(1_765_584_000_123_456_789),
        frame_id: frame_id.to_owned(),
    }
}

fn image_payload() -> (Image, Vec<u8>) {
    let intrinsics = synthetic::camera_intrinsics();
    let [_, external] = synthetic::scenario_cameras();
    let depth = synthetic::render(
        &synthetic::room(0.3),
        &intrinsics,
        &external,
        &RenderOptions::default(),
    );
    let image = depth_to_ros(&depth, header("external_optical_frame"));
    assert_eq!(
        (image.width, image.height, image.encoding.as_str()),
        (640, 480, "16UC1")
    );
    let payload = encode(&image);
    (image, payload)
}

fn image(c: &mut Criterion) {
    let (image, payload) = image_payload();
    let mut group = c.benchmark_group("ros2_image_640x480_16uc1");
    group.throughput(Throughput::Bytes(payload.len() as u64));
    group.bench_function("decode_to_depth", |b| {
        b.iter(|| {
            let image: Image = decode(black_box(&payload)).expect("an Image");
            depth_from_ros(&image).expect("a depth image")
        })
    });
    group.bench_function("cdr_decode", |b| {
        b.iter(|| decode::<Image>(black_box(&payload)).expect("an Image"))
    });
    group.bench_function("depth_from_ros", |b| {
        b.iter(|| depth_from_ros(black_box(&image)).expect("a depth image"))
    });
    let mut out = Vec::new();
    group.bench_function("cdr_encode", |b| {
        b.iter(|| encode_into(black_box(&image), &mut out))
    });
    assert_eq!(out, payload);
    group.finish();
}

fn joints(c: &mut Criterion) {
    let names: Vec<String> = (1..=7).map(|i| format!("iiwa_joint_{i}")).collect();
    let q = [0.1, 0.5, -0.2, -1.2, 0.05, 0.9, 0.0];
    let v = [0.0, 0.1, -0.1, 0.2, 0.0, -0.05, 0.0];
    let mut group = c.benchmark_group("ros2_joints_7");
    let trajectory: JointTrajectory = trajectory_to(&names, &q, &v, 0.012);
    let mut out = Vec::new();
    group.bench_function("trajectory_encode", |b| {
        b.iter(|| encode_into(black_box(&trajectory), &mut out))
    });
    group.bench_function("trajectory_build_and_encode", |b| {
        b.iter(|| encode_into(&trajectory_to(&names, black_box(&q), &v, 0.012), &mut out))
    });
    let state = JointState {
        header: header(""),
        name: names.clone(),
        position: q.to_vec(),
        velocity: v.to_vec(),
        effort: vec![0.0; 7],
    };
    let payload = encode(&state);
    group.bench_function("state_decode", |b| {
        b.iter(|| decode::<JointState>(black_box(&payload)).expect("a JointState"))
    });
    let mut order = JointOrder::new(names.clone());
    let (mut positions, mut velocities) = (Vec::new(), Vec::new());
    group.bench_function("state_decode_and_order", |b| {
        b.iter(|| {
            let state: JointState = decode(black_box(&payload)).expect("a JointState");
            order
                .read(&state, &mut positions, &mut velocities)
                .expect("the model's joints")
        })
    });
    assert_eq!(positions, q);
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(60).measurement_time(std::time::Duration::from_secs(3));
    targets = image, joints
}
criterion_main!(benches);
