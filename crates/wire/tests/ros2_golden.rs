//! Sightline's ROS 2 messages against an independent implementation: the payloads and type
//! hashes in `tests/ros2-golden/` were made by the `rosbags` Python package
//! (`scripts/ros2-golden.py`). Each payload decodes, re-encodes to the same bytes, matches the
//! JSON it was made from, and each hash is the one rosbags computes.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use std::collections::BTreeMap;
use std::path::PathBuf;

use sightline_wire::ros2::{MessageType, RosMessage, decode, encode, msg};

fn golden(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/ros2-golden")
        .join(name)
}

fn stem(t: MessageType) -> String {
    t.name().replace("/msg/", "__")
}

#[test]
fn every_type_decodes_and_re_encodes_its_golden_payload_bit_for_bit() {
    for t in MessageType::ALL {
        let path = golden(&format!("{}.cdr", stem(t)));
        let payload = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let json = t
            .cdr_to_json(&payload)
            .unwrap_or_else(|e| panic!("{}: {e}", t.name()));
        // JSON → CDR gives the same bytes…
        assert_eq!(
            t.json_to_cdr(json.clone()).unwrap(),
            payload,
            "{}",
            t.name()
        );
        // …and so does the JSON the golden payload was made from.
        let text = std::fs::read_to_string(golden(&format!("{}.json", stem(t)))).unwrap();
        let source: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(
            t.json_to_cdr(source).unwrap(),
            payload,
            "{}: the JSON's encoding",
            t.name()
        );
    }
}

fn typed_round_trip<T: RosMessage + PartialEq + std::fmt::Debug>() {
    let payload = std::fs::read(golden(&format!("{}.cdr", stem(T::TYPE)))).unwrap();
    let message: T = decode(&payload).unwrap();
    assert_eq!(encode(&message), payload, "{}", T::TYPE.name());
}

#[test]
fn the_typed_structs_round_trip_too() {
    typed_round_trip::<msg::Image>();
    typed_round_trip::<msg::CameraInfo>();
    typed_round_trip::<msg::JointState>();
    typed_round_trip::<msg::JointTrajectory>();
    typed_round_trip::<msg::PoseStamped>();
    let state: msg::JointState =
        decode(&std::fs::read(golden("sensor_msgs__JointState.cdr")).unwrap()).unwrap();
    assert_eq!(state.name, ["iiwa_joint_1", "iiwa_joint_2", "j3"]);
    assert_eq!(state.header.frame_id, "w");
}

#[test]
fn every_type_hash_is_the_one_rosbags_computes() {
    let text = std::fs::read_to_string(golden("hashes.json")).unwrap();
    let hashes: BTreeMap<String, String> = serde_json::from_str(&text).unwrap();
    assert_eq!(hashes.len(), MessageType::ALL.len());
    for t in MessageType::ALL {
        assert_eq!(
            Some(&t.hash().to_owned()),
            hashes.get(t.name()),
            "{}",
            t.name()
        );
    }
}

#[test]
fn truncated_and_corrupted_golden_payloads_are_errors_not_panics() {
    for t in MessageType::ALL {
        let payload = std::fs::read(golden(&format!("{}.cdr", stem(t)))).unwrap();
        for cut in 0..payload.len() {
            // Some prefixes of a payload are themselves valid (a shorter trailing sequence
            // cannot be, but padding can be cut); none may panic.
            let _ = t.cdr_to_json(&payload[..cut]);
        }
        for i in 0..payload.len() {
            let mut bad = payload.clone();
            bad[i] ^= 0xA5;
            let _ = t.cdr_to_json(&bad);
        }
        assert!(t.cdr_to_json(&payload[..payload.len() / 2]).is_err() || payload.len() < 16);
    }
}
