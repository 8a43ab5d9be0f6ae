//! Two real Zenoh sessions on loopback, set up through `ZenohArgs`, exchange a joint
//! command on the key layout's command key, with multicast off and a timeout on every wait.

use std::time::Duration;

use sightline_schemas::{JointCommand, Keys, WireMessage, golden};
use sightline_transport::command_publisher;

mod common;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_command_crosses_between_two_sessions() {
    let (a, b) = common::loopback_pair().await;
    let wait = common::WAIT;
    let keys = Keys::new("test/transport").unwrap();
    let key = keys.robot_command("iiwa").unwrap();
    let subscriber = a.declare_subscriber(key.clone()).await.unwrap();
    let publisher = command_publisher(&b, key).await.unwrap();
    let command = golden::joint_command();
    // The subscription needs a moment to reach the other side: publish until it arrives.
    let received = tokio::time::timeout(wait, async {
        loop {
            publisher.put(command.encode()).await.unwrap();
            // Re-publishes every 100 ms until the route exists: a retry period, not a bound.
            if let Ok(Ok(sample)) =
                tokio::time::timeout(Duration::from_millis(100), subscriber.recv_async()).await
            {
                return sample;
            }
        }
    })
    .await
    .expect("no command arrived within 10 s");
    let decoded = JointCommand::decode(&received.payload().to_bytes()).unwrap();
    assert_eq!(decoded, command);
    assert!(
        sightline_transport::sample_time_ns(&received).is_some(),
        "samples carry HLC timestamps"
    );
    a.close().await.unwrap();
    b.close().await.unwrap();
}
