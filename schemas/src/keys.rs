//! The key-expression layout, namespaced by a deployment prefix so that several cells can
//! share one Zenoh network. No other crate writes a key string by hand.
//!
//! ```text
//! <prefix>/camera/<camera_id>/depth      DepthFrame         (edge camera → planner)
//! <prefix>/camera/<camera_id>/markers    MarkerDetections   (edge camera → planner)
//! <prefix>/camera/<camera_id>/info       CameraInfo         (queryable on the edge camera)
//! <prefix>/robot/<robot_id>/command      JointCommand       (planner → bridge)
//! <prefix>/robot/<robot_id>/state        JointState         (bridge → everyone)
//! <prefix>/planner/<planner_id>/status   PlannerStatus      (planner → everyone)
//! <prefix>/planner/<planner_id>/map      OccupancyMap       (planner → viewers, rate-limited)
//! <prefix>/sim/world                     WorldState         (simulator → everyone)
//! <prefix>/alive/<role>/<id>             liveliness tokens
//! ```

/// Why a prefix or an id cannot be part of a key expression.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error("key prefix {prefix:?}: {reason}")]
    BadPrefix { prefix: String, reason: String },
    #[error("{kind} id {id:?}: {reason}")]
    BadId {
        kind: &'static str,
        id: String,
        reason: String,
    },
}

pub use crate::id::check_id;

/// A process's role, for liveliness tokens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    Camera,
    Planner,
    Bridge,
    Simulator,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Camera => "camera",
            Self::Planner => "planner",
            Self::Bridge => "bridge",
            Self::Simulator => "simulator",
        }
    }
}

/// Every key expression of one deployment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Default for Keys {
    fn default() -> Self {
        Self {
            prefix: Self::DEFAULT_PREFIX.to_owned(),
        }
    }
}

impl Keys {
    pub const DEFAULT_PREFIX: &'static str = "sightline";

    /// A layout under `prefix`: one or more `/`-separated chunks, each a valid id.
    pub fn new(prefix: &str) -> Result<Self, KeyError> {
        if prefix.is_empty() {
            return Err(KeyError::BadPrefix {
                prefix: prefix.into(),
                reason: "is empty".into(),
            });
        }
        for chunk in prefix.split('/') {
            check_id(chunk).map_err(|reason| KeyError::BadPrefix {
                prefix: prefix.into(),
                reason: format!("chunk {chunk:?} {reason}"),
            })?;
        }
        Ok(Self {
            prefix: prefix.into(),
        })
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    fn keyed(&self, kind: &'static str, id: &str, tail: &str) -> Result<String, KeyError> {
        check_id(id).map_err(|reason| KeyError::BadId {
            kind,
            id: id.into(),
            reason,
        })?;
        Ok(format!("{}/{kind}/{id}/{tail}", self.prefix))
    }

    pub fn camera_depth(&self, camera_id: &str) -> Result<String, KeyError> {
        self.keyed("camera", camera_id, "depth")
    }

    pub fn camera_markers(&self, camera_id: &str) -> Result<String, KeyError> {
        self.keyed("camera", camera_id, "markers")
    }

    pub fn camera_info(&self, camera_id: &str) -> Result<String, KeyError> {
        self.keyed("camera", camera_id, "info")
    }

    /// Depth frames from every camera.
    pub fn all_camera_depth(&self) -> String {
        format!("{}/camera/*/depth", self.prefix)
    }

    /// Marker detections from every camera.
    pub fn all_camera_markers(&self) -> String {
        format!("{}/camera/*/markers", self.prefix)
    }

    /// Camera info of every camera (for a query).
    pub fn all_camera_info(&self) -> String {
        format!("{}/camera/*/info", self.prefix)
    }

    pub fn robot_command(&self, robot_id: &str) -> Result<String, KeyError> {
        self.keyed("robot", robot_id, "command")
    }

    pub fn robot_state(&self, robot_id: &str) -> Result<String, KeyError> {
        self.keyed("robot", robot_id, "state")
    }

    pub fn planner_status(&self, planner_id: &str) -> Result<String, KeyError> {
        self.keyed("planner", planner_id, "status")
    }

    /// The planner's occupied voxels, for viewers and recorders.
    pub fn planner_map(&self, planner_id: &str) -> Result<String, KeyError> {
        self.keyed("planner", planner_id, "map")
    }

    /// The maps of every planner (for a subscription).
    pub fn all_planner_map(&self) -> String {
        format!("{}/planner/*/map", self.prefix)
    }

    /// Status of every planner (for a subscription).
    pub fn all_planner_status(&self) -> String {
        format!("{}/planner/*/status", self.prefix)
    }

    pub fn world_state(&self) -> String {
        format!("{}/sim/world", self.prefix)
    }

    /// The liveliness token of one process.
    pub fn alive(&self, role: Role, id: &str) -> Result<String, KeyError> {
        check_id(id).map_err(|reason| KeyError::BadId {
            kind: role.as_str(),
            id: id.into(),
            reason,
        })?;
        Ok(format!("{}/alive/{}/{id}", self.prefix, role.as_str()))
    }

    /// Liveliness tokens of every process of a role.
    pub fn all_alive(&self, role: Role) -> String {
        format!("{}/alive/{}/*", self.prefix, role.as_str())
    }

    /// The camera id in a `<prefix>/camera/<id>/<stream>` key, if the key is one.
    pub fn camera_id_of<'k>(&self, key: &'k str) -> Option<&'k str> {
        let rest = key
            .strip_prefix(self.prefix.as_str())?
            .strip_prefix("/camera/")?;
        let (id, stream) = rest.split_once('/')?;
        (check_id(id).is_ok() && !stream.contains('/')).then_some(id)
    }

    /// The id in a `<prefix>/alive/<role>/<id>` liveliness key, if the key is one.
    pub fn alive_id_of<'k>(&self, role: Role, key: &'k str) -> Option<&'k str> {
        let id = key
            .strip_prefix(self.prefix.as_str())?
            .strip_prefix("/alive/")?
            .strip_prefix(role.as_str())?
            .strip_prefix('/')?;
        check_id(id).is_ok().then_some(id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_namespaced_by_the_prefix() {
        let keys = Keys::new("cell-3/lab").unwrap();
        assert_eq!(
            keys.camera_depth("wrist").unwrap(),
            "cell-3/lab/camera/wrist/depth"
        );
        assert_eq!(
            keys.robot_command("iiwa").unwrap(),
            "cell-3/lab/robot/iiwa/command"
        );
        assert_eq!(keys.all_camera_depth(), "cell-3/lab/camera/*/depth");
        assert_eq!(
            keys.alive(Role::Bridge, "iiwa").unwrap(),
            "cell-3/lab/alive/bridge/iiwa"
        );
        assert_eq!(keys.world_state(), "cell-3/lab/sim/world");
        assert_eq!(keys.all_planner_status(), "cell-3/lab/planner/*/status");
        assert_eq!(
            keys.planner_map("planner-1").unwrap(),
            "cell-3/lab/planner/planner-1/map"
        );
        assert_eq!(keys.all_planner_map(), "cell-3/lab/planner/*/map");
        assert!(keys.planner_map("a/b").is_err());
    }

    #[test]
    fn ids_with_wildcards_or_separators_are_refused() {
        let keys = Keys::default();
        for bad in ["", "a/b", "*", "**", "cam$1", "x?y", "a#b", "é"] {
            assert!(keys.camera_depth(bad).is_err(), "{bad:?} accepted");
        }
        assert!(Keys::new("").is_err());
        assert!(Keys::new("a//b").is_err());
        assert!(Keys::new("a/*").is_err());
    }

    #[test]
    fn ids_are_parsed_back_from_keys() {
        let keys = Keys::default();
        let key = keys.camera_markers("external-1").unwrap();
        assert_eq!(keys.camera_id_of(&key), Some("external-1"));
        assert_eq!(keys.camera_id_of("other/camera/x/depth"), None);
        assert_eq!(keys.camera_id_of("sightline/camera/x/depth/extra"), None);
        let alive = keys.alive(Role::Camera, "wrist").unwrap();
        assert_eq!(keys.alive_id_of(Role::Camera, &alive), Some("wrist"));
        assert_eq!(keys.alive_id_of(Role::Planner, &alive), None);
    }
}
