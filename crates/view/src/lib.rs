//! What a person sees of Sightline, and what is kept of a run.
//!
//! - [`wire_channels`]: every wire message as an MCAP/Foxglove channel named by its Zenoh key,
//!   message encoding `flatbuffer`, its binary schema (`.bfbs`) as the channel's schema.
//! - [`scene`]: the channels for people, in Foxglove's well-known schemas: depth images
//!   (`RawImage`), the arm's links and the camera (`FrameTransforms`), the scene
//!   (`SceneUpdate`: the map's occupied voxels, the view cone, the target, the camera goal, the
//!   people of a simulated run) and the objective terms as plottable numbers.
//! - [`record`]: an MCAP file of both (indexed, with a summary); [`replay`]: reading one back.
//! - [`live`]: the same channels over Foxglove's WebSocket protocol.
//!
//! Every channel lives on one `foxglove::Context`; a recording and a live view are sinks on it.

pub mod error;
pub mod live;
pub mod record;
pub mod replay;
pub mod scene;
pub mod wire_channels;

pub use error::ViewError;
