//! `scripts/mcap-check.py`, an MCAP reader independent of this crate (the `mcap` and
//! `flatbuffers` Python packages), reads a recording of every wire message type and the
//! channels for people: the channels, their schemas, the counts, every message decoded.
//! And it fails on a message that does not fit its schema. Skipped, saying so, where
//! python3 or those packages are missing.

#![allow(clippy::unwrap_used)] // test code: a failure is a failed test

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Arc;

use sightline_schemas::{Header, JointState, WireMessage, bfbs, golden};
use sightline_view::record::{RecordOptions, Recorder};
use sightline_view::replay::RecordedSchema;
use sightline_view::scene::SceneOptions;

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/mcap-check.py")
}

/// Whether python3 with the `mcap` and `flatbuffers` packages is on this machine.
fn python_with_mcap() -> bool {
    Command::new("python3")
        .args(["-c", "import mcap.reader, flatbuffers"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn check(path: &Path, extra: &[&str]) -> Output {
    Command::new("python3")
        .arg(script())
        .arg(path)
        .args(extra)
        .output()
        .expect("python3 runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sightline-view-{}-{}", name, std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_independent_reader_decodes_every_message_and_fails_on_a_bad_one() {
    if !python_with_mcap() {
        eprintln!("skipped: python3 with the mcap and flatbuffers packages is not installed");
        return;
    }
    let dir = scratch("mcap-check");
    let good = dir.join("good.mcap");
    let mut model = sightline_robot::iiwa14::model().unwrap();
    model.set_world_from_base(nalgebra::Isometry3::translation(-1.0, 0.5, 0.8));
    let names = model.dof_names();
    let mut recorder = Recorder::create(
        &good,
        RecordOptions {
            people_channels: Some((
                Arc::new(model),
                SceneOptions {
                    scene_rate_hz: 0.0,
                    image_rate_hz: 0.0,
                    ..SceneOptions::default()
                },
            )),
            ..RecordOptions::default()
        },
    )
    .unwrap();
    let mut t = 1_000_000_000u64;
    for (name, bytes) in golden::all() {
        let key = format!("sightline/golden/{}", name.trim_end_matches(".bin"));
        recorder.ingest(&key, &bytes, t).unwrap();
        t += 10_000_000;
    }
    // A joint state of the model's own joints, so the arm is drawn.
    for i in 0..3u64 {
        let state = JointState::at_rest(
            Header::new(t as i64, i, "iiwa_link_0"),
            "iiwa",
            names.clone(),
            vec![0.1 * i as f64; names.len()],
        );
        recorder
            .ingest("sightline/robot/iiwa/state", &state.encode(), t)
            .unwrap();
        t += 50_000_000;
    }
    let summary = recorder.close().unwrap();
    assert!(
        summary.channels.iter().any(|c| c.topic == "/sightline/tf"),
        "{summary}"
    );

    let out = check(
        &good,
        &[
            "--expect-topic",
            "sightline/golden/depth_frame",
            "--expect-topic",
            "sightline/robot/iiwa/state",
            "--expect-topic",
            "/sightline/scene",
            "--show",
            "sightline/golden/joint_command",
        ],
    );
    let said = text(&out);
    assert!(out.status.success(), "{said}");
    assert!(said.contains("every message decoded"), "{said}");
    assert!(
        said.contains("sightline.wire.DepthFrame (flatbuffer"),
        "{said}"
    );
    assert!(
        said.contains("sightline.wire.OccupancyMap (flatbuffer"),
        "{said}"
    );
    assert!(said.contains("foxglove.SceneUpdate (protobuf"), "{said}");
    assert!(
        said.contains("chunks: 1 (zstd)") || said.contains("(zstd)"),
        "{said}"
    );
    // The decoded command, by the schema's reflection.
    assert!(said.contains("\"planner_id\""), "{said}");
    assert!(
        said.contains(&format!("{} messages", summary.messages)),
        "{said}"
    );

    // A topic that is not there.
    let out = check(&good, &["--expect-topic", "sightline/nothing"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));

    // A DepthFrame channel carrying a JointCommand, and a truncated DepthFrame.
    let bad = dir.join("bad.mcap");
    let mut recorder = Recorder::create(&bad, RecordOptions::default()).unwrap();
    let depth_schema = RecordedSchema {
        name: bfbs::DEPTH_FRAME.name.to_owned(),
        encoding: "flatbuffer".to_owned(),
        data: bfbs::DEPTH_FRAME.bfbs.to_vec(),
    };
    let command = golden::joint_command().encode();
    recorder
        .log_raw(
            "sightline/camera/wrist/depth",
            "flatbuffer",
            Some(&depth_schema),
            &command,
            1,
        )
        .unwrap();
    let mut truncated = golden::depth_frame().encode();
    truncated.truncate(truncated.len() / 2);
    recorder
        .log_raw(
            "sightline/camera/wrist/depth",
            "flatbuffer",
            Some(&depth_schema),
            &truncated,
            2,
        )
        .unwrap();
    recorder.close().unwrap();
    let out = check(&bad, &[]);
    let said = text(&out);
    assert_eq!(out.status.code(), Some(1), "{said}");
    assert!(said.contains("file identifier"), "{said}");
    assert!(said.contains("2 of 2 messages do not decode"), "{said}");
    let _ = std::fs::remove_dir_all(&dir);
}
