//! Two real Zenoh sessions on loopback speak rmw_zenoh: a node publishes a JointState, the
//! other's subscription receives it with its attachment (sequence from 1, the publisher's
//! GID), the graph shows both nodes and both endpoints, and a sample without an attachment
//! or with a truncated payload is handed over as a drop with its reason.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use sightline_transport::ros2::{
    Qos, Received, Ros2Node, Ros2Settings, SampleError, graph, topic_key,
};
use sightline_wire::ros2::{MessageType, msg};

mod common;

type Log = Arc<Mutex<Vec<Result<Received<msg::JointState>, SampleError>>>>;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_joint_state_crosses_with_its_attachment_and_the_graph_shows_both_nodes() {
    let (a, b) = common::loopback_pair().await;
    let wait = common::WAIT;
    let settings = Ros2Settings {
        domain: 7,
        ..Ros2Settings::default()
    };
    let listener = Ros2Node::new(&a, &settings, "listener").await.unwrap();
    let talker = Ros2Node::new(&b, &settings, "talker").await.unwrap();
    let log: Log = Arc::default();
    let sink = log.clone();
    let _sub = listener
        .subscriber::<msg::JointState, _>("joint_states", Qos::DEFAULT, move |r| {
            sink.lock().unwrap().push(r);
        })
        .await
        .unwrap();
    let publisher = talker
        .publisher::<msg::JointState>("/joint_states", Qos::DEFAULT)
        .await
        .unwrap();
    assert_eq!(
        publisher.key(),
        topic_key(7, "/joint_states", MessageType::JointState)
    );
    let state = msg::JointState {
        name: vec!["a".into()],
        position: vec![0.5],
        ..msg::JointState::default()
    };
    // Publish until the route exists (a retry period, not a bound), then twice more.
    tokio::time::timeout(wait, async {
        while log.lock().unwrap().is_empty() {
            publisher.publish(&state).await.unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .expect("no joint state arrived within 10 s");
    // A malformed payload and a bare put without an attachment are drops with reasons.
    publisher.put(vec![0u8, 1, 0, 0, 9]).await.unwrap();
    b.put(publisher.key().to_owned(), msg_bytes(&state))
        .await
        .unwrap();
    tokio::time::timeout(wait, async {
        while log.lock().unwrap().len() < 3 {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
    .expect("the two bad samples arrived");
    {
        let log = log.lock().unwrap();
        let first = log[0].as_ref().expect("a good sample");
        assert_eq!(first.message, state);
        assert!(first.attachment.sequence_number >= 1);
        assert_eq!(first.attachment.source_gid, publisher.gid());
        let bad: Vec<String> = log
            .iter()
            .filter_map(|r| r.as_ref().err().map(|e| e.to_string()))
            .collect();
        assert!(
            bad.iter()
                .any(|e| e.contains("not a sensor_msgs/msg/JointState")),
            "{bad:?}"
        );
        assert!(bad.iter().any(|e| e.contains("no attachment")), "{bad:?}");
    }
    let entities = graph(&a, 7, Duration::from_secs(2)).await.unwrap();
    let has = |kind: &str, node: &str| {
        entities
            .iter()
            .any(|e| e.kind == kind && e.node == node && e.domain == 7)
    };
    assert!(has("NN", "talker") && has("NN", "listener"), "{entities:?}");
    assert!(has("MP", "talker") && has("MS", "listener"), "{entities:?}");
    let topic = entities
        .iter()
        .find(|e| e.kind == "MP")
        .and_then(|e| e.topic.clone())
        .unwrap();
    assert_eq!(topic.0, "/joint_states");
    assert_eq!(topic.1, "sensor_msgs::msg::dds_::JointState_");
    // Other domains see nothing of it.
    assert!(
        graph(&a, 8, Duration::from_secs(1))
            .await
            .unwrap()
            .is_empty()
    );
    drop(publisher);
    a.close().await.unwrap();
    b.close().await.unwrap();
}

fn msg_bytes(state: &msg::JointState) -> Vec<u8> {
    sightline_wire::ros2::encode(state)
}
