//! Round trips of every codec on random and structured depth images, and the decoders'
//! refusal of truncated, inflated and garbage payloads.

#![allow(clippy::unwrap_used)] // test helpers: a panic is a failed test

use proptest::prelude::*;
use sightline_perception::synthetic::{self, RenderOptions};
use sightline_perception::{DepthCodec, DepthDecoder, DepthEncoder};

fn round_trip_all(pixels: &[u16]) {
    let mut encoder = DepthEncoder::new(1).unwrap();
    let mut decoder = DepthDecoder::new().unwrap();
    let mut payload = Vec::new();
    let mut back = vec![0u16; pixels.len()];
    for codec in DepthCodec::ALL {
        encoder.encode_into(codec, pixels, &mut payload).unwrap();
        if codec == DepthCodec::Rvl {
            let bound = sightline_perception::codec::rvl::max_encoded_len(pixels.len());
            assert!(
                payload.len() <= bound,
                "RVL {} bytes over its bound {bound}",
                payload.len()
            );
        }
        back.fill(0xBEEF);
        decoder.decode_into(codec, &payload, &mut back).unwrap();
        assert_eq!(back, pixels, "{codec} round trip");
        // Every strict prefix is refused, and so is a payload with a byte appended.
        for cut in [1usize, 2, 3, 4, 5, 8] {
            if cut <= payload.len() && !(pixels.is_empty() && codec == DepthCodec::Rvl) {
                assert!(
                    decoder
                        .decode_into(codec, &payload[..payload.len() - cut], &mut back)
                        .is_err(),
                    "{codec} accepted a payload cut by {cut}"
                );
            }
        }
        let mut longer = payload.clone();
        longer.push(0);
        assert!(
            decoder.decode_into(codec, &longer, &mut back).is_err(),
            "{codec} accepted a payload with a byte appended"
        );
    }
}

/// Depth-like rows: smooth ramps with steps, holes of zeros and noise.
fn structured(width: usize, height: usize, seed: u64, holes: u8) -> Vec<u16> {
    let mut state = seed | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut pixels = Vec::with_capacity(width * height);
    for v in 0..height {
        let mut depth = 500 + (next() % 5000) as i32;
        for u in 0..width {
            let r = next();
            if r % 97 == 0 {
                depth += (r % 2001) as i32 - 1000; // an edge
            }
            depth += ((r >> 8) % 7) as i32 - 3 + ((v + u) % 3) as i32 / 2;
            depth = depth.clamp(1, 65535);
            let hole = (r >> 20) % 256 < u64::from(holes);
            pixels.push(if hole { 0 } else { depth as u16 });
        }
    }
    pixels
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn random_images_round_trip(pixels in proptest::collection::vec(any::<u16>(), 0..4000)) {
        round_trip_all(&pixels);
    }

    #[test]
    fn sparse_random_images_round_trip(
        values in proptest::collection::vec((any::<u16>(), 0u8..4), 0..4000)
    ) {
        // Mostly zeros and long runs: the RVL run-length paths.
        let pixels: Vec<u16> = values.iter().map(|&(v, k)| if k == 0 { v } else { 0 }).collect();
        round_trip_all(&pixels);
    }

    #[test]
    fn structured_images_round_trip(
        width in 1usize..200, height in 1usize..40, seed in any::<u64>(), holes in 0u8..128
    ) {
        round_trip_all(&structured(width, height, seed, holes));
    }

    #[test]
    fn garbage_never_panics(
        payload in proptest::collection::vec(any::<u8>(), 0..600), pixels in 0usize..500
    ) {
        let mut decoder = DepthDecoder::new().unwrap();
        let mut out = vec![0u16; pixels];
        for codec in DepthCodec::ALL {
            let _ = decoder.decode_into(codec, &payload, &mut out);
        }
    }
}

#[test]
fn rendered_room_frames_round_trip() {
    let intrinsics = synthetic::camera_intrinsics();
    let scene = synthetic::room(0.4);
    for pose in synthetic::scenario_cameras() {
        let depth = synthetic::render(&scene, &intrinsics, &pose, &RenderOptions::default());
        round_trip_all(depth.pixels());
    }
}

#[test]
fn edge_images_round_trip() {
    round_trip_all(&[]);
    round_trip_all(&[0]);
    round_trip_all(&[65535]);
    round_trip_all(&[1, 65535, 1, 65535, 0, 0, 65535]);
    round_trip_all(&vec![0; 70_000]);
    round_trip_all(&vec![4321; 70_000]);
}
