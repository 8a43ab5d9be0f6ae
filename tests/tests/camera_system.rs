//! System tests of the edge cameras and the sim node: the real `edge-camera` and
//! `sightline sim-node` binaries over Zenoh on loopback (dynamic ports, multicast off, a
//! timeout on every wait). The arm and the planner are played by the test's own session.
//! The test's hub is either a Zenoh router whose clients the services are, or (as the
//! one-machine default deploys them) a peer that the services connect to as peers, each also
//! listening on an ephemeral loopback port so that they mesh. (A router does not forward
//! between two peers, and a peer hub does not forward between its spokes: without their own
//! listening port two spokes would never hear each other.)
//!
//! Build the binaries first (`cargo build -p edge-camera -p sightline`), or run
//! `cargo test --workspace`.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, ensure};
use nalgebra::Point3;
use sightline_perception::{DepthCodec, PinholeIntrinsics};
use sightline_schemas::keys::Role;
use sightline_schemas::{
    BridgeMode, CameraInfo, DepthCodec as WireCodec, DepthFrame, Header, IkOutcome, JointState,
    Keys, MountKind, ObjectiveTerms, PlannerStatus, ShapeKind, StageTimings, WireMessage,
    WorldState,
};
use sightline_sim::render::look_at;
use sightline_sim::scenario::MountSpec;
use sightline_sim::world::{Stream, rng_stream};
use sightline_sim::{
    Body, Case, DepthSensor, Renderer, ScenarioFile, SceneView, Shape, World, load_robot,
};
use sightline_system_tests::{Hub, Recorder, Service, WAIT, free_endpoint, unique_prefix, within};
use sightline_transport::now_ns;
use sightline_transport::zenoh::Session;
use sightline_transport::{DefaultEndpoints, ZenohArgs};

const ROBOT: &str = "iiwa";

/// The test's end of the network.
struct Net {
    session: Session,
    endpoint: String,
    /// The Zenoh mode the services run in.
    mode: &'static str,
    _router: Option<Hub>,
}

impl Net {
    /// A router hub; the services are its clients.
    async fn router() -> anyhow::Result<Self> {
        let hub = Hub::start().await?;
        Ok(Net {
            session: hub.session().clone(),
            endpoint: hub.endpoint().to_owned(),
            mode: "client",
            _router: Some(hub),
        })
    }

    /// A peer hub; the services are peers with their default (meshing) endpoints.
    async fn peer() -> anyhow::Result<Self> {
        let endpoint = free_endpoint()?;
        let args = ZenohArgs {
            listen: vec![endpoint.clone()],
            ..Default::default()
        };
        let session = within(
            "the test's peer session",
            WAIT,
            args.open(&DefaultEndpoints::default()),
        )
        .await??;
        Ok(Net {
            session,
            endpoint,
            mode: "peer",
            _router: None,
        })
    }

    fn session(&self) -> &Session {
        &self.session
    }

    fn endpoint(&self) -> &str {
        &self.endpoint
    }
}

fn config(name: &str) -> String {
    format!(
        "{}/../edge-camera/config/{name}",
        env!("CARGO_MANIFEST_DIR")
    )
}

/// The test plays the arm: the scenario's initial joints, published at 100 Hz.
fn fake_arm(hub: &Net, keys: &Keys) -> tokio::task::JoinHandle<()> {
    let session = hub.session().clone();
    let key = keys.robot_state(ROBOT).unwrap();
    let file = ScenarioFile::paper();
    let names = load_robot(&file, std::path::Path::new("."))
        .unwrap()
        .dof_names();
    let positions = file.robot.initial_joints_rad.clone();
    tokio::spawn(async move {
        for seq in 0u64.. {
            let state = JointState {
                header: Header::new(now_ns(), seq, "iiwa_link_0"),
                robot_id: ROBOT.into(),
                velocities: vec![0.0; names.len()],
                joint_names: names.clone(),
                positions: positions.clone(),
                mode: BridgeMode::Running,
                fault_reason: String::new(),
                last_command_seq: 0,
                commands_accepted: 0,
                commands_dropped: 0,
            };
            let _ = session.put(key.clone(), state.encode()).await;
            tokio::time::sleep(Duration::from_millis(10)).await; // a 100 Hz fake arm: a rate
        }
    })
}

fn sim_node(hub: &Net, prefix: &str, extra: &[&str]) -> anyhow::Result<Service> {
    let mut args = vec![
        "sim-node",
        "-m",
        hub.mode,
        "-e",
        hub.endpoint(),
        "--prefix",
        prefix,
        "--robot-id",
        ROBOT,
    ];
    args.extend_from_slice(extra);
    Service::spawn("sightline", &args)
}

fn camera(hub: &Net, prefix: &str, settings: &str, extra: &[&str]) -> anyhow::Result<Service> {
    let path = config(settings);
    let mut args = vec![
        "-e",
        hub.endpoint(),
        "--prefix",
        prefix,
        "--settings",
        &path,
    ];
    args.extend_from_slice(extra);
    let camera = Service::spawn("edge-camera", &args)?;
    camera.wait_for_stdout("ready", WAIT)?;
    Ok(camera)
}

/// What the camera should have rendered for `state`, built from the simulator's public
/// pieces (not the camera's code): the scenario's statics, the state's target and
/// obstacles, the arm at `joints`, the camera's noise stream for frame `seq`.
fn expected_render(
    camera_index: usize,
    state: &WorldState,
    joints: &[f64],
    seq: u64,
) -> anyhow::Result<Vec<u16>> {
    let file = ScenarioFile::paper();
    let spec = [&file.wrist_camera, &file.external_camera][camera_index];
    let mut world = World::new(
        &file,
        Case::Scenario1 { obstacles: 0 },
        0,
        &Point3::origin(),
    );
    world.clear_obstacles();
    world.target.position_in_world = Point3::from(state.world_from_target.translation.vector);
    world.target.edge_m = state.target_size_m;
    for o in &state.obstacles {
        ensure!(
            o.shape == ShapeKind::Capsule,
            "the scenario's obstacles are capsules"
        );
        world.add_linear_obstacle(
            Body {
                shape: Shape::Capsule {
                    radius_m: o.size.x,
                    half_length_m: o.size.y,
                },
                world_from_body: o.world_from_obstacle,
            },
            nalgebra::Vector3::zeros(),
        );
    }
    let model = load_robot(&file, std::path::Path::new("."))?;
    let capsules = model.capsules_in_world(joints)?;
    let world_from_camera = match &spec.mount {
        MountSpec::RobotLink { link } => {
            // As the camera poses it: FK in the world, the optical frame on the link.
            let mut poses = vec![nalgebra::Isometry3::identity(); model.num_links()];
            model.fk_all_in_world(joints, &mut poses)?;
            poses[model.link_index(link)?]
        }
        MountSpec::World {
            position_m,
            look_at_m,
        } => look_at(&Point3::from(*position_m), &Point3::from(*look_at_m)),
    };
    let bodies: Vec<Body> = world.visible_bodies().collect();
    let mut renderer = Renderer::new(DepthSensor::from_spec(spec));
    let mut noise = rng_stream(
        state.seed,
        Stream::DepthNoise {
            camera: camera_index as u32,
            step: seq as u32,
        },
    );
    let image = renderer.render(
        &world_from_camera,
        &SceneView {
            floor_z_m: Some(world.floor_z_m),
            bodies: &bodies,
            capsules: &capsules,
        },
        Some(&mut noise),
    );
    Ok(image.pixels().to_vec())
}

fn codec_of(codec: WireCodec) -> DepthCodec {
    match codec {
        WireCodec::Raw => DepthCodec::Raw,
        WireCodec::Rvl => DepthCodec::Rvl,
        WireCodec::Zstd => DepthCodec::Zstd,
        WireCodec::RvlZstd => DepthCodec::RvlZstd,
    }
}

async fn camera_info(hub: &Net, key: String) -> anyhow::Result<Vec<CameraInfo>> {
    let replies = within("a camera info query", WAIT, async {
        hub.session().get(key.clone()).await
    })
    .await?
    .map_err(|e| anyhow!("querying {key}: {e}"))?;
    let mut infos = Vec::new();
    while let Ok(Ok(reply)) = tokio::time::timeout(WAIT, replies.recv_async()).await {
        let sample = reply
            .result()
            .map_err(|e| anyhow!("an error reply: {e:?}"))?;
        infos.push(CameraInfo::decode(&sample.payload().to_bytes())?);
    }
    Ok(infos)
}

async fn alive_cameras(hub: &Net, keys: &Keys) -> anyhow::Result<Vec<String>> {
    let replies = hub
        .session()
        .liveliness()
        .get(keys.all_alive(Role::Camera))
        .await
        .map_err(|e| anyhow!("liveliness query: {e}"))?;
    let mut ids = Vec::new();
    while let Ok(Ok(reply)) = tokio::time::timeout(WAIT, replies.recv_async()).await {
        if let Ok(sample) = reply.result() {
            let key = sample.key_expr().as_str();
            ids.push(
                keys.alive_id_of(Role::Camera, key)
                    .ok_or_else(|| anyhow!("odd liveliness key {key}"))?
                    .to_owned(),
            );
        }
    }
    ids.sort();
    Ok(ids)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn camera_frames_against_a_sim_node_decode_and_match_a_render_of_the_same_world()
-> anyhow::Result<()> {
    let hub = Net::router().await?;
    let prefix = unique_prefix("camera-render");
    let keys = Keys::new(&prefix)?;
    let wrist_frames =
        Recorder::<DepthFrame>::start(hub.session(), keys.camera_depth("wrist")?).await?;
    let external_frames =
        Recorder::<DepthFrame>::start(hub.session(), keys.camera_depth("external")?).await?;
    let worlds = Recorder::<WorldState>::start(hub.session(), keys.world_state()).await?;
    let mut wrist = camera(&hub, &prefix, "wrist.toml", &[])?;
    let mut external = camera(&hub, &prefix, "external.toml", &["--codec", "rvl_zstd"])?;
    // Nothing to render yet: the camera says so and publishes nothing.
    wrist.wait_for_stderr("no world state yet", WAIT)?;
    ensure!(wrist_frames.is_empty(), "a frame without a world");
    let _sim = sim_node(
        &hub,
        &prefix,
        &["--case", "s1-2", "--seed", "5", "--duration", "120"],
    )?;
    let arm = fake_arm(&hub, &keys);
    let joints = ScenarioFile::paper().robot.initial_joints_rad;
    for (index, frames, codec) in [
        (0, &wrist_frames, WireCodec::Rvl),
        (1, &external_frames, WireCodec::RvlZstd),
    ] {
        let frame = frames
            .wait_for("a third depth frame", WAIT, None, |f| f.header.seq >= 2)
            .await?
            .message;
        ensure!(frame.codec == codec, "codec {:?}", frame.codec);
        let k = frame.intrinsics;
        let pixels = sightline_perception::decode(
            codec_of(frame.codec),
            &frame.payload,
            (k.width * k.height) as usize,
        )?;
        // Lossless: the pixels encode back to the very payload.
        ensure!(sightline_perception::encode(codec_of(frame.codec), &pixels)? == frame.payload);
        // The frame is stamped with the world state it rendered.
        let state = worlds
            .snapshot()
            .into_iter()
            .map(|r| r.message)
            .find(|w| w.header.stamp_ns == frame.header.stamp_ns)
            .ok_or_else(|| anyhow!("no world state stamped {}", frame.header.stamp_ns))?;
        let expected = expected_render(index, &state, &joints, frame.header.seq)?;
        let differ = pixels.iter().zip(&expected).filter(|(a, b)| a != b).count();
        ensure!(
            differ == 0,
            "{}: {differ} of {} pixels differ from the render",
            frame.camera_id,
            pixels.len()
        );
        ensure!(pixels.iter().filter(|p| **p > 0).count() > pixels.len() / 4);
    }
    // CameraInfo is answered, one camera at a time and both at once.
    let info = camera_info(&hub, keys.camera_info("wrist")?).await?;
    ensure!(info.len() == 1, "{} replies", info.len());
    ensure!(info[0].mount.kind == MountKind::RobotLink);
    ensure!(info[0].mount.parent_frame == "camera_optical_frame");
    let sensor = DepthSensor::from_spec(&ScenarioFile::paper().wrist_camera);
    let k: PinholeIntrinsics = sensor.intrinsics;
    ensure!((info[0].intrinsics.fx - k.fx).abs() < 1e-9);
    let all = camera_info(&hub, keys.all_camera_info()).await?;
    let mut ids: Vec<_> = all.iter().map(|i| i.camera_id.clone()).collect();
    ids.sort();
    ensure!(ids == ["external", "wrist"], "{ids:?}");
    // Resident memory after two seconds at 20 Hz (goal: 50 MB each).
    wrist_frames
        .wait_for("two seconds of frames", WAIT, None, |f| f.header.seq >= 40)
        .await?;
    for camera in [&wrist, &external] {
        let (rss_kb, peak_kb) = camera.resident_memory_kb()?;
        eprintln!(
            "{}: resident {:.1} MB, peak {:.1} MB",
            camera.name(),
            rss_kb as f64 / 1024.0,
            peak_kb as f64 / 1024.0
        );
        ensure!(
            peak_kb <= 50 * 1024,
            "peak resident memory {peak_kb} kB > 50 MB"
        );
    }
    arm.abort();
    // A clean stop: SIGTERM, exit 0, a summary.
    for camera in [&mut wrist, &mut external] {
        camera.terminate()?;
        let status = camera.wait_exit(WAIT)?;
        ensure!(status.success(), "{} exited {status}", camera.name());
        camera.wait_for_stderr("stopped:", WAIT)?;
    }
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killing_one_camera_leaves_the_other_publishing_and_removes_its_liveliness_token()
-> anyhow::Result<()> {
    let prefix = unique_prefix("camera-kill");
    // The one-machine default: peers meshing through a peer hub.
    let hub = Net::peer().await?;
    let keys = Keys::new(&prefix)?;
    let wrist_frames =
        Recorder::<DepthFrame>::start(hub.session(), keys.camera_depth("wrist")?).await?;
    let external_frames =
        Recorder::<DepthFrame>::start(hub.session(), keys.camera_depth("external")?).await?;
    let mut wrist = camera(&hub, &prefix, "wrist.toml", &[])?;
    let _external = camera(&hub, &prefix, "external.toml", &[])?;
    let _sim = sim_node(&hub, &prefix, &["--case", "s1-1", "--duration", "120"])?;
    let arm = fake_arm(&hub, &keys);
    for frames in [&wrist_frames, &external_frames] {
        frames
            .wait_for("a depth frame", WAIT, None, |_| true)
            .await?;
    }
    ensure!(alive_cameras(&hub, &keys).await? == ["external", "wrist"]);
    // `kill` returns once the process is reaped: nothing it captured can carry a later stamp.
    wrist.kill()?;
    let killed = Instant::now();
    let killed_ns = now_ns();
    // The token goes within moments (the router sees the connection close), not after a
    // lease; 5 s bounds the wait on a loaded machine, and the time is printed.
    let deadline = killed + Duration::from_secs(5);
    loop {
        let alive = alive_cameras(&hub, &keys).await?;
        if alive == ["external"] {
            break;
        }
        ensure!(
            Instant::now() < deadline,
            "tokens still {alive:?} 5 s after SIGKILL"
        );
        tokio::time::sleep(Duration::from_millis(50)).await; // polling
    }
    let token_gone_ms = killed.elapsed().as_millis();
    // The other camera goes on; the killed one is silent.
    let after = Instant::now();
    let first = external_frames
        .wait_for(
            "an external frame after the kill",
            WAIT,
            Some(after),
            |_| true,
        )
        .await?;
    external_frames
        .wait_for("ten more external frames", WAIT, Some(after), |f| {
            f.header.seq >= first.message.header.seq + 10
        })
        .await?;
    // Judged on the frames' own capture stamps (the camera's wall clock, no offset here), not
    // on when they reached the test, which a loaded machine delays.
    let late = wrist_frames
        .snapshot()
        .iter()
        .filter(|r| r.message.header.stamp_ns > killed_ns)
        .count();
    ensure!(late == 0, "{late} wrist frames captured after its kill");
    eprintln!("liveliness token gone {token_gone_ms} ms after SIGKILL");
    arm.abort();
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_camera_fed_garbage_on_its_input_keys_counts_and_drops_it_and_keeps_publishing()
-> anyhow::Result<()> {
    let hub = Net::router().await?;
    let prefix = unique_prefix("camera-garbage");
    let keys = Keys::new(&prefix)?;
    let frames = Recorder::<DepthFrame>::start(hub.session(), keys.camera_depth("wrist")?).await?;
    let mut wrist = camera(&hub, &prefix, "wrist.toml", &[])?;
    let _sim = sim_node(&hub, &prefix, &["--case", "s1-0", "--duration", "120"])?;
    let arm = fake_arm(&hub, &keys);
    frames
        .wait_for("a first frame", WAIT, None, |_| true)
        .await?;
    // Garbage of every kind on both input keys: random bytes, empty, truncated and
    // bit-flipped valid buffers, the other message type, NaN-free but wrong identifiers.
    let valid_joints = JointState::at_rest(
        Header::new(now_ns(), 0, "x"),
        ROBOT,
        vec!["a".into()],
        vec![0.0],
    )
    .encode();
    let world_key = keys.world_state();
    let joint_key = keys.robot_state(ROBOT)?;
    let mut sent = 0u64;
    for i in 0..100u32 {
        let mut flipped = valid_joints.clone();
        let at = (i as usize * 7) % flipped.len();
        flipped[at] ^= 0xA5;
        let truncated = valid_joints[..(i as usize % valid_joints.len())].to_vec();
        let noise: Vec<u8> = (0..(i * 13 % 300)).map(|b| (b * 31 + i) as u8).collect();
        for buf in [noise.clone(), truncated, Vec::new()] {
            hub.session()
                .put(world_key.clone(), buf.clone())
                .await
                .unwrap();
            hub.session().put(joint_key.clone(), buf).await.unwrap();
            sent += 2;
        }
        // A JointState is garbage on the world key.
        hub.session()
            .put(world_key.clone(), valid_joints.clone())
            .await
            .unwrap();
        hub.session().put(joint_key.clone(), flipped).await.unwrap();
        sent += 2;
        // Paced, so that congestion control drops none of the garbage before it is counted.
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    wrist.wait_for_stderr("bad input buffers", WAIT)?;
    // It keeps publishing.
    let after = Instant::now();
    frames
        .wait_for("frames after the garbage", WAIT, Some(after), |_| true)
        .await?;
    ensure!(wrist.stderr().iter().all(|l| !l.contains("panicked")));
    arm.abort();
    wrist.terminate()?;
    ensure!(wrist.wait_exit(WAIT)?.success());
    let summary = wrist.wait_for_stderr("stopped:", WAIT)?;
    // "world N ok / M malformed / ..., joints N ok / M malformed / K mismatched ..."
    let number_before = |word: &str, from: &str| -> anyhow::Result<u64> {
        let part = summary
            .split(from)
            .nth(1)
            .ok_or_else(|| anyhow!("no {from:?} in {summary}"))?;
        let before = part
            .split(word)
            .next()
            .ok_or_else(|| anyhow!("no {word:?} in {summary}"))?;
        before
            .rsplit(|c: char| !c.is_ascii_digit())
            .find(|s| !s.is_empty())
            .context("a count")?
            .parse()
            .context("a count")
    };
    let world_bad = number_before(" malformed", "world ")?;
    let joints_bad = number_before(" malformed", "joints ")?;
    let joints_odd = number_before(" mismatched", "joints ")?;
    let dropped = world_bad + joints_bad + joints_odd;
    ensure!(
        dropped > sent / 2 && dropped <= sent,
        "{dropped} of {sent} garbage buffers counted: {summary}"
    );
    eprintln!("{dropped} of {sent} garbage buffers counted and dropped");
    Ok(())
}

fn read_report(path: &PathBuf) -> anyhow::Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
    Ok(serde_json::from_str(&text)?)
}

fn report_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("sim-node-{}-{name}.json", std::process::id()))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sim_node_without_arm_or_planner_runs_its_duration_and_reports_it() -> anyhow::Result<()>
{
    let hub = Net::router().await?;
    let prefix = unique_prefix("sim-alone");
    let keys = Keys::new(&prefix)?;
    let worlds = Recorder::<WorldState>::start(hub.session(), keys.world_state()).await?;
    let json = report_path("alone");
    let json_arg = json.display().to_string();
    let mut sim = sim_node(
        &hub,
        &prefix,
        &[
            "--case",
            "s1-1",
            "--duration",
            "1.5",
            "--status-every-s",
            "0.2",
            "--json",
            &json_arg,
        ],
    )?;
    let status = sim.wait_exit(WAIT)?;
    ensure!(status.success(), "exit {status}: {}", sim.stderr_tail(20));
    // The process has exited: these only wait for its pipes to drain (already read).
    sim.wait_for_stderr("no joint state yet", Duration::from_secs(1))?;
    sim.wait_for_stdout("tracking rate", Duration::from_secs(1))?;
    let report = read_report(&json)?;
    ensure!(report["steps_before_arm"] == 30, "{report}");
    ensure!(report["metrics"]["elapsed_steps"] == 0, "{report}");
    ensure!(report["interrupted"] == false);
    // The world moved and was published along the way.
    let states = worlds.snapshot();
    ensure!(states.len() > 50, "{} world states", states.len());
    let first = &states[0].message;
    let last = &states[states.len() - 1].message;
    ensure!(first.obstacles.len() == 1 && first.scenario == "s1-1");
    let moved = (last.obstacles[0].world_from_obstacle.translation.vector
        - first.obstacles[0].world_from_obstacle.translation.vector)
        .norm();
    ensure!(moved > 0.5, "the obstacle moved {moved} m in 1.5 s");
    ensure!(
        states
            .windows(2)
            .all(|w| w[1].message.header.stamp_ns > w[0].message.header.stamp_ns)
    );
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sim_node_scores_tracking_from_the_arm_and_ik_failures_from_the_planner()
-> anyhow::Result<()> {
    let hub = Net::router().await?;
    let prefix = unique_prefix("sim-score");
    let keys = Keys::new(&prefix)?;
    let json = report_path("score");
    let json_arg = json.display().to_string();
    let arm = fake_arm(&hub, &keys);
    // The planner: a status every 50 ms, every third one an IK failure.
    let session = hub.session().clone();
    let status_key = keys.planner_status("planner-1")?;
    let planner = tokio::spawn(async move {
        for step in 0u64.. {
            let status = PlannerStatus {
                header: Header::new(now_ns(), step, "world"),
                planner_id: "planner-1".into(),
                step,
                timings: StageTimings::default(),
                terms: ObjectiveTerms::default(),
                ik_outcome: if step % 3 == 0 {
                    IkOutcome::Unreachable
                } else {
                    IkOutcome::Ok
                },
                target_seen: true,
                nearest_obstacle_m: 1.0,
                frames_fused: 2,
                newest_frame_age_ms: 5.0,
                world_from_camera_goal: None,
                world_from_target: None,
            };
            let _ = session.put(status_key.clone(), status.encode()).await;
            tokio::time::sleep(Duration::from_millis(50)).await; // a 20 Hz fake planner: a rate
        }
    });
    let mut sim = sim_node(
        &hub,
        &prefix,
        &[
            "--case",
            "s1-0",
            "--duration",
            "2",
            "--start",
            "planner",
            "--json",
            &json_arg,
        ],
    )?;
    let status = sim.wait_exit(WAIT)?;
    ensure!(status.success(), "exit {status}: {}", sim.stderr_tail(20));
    arm.abort();
    planner.abort();
    let report = read_report(&json)?;
    let m = &report["metrics"];
    ensure!(m["elapsed_steps"] == 40, "{report}");
    ensure!(m["collided"] == false, "{report}");
    let tracking = m["tracking_rate"].as_f64().context("tracking_rate")?;
    ensure!(
        tracking > 0.5,
        "the start pose mostly sees the target: {report}"
    );
    let ik = m["ik_failure_rate"].as_f64().context("ik_failure_rate")?;
    ensure!(
        (0.15..=0.5).contains(&ik),
        "a third of the planner's steps failed: {report}"
    );
    let without = report["steps_without_planner"].as_u64().context("steps")?;
    ensure!(without <= 6, "{report}");
    ensure!(
        report["joint_states"]["ok"].as_u64().unwrap_or(0) > 100,
        "{report}"
    );
    Ok(())
}
