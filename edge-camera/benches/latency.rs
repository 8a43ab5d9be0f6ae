//! Depth-frame latency over loopback, from the camera's publish to receipt at a subscriber,
//! with what each stage before and after it costs; and Zenoh's own latency for a tiny and a
//! frame-sized opaque payload in the same run, for comparison.
//!
//! `cargo bench -p edge-camera --bench latency` (release build). Two Zenoh peer sessions in
//! this process over TCP on 127.0.0.1, multicast off; a simulated wrist camera renders the
//! scenario (s1-2, seed 3) as the lock-step simulator advances it; frames are published at
//! 50 Hz, each waited for before the next (no queueing). Environment:
//! `LATENCY_FRAMES` (default 600 per series).
//!
//! Publish-to-receipt is measured with one clock (this process's monotonic clock), from just
//! before `put` to the subscriber callback's first instruction.

#![allow(clippy::unwrap_used, clippy::expect_used)] // benchmark set-up: a failure is a bug

use std::sync::mpsc;
use std::time::{Duration, Instant};

use edge_camera::inputs::{Inputs, SharedInputs};
use edge_camera::settings::Settings;
use sightline_perception::{DepthCodec, DepthDecoder};
use sightline_schemas::{BridgeMode, DepthFrame, Header, JointState, WireMessage};
use sightline_sim::{
    ArmCommand, Case, IkOutcomeKind, ScenarioFile, SimOptions, Simulation, StepReport,
};
use sightline_transport::zenoh::Wait;
use sightline_transport::zenoh::qos::Priority;
use sightline_transport::{DefaultEndpoints, ZenohArgs, stream_publisher};
use sightline_wire::sim::world_state_from_world;
use sightline_wire::{WORLD_FRAME, codec_from_wire, intrinsics_from_wire};

fn free_endpoint() -> String {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", listener.local_addr().unwrap().port())
}

struct Stats(Vec<f64>);

impl Stats {
    fn quantile(&self, q: f64) -> f64 {
        sightline_robot::stats::quantile_of(&self.0, q)
    }

    fn row(&self, what: &str) {
        println!(
            "| {what} | {:.3} | {:.3} | {} |",
            self.quantile(0.5),
            self.quantile(0.99),
            self.0.len()
        );
    }
}

type Arrival = (Instant, Vec<u8>);

/// Publishes `payloads()` one at a time, each waited for; returns the latencies (ms) and
/// the buffers as received.
fn round_trips(
    publisher: &sightline_transport::zenoh::pubsub::Publisher<'static>,
    arrivals: &mpsc::Receiver<Arrival>,
    n: usize,
    period: Duration,
    mut payload: impl FnMut(usize) -> Vec<u8>,
) -> (Vec<f64>, Vec<Vec<u8>>) {
    let mut latencies = Vec::with_capacity(n);
    let mut received = Vec::with_capacity(n);
    let mut next = Instant::now();
    for i in 0..n {
        let bytes = payload(i);
        let sent = Instant::now();
        publisher.put(bytes).wait().unwrap();
        let (at, bytes) = arrivals
            .recv_timeout(Duration::from_secs(5))
            .expect("a sample within 5 s");
        latencies.push((at - sent).as_secs_f64() * 1e3);
        received.push(bytes);
        next += period;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    (latencies, received)
}

fn main() {
    let n: usize = std::env::var("LATENCY_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(600);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let endpoint = free_endpoint();
    let (hub, spoke) = ZenohArgs::hub_and_spoke(&endpoint);
    let (a, b) = runtime.block_on(async {
        let a = hub.open(&DefaultEndpoints::default()).await.unwrap();
        let b = spoke.open(&DefaultEndpoints::default()).await.unwrap();
        (a, b)
    });
    let key = sightline_schemas::Keys::new("bench/latency")
        .unwrap()
        .camera_depth("wrist")
        .unwrap();
    let (tx, arrivals) = mpsc::sync_channel::<Arrival>(4);
    let _subscriber = runtime.block_on(async {
        b.declare_subscriber(key.clone())
            .callback(move |sample| {
                let at = Instant::now();
                let _ = tx.try_send((at, sample.payload().to_bytes().into_owned()));
            })
            .await
            .unwrap()
    });
    let publisher = runtime
        .block_on(stream_publisher(&a, key, Priority::Data))
        .unwrap();
    // Wait for the subscription to reach the publisher's side.
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        publisher.put(vec![0u8; 8]).wait().unwrap();
        if arrivals.recv_timeout(Duration::from_millis(100)).is_ok() {
            break;
        }
        assert!(Instant::now() < deadline, "no subscription after 10 s");
    }
    while arrivals.try_recv().is_ok() {}
    let period = Duration::from_millis(20);

    println!("# Depth-frame latency over loopback ({n} samples per row, ms)\n");
    println!("| stage | median | p99 | n |");
    println!("|---|---|---|---|");
    let (tiny, _) = round_trips(&publisher, &arrivals, n, period, |_| vec![0u8; 8]);
    Stats(tiny).row("zenoh, 8-byte payload, publish → receipt");
    let opaque = vec![7u8; 640 * 480 * 2];
    let (big, _) = round_trips(&publisher, &arrivals, n, period, |_| opaque.clone());
    Stats(big).row("zenoh, 614 400-byte opaque payload, publish → receipt");

    for codec in [DepthCodec::Rvl, DepthCodec::Raw] {
        let file = ScenarioFile::paper();
        let mut sim = Simulation::new(
            &file,
            Case::Scenario1 { obstacles: 2 },
            3,
            SimOptions::default(),
        )
        .unwrap();
        let settings = Settings {
            codec,
            ..Settings::default()
        };
        let mut camera = edge_camera::build_camera(&settings, std::path::Path::new(".")).unwrap();
        let names = camera.joint_names().unwrap();
        let mut capture = Vec::new();
        let mut encode = Vec::new();
        let mut serialise = Vec::new();
        let mut sizes = Vec::new();
        let mut total = Vec::new();
        let (latencies, received) = round_trips(&publisher, &arrivals, n, period, |i| {
            // A fresh world and joint state for every frame, as the sim node and the bridge
            // would send them.
            if sim.finished() {
                sim = Simulation::new(
                    &file,
                    Case::Scenario1 { obstacles: 2 },
                    3,
                    SimOptions::default(),
                )
                .unwrap();
            }
            let stamp = 1_000_000_000 + i as i64 * 20_000_000;
            let mut inputs = Inputs::new(names.clone());
            let world = world_state_from_world(
                sim.world(),
                Header::new(stamp, i as u64, WORLD_FRAME),
                "s1-2",
                3,
                i as u64,
            );
            inputs.on_world_state(&world.encode(), stamp).unwrap();
            let joints = JointState {
                header: Header::new(stamp, i as u64, "iiwa_link_0"),
                robot_id: "iiwa".into(),
                joint_names: names.clone(),
                positions: sim.joint_positions().to_vec(),
                velocities: vec![0.0; names.len()],
                mode: BridgeMode::Running,
                fault_reason: String::new(),
                last_command_seq: 0,
                commands_accepted: 0,
                commands_dropped: 0,
            };
            inputs.on_joint_state(&joints.encode(), stamp).unwrap();
            let started = Instant::now();
            let out = camera.tick(&SharedInputs::new(inputs), stamp).unwrap();
            total.push(started.elapsed().as_secs_f64() * 1e3);
            capture.push(out.timings.capture_us * 1e-3);
            encode.push(out.timings.encode_us * 1e-3);
            serialise.push(out.timings.serialise_us * 1e-3);
            sizes.push(out.depth.len() as f64);
            sim.observe().unwrap();
            sim.apply(
                &ArmCommand::Hold,
                StepReport {
                    ik: IkOutcomeKind::NotRun,
                    terms: None,
                },
            )
            .unwrap();
            out.depth
        });
        let mut decoder = DepthDecoder::new().unwrap();
        let mut verify = Vec::new();
        let mut decode = Vec::new();
        let mut pixels = Vec::new();
        for buf in &received {
            let started = Instant::now();
            let frame = DepthFrame::decode(buf).unwrap();
            let verified = Instant::now();
            let k = intrinsics_from_wire(&frame.intrinsics);
            pixels.resize(k.pixel_count(), 0);
            decoder
                .decode_into(codec_from_wire(frame.codec), &frame.payload, &mut pixels)
                .unwrap();
            verify.push((verified - started).as_secs_f64() * 1e3);
            decode.push(verified.elapsed().as_secs_f64() * 1e3);
        }
        let name = codec.name();
        Stats(capture).row(&format!("{name}: render 640×480 (wrist camera, s1-2)"));
        Stats(encode).row(&format!("{name}: depth codec"));
        Stats(serialise).row(&format!("{name}: FlatBuffers serialisation"));
        Stats(total).row(&format!("{name}: camera tick (render + codec + serialise)"));
        Stats(latencies).row(&format!("{name}: DepthFrame publish → receipt"));
        Stats(verify).row(&format!(
            "{name}: receiver verify + validate (DepthFrame::decode)"
        ));
        Stats(decode).row(&format!("{name}: receiver depth decode"));
        let sizes = Stats(sizes);
        println!(
            "| {name}: message size (bytes) | {:.0} | {:.0} | {} |",
            sizes.quantile(0.5),
            sizes.quantile(0.99),
            sizes.0.len()
        );
    }
    drop(publisher);
    runtime.block_on(async {
        a.close().await.unwrap();
        b.close().await.unwrap();
    });
}
