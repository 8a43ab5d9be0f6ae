//! Sightline's wire traffic as Foxglove channels: one raw channel per Zenoh key (the topic is
//! the key exactly, e.g. `sightline/camera/wrist/depth`), message encoding `flatbuffer`, the
//! message type's binary schema (`.bfbs`, [`sightline_schemas::bfbs`]) as the channel's
//! schema, named by the root table's full name (`sightline.wire.DepthFrame`), schema encoding
//! `flatbuffer`. The bytes are logged as they came: an MCAP reader gets the publisher's
//! FlatBuffers unchanged.
//!
//! The message type is told by the buffer's file identifier (bytes 4..8). A payload that is
//! no Sightline message is counted and not logged; with verification on (the default) a
//! payload that claims a Sightline type but does not verify and validate
//! ([`AnyMessage::decode`]) is counted, not logged, and returned as an error, so that every
//! message of a recording decodes.

use std::collections::HashMap;
use std::sync::Arc;

use foxglove::{Context, PartialMetadata, RawChannel, Schema};
use sightline_schemas::AnyMessage;
use sightline_schemas::bfbs::{self, WireSchema};

use crate::ViewError;

/// The message encoding of every wire channel.
pub const MESSAGE_ENCODING: &str = "flatbuffer";
/// The schema encoding of every wire channel (the schema's data is a `.bfbs`).
pub const SCHEMA_ENCODING: &str = "flatbuffer";

/// What the wire channels logged and turned away.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WireStats {
    /// Messages logged.
    pub messages: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Payloads with no Sightline file identifier (not logged).
    pub not_sightline: u64,
    /// Payloads with a Sightline identifier that did not verify (not logged).
    pub invalid: u64,
    /// The last payload turned away and why (`key: reason`).
    pub last_rejected: Option<String>,
}

/// One logged channel's counts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireChannelStats {
    pub topic: String,
    pub schema_name: &'static str,
    pub messages: u64,
    pub bytes: u64,
}

struct Entry {
    channel: Arc<RawChannel>,
    schema: WireSchema,
    messages: u64,
    bytes: u64,
}

/// The wire channels of one [`Context`], made as keys are first seen.
pub struct WireChannels {
    ctx: Arc<Context>,
    verify: bool,
    /// By key, then by file identifier (a key carries one type in Sightline; should one
    /// carry two, each gets its own channel on the same topic, as MCAP allows).
    channels: HashMap<String, Vec<Entry>>,
    stats: WireStats,
}

impl std::fmt::Debug for WireChannels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WireChannels")
            .field("verify", &self.verify)
            .field("keys", &self.channels.len())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl WireChannels {
    /// Wire channels on `ctx`, verifying every payload before it is logged.
    pub fn new(ctx: &Arc<Context>) -> Self {
        Self {
            ctx: ctx.clone(),
            verify: true,
            channels: HashMap::new(),
            stats: WireStats::default(),
        }
    }

    /// Whether a payload is verified and validated before it is logged (on by default). Off,
    /// only its file identifier is read.
    pub fn with_verification(mut self, verify: bool) -> Self {
        self.verify = verify;
        self
    }

    /// Logs `payload`, received on `key`, at `log_time_ns` (ns since the Unix epoch).
    ///
    /// `Ok` when it was logged, or counted as no Sightline message ([`WireStats::not_sightline`]).
    /// `Err(ViewError::Wire)` when it claims a Sightline type and does not verify (counted in
    /// [`WireStats::invalid`], not logged).
    pub fn log(&mut self, key: &str, payload: &[u8], log_time_ns: u64) -> Result<(), ViewError> {
        self.log_checked(key, payload, log_time_ns, self.verify)
    }

    /// [`log`](Self::log) for a payload the caller has already decoded (with
    /// [`AnyMessage::decode`]): only its file identifier is read.
    pub fn log_decoded(
        &mut self,
        key: &str,
        payload: &[u8],
        log_time_ns: u64,
    ) -> Result<(), ViewError> {
        self.log_checked(key, payload, log_time_ns, false)
    }

    /// Counts a payload that the caller found not to verify (not logged).
    pub fn count_invalid(&mut self, key: &str, error: &ViewError) {
        self.stats.invalid += 1;
        self.stats.last_rejected = Some(format!("{key}: {error}"));
    }

    fn log_checked(
        &mut self,
        key: &str,
        payload: &[u8],
        log_time_ns: u64,
        verify: bool,
    ) -> Result<(), ViewError> {
        let Some(schema) = bfbs::schema_for_buffer(payload) else {
            self.stats.not_sightline += 1;
            self.stats.last_rejected = Some(format!(
                "{key}: {} bytes with no Sightline file identifier",
                payload.len()
            ));
            return Ok(());
        };
        if verify && let Err(source) = AnyMessage::decode(payload) {
            self.stats.invalid += 1;
            self.stats.last_rejected = Some(format!("{key}: {source}"));
            return Err(ViewError::Wire {
                key: key.to_owned(),
                source,
            });
        }
        let entry = self.entry(key, schema)?;
        entry
            .channel
            .log_with_meta(payload, PartialMetadata::with_log_time(log_time_ns));
        entry.messages += 1;
        entry.bytes += payload.len() as u64;
        self.stats.messages += 1;
        self.stats.bytes += payload.len() as u64;
        Ok(())
    }

    fn entry(&mut self, key: &str, schema: WireSchema) -> Result<&mut Entry, ViewError> {
        let entries = self.channels.entry(key.to_owned()).or_default();
        let index = match entries
            .iter()
            .position(|e| e.schema.identifier == schema.identifier)
        {
            Some(index) => index,
            None => {
                entries.push(Entry {
                    channel: channel(&self.ctx, key, &schema)?,
                    schema,
                    messages: 0,
                    bytes: 0,
                });
                entries.len() - 1
            }
        };
        Ok(&mut entries[index])
    }

    /// What was logged and turned away so far.
    pub fn stats(&self) -> &WireStats {
        &self.stats
    }

    /// Each channel's counts, by topic.
    pub fn channel_stats(&self) -> Vec<WireChannelStats> {
        let mut out: Vec<WireChannelStats> = self
            .channels
            .iter()
            .flat_map(|(topic, entries)| {
                entries.iter().map(move |e| WireChannelStats {
                    topic: topic.clone(),
                    schema_name: e.schema.name,
                    messages: e.messages,
                    bytes: e.bytes,
                })
            })
            .collect();
        out.sort_by(|a, b| (&a.topic, a.schema_name).cmp(&(&b.topic, b.schema_name)));
        out
    }
}

/// The raw channel for `key` carrying `schema`'s type.
fn channel(
    ctx: &Arc<Context>,
    key: &str,
    schema: &WireSchema,
) -> Result<Arc<RawChannel>, ViewError> {
    ctx.channel_builder(key)
        .message_encoding(MESSAGE_ENCODING)
        .schema(Schema::new(schema.name, SCHEMA_ENCODING, schema.bfbs))
        .build_raw()
        .map_err(|e| ViewError::Other(format!("the channel for {key}: {e}")))
}

#[cfg(test)]
mod tests {
    use sightline_schemas::{Header, JointCommand, WireMessage};

    use super::*;

    fn command(seq: u64) -> Vec<u8> {
        JointCommand {
            header: Header::new(1_000 + seq as i64, seq, "iiwa_link_0"),
            planner_id: "p".into(),
            joint_names: vec!["a".into()],
            positions: vec![0.5],
            velocities: vec![0.0],
            valid_until_ns: 2_000,
            step: seq,
            newest_frame_stamp_ns: 0,
        }
        .encode()
    }

    #[test]
    fn sightline_messages_are_logged_and_the_rest_counted() {
        let ctx = Context::new();
        let mut wire = WireChannels::new(&ctx);
        wire.log("sightline/robot/iiwa/command", &command(0), 1)
            .unwrap();
        wire.log("sightline/robot/iiwa/command", &command(1), 2)
            .unwrap();
        wire.log("sightline/other", b"not a flatbuffer", 3).unwrap();
        wire.log("sightline/short", b"ab", 3).unwrap();
        let mut broken = command(2);
        broken.truncate(broken.len() - 8);
        let error = wire
            .log("sightline/robot/iiwa/command", &broken, 4)
            .unwrap_err();
        assert!(
            error.to_string().contains("sightline/robot/iiwa/command"),
            "{error}"
        );
        let stats = wire.stats();
        assert_eq!(stats.messages, 2);
        assert_eq!(stats.not_sightline, 2);
        assert_eq!(stats.invalid, 1);
        let channels = wire.channel_stats();
        assert_eq!(channels.len(), 1);
        assert_eq!(channels[0].topic, "sightline/robot/iiwa/command");
        assert_eq!(channels[0].schema_name, "sightline.wire.JointCommand");
        assert_eq!(channels[0].messages, 2);
        let channel = ctx
            .get_channel_by_topic("sightline/robot/iiwa/command")
            .unwrap();
        assert_eq!(channel.message_encoding(), "flatbuffer");
        let schema = channel.schema().unwrap();
        assert_eq!(schema.name, "sightline.wire.JointCommand");
        assert_eq!(schema.encoding, "flatbuffer");
        assert_eq!(&schema.data[..], bfbs::JOINT_COMMAND.bfbs);
    }

    #[test]
    fn without_verification_a_broken_buffer_with_a_known_identifier_is_logged() {
        let ctx = Context::new();
        let mut wire = WireChannels::new(&ctx).with_verification(false);
        let mut broken = command(0);
        broken.truncate(broken.len() - 8);
        wire.log("k", &broken, 1).unwrap();
        assert_eq!(wire.stats().messages, 1);
        assert_eq!(JointCommand::IDENTIFIER, "SLJC");
    }
}
