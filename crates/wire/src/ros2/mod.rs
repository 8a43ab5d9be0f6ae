//! ROS 2's wire: the messages Sightline reads and writes ([`msg`]), their CDR encoding
//! ([`cdr`]), and their type descriptions, RIHS01 hashes and DDS names ([`types`]). How they
//! travel on Zenoh under rmw_zenoh's conventions (key expressions, attachments, liveliness
//! tokens) is `sightline_transport::ros2`; the conversions to Sightline's own types are
//! [`depth`] (feature `fb`), [`joints`] and [`camera`](depth).

pub mod cdr;
pub mod joints;
pub mod msg;
pub mod types;

#[cfg(feature = "fb")]
pub mod depth;

pub use cdr::{CdrError, decode, encode, encode_into};
pub use types::{JsonError, MessageType, RosMessage, TypeVisitor, UnknownType};
