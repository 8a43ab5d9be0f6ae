//! `sightline-probe`: the small Zenoh tool that every Sightline container image carries
//! beside its service (see `compose/README.md`).
//!
//! - `router`: a Zenoh router and nothing else: the hub of a compose deployment, where the
//!   access-control rules are enforced (its `-c` file holds them). Stops on SIGTERM/SIGINT.
//! - `health`: the health check of a container (a `FROM scratch` image has no shell). It
//!   opens a short-lived session, checks that it reached a router, that each `--alive`
//!   liveliness token is declared, and that each `--fresh` stream delivers a sample, all
//!   within `--timeout-ms`. Exit 0 healthy, 1 unhealthy (the reason on stderr), 2 bad flags.
//! - `observe`: a status line per interval from the services' own published state: the
//!   bridge's `JointState` mode and gate counters, the planners' `PlannerStatus`, the
//!   simulator's `WorldState`.
//!
//! Every wait has a timeout; multicast scouting stays off (the shared `ZenohArgs`).

use std::process::ExitCode;

use anyhow::anyhow;
use clap::{Parser, Subcommand};
use sightline_transport::{DefaultEndpoints, Mode, ZenohArgs};

mod health;
mod observe;

use health::HealthArgs;
use observe::ObserveArgs;

#[derive(Debug, Parser)]
#[command(
    name = "sightline-probe",
    version,
    about = "Router, health check and status observer for Sightline deployments"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a Zenoh router (mode router unless -m says otherwise) until SIGTERM/SIGINT.
    Router {
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Check a service's health over Zenoh; exit 0 healthy, 1 unhealthy.
    Health(HealthArgs),
    /// Print a status line per interval from the deployment's published state.
    Observe(ObserveArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let runtime = match sightline_transport::process::runtime() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("sightline-probe: starting the runtime: {e}");
            return ExitCode::from(1);
        }
    };
    let result = runtime.block_on(async {
        match cli.command {
            Command::Router { zenoh } => router(zenoh).await,
            Command::Health(args) => health::health(args).await,
            Command::Observe(args) => observe::observe(args).await,
        }
    });
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("sightline-probe: {e:#}");
            ExitCode::from(1)
        }
    }
}

async fn router(mut zenoh: ZenohArgs) -> anyhow::Result<ExitCode> {
    zenoh.mode.get_or_insert(Mode::Router);
    let session = zenoh
        .open(&DefaultEndpoints::hub())
        .await
        .map_err(|e| anyhow!("{e}"))?;
    println!("sightline-probe router ready: zid {}", session.zid());
    sightline_transport::process::shutdown_signal().await;
    println!("sightline-probe router stopping");
    session.close().await.map_err(|e| anyhow!("{e}"))?;
    Ok(ExitCode::SUCCESS)
}
