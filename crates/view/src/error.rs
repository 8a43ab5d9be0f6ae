//! Errors of recording, replay and the live view.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// A file could not be created, read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The MCAP layer refused (a malformed file, a write error).
    #[error("MCAP {context}: {message}")]
    Mcap { context: String, message: String },
    /// A wire message that does not decode.
    #[error("{key}: {source}")]
    Wire {
        key: String,
        #[source]
        source: sightline_schemas::WireError,
    },
    /// The live view's server could not start.
    #[error("Foxglove WebSocket server on {address}: {message}")]
    Server { address: String, message: String },
    /// Anything else, with its context.
    #[error("{0}")]
    Other(String),
}
