//! The one error type of the wire crate.

/// Why a buffer was refused. Every variant names the message type it was decoded as.
#[derive(Debug, thiserror::Error)]
pub enum WireError {
    /// The buffer's file identifier is not the one of the expected message.
    #[error("{message}: not a {message} buffer (file identifier {found:?}, expected {expected:?})")]
    WrongIdentifier {
        message: &'static str,
        expected: &'static str,
        found: String,
    },
    /// The buffer is larger than this message type may ever be.
    #[error("{message}: buffer of {len} bytes exceeds the limit of {limit} bytes")]
    TooLarge {
        message: &'static str,
        len: usize,
        limit: usize,
    },
    /// The FlatBuffers verifier refused the buffer (truncated, out-of-bounds offsets, ...).
    #[error("{message}: buffer failed verification: {source}")]
    Verify {
        message: &'static str,
        #[source]
        source: flatbuffers::InvalidFlatbuffer,
    },
    /// The buffer is well-formed but its content is not acceptable.
    #[error("{message}: field `{field}` {reason}")]
    Invalid {
        message: &'static str,
        field: String,
        reason: String,
    },
}

impl WireError {
    /// The message type the buffer was decoded as.
    pub fn message_type(&self) -> &'static str {
        match self {
            Self::WrongIdentifier { message, .. }
            | Self::TooLarge { message, .. }
            | Self::Verify { message, .. }
            | Self::Invalid { message, .. } => message,
        }
    }
}
