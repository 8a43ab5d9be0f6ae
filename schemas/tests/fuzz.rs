//! Fuzz-style tests: truncated, bit-flipped and random buffers fed to every decoder. Each
//! returns a value or an error; none panics. (A bit flip can land in padding or a value
//! and still give a valid message, so only "no panic, and an error names the type" is
//! asserted.)

use proptest::prelude::*;
use sightline_schemas::{
    AnyMessage, CameraInfo, DepthFrame, JointCommand, JointState, MarkerDetections, OccupancyMap,
    PlannerStatus, WireMessage, WorldState, golden,
};

fn decode_all(bytes: &[u8]) {
    fn one<M: WireMessage>(bytes: &[u8]) {
        if let Err(e) = M::decode(bytes) {
            assert_eq!(e.message_type(), M::NAME);
        }
    }
    one::<DepthFrame>(bytes);
    one::<MarkerDetections>(bytes);
    one::<CameraInfo>(bytes);
    one::<JointCommand>(bytes);
    one::<JointState>(bytes);
    one::<PlannerStatus>(bytes);
    one::<WorldState>(bytes);
    one::<OccupancyMap>(bytes);
    let _ = AnyMessage::decode(bytes);
}

fn goldens() -> Vec<Vec<u8>> {
    golden::all().into_iter().map(|(_, b)| b).collect()
}

#[test]
fn every_truncation_of_every_golden_is_handled() {
    for bytes in goldens() {
        let full = AnyMessage::decode(&bytes).unwrap();
        for len in 0..bytes.len() {
            decode_all(&bytes[..len]);
            // A prefix that cuts into the data is refused; one that only drops trailing
            // alignment padding (under 8 bytes) decodes to the very same message.
            if let Ok(prefix) = AnyMessage::decode(&bytes[..len]) {
                assert!(
                    len + 8 > bytes.len(),
                    "prefix of {len} of {} bytes accepted",
                    bytes.len()
                );
                assert_eq!(prefix, full);
            }
        }
    }
}

#[test]
fn every_single_bit_flip_of_every_golden_is_handled() {
    for bytes in goldens() {
        for i in 0..bytes.len() {
            for bit in 0..8 {
                let mut flipped = bytes.clone();
                flipped[i] ^= 1 << bit;
                decode_all(&flipped);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_buffers_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        decode_all(&bytes);
    }

    #[test]
    fn random_buffers_with_a_valid_identifier_never_panic(
        which in 0usize..8,
        mut bytes in proptest::collection::vec(any::<u8>(), 8..512),
    ) {
        let ids = ["SLDF", "SLMD", "SLCI", "SLJC", "SLJS", "SLPS", "SLWS", "SLOM"];
        bytes[4..8].copy_from_slice(ids[which].as_bytes());
        decode_all(&bytes);
    }

    #[test]
    fn random_multi_byte_corruption_never_panics(
        which in 0usize..8,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..16),
    ) {
        let mut bytes = goldens()[which].clone();
        for (index, value) in edits {
            let i = index.index(bytes.len());
            bytes[i] = value;
        }
        decode_all(&bytes);
    }
}
