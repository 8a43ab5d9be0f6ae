//! The robot model's error type: every variant carries the names and numbers a user needs to
//! fix the input.

use std::path::PathBuf;

/// An error from loading a robot description or from a kinematic query.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// A file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// The URDF is not well-formed XML or does not follow the URDF schema.
    #[error("malformed URDF {origin}: {message}")]
    MalformedUrdf { origin: String, message: String },

    /// A value in the URDF is unusable (NaN, a zero axis, a negative limit, ...).
    #[error("invalid value in {context}: {message}")]
    InvalidValue { context: String, message: String },

    /// A link name that the URDF does not have.
    #[error("unknown link `{name}`; the URDF has: {}", available.join(", "))]
    UnknownLink {
        name: String,
        available: Vec<String>,
    },

    /// A link that exists but is not part of the model built from the chain.
    #[error(
        "link `{link}` is not on the chain from `{base}` to `{tip}` (nor fixed to it); the model has: {}",
        model_links.join(", ")
    )]
    NotOnChain {
        link: String,
        base: String,
        tip: String,
        model_links: Vec<String>,
    },

    /// A base or tip link was not named and the URDF does not make the choice obvious.
    #[error("cannot choose the {role} link: {reason}; candidates: {}", candidates.join(", "))]
    AmbiguousLink {
        role: &'static str,
        reason: String,
        candidates: Vec<String>,
    },

    /// The base and tip links are not joined by a downward chain.
    #[error("no chain from `{base}` to `{tip}`: {reason}")]
    NoChain {
        base: String,
        tip: String,
        reason: String,
    },

    /// A joint type on the chain that a serial chain cannot hold.
    #[error(
        "joint `{joint}` on the chain is {kind}; only revolute, continuous, prismatic and fixed joints can be on a chain"
    )]
    UnsupportedJoint { joint: String, kind: String },

    /// A mimic joint on the chain whose leader is not a movable joint on the chain.
    #[error(
        "mimic joint `{joint}` follows `{leader}`, which is not a movable, non-mimic joint on the chain"
    )]
    MimicLeaderNotOnChain { joint: String, leader: String },

    /// The wrong number of joint values for the chain.
    #[error("expected {expected} joint values ({}), got {got}", names.join(", "))]
    WrongJointCount {
        expected: usize,
        got: usize,
        names: Vec<String>,
    },

    /// A joint value that is NaN or infinite.
    #[error("joint `{joint}` value {value} is not finite")]
    NonFinite { joint: String, value: f64 },

    /// A joint value outside the joint's position limit.
    #[error("joint `{joint}` value {value} is outside its limit [{}, {}]", limit[0], limit[1])]
    OutOfLimit {
        joint: String,
        value: f64,
        /// `[lower, upper]`.
        limit: [f64; 2],
    },

    /// An output buffer of the wrong size was passed to an allocation-free query.
    #[error("{what} buffer has {got} entries, expected {expected}")]
    BufferSize {
        what: &'static str,
        expected: usize,
        got: usize,
    },

    /// A mesh could not be found or read where the collision model needs it.
    #[error("mesh `{uri}` of link `{link}`: {reason}")]
    Mesh {
        link: String,
        uri: String,
        reason: String,
    },

    /// The robot configuration (limits, collision overrides, ignored pairs) is invalid.
    #[error("robot configuration {origin}: {message}")]
    Config { origin: String, message: String },
}

/// Something the loader could work around, worth telling the user.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadWarning {
    /// The link or joint the warning is about, if any.
    pub subject: Option<String>,
    pub message: String,
}

impl std::fmt::Display for LoadWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.subject {
            Some(subject) => write!(f, "{subject}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}
