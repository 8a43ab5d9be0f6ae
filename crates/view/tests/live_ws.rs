//! A Foxglove WebSocket client against the live view: it connects with Foxglove's
//! subprotocol, reads the server's `serverInfo` and `advertise`, subscribes to the scene
//! channel and decodes the `SceneUpdate` it is sent (binary message data: opcode 0x01, the
//! subscription id as u32 LE, the log time as u64 LE, then the protobuf bytes). The
//! protocol is Foxglove's ws-protocol spec, written out here rather than taken from the
//! server's crate, so the test checks the wire a Foxglove app sees.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a test failure

use std::sync::Arc;
use std::time::Duration;

use foxglove::Decode;
use foxglove::messages::SceneUpdate;
use futures_util::{SinkExt, StreamExt};
use nalgebra::{Isometry3, Vector3};
use serde_json::{Value, json};
use sightline_robot::{RobotModel, iiwa14};
use sightline_schemas::{
    Header, JointState, Obstacle, OccupancyMap, ShapeKind, Voxel, WireMessage, WorldState,
};
use sightline_view::live::{LiveOptions, LiveView};
use sightline_view::scene::{SCENE_TOPIC, Scene, SceneOptions, entity};
use tokio::time::{Instant, timeout};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;

/// The longest wait for any one step (a timeout: the run fails past it).
const STEP_TIMEOUT: Duration = Duration::from_secs(10);
/// The longest wait for the scene with the arm and the map (a timeout).
const SCENE_TIMEOUT: Duration = Duration::from_secs(20);
/// How often the scene is fed while waiting (a rate, in wall time; the log times advance
/// 100 ms a round, one scene tick).
const FEED_EVERY: Duration = Duration::from_millis(50);

const T0: u64 = 1_700_000_000_000_000_000;
const VOXELS: usize = 64;

fn joint_state(model: &RobotModel, round: u64) -> Vec<u8> {
    let q: Vec<f64> = (0..model.dof())
        .map(|i| 0.1 * i as f64 + 0.01 * round as f64)
        .collect();
    JointState::at_rest(
        Header::new(1, round, iiwa14::BASE_LINK),
        "iiwa",
        model.dof_names(),
        q,
    )
    .encode()
}

fn occupancy_map() -> Vec<u8> {
    OccupancyMap {
        header: Header::new(1, 1, "world"),
        planner_id: "planner".into(),
        voxel_size_m: 0.05,
        origin: Vector3::new(-1.0, -1.0, 0.0),
        dims: [40, 40, 40],
        occupied: (0..VOXELS)
            .map(|i| Voxel::new((i % 8) as u16, (i / 8) as u16, 3))
            .collect(),
        occupied_total: VOXELS as u32,
    }
    .encode()
}

fn world_state() -> Vec<u8> {
    WorldState {
        header: Header::new(1, 1, "world"),
        scenario: "s1".into(),
        seed: 0,
        step: 0,
        world_from_target: Isometry3::translation(0.3, 0.5, 1.0),
        target_velocity_m_per_s: Vector3::zeros(),
        target_size_m: 0.06,
        obstacles: vec![Obstacle {
            id: 1,
            shape: ShapeKind::Capsule,
            size: Vector3::new(0.2, 0.6, 0.0),
            world_from_obstacle: Isometry3::translation(0.0, 1.2, 1.0),
            linear_velocity_m_per_s: Vector3::zeros(),
        }],
    }
    .encode()
}

/// One round of inputs at `round` × 100 ms of log time.
fn feed(scene: &mut Scene, model: &RobotModel, round: u64) {
    let t = T0 + round * 100_000_000;
    scene
        .ingest("sightline/sim/world", &world_state(), t)
        .unwrap();
    if round.is_multiple_of(10) {
        scene
            .ingest("sightline/planner/planner/map", &occupancy_map(), t + 1)
            .unwrap();
    }
    scene
        .ingest(
            "sightline/robot/iiwa/state",
            &joint_state(model, round),
            t + 2,
        )
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_subscribes_to_the_scene_and_gets_the_arm_and_the_map() {
    let ctx = foxglove::Context::new();
    let model = Arc::new(iiwa14::scenario_model().unwrap());
    let mut scene = Scene::new(&ctx, model.clone(), SceneOptions::default());
    let options = LiveOptions {
        host: "127.0.0.1".into(),
        port: 0,
        message_backlog: None,
    };
    let live = timeout(STEP_TIMEOUT, LiveView::start(&ctx, &options))
        .await
        .expect("the server starts in time")
        .unwrap();
    assert_ne!(live.port(), 0);
    assert_eq!(live.url(), format!("ws://127.0.0.1:{}", live.port()));
    // Inputs before anyone connects: the map must still reach a late client.
    for round in 0..3 {
        feed(&mut scene, &model, round);
    }

    let mut request = live.url().into_client_request().unwrap();
    request.headers_mut().insert(
        "sec-websocket-protocol",
        HeaderValue::from_static("foxglove.sdk.v1"),
    );
    let (mut ws, response) = timeout(STEP_TIMEOUT, tokio_tungstenite::connect_async(request))
        .await
        .expect("the handshake in time")
        .unwrap();
    assert_eq!(
        response.headers().get("sec-websocket-protocol").unwrap(),
        "foxglove.sdk.v1"
    );

    // serverInfo, then the advertisement of the context's channels.
    let mut server_name = None;
    let mut scene_channel = None;
    let deadline = Instant::now() + STEP_TIMEOUT;
    while scene_channel.is_none() {
        let message = timeout(deadline - Instant::now(), ws.next())
            .await
            .expect("serverInfo and advertise in time")
            .expect("the connection stays open")
            .unwrap();
        let Message::Text(text) = message else {
            continue;
        };
        let value: Value = serde_json::from_str(&text).unwrap();
        match value["op"].as_str() {
            Some("serverInfo") => server_name = value["name"].as_str().map(str::to_owned),
            Some("advertise") => {
                for channel in value["channels"].as_array().unwrap() {
                    if channel["topic"] == SCENE_TOPIC {
                        assert_eq!(channel["encoding"], "protobuf");
                        assert_eq!(channel["schemaName"], "foxglove.SceneUpdate");
                        scene_channel = channel["id"].as_u64();
                    }
                }
            }
            _ => {}
        }
    }
    assert_eq!(server_name.as_deref(), Some("sightline"));
    let channel_id = scene_channel.unwrap();

    let subscription_id: u32 = 7;
    let subscribe = json!({
        "op": "subscribe",
        "subscriptions": [{ "id": subscription_id, "channelId": channel_id }],
    });
    timeout(
        STEP_TIMEOUT,
        ws.send(Message::Text(subscribe.to_string().into())),
    )
    .await
    .expect("subscribe sent in time")
    .unwrap();

    // Feed a round every 50 ms until a scene update with the arm and the map arrives.
    let deadline = Instant::now() + SCENE_TIMEOUT;
    let mut round = 3;
    let update = loop {
        assert!(
            Instant::now() < deadline,
            "no scene update with the arm and the map within {SCENE_TIMEOUT:?}"
        );
        feed(&mut scene, &model, round);
        round += 1;
        let Ok(next) = timeout(FEED_EVERY, ws.next()).await else {
            continue;
        };
        let message = next.expect("the connection stays open").unwrap();
        let Message::Binary(bytes) = message else {
            continue;
        };
        assert!(bytes.len() >= 13, "message data has its 13-byte header");
        assert_eq!(bytes[0], 0x01, "opcode: message data");
        let id = u32::from_le_bytes(bytes[1..5].try_into().unwrap());
        assert_eq!(id, subscription_id);
        let log_time = u64::from_le_bytes(bytes[5..13].try_into().unwrap());
        assert!(log_time >= T0, "stamped with the scene's log time");
        let update = SceneUpdate::decode(&bytes[13..]).unwrap();
        let has = |name: &str| update.entities.iter().any(|e| e.id == name);
        if has(entity::ARM) && has(entity::MAP) {
            break update;
        }
    };
    let arm = update
        .entities
        .iter()
        .find(|e| e.id == entity::ARM)
        .unwrap();
    assert_eq!(arm.spheres.len(), 2 * model.num_capsules());
    assert!(!arm.cylinders.is_empty());
    let map = update
        .entities
        .iter()
        .find(|e| e.id == entity::MAP)
        .unwrap();
    assert_eq!(map.cubes.len(), VOXELS);
    let people = update
        .entities
        .iter()
        .find(|e| e.id == entity::PEOPLE)
        .unwrap();
    assert_eq!(people.cylinders.len(), 1, "the capsule person");
    assert_eq!(live.client_count(), 1);
    assert!(scene.stats().scenes > 0);

    let _ = timeout(STEP_TIMEOUT, ws.close(None)).await;
    timeout(STEP_TIMEOUT, live.stop())
        .await
        .expect("the server stops in time");
}
