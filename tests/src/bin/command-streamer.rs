//! A fault actor for the system tests: a stand-in planner that streams valid joint commands
//! to one robot bridge until it is killed.
//!
//! It waits for a `JointState` in which the bridge is not braking (`Stopped`, or `Running`
//! for another sender), as a planner that plans from the measured state would, then moves every joint along a smooth
//! `q0 + A·(1 − cos(2πt/P))/2` (alternating in sign from joint to joint) starting from the
//! measured positions `q0` at rest, at `--rate-hz`. Like a planner, each command's positions
//! are where the arm should be one command period later, with the velocities there. The
//! header's `seq` starts at 0, so a second streamer with the same `--planner-id` is a
//! restarted planner. Prints `streaming from <q0>` once it starts.

use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use clap::Parser;
use sightline_schemas::{BridgeMode, Header, JointCommand, JointState, Keys, WireMessage};
use sightline_transport::{DefaultEndpoints, ZenohArgs, command_publisher, now_ns};

#[derive(Debug, Parser)]
struct Args {
    #[arg(long, default_value = "sightline")]
    prefix: String,
    #[arg(long, default_value = "iiwa")]
    robot_id: String,
    #[arg(long, default_value = "streamer")]
    planner_id: String,
    #[arg(long, default_value_t = 20.0)]
    rate_hz: f64,
    /// Peak displacement of each joint (rad).
    #[arg(long, default_value_t = 0.3)]
    amplitude_rad: f64,
    /// Period of the motion (s).
    #[arg(long, default_value_t = 2.0)]
    period_s: f64,
    /// How long each command stays valid (s).
    #[arg(long, default_value_t = 0.15)]
    validity_s: f64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let keys = Keys::new(&args.prefix)?;
    let session = args
        .zenoh
        .open(&DefaultEndpoints::spoke())
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let states = session
        .declare_subscriber(keys.robot_state(&args.robot_id)?)
        .await
        .map_err(|e| anyhow!("{e}"))?;
    // A timeout (as the tests' WAIT): the bridge publishes a state every 4 ms once it is up.
    let first = tokio::time::timeout(Duration::from_secs(15), async {
        loop {
            let sample = states.recv_async().await.map_err(|e| anyhow!("{e}"))?;
            if let Ok(state) = JointState::decode(&sample.payload().to_bytes())
                && matches!(state.mode, BridgeMode::Stopped | BridgeMode::Running)
            {
                return anyhow::Ok(state);
            }
        }
    })
    .await
    .context("no JointState from a bridge at rest or running within 15 s")??;
    let publisher = command_publisher(&session, keys.robot_command(&args.robot_id)?).await?;
    let q0 = first.positions.clone();
    println!("streaming from {q0:?}");
    let period_s = 1.0 / args.rate_hz;
    let omega = 2.0 * std::f64::consts::PI / args.period_s;
    let start = Instant::now();
    let mut interval = tokio::time::interval(Duration::from_secs_f64(period_s));
    for seq in 0u64.. {
        interval.tick().await;
        // Where the arm should be one period from now.
        let t = start.elapsed().as_secs_f64() + period_s;
        let (positions, velocities): (Vec<f64>, Vec<f64>) = q0
            .iter()
            .enumerate()
            .map(|(j, q)| {
                let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
                let a = sign * args.amplitude_rad / 2.0;
                (
                    q + a * (1.0 - (omega * t).cos()),
                    a * omega * (omega * t).sin(),
                )
            })
            .unzip();
        let stamp_ns = now_ns();
        let command = JointCommand {
            header: Header::new(stamp_ns, seq, first.header.frame_id.clone()),
            planner_id: args.planner_id.clone(),
            joint_names: first.joint_names.clone(),
            positions,
            velocities,
            valid_until_ns: stamp_ns + (args.validity_s * 1e9) as i64,
            step: seq,
            newest_frame_stamp_ns: 0,
        };
        publisher
            .put(command.encode())
            .await
            .map_err(|e| anyhow!("{e}"))?;
    }
    Ok(())
}
