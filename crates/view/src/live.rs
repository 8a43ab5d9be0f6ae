//! The live view: Foxglove's WebSocket server (the `foxglove` crate's) as a sink on a
//! context, so every channel logged there (the [`Scene`](crate::scene::Scene)'s, the wire
//! channels) is served to Foxglove at `ws://host:port`.
//!
//! The server speaks Foxglove's WebSocket protocol (subprotocols `foxglove.sdk.v1` and
//! `foxglove.sdk.v1.1`): it advertises the context's channels and sends a channel's
//! messages only to the clients subscribed to it, so a channel nobody watches costs
//! nothing. A slow client's oldest queued messages are dropped (the crate's backlog,
//! [`LiveOptions::message_backlog`]).

use std::sync::Arc;

pub use foxglove::Context;
use foxglove::{WebSocketServer, WebSocketServerHandle};

use crate::ViewError;

/// The name the server gives itself to clients.
pub const SERVER_NAME: &str = "sightline";

/// How the live view is served.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveOptions {
    /// The address to bind (an IP address or a host name).
    pub host: String,
    /// The TCP port; 0 picks a free one ([`LiveView::port`] says which).
    pub port: u16,
    /// Messages queued per client before the oldest are dropped (the crate's default, 1024,
    /// when `None`).
    pub message_backlog: Option<usize>,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".to_owned(),
            port: 8765,
            message_backlog: None,
        }
    }
}

/// A running Foxglove WebSocket server on a context. Dropping it stops the server at once
/// (its client tasks are aborted); [`LiveView::stop`] closes the connections first.
pub struct LiveView {
    handle: Option<WebSocketServerHandle>,
    host: String,
    port: u16,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView")
            .field("host", &self.host)
            .field("port", &self.port)
            .finish_non_exhaustive()
    }
}

impl LiveView {
    /// Starts the server on `ctx`, bound as `options` say. Must be called inside a Tokio
    /// runtime (the server's tasks run on it).
    pub async fn start(ctx: &Arc<Context>, options: &LiveOptions) -> Result<Self, ViewError> {
        let wanted = format!("{}:{}", options.host, options.port);
        let mut server = WebSocketServer::new()
            .name(SERVER_NAME)
            .bind(options.host.clone(), options.port)
            .context(ctx);
        if let Some(backlog) = options.message_backlog {
            server = server.message_backlog_size(backlog.max(1));
        }
        let handle = server.start().await.map_err(|e| ViewError::Server {
            address: wanted,
            message: e.to_string(),
        })?;
        Ok(Self {
            port: handle.port(),
            handle: Some(handle),
            host: options.host.clone(),
        })
    }

    /// The host the server is bound to, as asked for.
    pub fn host(&self) -> &str {
        &self.host
    }

    /// The TCP port bound (the one picked, when 0 was asked for).
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The URL a Foxglove client connects to, `ws://HOST:PORT` (the host as asked for).
    pub fn url(&self) -> String {
        let host = if self.host.contains(':') && !self.host.starts_with('[') {
            format!("[{}]", self.host)
        } else {
            self.host.clone()
        };
        format!("ws://{host}:{}", self.port)
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        self.handle.as_ref().map_or(0, |h| h.client_count())
    }

    /// Stops the server: closes every connection and waits for its tasks to end.
    pub async fn stop(mut self) {
        if let Some(handle) = self.handle.take() {
            handle.stop().wait().await;
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        if let Some(handle) = self.handle.take() {
            // Dropping the shutdown handle aborts the remaining client tasks.
            drop(handle.stop());
        }
    }
}
