//! Zenoh session set-up shared by every Sightline process.
//!
//! Every binary takes the Zenoh ecosystem's usual flags through [`ZenohArgs`]:
//! `-m/--mode`, `-e/--connect`, `-l/--listen`, `-c/--config` (a Zenoh JSON5 file), plus
//! `--multicast` to turn multicast scouting back on. Sightline's own settings come from a
//! separate `--settings` TOML file in each service.
//!
//! Multicast scouting is off unless asked for: deployments name their endpoints, tests bind
//! their own ports, and multicast is unreliable in containers.

use std::time::{SystemTime, UNIX_EPOCH};

use zenoh::Session;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};

pub use zenoh;

pub mod process;
pub mod ros2;

/// The Zenoh mode of a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Peer,
    Client,
    Router,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Self::Peer => "peer",
            Self::Client => "client",
            Self::Router => "router",
        }
    }
}

/// The Zenoh flags every Sightline binary takes.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Zenoh mode [default: peer].
    #[arg(short = 'm', long = "mode", value_enum)]
    pub mode: Option<Mode>,
    /// Endpoints to connect to, e.g. tcp/192.168.1.10:7447 (repeatable). Replaces the
    /// service's default.
    #[arg(short = 'e', long = "connect")]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. tcp/0.0.0.0:7447 (repeatable). Replaces the service's
    /// default.
    #[arg(short = 'l', long = "listen")]
    pub listen: Vec<String>,
    /// A Zenoh JSON5 configuration file; the flags above override what it says.
    #[arg(short = 'c', long = "config")]
    pub config: Option<std::path::PathBuf>,
    /// Turn multicast scouting on (off by default).
    #[arg(long)]
    pub multicast: bool,
}

/// A service's built-in endpoints, used when neither the flags nor the Zenoh file give any.
#[derive(Debug, Clone, Default)]
pub struct DefaultEndpoints {
    pub connect: Vec<String>,
    pub listen: Vec<String>,
}

impl DefaultEndpoints {
    /// The embedded one-machine default: the planner listens on this endpoint, everyone
    /// else connects to it. No router and no multicast needed.
    pub const LOCAL_HUB: &'static str = "tcp/127.0.0.1:7447";

    /// Listen on the local hub.
    pub fn hub() -> Self {
        Self {
            connect: Vec::new(),
            listen: vec![Self::LOCAL_HUB.into()],
        }
    }

    /// Connect to the local hub.
    pub fn spoke() -> Self {
        Self {
            connect: vec![Self::LOCAL_HUB.into()],
            listen: Vec::new(),
        }
    }
}

/// Why a Zenoh session could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("zenoh config file {path}: {reason}")]
    ConfigFile { path: String, reason: String },
    #[error("zenoh config `{key}` = {value}: {reason}")]
    ConfigValue {
        key: String,
        value: String,
        reason: String,
    },
    #[error("opening the zenoh session: {0}")]
    Open(String),
    #[error("declaring {what} on `{key}`: {reason}")]
    Declare {
        what: &'static str,
        key: String,
        reason: String,
    },
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

fn insert(config: &mut zenoh::Config, key: &str, value: String) -> Result<(), TransportError> {
    config
        .insert_json5(key, &value)
        .map_err(|e| TransportError::ConfigValue {
            key: key.into(),
            value,
            reason: e.to_string(),
        })
}

impl ZenohArgs {
    /// Two processes' flags on one link: a hub listening on `endpoint` and a spoke that
    /// connects to it (loopback tests and benches).
    pub fn hub_and_spoke(endpoint: &str) -> (Self, Self) {
        let hub = Self {
            listen: vec![endpoint.to_owned()],
            ..Self::default()
        };
        let spoke = Self {
            connect: vec![endpoint.to_owned()],
            ..Self::default()
        };
        (hub, spoke)
    }

    /// The Zenoh configuration these flags describe, over `defaults`.
    pub fn to_config(&self, defaults: &DefaultEndpoints) -> Result<zenoh::Config, TransportError> {
        let mut config = match &self.config {
            Some(path) => {
                zenoh::Config::from_file(path).map_err(|e| TransportError::ConfigFile {
                    path: path.display().to_string(),
                    reason: e.to_string(),
                })?
            }
            None => zenoh::Config::default(),
        };
        let from_file = |key: &str| {
            self.config.is_some()
                && config
                    .get_json(key)
                    .map(|v| v != "[]" && v != "null")
                    .unwrap_or(false)
        };
        let file_connects = from_file("connect/endpoints");
        let file_listens = from_file("listen/endpoints");
        if let Some(mode) = self.mode {
            insert(&mut config, "mode", format!("{:?}", mode.as_str()))?;
        } else if self.config.is_none() {
            insert(&mut config, "mode", "\"peer\"".into())?;
        }
        let connect = if !self.connect.is_empty() {
            Some(&self.connect)
        } else if file_connects {
            None
        } else {
            Some(&defaults.connect)
        };
        if let Some(endpoints) = connect {
            insert(&mut config, "connect/endpoints", json_list(endpoints))?;
        }
        let listen = if !self.listen.is_empty() {
            Some(&self.listen)
        } else if file_listens {
            None
        } else {
            Some(&defaults.listen)
        };
        if let Some(endpoints) = listen {
            insert(&mut config, "listen/endpoints", json_list(endpoints))?;
        }
        insert(
            &mut config,
            "scouting/multicast/enabled",
            self.multicast.to_string(),
        )?;
        // Peers keep trying their endpoints, so a process started before its hub, or a
        // hub that restarts, is found again.
        insert(&mut config, "connect/timeout_ms", "-1".into())?;
        insert(&mut config, "connect/exit_on_failure", "false".into())?;
        // Timestamp every sample with the sender's hybrid logical clock.
        insert(&mut config, "timestamping/enabled", "true".into())?;
        Ok(config)
    }

    /// Opens a session with these flags over `defaults`.
    pub async fn open(&self, defaults: &DefaultEndpoints) -> Result<Session, TransportError> {
        let config = self.to_config(defaults)?;
        zenoh::open(config)
            .await
            .map_err(|e| TransportError::Open(e.to_string()))
    }
}

/// A publisher for joint commands: highest priority, no batching, dropped rather than
/// queued on congestion (a late command is worse than none).
pub async fn command_publisher(
    session: &Session,
    key: String,
) -> Result<Publisher<'static>, TransportError> {
    session
        .declare_publisher(key.clone())
        .priority(Priority::RealTime)
        .express(true)
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(|e| TransportError::Declare {
            what: "a command publisher",
            key,
            reason: e.to_string(),
        })
}

/// A publisher for a latest-wins stream (depth, detections, state, status): dropped on
/// congestion, never queued without bound.
pub async fn stream_publisher(
    session: &Session,
    key: String,
    priority: Priority,
) -> Result<Publisher<'static>, TransportError> {
    session
        .declare_publisher(key.clone())
        .priority(priority)
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(|e| TransportError::Declare {
            what: "a stream publisher",
            key,
            reason: e.to_string(),
        })
}

/// Wall-clock time in nanoseconds since the Unix epoch.
pub fn now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
        .unwrap_or(0)
}

/// The capture time a sample's Zenoh timestamp gives, in ns since the Unix epoch.
pub fn sample_time_ns(sample: &zenoh::sample::Sample) -> Option<i64> {
    let time = sample.timestamp()?.get_time().to_system_time();
    time.duration_since(UNIX_EPOCH)
        .ok()
        .and_then(|d| i64::try_from(d.as_nanos()).ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> ZenohArgs {
        ZenohArgs::default()
    }

    #[test]
    fn defaults_apply_without_flags_and_multicast_is_off() {
        let config = args().to_config(&DefaultEndpoints::spoke()).unwrap();
        assert_eq!(config.get_json("mode").unwrap(), "\"peer\"");
        assert_eq!(
            config.get_json("connect/endpoints").unwrap(),
            "[\"tcp/127.0.0.1:7447\"]"
        );
        assert_eq!(
            config.get_json("scouting/multicast/enabled").unwrap(),
            "false"
        );
    }

    #[test]
    fn flags_replace_the_defaults() {
        let mut a = args();
        a.mode = Some(Mode::Router);
        a.connect = vec!["tcp/10.0.0.2:7447".into()];
        a.listen = vec!["tcp/0.0.0.0:7448".into()];
        a.multicast = true;
        let config = a.to_config(&DefaultEndpoints::spoke()).unwrap();
        assert_eq!(config.get_json("mode").unwrap(), "\"router\"");
        assert_eq!(
            config.get_json("connect/endpoints").unwrap(),
            "[\"tcp/10.0.0.2:7447\"]"
        );
        assert_eq!(
            config.get_json("listen/endpoints").unwrap(),
            "[\"tcp/0.0.0.0:7448\"]"
        );
        assert_eq!(
            config.get_json("scouting/multicast/enabled").unwrap(),
            "true"
        );
    }

    #[test]
    fn a_bad_endpoint_is_an_error_not_a_panic() {
        let mut a = args();
        a.connect = vec!["not an endpoint".into()];
        assert!(a.to_config(&DefaultEndpoints::default()).is_err());
    }

    #[test]
    fn a_missing_config_file_is_reported_with_its_path() {
        let mut a = args();
        a.config = Some("/nonexistent/zenoh.json5".into());
        let error = a
            .to_config(&DefaultEndpoints::default())
            .unwrap_err()
            .to_string();
        assert!(error.contains("/nonexistent/zenoh.json5"), "{error}");
    }
}
