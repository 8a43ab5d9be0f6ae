//! `sightline eval --record` and `sightline replay --lockstep` end to end on short tests:
//! a recorded test replayed through a rebuilt planner gives the recorded commands bit for
//! bit; a recording with one command changed is reported as a mismatch; recording changes
//! none of the evaluation's numbers; `--record-failures` keeps the failed tests only.

#![allow(clippy::unwrap_used)] // test code: a failure is a failed test

mod common;

use std::path::{Path, PathBuf};

use common::{sightline, stderr, stdout};
use sightline_schemas::{JointCommand, WireMessage};
use sightline_sim::ScenarioFile;
use sightline_view::record::{RecordOptions, Recorder};
use sightline_view::replay::Recording;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sightline-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The paper's scenario cut to `steps` steps, written into `dir`.
fn short_scenario(dir: &Path, steps: u32) -> String {
    let mut scenario = ScenarioFile::paper();
    scenario.timing.steps = steps;
    let path = dir.join(format!("scenario-{steps}.toml"));
    std::fs::write(&path, toml::to_string(&scenario).unwrap()).unwrap();
    path.display().to_string()
}

/// `sightline eval` of the planner on one short test, with extra arguments.
fn eval_planner(scenario: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "eval",
        "--scenario",
        scenario,
        "--case",
        "s1-1",
        "--config",
        "track_occl_col",
        "--seeds",
        "3",
        "--resolution",
        "80x60",
        "--threads",
        "1",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    sightline(&args)
}

/// A copy of `from` with the command of step `step` changed by one bit in its first
/// velocity, through the crate's own reader and writer (every channel and metadata record
/// copied as it is).
fn tampered_copy(from: &Path, to: &Path, step: u64) {
    let recording = Recording::open(from).unwrap();
    let channels = recording.channels().unwrap();
    let mut recorder = Recorder::create(to, RecordOptions::default()).unwrap();
    for m in recording.metadata().unwrap() {
        recorder.metadata(&m.name, m.map).unwrap();
    }
    let mut changed = false;
    for message in recording.messages() {
        let message = message.unwrap();
        let channel = channels.iter().find(|c| c.topic == message.topic).unwrap();
        let mut data = message.data.clone();
        if message.topic == "sightline/robot/iiwa/command" {
            let mut command = JointCommand::decode(&data).unwrap();
            if command.header.seq == step {
                let v = command.velocities[0];
                command.velocities[0] = f64::from_bits(v.to_bits() ^ 1);
                data = command.encode();
                changed = true;
            }
        }
        recorder
            .log_raw(
                &message.topic,
                &message.message_encoding,
                channel.schema.as_ref(),
                &data,
                message.log_time_ns,
            )
            .unwrap();
    }
    assert!(changed, "step {step} has a command to change");
    recorder.close().unwrap();
}

#[test]
fn a_recorded_test_replays_bit_for_bit_and_a_tampered_one_does_not() {
    let dir = scratch("eval-record");
    let scenario = short_scenario(&dir, 12);
    let record = dir.join("rec");
    let record_arg = record.display().to_string();
    let json_recorded = dir.join("recorded.json").display().to_string();
    let json_plain = dir.join("plain.json").display().to_string();

    let recorded = eval_planner(
        &scenario,
        &["--record", &record_arg, "--json", &json_recorded],
    );
    let out = stdout(&recorded);
    assert!(recorded.status.success(), "{out}\n{}", stderr(&recorded));
    assert!(out.contains("Recorded 1 of 1 tests"), "{out}");
    let file = record.join("s1-1_track_occl_col_seed003.mcap");
    assert!(file.is_file(), "{out}");

    // Recording changes none of the numbers.
    let plain = eval_planner(&scenario, &["--json", &json_plain]);
    assert!(plain.status.success(), "{}", stderr(&plain));
    let rows = |path: &str| -> serde_json::Value {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        v["rows"].clone()
    };
    assert_eq!(rows(&json_recorded), rows(&json_plain));

    // The recording: every step's messages, the metadata records.
    let recording = Recording::open(&file).unwrap();
    let stats = recording.statistics().unwrap();
    let count = |topic: &str| {
        let channel = recording
            .channels()
            .unwrap()
            .into_iter()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| panic!("no channel {topic}"));
        stats.channel_message_counts[&channel.id]
    };
    for topic in [
        "sightline/camera/wrist/depth",
        "sightline/camera/external/depth",
        "sightline/camera/wrist/markers",
        "sightline/robot/iiwa/state",
        "sightline/sim/world",
        "sightline/planner/eval/status",
        "sightline/eval/step",
    ] {
        assert_eq!(count(topic), 12, "{topic}");
    }
    assert_eq!(count("sightline/camera/wrist/info"), 1);
    assert!(count("/sightline/scene") >= 12);
    assert!(count("/sightline/tf") >= 12);
    let test = recording
        .metadata_named("sightline.test")
        .unwrap()
        .expect("the test's metadata");
    assert_eq!(test.map["case"], "s1-1");
    assert_eq!(test.map["configuration"], "track_occl_col");
    assert_eq!(test.map["seed"], "3");
    assert_eq!(test.map["command_mode"], "ramp");
    assert!(test.map["scenario_toml"].contains("steps = 12"));
    let result = recording
        .metadata_named("sightline.result")
        .unwrap()
        .expect("the test's result");
    assert_eq!(result.map["elapsed_steps"], "12");

    // Replayed through the rebuilt planner: the same commands, bit for bit.
    let file_arg = file.display().to_string();
    let replay = sightline(&["replay", &file_arg, "--lockstep"]);
    let out = stdout(&replay);
    assert!(replay.status.success(), "{out}\n{}", stderr(&replay));
    assert!(out.contains("12 steps, 12 commands identical"), "{out}");
    assert!(!out.contains("mismatch"), "{out}");

    // One bit of one command changed: found, and the exit status says so.
    let tampered = dir.join("tampered.mcap");
    tampered_copy(&file, &tampered, 5);
    let tampered_arg = tampered.display().to_string();
    let replay = sightline(&["replay", &tampered_arg, "--lockstep"]);
    let out = stdout(&replay);
    assert_eq!(replay.status.code(), Some(1), "{out}\n{}", stderr(&replay));
    assert!(out.contains("12 steps, 11 commands identical"), "{out}");
    assert!(
        out.contains("first mismatch: step 5: velocities[0] (iiwa_joint_1)"),
        "{out}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn record_failures_keeps_the_failed_tests_only() {
    let dir = scratch("eval-record-failures");
    // The held arm in scenario 1 with two obstacles: seed 0 is hit within 40 steps, seed 1
    // is not.
    let scenario = short_scenario(&dir, 40);
    let record = dir.join("rec");
    let record_arg = record.display().to_string();
    let output = sightline(&[
        "eval",
        "--controller",
        "hold",
        "--scenario",
        &scenario,
        "--case",
        "s1-2",
        "--config",
        "all",
        "--seeds",
        "0-1",
        "--resolution",
        "40x30",
        "--quiet",
        "--record",
        &record_arg,
        "--record-failures",
    ]);
    let out = stdout(&output);
    assert!(output.status.success(), "{out}\n{}", stderr(&output));
    assert!(out.contains("Recorded 1 of 2 tests"), "{out}");
    assert!(record.join("s1-2_all_seed000.mcap").is_file());
    assert!(!record.join("s1-2_all_seed001.mcap").exists());
    let recording = Recording::open(&record.join("s1-2_all_seed000.mcap")).unwrap();
    let result = recording
        .metadata_named("sightline.result")
        .unwrap()
        .unwrap();
    assert_eq!(result.map["failed"], "true");
    assert_eq!(result.map["collided"], "true");
    // Not the planner: --lockstep says what it re-runs.
    let file_arg = record.join("s1-2_all_seed000.mcap").display().to_string();
    let replay = sightline(&["replay", &file_arg, "--lockstep"]);
    assert_eq!(replay.status.code(), Some(1));
    assert!(
        stderr(&replay).contains("re-runs the planner"),
        "{}",
        stderr(&replay)
    );
    // --record-failures alone is refused.
    let refused = sightline(&["eval", "--controller", "hold", "--record-failures"]);
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    let _ = std::fs::remove_dir_all(&dir);
}
