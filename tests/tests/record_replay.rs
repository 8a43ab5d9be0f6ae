//! `sightline record` and `sightline replay` over Zenoh on loopback: a publisher's messages
//! recorded by the real binary, replayed by the real binary to a subscriber, arrive with the
//! same bytes on the same keys in the same order. The test's router is the hub (dynamic
//! port, multicast off); both binaries are its clients.
//!
//! Build the binary first (`cargo build -p sightline`), or run `cargo test --workspace`.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, ensure};
use sightline_schemas::{
    Header, JointCommand, JointState, Keys, MarkerDetections, WireMessage, WorldState,
};
use sightline_system_tests::{Hub, Service, WAIT, scratch_dir, unique_prefix, within};
use sightline_transport::zenoh::Session;

/// Messages as (key, bytes), in order.
type Messages = Vec<(String, Vec<u8>)>;

/// The messages published, in publication order: four types, interleaved.
fn messages(keys: &Keys, n: u64) -> Messages {
    let mut out = Vec::new();
    for i in 0..n {
        let stamp = 1_000_000 * i as i64;
        out.push((
            keys.robot_state("iiwa").unwrap(),
            JointState::at_rest(
                Header::new(stamp, i, "iiwa_link_0"),
                "iiwa",
                (1..=7).map(|j| format!("iiwa_joint_{j}")).collect(),
                vec![0.1 * i as f64; 7],
            )
            .encode(),
        ));
        out.push((
            keys.robot_command("iiwa").unwrap(),
            JointCommand {
                header: Header::new(stamp, i, "iiwa_link_0"),
                step: i,
                ..sightline_schemas::golden::joint_command()
            }
            .encode(),
        ));
        if i % 4 == 0 {
            out.push((
                keys.camera_markers("wrist").unwrap(),
                MarkerDetections {
                    header: Header::new(stamp, i, "wrist"),
                    ..sightline_schemas::golden::marker_detections()
                }
                .encode(),
            ));
            out.push((
                keys.world_state(),
                WorldState {
                    header: Header::new(stamp, i, "world"),
                    step: i,
                    ..sightline_schemas::golden::world_state()
                }
                .encode(),
            ));
        }
    }
    out
}

/// Waits until `session`'s publisher on `key` has a subscriber (the recorder's, across the
/// router).
async fn wait_for_subscriber(session: &Session, key: &str) -> anyhow::Result<()> {
    let publisher = session.declare_publisher(key.to_owned()).await.unwrap();
    within("a subscriber to the published keys", WAIT, async {
        loop {
            if publisher.matching_status().await.unwrap().matching() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await; // polling
        }
    })
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recorded_messages_replay_with_the_same_bytes_in_order() -> anyhow::Result<()> {
    let hub = Hub::start().await?;
    let prefix = unique_prefix("record-replay");
    let keys = Keys::new(&prefix)?;
    let dir = scratch_dir("record-replay")?;
    let file = dir.join("traffic.mcap");
    let _ = std::fs::remove_file(&file);
    let file_arg = file.to_string_lossy().into_owned();

    // Record.
    let mut recorder = Service::spawn(
        "sightline",
        &[
            "record",
            "-o",
            &file_arg,
            "-m",
            "client",
            "-e",
            hub.endpoint(),
            "--prefix",
            &prefix,
        ],
    )?;
    recorder.wait_for_stdout("record: recording", WAIT)?;
    let sent = messages(&keys, 40);
    wait_for_subscriber(hub.session(), &keys.robot_state("iiwa")?).await?;
    for (key, bytes) in &sent {
        hub.session().put(key.clone(), bytes.clone()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(2)).await; // a publisher's pace
    }
    // Every sample is in before the stop: the recorder prints nothing per sample, so give
    // the router's forwarding a moment (a window, not a measurement).
    tokio::time::sleep(Duration::from_millis(300)).await;
    recorder.signal("INT")?;
    let status = recorder.wait_exit(WAIT)?;
    ensure!(
        status.success(),
        "record exited {status}: {}",
        recorder.stderr_tail(20)
    );
    let out = recorder.stdout().join("\n");
    ensure!(out.contains("stopped by SIGINT"), "{out}");
    ensure!(
        out.contains(&format!("{} samples received", sent.len())),
        "{out}"
    );
    ensure!(out.contains("0 dropped"), "{out}");
    ensure!(
        out.contains(&format!("{}  ", keys.robot_command("iiwa")?))
            && out.contains("sightline.wire.JointCommand (flatbuffer)"),
        "{out}"
    );

    // Replay to a subscriber.
    let received: Arc<Mutex<Messages>> = Arc::default();
    let sink = Arc::clone(&received);
    let subscriber = hub
        .session()
        .declare_subscriber(format!("{prefix}/**"))
        .callback(move |sample| {
            sink.lock().unwrap().push((
                sample.key_expr().as_str().to_owned(),
                sample.payload().to_bytes().into_owned(),
            ));
        })
        .await
        .unwrap();
    let mut replay = Service::spawn(
        "sightline",
        &[
            "replay",
            &file_arg,
            "-m",
            "client",
            "-e",
            hub.endpoint(),
            "--rate",
            "4",
            "--wait-subscribers",
            "10",
        ],
    )?;
    let status = replay.wait_exit(WAIT)?;
    ensure!(
        status.success(),
        "replay exited {status}: {}",
        replay.stderr_tail(20)
    );
    let out = replay.stdout().join("\n");
    ensure!(
        out.contains(&format!("replay: {} messages on 4 topics", sent.len())),
        "{out}"
    );
    let deadline = Instant::now() + WAIT;
    while received.lock().unwrap().len() < sent.len() {
        ensure!(
            Instant::now() < deadline,
            "received {} of {} replayed messages",
            received.lock().unwrap().len(),
            sent.len()
        );
        tokio::time::sleep(Duration::from_millis(20)).await; // polling
    }
    subscriber.undeclare().await.unwrap();
    let received = received.lock().unwrap().clone();
    ensure!(received.len() == sent.len(), "{} received", received.len());
    for (i, (got, want)) in received.iter().zip(&sent).enumerate() {
        ensure!(
            got == want,
            "message {i}: got {} ({} bytes), sent {} ({} bytes)",
            got.0,
            got.1.len(),
            want.0,
            want.1.len()
        );
    }

    // Paced by the log times (the replay's own clock): the published span, at 4 times the
    // rate, took at least a quarter of its log time (less a timer's slack).
    let line = replay
        .stdout()
        .into_iter()
        .find(|l| l.contains("s of log time in"))
        .context("the replay's summary line")?;
    let numbers: Vec<f64> = line
        .split(' ')
        .filter_map(|w| w.parse::<f64>().ok())
        .collect();
    let (span_s, wall_s) = (numbers[numbers.len() - 2], numbers[numbers.len() - 1]);
    ensure!(span_s > 0.1, "{line}");
    ensure!(wall_s >= 0.9 * span_s / 4.0, "not paced: {line}");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn record_and_replay_refuse_bad_arguments_with_status_2() -> anyhow::Result<()> {
    let dir = scratch_dir("record-replay-args")?;
    let existing = dir.join("exists.mcap");
    std::fs::write(&existing, b"x")?;
    let existing = existing.to_string_lossy().into_owned();
    let fresh = dir.join("fresh.mcap").to_string_lossy().into_owned();
    for (args, needle) in [
        (vec!["record", "-o", &existing], "exists"),
        (
            vec!["record", "-o", &fresh, "--duration", "0"],
            "--duration",
        ),
        (vec!["record", "-o", &fresh, "a//b"], "key expression"),
        (
            vec!["record", "-o", &fresh, "--prefix", "bad prefix"],
            "prefix",
        ),
        (vec!["replay", &existing], "not an MCAP file"),
        (vec!["replay", "/no/such/file.mcap"], "/no/such/file.mcap"),
    ] {
        let mut service = Service::spawn("sightline", &args)?;
        let status = service.wait_exit(WAIT).context("waiting for the exit")?;
        ensure!(status.code() == Some(2), "{args:?}: exited {status}");
        let err = service.stderr().join("\n");
        ensure!(err.contains(needle), "{args:?}: {err}");
    }
    ensure!(
        !std::path::Path::new(&fresh).exists(),
        "a refused recording left a file"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
