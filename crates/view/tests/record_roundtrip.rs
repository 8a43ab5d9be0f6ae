//! A recording of typed wire messages, read back: one channel per key with the message's
//! binary schema, the file's summary with its statistics and indexes, zstd chunks, the
//! metadata, and every message's bytes as they were given, in log-time order. Read twice:
//! by this crate's reader and by the `mcap` crate's own linear reader (which checks the
//! CRCs).

#![allow(clippy::unwrap_used)] // test code: a failure is a failed test

use std::collections::BTreeMap;
use std::path::PathBuf;

use sightline_schemas::bfbs;
use sightline_schemas::golden;
use sightline_schemas::{Header, JointCommand, WireMessage};
use sightline_view::record::{RecordOptions, Recorder};
use sightline_view::replay::Recording;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sightline-view-{}-{}", name, std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn command(seq: u64) -> Vec<u8> {
    JointCommand {
        header: Header::new(1_000_000 * seq as i64, seq, "iiwa_link_0"),
        step: seq,
        ..golden::joint_command()
    }
    .encode()
}

#[test]
fn typed_messages_come_back_with_their_schemas_counts_and_bytes() {
    let dir = scratch("roundtrip");
    let path = dir.join("roundtrip.mcap");
    let mut recorder = Recorder::create(&path, RecordOptions::default()).unwrap();

    // (key, bytes, log time): commands every 10 ms, a depth frame every 30 ms, and one of
    // every other type, interleaved; the log times of two sources out of order, as two
    // publishers' stamps arrive.
    let mut sent: Vec<(String, Vec<u8>, u64)> = Vec::new();
    for i in 0..30u64 {
        sent.push((
            "sightline/robot/iiwa/command".into(),
            command(i),
            1_000 + i * 10_000_000,
        ));
        if i % 3 == 0 {
            sent.push((
                "sightline/camera/wrist/depth".into(),
                golden::depth_frame().encode(),
                1_000 + i * 10_000_000 - 5_000_000_u64.min(i * 10_000_000),
            ));
        }
    }
    let others = [
        (
            "sightline/camera/wrist/markers",
            golden::marker_detections().encode(),
        ),
        (
            "sightline/camera/wrist/info",
            golden::camera_info().encode(),
        ),
        ("sightline/robot/iiwa/state", golden::joint_state().encode()),
        (
            "sightline/planner/p/status",
            golden::planner_status().encode(),
        ),
        ("sightline/planner/p/map", golden::occupancy_map().encode()),
        ("sightline/sim/world", golden::world_state().encode()),
    ];
    for (i, (key, bytes)) in others.iter().enumerate() {
        sent.push((key.to_string(), bytes.clone(), 2_000 + i as u64));
    }
    for (key, bytes, t) in &sent {
        recorder.ingest(key, bytes, *t).unwrap();
    }
    // Not a Sightline message: counted, not recorded.
    recorder
        .ingest("sightline/robot/iiwa/command", b"garbage bytes", 5)
        .unwrap();
    recorder
        .metadata(
            "sightline.test",
            BTreeMap::from([("case".to_owned(), "s1-1".to_owned())]),
        )
        .unwrap();
    let summary = recorder.close().unwrap();

    assert_eq!(summary.messages, sent.len() as u64);
    assert_eq!(summary.wire.not_sightline, 1);
    assert_eq!(summary.wire.messages, sent.len() as u64);
    assert_eq!(summary.channels.len(), 2 + others.len());
    let count = |topic: &str| {
        summary
            .channels
            .iter()
            .find(|c| c.topic == topic)
            .map(|c| c.messages)
    };
    assert_eq!(count("sightline/robot/iiwa/command"), Some(30));
    assert_eq!(count("sightline/camera/wrist/depth"), Some(10));
    assert_eq!(count("sightline/sim/world"), Some(1));
    assert_eq!(summary.file_bytes, std::fs::metadata(&path).unwrap().len());
    let text = summary.to_string();
    assert!(text.contains("sightline/camera/wrist/depth"), "{text}");

    // This crate's reader.
    let recording = Recording::open(&path).unwrap();
    let file_summary = recording.summary().expect("a summary section");
    let stats = recording.statistics().expect("statistics in the summary");
    assert_eq!(stats.message_count, sent.len() as u64);
    assert_eq!(stats.channel_count as usize, 2 + others.len());
    assert_eq!(stats.metadata_count, 1);
    assert!(stats.chunk_count >= 1);
    assert_eq!(
        stats.channel_message_counts.values().sum::<u64>(),
        sent.len() as u64
    );
    assert!(!file_summary.chunk_indexes.is_empty());
    assert!(
        file_summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd"),
        "{:?}",
        file_summary.chunk_indexes
    );
    assert_eq!(file_summary.metadata_indexes.len(), 1);

    let channels = recording.channels().unwrap();
    for channel in &channels {
        assert_eq!(channel.message_encoding, "flatbuffer", "{}", channel.topic);
        let schema = channel.schema.as_ref().expect("a schema");
        assert_eq!(schema.encoding, "flatbuffer", "{}", channel.topic);
        let sample = &sent.iter().find(|(k, _, _)| *k == channel.topic).unwrap().1;
        let expected = bfbs::schema_for_buffer(sample).unwrap();
        assert_eq!(schema.name, expected.name, "{}", channel.topic);
        assert_eq!(schema.data, expected.bfbs, "{}", channel.topic);
        // The schema is a FlatBuffers reflection schema.
        assert_eq!(&schema.data[4..8], b"BFBS", "{}", channel.topic);
    }
    let depth = channels
        .iter()
        .find(|c| c.topic == "sightline/camera/wrist/depth")
        .unwrap();
    assert_eq!(
        depth.schema.as_ref().unwrap().name,
        "sightline.wire.DepthFrame"
    );

    let mut expected = sent.clone();
    expected.sort_by_key(|(_, _, t)| *t);
    let read: Vec<_> = recording.messages().map(|m| m.unwrap()).collect();
    assert_eq!(read.len(), expected.len());
    for (got, (key, bytes, t)) in read.iter().zip(&expected) {
        assert_eq!(&got.topic, key);
        assert_eq!(got.log_time_ns, *t);
        assert_eq!(&got.data, bytes, "{key} at {t}");
        assert_eq!(got.message_encoding, "flatbuffer");
    }
    let metadata = recording.metadata().unwrap();
    assert_eq!(metadata.len(), 1);
    assert_eq!(metadata[0].name, "sightline.test");
    assert_eq!(metadata[0].map["case"], "s1-1");

    // The mcap crate's linear reader: the same messages, in file order.
    let bytes = std::fs::read(&path).unwrap();
    let mut linear: Vec<(String, u64, Vec<u8>)> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time, m.data.into_owned())
        })
        .collect();
    linear.sort_by_key(|(_, t, _)| *t);
    assert_eq!(linear.len(), expected.len());
    for ((topic, t, data), (key, bytes, t0)) in linear.iter().zip(&expected) {
        assert_eq!((topic, t, data), (key, t0, bytes));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_existing_file_is_replaced_and_an_unwritable_path_is_an_error_with_its_path() {
    let dir = scratch("replace");
    let path = dir.join("r.mcap");
    std::fs::write(&path, b"old").unwrap();
    let recorder = Recorder::create(&path, RecordOptions::default()).unwrap();
    let summary = recorder.close().unwrap();
    assert_eq!(summary.messages, 0);
    assert!(summary.channels.is_empty());
    assert_eq!(Recording::open(&path).unwrap().messages().count(), 0);
    let missing = dir.join("no/such/dir/r.mcap");
    let error = Recorder::create(&missing, RecordOptions::default()).unwrap_err();
    assert!(error.to_string().contains("no/such/dir"), "{error}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn with_the_channels_for_people_a_broken_message_is_refused_and_one_they_cannot_use_kept() {
    let dir = scratch("people");
    let path = dir.join("people.mcap");
    let model = sightline_robot::iiwa14::model().unwrap();
    let options = RecordOptions {
        people_channels: Some((
            std::sync::Arc::new(model),
            sightline_view::scene::SceneOptions::default(),
        )),
        ..RecordOptions::default()
    };
    let mut recorder = Recorder::create(&path, options).unwrap();
    // A joint state of other joints: recorded, the arm cannot be drawn from it.
    let other = sightline_schemas::JointState {
        joint_names: (0..7).map(|i| format!("other_{i}")).collect(),
        ..golden::joint_state()
    };
    recorder
        .ingest("sightline/robot/iiwa/state", &other.encode(), 10)
        .unwrap();
    // The arm's own joints: recorded and drawn.
    recorder
        .ingest(
            "sightline/robot/iiwa/state",
            &golden::joint_state().encode(),
            20,
        )
        .unwrap();
    // A truncated depth frame: refused, not recorded.
    let mut broken = golden::depth_frame().encode();
    broken.truncate(broken.len() / 2);
    let error = recorder
        .ingest("sightline/camera/wrist/depth", &broken, 30)
        .unwrap_err();
    assert!(
        error.to_string().contains("sightline/camera/wrist/depth"),
        "{error}"
    );
    assert_eq!(recorder.scene_errors().0, 1);
    let summary = recorder.close().unwrap();
    assert_eq!(summary.wire.messages, 2);
    assert_eq!(summary.wire.invalid, 1);
    assert_eq!(summary.scene_errors, 1);
    let topics: Vec<&str> = summary.channels.iter().map(|c| c.topic.as_str()).collect();
    assert!(topics.contains(&"sightline/robot/iiwa/state"), "{topics:?}");
    assert!(
        !topics.contains(&"sightline/camera/wrist/depth"),
        "{topics:?}"
    );
    assert!(topics.contains(&"/sightline/tf"), "{topics:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
