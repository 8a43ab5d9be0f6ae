//! `sightline-probe health`: a container's health check over Zenoh.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail};
use sightline_schemas::Keys;
use sightline_schemas::keys::Role;
use sightline_transport::zenoh::Session;
use sightline_transport::{DefaultEndpoints, Mode, ZenohArgs};

#[derive(Debug, clap::Args)]
pub(crate) struct HealthArgs {
    /// Deployment prefix of every key.
    #[arg(long, default_value = Keys::DEFAULT_PREFIX)]
    prefix: String,
    /// A liveliness token that must be declared, as ROLE/ID (role: camera, planner,
    /// bridge, simulator), e.g. `bridge/iiwa` (repeatable).
    #[arg(long, value_name = "ROLE/ID")]
    alive: Vec<String>,
    /// A stream that must deliver a sample: `state/<robot>`, `status/<planner>`,
    /// `depth/<camera>` or `world` (repeatable).
    #[arg(long, value_name = "STREAM")]
    fresh: Vec<String>,
    /// The whole check's time limit.
    #[arg(long, default_value_t = 3000)]
    timeout_ms: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// What one `--fresh` names.
fn fresh_key(keys: &Keys, spec: &str) -> anyhow::Result<String> {
    let (kind, id) = spec.split_once('/').unwrap_or((spec, ""));
    Ok(match kind {
        "state" => keys.robot_state(id)?,
        "status" => keys.planner_status(id)?,
        "depth" => keys.camera_depth(id)?,
        "world" if id.is_empty() => keys.world_state(),
        _ => bail!(
            "--fresh {spec:?}: expected state/<robot>, status/<planner>, depth/<camera> or world"
        ),
    })
}

/// What one `--alive` names.
fn alive_key(keys: &Keys, spec: &str) -> anyhow::Result<String> {
    let (role, id) = spec
        .split_once('/')
        .ok_or_else(|| anyhow!("--alive {spec:?}: expected ROLE/ID"))?;
    let role = match role {
        "camera" => Role::Camera,
        "planner" => Role::Planner,
        "bridge" => Role::Bridge,
        "simulator" => Role::Simulator,
        _ => bail!("--alive {spec:?}: role must be camera, planner, bridge or simulator"),
    };
    Ok(keys.alive(role, id)?)
}

/// Opens a session that gives up after `timeout` instead of retrying for ever.
async fn bounded_session(zenoh: &ZenohArgs, timeout: Duration) -> anyhow::Result<Session> {
    let mut zenoh = zenoh.clone();
    zenoh.mode.get_or_insert(Mode::Client);
    let mut config = zenoh
        .to_config(&DefaultEndpoints::spoke())
        .map_err(|e| anyhow!("{e}"))?;
    let ms = timeout.as_millis().to_string();
    for (key, value) in [
        ("connect/timeout_ms", ms.as_str()),
        ("connect/exit_on_failure", "true"),
    ] {
        config
            .insert_json5(key, value)
            .map_err(|e| anyhow!("zenoh config {key}: {e}"))?;
    }
    tokio::time::timeout(timeout, sightline_transport::zenoh::open(config))
        .await
        .map_err(|_| anyhow!("no Zenoh session within {timeout:?}"))?
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))
}

pub(crate) async fn health(args: HealthArgs) -> anyhow::Result<ExitCode> {
    let keys = match Keys::new(&args.prefix) {
        Ok(k) => k,
        Err(e) => {
            eprintln!("sightline-probe health: --prefix: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    let checks: anyhow::Result<(Vec<String>, Vec<String>)> = (|| {
        let alive = args
            .alive
            .iter()
            .map(|s| alive_key(&keys, s))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let fresh = args
            .fresh
            .iter()
            .map(|s| fresh_key(&keys, s))
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok((alive, fresh))
    })();
    let (alive, fresh) = match checks {
        Ok(c) => c,
        Err(e) => {
            eprintln!("sightline-probe health: {e:#}");
            return Ok(ExitCode::from(2));
        }
    };
    let timeout = Duration::from_millis(args.timeout_ms.max(100));
    let deadline = Instant::now() + timeout;
    match check_health(&args.zenoh, timeout, deadline, &alive, &fresh).await {
        Ok(()) => {
            println!("healthy");
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("unhealthy: {e:#}");
            Ok(ExitCode::from(1))
        }
    }
}

async fn check_health(
    zenoh: &ZenohArgs,
    timeout: Duration,
    deadline: Instant,
    alive: &[String],
    fresh: &[String],
) -> anyhow::Result<()> {
    let session = bounded_session(zenoh, timeout).await?;
    let result = async {
        let left = || deadline.saturating_duration_since(Instant::now());
        let routers = session.info().routers_zid().await.count();
        let peers = session.info().peers_zid().await.count();
        if routers + peers == 0 {
            bail!("connected to no router or peer");
        }
        for key in alive {
            let replies = session
                .liveliness()
                .get(key.as_str())
                .timeout(left())
                .await
                .map_err(|e| anyhow!("liveliness query {key}: {e}"))?;
            let found = tokio::time::timeout(left(), async {
                while let Ok(reply) = replies.recv_async().await {
                    if reply.result().is_ok() {
                        return true;
                    }
                }
                false
            })
            .await
            .unwrap_or(false);
            if !found {
                bail!("no liveliness token {key}");
            }
        }
        for key in fresh {
            let subscriber = session
                .declare_subscriber(key.as_str())
                .await
                .map_err(|e| anyhow!("subscribing to {key}: {e}"))?;
            tokio::time::timeout(left(), subscriber.recv_async())
                .await
                .map_err(|_| anyhow!("no sample on {key} within the time limit"))?
                .map_err(|e| anyhow!("{key}: {e}"))?;
        }
        Ok(())
    }
    .await;
    let _ = session.close().await;
    result
}
