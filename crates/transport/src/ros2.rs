//! rmw_zenoh's conventions, so that ROS 2 nodes on the same Zenoh network (`RMW_IMPLEMENTATION=
//! rmw_zenoh_cpp`) and Sightline's processes see each other: the data key expressions, the
//! attachment every sample carries, and the liveliness tokens that make `ros2 node list` and
//! `ros2 topic list` show Sightline's nodes and topics.
//!
//! Read from rmw_zenoh's source (`liveliness_utils.cpp`, `attachment_helpers.cpp`,
//! `type_support_common.cpp`, `qos.cpp`) for ROS 2 Jazzy 0.2.4 and later; Kilted and Rolling
//! put the same bytes on the wire for plain messages ([`Distro`] says where they differ).
//!
//! - data: `<domain>/<topic without its leading '/'>/<pkg>::msg::dds_::<Name>_/RIHS01_<hex>`;
//! - attachment (33 bytes): sequence number (i64 LE, from 1 per publisher), source timestamp
//!   (i64 LE, ns since the Unix epoch), the GID's length as a LEB128 varint (16), the GID;
//! - liveliness: `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/
//!   <namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`, every `/` inside a chunk written
//!   `%`, an empty enclave or the root namespace as `%`;
//! - GID: the XXH3-128 of the entity's liveliness key expression, low 64 bits first.
//!
//! The message types and their CDR are `sightline_wire::ros2`; this module moves them.

use std::marker::PhantomData;
use std::sync::atomic::{AtomicI64, AtomicU64, AtomicUsize, Ordering};

use sightline_wire::ros2::{CdrError, MessageType, RosMessage, cdr};

use zenoh::Session;
use zenoh::bytes::ZBytes;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;

/// The ROS 2 distribution the peers run. For the plain messages Sightline speaks all three
/// put the same bytes on the wire; Rolling's tokens may carry a trailing `/<backends>` chunk,
/// but only for buffer-aware (`rosidl::Buffer`) endpoints, which Sightline neither declares
/// nor needs to parse. rmw_zenoh's Jazzy releases before 0.2.4 used a keyed attachment
/// (`"sequence_number"`, … as strings); those are refused with a clear error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
#[derive(clap::ValueEnum)]
pub enum Distro {
    #[default]
    Jazzy,
    Kilted,
    Rolling,
}

impl std::str::FromStr for Distro {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "jazzy" => Ok(Distro::Jazzy),
            "kilted" => Ok(Distro::Kilted),
            "rolling" => Ok(Distro::Rolling),
            other => Err(format!(
                "ROS 2 distro {other:?}: expected jazzy, kilted or rolling"
            )),
        }
    }
}

/// Where a node lives on the ROS graph.
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Settings {
    /// `ROS_DOMAIN_ID`.
    pub domain: u32,
    /// The node's namespace, `/` for the root.
    pub namespace: String,
    pub distro: Distro,
}

impl Default for Ros2Settings {
    fn default() -> Self {
        Self {
            domain: 0,
            namespace: "/".into(),
            distro: Distro::Jazzy,
        }
    }
}

/// The delivery a topic asks for; everything else is rmw_zenoh's default (volatile, keep
/// last, no deadline, lifespan or lease).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub reliable: bool,
    pub depth: u32,
}

impl Qos {
    /// `rclcpp::SensorDataQoS`: best effort, keep last 5.
    pub const SENSOR_DATA: Qos = Qos {
        reliable: false,
        depth: 5,
    };
    /// `rclcpp::QoS(10)`: reliable, keep last 10 (the default of most topics).
    pub const DEFAULT: Qos = Qos {
        reliable: true,
        depth: 10,
    };

    /// The token's QoS chunk: `<reliability>:<durability>:<history>,<depth>:<deadline>:
    /// <lifespan>:<liveliness>`, each component empty when it is rmw_zenoh's default
    /// (reliable, volatile, keep last, depth 42, infinite durations, automatic).
    pub fn to_keyexpr(self) -> String {
        // rmw_qos_reliability_policy_e: BEST_EFFORT = 2.
        let reliability = if self.reliable { "" } else { "2" };
        let depth = if self.depth == 42 {
            String::new()
        } else {
            self.depth.to_string()
        };
        format!("{reliability}::,{depth}:,:,:,,")
    }
}

/// Every `/` of a name written `%`, as rmw_zenoh mangles token chunks.
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// A topic name made absolute in `namespace` (`camera/depth` in `/arm` is `/arm/camera/depth`).
pub fn fully_qualified(namespace: &str, topic: &str) -> Result<String, Ros2Error> {
    let bad = |why: &str| Ros2Error::TopicName {
        topic: topic.to_owned(),
        why: why.to_owned(),
    };
    if topic.is_empty() {
        return Err(bad("empty"));
    }
    if topic.starts_with('~') {
        return Err(bad(
            "private (~) names are not supported; give the full name",
        ));
    }
    let name = if topic.starts_with('/') {
        topic.to_owned()
    } else if namespace == "/" || namespace.is_empty() {
        format!("/{topic}")
    } else {
        format!("/{}/{topic}", namespace.trim_matches('/'))
    };
    let valid = name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/');
    if !valid || name.contains("//") || name.ends_with('/') {
        return Err(bad(
            "only letters, digits, '_' and single '/' between tokens",
        ));
    }
    Ok(name)
}

/// The data key expression of a topic: `<domain>/<topic>/<dds type>/<hash>`.
pub fn topic_key(domain: u32, fully_qualified_topic: &str, ty: MessageType) -> String {
    let topic = fully_qualified_topic.trim_start_matches('/');
    format!("{domain}/{topic}/{}/{}", ty.dds_name(), ty.hash())
}

/// The data key expression of a topic whatever its type (`<domain>/<topic>/*/*`), for tools
/// that learn the type from each sample's key.
pub fn topic_key_any_type(domain: u32, fully_qualified_topic: &str) -> String {
    let topic = fully_qualified_topic.trim_start_matches('/');
    format!("{domain}/{topic}/*/*")
}

/// The DDS type name and hash of a data key expression (its last two chunks).
pub fn type_of_key(key: &str) -> Option<(&str, &str)> {
    let (rest, hash) = key.rsplit_once('/')?;
    let (_, dds) = rest.rsplit_once('/')?;
    Some((dds, hash))
}

/// The message type a data key expression names, when Sightline speaks it (its DDS name and
/// its hash must both match).
pub fn message_type_of_key(key: &str) -> Option<MessageType> {
    let (dds, hash) = type_of_key(key)?;
    MessageType::ALL
        .into_iter()
        .find(|t| t.dds_name() == dds && t.hash() == hash)
}

/// The GID rmw_zenoh derives from a liveliness key expression.
pub fn gid_of(liveliness_key: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(liveliness_key.as_bytes()).to_le_bytes()
}

/// What rides with every sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    pub sequence_number: i64,
    /// ns since the Unix epoch, at publication.
    pub source_timestamp_ns: i64,
    pub source_gid: [u8; 16],
}

/// Why an attachment is not rmw_zenoh's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AttachmentError {
    #[error("the sample has no attachment (rmw_zenoh drops such samples)")]
    Missing,
    #[error(
        "attachment of {0} bytes is not rmw_zenoh's 33 (i64 sequence, i64 timestamp, 16-byte GID); \
         a keyed attachment is rmw_zenoh before 0.2.4"
    )]
    Layout(usize),
}

impl Attachment {
    pub const LEN: usize = 33;

    pub fn encode(&self) -> [u8; Self::LEN] {
        let mut out = [0u8; Self::LEN];
        out[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        out[16] = 16;
        out[17..].copy_from_slice(&self.source_gid);
        out
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, AttachmentError> {
        if bytes.len() != Self::LEN || bytes[16] != 16 {
            return Err(AttachmentError::Layout(bytes.len()));
        }
        let i64_at = |i: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[i..i + 8]);
            i64::from_le_bytes(b)
        };
        let mut source_gid = [0u8; 16];
        source_gid.copy_from_slice(&bytes[17..]);
        Ok(Self {
            sequence_number: i64_at(0),
            source_timestamp_ns: i64_at(8),
            source_gid,
        })
    }

    /// The attachment of a received sample.
    pub fn of(sample: &Sample) -> Result<Self, AttachmentError> {
        let bytes = sample.attachment().ok_or(AttachmentError::Missing)?;
        Self::decode(&bytes.to_bytes())
    }
}

/// What went wrong on the ROS 2 side.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("ROS 2 topic {topic:?}: {why}")]
    TopicName { topic: String, why: String },
    #[error("ROS 2 node name {0:?}: only letters, digits and '_', not starting with a digit")]
    NodeName(String),
    #[error("declaring {what} on {key}: {reason}")]
    Declare {
        what: &'static str,
        key: String,
        reason: String,
    },
    #[error("publishing on {key}: {reason}")]
    Put { key: String, reason: String },
}

/// Why a received sample was dropped.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    #[error("{key}: {source}")]
    Attachment {
        key: String,
        #[source]
        source: AttachmentError,
    },
    #[error("{key}: not a {ty}: {source}")]
    Payload {
        key: String,
        ty: &'static str,
        #[source]
        source: CdrError,
    },
}

/// Which rule a dropped sample broke, for counters by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleErrorKind {
    /// No attachment at all (rmw_zenoh drops such samples).
    MissingAttachment,
    /// An attachment that is not rmw_zenoh's 33 bytes.
    BadAttachment,
    /// A payload that is not the topic type's CDR.
    BadCdr,
}

impl SampleError {
    pub fn kind(&self) -> SampleErrorKind {
        match self {
            SampleError::Attachment {
                source: AttachmentError::Missing,
                ..
            } => SampleErrorKind::MissingAttachment,
            SampleError::Attachment { .. } => SampleErrorKind::BadAttachment,
            SampleError::Payload { .. } => SampleErrorKind::BadCdr,
        }
    }
}

/// A received message and what rode with it.
#[derive(Debug, Clone)]
pub struct Received<T> {
    pub message: T,
    pub attachment: Attachment,
    /// When it arrived, ns since the Unix epoch.
    pub received_ns: i64,
}

/// Checks a sample's attachment and decodes its payload, as rmw_zenoh does (a sample without
/// an attachment is dropped).
pub fn receive<T: RosMessage>(sample: &Sample) -> Result<Received<T>, SampleError> {
    let key = || sample.key_expr().as_str().to_owned();
    let attachment =
        Attachment::of(sample).map_err(|source| SampleError::Attachment { key: key(), source })?;
    let payload = sample.payload().to_bytes();
    let message = cdr::decode::<T>(&payload).map_err(|source| SampleError::Payload {
        key: key(),
        ty: T::TYPE.name(),
        source,
    })?;
    Ok(Received {
        message,
        attachment,
        received_ns: crate::now_ns(),
    })
}

/// Entity ids: one counter per process, as rmw_zenoh keeps one per context.
static NEXT_ENTITY: AtomicU64 = AtomicU64::new(0);

/// A ROS 2 node on the graph: its liveliness token, and the publishers and subscriptions it
/// declares.
pub struct Ros2Node {
    session: Session,
    settings: Ros2Settings,
    name: String,
    id: u64,
    zid: String,
    _token: LivelinessToken,
}

impl std::fmt::Debug for Ros2Node {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Node")
            .field("name", &self.name)
            .field("settings", &self.settings)
            .field("id", &self.id)
            .finish()
    }
}

impl Ros2Node {
    /// Declares the node `name` in `settings.namespace` on `settings.domain`.
    pub async fn new(
        session: &Session,
        settings: &Ros2Settings,
        name: &str,
    ) -> Result<Self, Ros2Error> {
        let valid = !name.is_empty()
            && !name.starts_with(|c: char| c.is_ascii_digit())
            && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !valid {
            return Err(Ros2Error::NodeName(name.to_owned()));
        }
        // The namespace must itself be a valid absolute name (or the root).
        if settings.namespace != "/" {
            fully_qualified("/", &settings.namespace)?;
        }
        let id = NEXT_ENTITY.fetch_add(1, Ordering::Relaxed);
        let zid = session.zid().to_string();
        let key = format!(
            "@ros2_lv/{}/{zid}/{id}/{id}/NN/%/{}/{}",
            settings.domain,
            namespace_chunk(&settings.namespace),
            mangle(name)
        );
        let token = declare_token(session, &key).await?;
        Ok(Self {
            session: session.clone(),
            settings: settings.clone(),
            name: name.to_owned(),
            id,
            zid,
            _token: token,
        })
    }

    pub fn settings(&self) -> &Ros2Settings {
        &self.settings
    }

    /// The fully-qualified name of `topic` in this node's namespace.
    pub fn resolve(&self, topic: &str) -> Result<String, Ros2Error> {
        fully_qualified(&self.settings.namespace, topic)
    }

    fn entity_token(&self, kind: &str, topic: &str, ty: MessageType, qos: Qos) -> String {
        let entity = NEXT_ENTITY.fetch_add(1, Ordering::Relaxed);
        format!(
            "@ros2_lv/{}/{}/{}/{entity}/{kind}/%/{}/{}/{}/{}/{}/{}",
            self.settings.domain,
            self.zid,
            self.id,
            namespace_chunk(&self.settings.namespace),
            mangle(&self.name),
            mangle(topic),
            ty.dds_name(),
            ty.hash(),
            qos.to_keyexpr()
        )
    }

    /// A publisher of `T` on `topic` (relative names resolve in the node's namespace).
    pub async fn publisher<T: RosMessage>(
        &self,
        topic: &str,
        qos: Qos,
    ) -> Result<Ros2Publisher<T>, Ros2Error> {
        let ty = T::TYPE;
        let topic = self.resolve(topic)?;
        let key = topic_key(self.settings.domain, &topic, ty);
        let token_key = self.entity_token("MP", &topic, ty, qos);
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .priority(if qos.reliable {
                Priority::DataHigh
            } else {
                Priority::Data
            })
            .await
            .map_err(|e| Ros2Error::Declare {
                what: "a ROS 2 publisher",
                key: key.clone(),
                reason: e.to_string(),
            })?;
        let token = declare_token(&self.session, &token_key).await?;
        Ok(Ros2Publisher {
            publisher,
            key,
            topic,
            gid: gid_of(&token_key),
            sequence: AtomicI64::new(1),
            last_len: AtomicUsize::new(64),
            _token: token,
            _type: PhantomData,
        })
    }

    /// A subscription to `T` on `topic`; `callback` gets each sample, decoded and checked
    /// by [`receive`] (a dropped sample as its [`SampleError`], for the caller to count and
    /// log).
    pub async fn subscriber<T, F>(
        &self,
        topic: &str,
        qos: Qos,
        callback: F,
    ) -> Result<Ros2Subscriber, Ros2Error>
    where
        T: RosMessage,
        F: Fn(Result<Received<T>, SampleError>) + Send + Sync + 'static,
    {
        self.raw_subscriber(topic, T::TYPE, qos, move |sample| {
            callback(receive::<T>(&sample))
        })
        .await
    }

    /// A subscription to `ty` on `topic` that hands over each sample as it came.
    pub async fn raw_subscriber<F>(
        &self,
        topic: &str,
        ty: MessageType,
        qos: Qos,
        callback: F,
    ) -> Result<Ros2Subscriber, Ros2Error>
    where
        F: Fn(Sample) + Send + Sync + 'static,
    {
        let topic = self.resolve(topic)?;
        let key = topic_key(self.settings.domain, &topic, ty);
        let token_key = self.entity_token("MS", &topic, ty, qos);
        let subscriber = self
            .session
            .declare_subscriber(key.clone())
            .callback(callback)
            .await
            .map_err(|e| Ros2Error::Declare {
                what: "a ROS 2 subscription",
                key: key.clone(),
                reason: e.to_string(),
            })?;
        let token = declare_token(&self.session, &token_key).await?;
        Ok(Ros2Subscriber {
            _subscriber: subscriber,
            key,
            topic,
            _token: token,
        })
    }
}

fn namespace_chunk(namespace: &str) -> String {
    if namespace == "/" || namespace.is_empty() {
        "%".into()
    } else {
        mangle(namespace)
    }
}

async fn declare_token(session: &Session, key: &str) -> Result<LivelinessToken, Ros2Error> {
    session
        .liveliness()
        .declare_token(key.to_owned())
        .await
        .map_err(|e| Ros2Error::Declare {
            what: "a liveliness token",
            key: key.to_owned(),
            reason: e.to_string(),
        })
}

/// A publisher of `T` that attaches rmw_zenoh's attachment to every sample.
pub struct Ros2Publisher<T> {
    publisher: Publisher<'static>,
    key: String,
    topic: String,
    gid: [u8; 16],
    sequence: AtomicI64,
    /// The last payload's size: the next one's allocation, so a large message (an image)
    /// is encoded without regrowing.
    last_len: AtomicUsize,
    _token: LivelinessToken,
    _type: PhantomData<fn(&T)>,
}

impl<T: RosMessage> Ros2Publisher<T> {
    /// Publishes one message.
    pub async fn publish(&self, message: &T) -> Result<(), Ros2Error> {
        // The payload moves into Zenoh, so each is its own allocation; a reused buffer would
        // only add a copy.
        let mut payload = Vec::with_capacity(self.last_len.load(Ordering::Relaxed));
        cdr::encode_into(message, &mut payload);
        self.last_len.store(payload.len(), Ordering::Relaxed);
        self.put(payload).await
    }

    /// The data key expression.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The fully-qualified topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    pub fn gid(&self) -> [u8; 16] {
        self.gid
    }

    /// Publishes one CDR payload (with its encapsulation header) as it is: for tools and for
    /// tests that must put malformed payloads on the wire.
    pub async fn put(&self, payload: impl Into<ZBytes>) -> Result<(), Ros2Error> {
        let attachment = Attachment {
            sequence_number: self.sequence.fetch_add(1, Ordering::Relaxed),
            source_timestamp_ns: crate::now_ns(),
            source_gid: self.gid,
        };
        self.publisher
            .put(payload)
            .attachment(attachment.encode().to_vec())
            .await
            .map_err(|e| Ros2Error::Put {
                key: self.key.clone(),
                reason: e.to_string(),
            })
    }
}

/// A subscription; dropping it undeclares it and its token.
pub struct Ros2Subscriber {
    _subscriber: Subscriber<()>,
    key: String,
    topic: String,
    _token: LivelinessToken,
}

impl Ros2Subscriber {
    pub fn key(&self) -> &str {
        &self.key
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }
}

/// An entity read back from a liveliness token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GraphEntity {
    pub domain: u32,
    pub kind: String,
    pub namespace: String,
    pub node: String,
    /// Topic, DDS type and hash, for publishers and subscriptions.
    pub topic: Option<(String, String, String)>,
}

/// Parses a liveliness token (`None` when it is not rmw_zenoh's).
pub fn parse_token(key: &str) -> Option<GraphEntity> {
    let parts: Vec<&str> = key.split('/').collect();
    if parts.len() < 9 || parts[0] != "@ros2_lv" {
        return None;
    }
    let demangle = |s: &str| s.replace('%', "/");
    let namespace = if parts[7] == "%" {
        "/".to_owned()
    } else {
        demangle(parts[7])
    };
    let topic = if parts.len() >= 13 {
        Some((
            demangle(parts[9]),
            parts[10].to_owned(),
            parts[11].to_owned(),
        ))
    } else {
        None
    };
    Some(GraphEntity {
        domain: parts[1].parse().ok()?,
        kind: parts[5].to_owned(),
        namespace,
        node: demangle(parts[8]),
        topic,
    })
}

/// Every entity on `domain`'s graph now (a liveliness query, waiting at most `timeout`).
pub async fn graph(
    session: &Session,
    domain: u32,
    timeout: std::time::Duration,
) -> Result<Vec<GraphEntity>, Ros2Error> {
    let key = format!("@ros2_lv/{domain}/**");
    let replies = session
        .liveliness()
        .get(key.clone())
        .timeout(timeout)
        .await
        .map_err(|e| Ros2Error::Declare {
            what: "a liveliness query",
            key,
            reason: e.to_string(),
        })?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result()
            && let Some(entity) = parse_token(sample.key_expr().as_str())
        {
            out.push(entity);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_rmw_zenohs_design_examples() {
        // The layout of rmw_zenoh's docs/design.md examples (there for std_msgs/String).
        let ty = MessageType::JointState;
        assert_eq!(
            topic_key(0, "/joint_states", ty),
            format!(
                "0/joint_states/sensor_msgs::msg::dds_::JointState_/{}",
                ty.hash()
            )
        );
        assert_eq!(
            topic_key(3, "/robot1/joint_states", ty),
            format!(
                "3/robot1/joint_states/sensor_msgs::msg::dds_::JointState_/{}",
                ty.hash()
            )
        );
        assert_eq!(message_type_of_key(&topic_key(3, "/a/b", ty)), Some(ty));
        assert_eq!(
            message_type_of_key("0/a/sensor_msgs::msg::dds_::JointState_/RIHS01_00"),
            None
        );
        assert_eq!(
            Qos {
                reliable: true,
                depth: 7
            }
            .to_keyexpr(),
            "::,7:,:,:,,"
        );
        assert_eq!(Qos::SENSOR_DATA.to_keyexpr(), "2::,5:,:,:,,");
        let token = "@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,";
        let entity = parse_token(token).unwrap();
        assert_eq!(entity.kind, "MP");
        assert_eq!(entity.node, "talker");
        assert_eq!(entity.namespace, "/");
        assert_eq!(entity.topic.unwrap().0, "/chatter");
        assert_eq!(
            type_of_key(&topic_key(0, "/a/b", ty)),
            Some(("sensor_msgs::msg::dds_::JointState_", ty.hash()))
        );
    }

    #[test]
    fn names_resolve_in_the_namespace_and_bad_ones_are_refused() {
        assert_eq!(
            fully_qualified("/", "joint_states").unwrap(),
            "/joint_states"
        );
        assert_eq!(
            fully_qualified("/arm", "joint_states").unwrap(),
            "/arm/joint_states"
        );
        assert_eq!(fully_qualified("/arm", "/x/y").unwrap(), "/x/y");
        for bad in ["", "~/x", "a//b", "a/", "a b", "a*"] {
            assert!(fully_qualified("/", bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn the_attachment_is_33_bytes_and_reads_back() {
        let a = Attachment {
            sequence_number: 1,
            source_timestamp_ns: 1_734_567_890_123_456_789,
            source_gid: gid_of("@ros2_lv/0/x/0/1/MP/%/%/n/%t/T/H/::,10:,:,:,,"),
        };
        let bytes = a.encode();
        assert_eq!(bytes[..8], [1, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(bytes[16], 0x10);
        assert_eq!(Attachment::decode(&bytes).unwrap(), a);
        assert_eq!(
            Attachment::decode(&bytes[..32]),
            Err(AttachmentError::Layout(32))
        );
        let mut keyed = bytes.to_vec();
        keyed.extend_from_slice(b"sequence_number");
        assert!(Attachment::decode(&keyed).is_err());
    }
}
