//! The wire contract of Sightline.
//!
//! - `fbs/*.fbs` are the source of truth; `src/generated/` is what `flatc` 25.12.19 makes of
//!   them (committed; `generate.sh --check` fails on drift).
//! - [`messages`] holds the typed values every other crate uses. Decoding verifies the
//!   buffer with bounded verifier options, then validates it (finite numbers, consistent
//!   lengths, unit quaternions, known enum values) and returns a [`WireError`] that names
//!   the message type and the field.
//! - [`bfbs`] embeds the binary schemas (`bfbs/*.bfbs`, also made by `generate.sh`) that a
//!   recording names for each message type.
//! - [`keys`] is the key-expression layout under a deployment prefix. No other crate writes
//!   a key string by hand.
//!
//! This is the only crate that touches FlatBuffers.

mod error;
mod fb;
mod id;

pub mod bfbs;
pub mod golden;
pub mod keys;
pub mod messages;
mod types;
mod validate;

pub use error::WireError;
pub use keys::{KeyError, Keys};
pub use messages::{
    AnyMessage, BridgeMode, CameraInfo, CameraMount, DepthCodec, DepthFrame, IkOutcome,
    JointCommand, JointState, Marker, MarkerDetections, MarkerFamily, MountKind, ObjectiveTerms,
    Obstacle, OccupancyMap, PlannerStatus, ShapeKind, StageTimings, Voxel, WireMessage, WorldState,
};
pub use types::{Header, Intrinsics};
