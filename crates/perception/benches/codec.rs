//! Depth codecs on one 640×480 frame of the synthetic room (the external camera's view,
//! Kinect-like noise and 1 % dropout): encode and decode per codec.
//! Run: `cargo bench -p sightline-perception --bench codec`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sightline_perception::synthetic::{self, RenderOptions};
use sightline_perception::{DepthCodec, DepthDecoder, DepthEncoder};

fn frame() -> Vec<u16> {
    let intrinsics = synthetic::camera_intrinsics();
    let [_, external] = synthetic::scenario_cameras();
    let scene = synthetic::room(0.3);
    synthetic::render(&scene, &intrinsics, &external, &RenderOptions::default()).into_pixels()
}

fn codecs(c: &mut Criterion) {
    let pixels = frame();
    let mut encoder = DepthEncoder::new(1).expect("zstd context");
    let mut decoder = DepthDecoder::new().expect("zstd context");
    let mut group = c.benchmark_group("codec_640x480");
    group.throughput(Throughput::Bytes((pixels.len() * 2) as u64));
    for codec in DepthCodec::ALL {
        let mut payload = Vec::new();
        encoder
            .encode_into(codec, &pixels, &mut payload)
            .expect("encode");
        eprintln!(
            "{codec}: {} bytes, ratio {:.2}:1",
            payload.len(),
            (pixels.len() * 2) as f64 / payload.len() as f64
        );
        group.bench_function(format!("{codec}_encode"), |b| {
            b.iter(|| {
                encoder
                    .encode_into(codec, black_box(&pixels), &mut payload)
                    .expect("encode")
            })
        });
        let mut out = vec![0u16; pixels.len()];
        group.bench_function(format!("{codec}_decode"), |b| {
            b.iter(|| {
                decoder
                    .decode_into(codec, black_box(&payload), &mut out)
                    .expect("decode")
            })
        });
        assert_eq!(out, pixels);
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(60).measurement_time(std::time::Duration::from_secs(3));
    targets = codecs
}
criterion_main!(benches);
