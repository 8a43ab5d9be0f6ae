//! The loopback pair the transport tests share.

use std::time::Duration;

use sightline_transport::zenoh::Session;
use sightline_transport::{DefaultEndpoints, ZenohArgs};

/// A timeout on each wait (a session opens and a sample crosses loopback in well under a
/// second); 10 s means Zenoh is stuck.
pub const WAIT: Duration = Duration::from_secs(10);

fn free_endpoint() -> String {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("a free loopback port");
    let port = listener.local_addr().expect("a bound address").port();
    format!("tcp/127.0.0.1:{port}")
}

/// Two sessions on one loopback link: a hub listening on a free port and a spoke connected
/// to it (multicast scouting off, as `ZenohArgs` defaults).
pub async fn loopback_pair() -> (Session, Session) {
    let (hub, spoke) = ZenohArgs::hub_and_spoke(&free_endpoint());
    let a = tokio::time::timeout(WAIT, hub.open(&DefaultEndpoints::default()))
        .await
        .expect("the hub opens within 10 s")
        .expect("the hub opens");
    let b = tokio::time::timeout(WAIT, spoke.open(&DefaultEndpoints::default()))
        .await
        .expect("the spoke opens within 10 s")
        .expect("the spoke opens");
    (a, b)
}
