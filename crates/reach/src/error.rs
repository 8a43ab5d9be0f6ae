//! The crate's error type.

use std::path::{Path, PathBuf};

/// Everything that can go wrong reading, writing, building or checking a map.
#[derive(Debug, thiserror::Error)]
pub enum ReachError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("not a Sightline reachability map (bad magic number)")]
    NotAMap,
    #[error(
        "reachability map format version {found} is not supported (this build reads version {supported})"
    )]
    UnsupportedVersion { found: u32, supported: u32 },
    #[error(
        "truncated reachability map: the {what} needs {needed} bytes at offset {offset}, {available} remain"
    )]
    Truncated {
        what: &'static str,
        offset: usize,
        needed: usize,
        available: usize,
    },
    #[error("corrupt reachability map: checksum {stored:016x} stored, {computed:016x} computed")]
    ChecksumMismatch { stored: u64, computed: u64 },
    #[error("corrupt reachability map: {reason}")]
    Corrupt { reason: String },
    #[error("the reachability map was built for robot `{map_robot}`, not `{expected_robot}`")]
    WrongRobot {
        map_robot: String,
        expected_robot: String,
    },
    #[error(
        "the reachability map was built for another chain of robot `{robot}`: the map's is {map_chain}, this model's is {expected_chain} (rebuild the map for this URDF, base and tip)"
    )]
    WrongChain {
        robot: String,
        map_chain: String,
        expected_chain: String,
    },
    #[error("{path}: {source}")]
    InFile {
        path: PathBuf,
        #[source]
        source: Box<ReachError>,
    },
    #[error("invalid reachability configuration: {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error(transparent)]
    Ik(#[from] sightline_ik::IkError),
    #[error(transparent)]
    Robot(#[from] sightline_robot::RobotError),
    #[error("writing the PNG: {0}")]
    Png(String),
}

impl ReachError {
    /// The error, naming the file it came from.
    pub fn in_file(self, path: &Path) -> Self {
        match self {
            e @ (ReachError::Io { .. } | ReachError::InFile { .. }) => e,
            e => ReachError::InFile {
                path: path.to_owned(),
                source: Box::new(e),
            },
        }
    }

    /// The error beneath any file context.
    pub fn root(&self) -> &ReachError {
        match self {
            ReachError::InFile { source, .. } => source.root(),
            e => e,
        }
    }
}
