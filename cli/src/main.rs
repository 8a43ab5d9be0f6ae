//! `sightline`: the one user-facing command-line tool.
//!
//! Each subcommand group lives in its own module and is a thin shell over a library
//! crate. Exit status: 0 on success, 1 when the work itself failed, 2 on bad input
//! (a missing file, a malformed URDF, an unknown link, a wrong argument).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod codec;
mod demo;
mod detect;
mod eval;
mod exit;
mod model_args;
mod reach;
mod record;
mod render;
mod replay;
mod robot;
mod robot_ik;
mod ros2;
mod sim_node;
mod view;
mod wire;

/// Sightline: keep a moving target in view of an arm-mounted camera, dodging obstacles.
#[derive(Debug, Parser)]
#[command(name = "sightline", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The whole closed loop on this machine, in real time: simulator, two cameras, the
    /// planner and the bridge as separate processes over Zenoh.
    Demo(demo::Args),
    /// Check wire buffers: verify and print files holding Sightline messages.
    Wire(wire::Args),
    /// Robot model: inspect a URDF, forward kinematics.
    Robot(robot::Args),
    /// Depth codecs: compression ratio and speed on 16-bit depth PNGs.
    Codec(codec::Args),
    /// Reachability maps: build, inspect, query, render a layer, check against IK.
    Reachability(reach::Args),
    /// Fiducials: find AprilTag 36h11 tags in a PNG, print ids, corners and poses.
    Detect(detect::Args),
    /// Lock-step evaluation: the paper's Tables I and II, beside the paper's numbers.
    Eval(eval::Args),
    /// The simulator as a real-time node: publishes the world, scores the run live.
    SimNode(sim_node::Args),
    /// ROS 2: decode, encode and echo messages, rmw_zenoh keys, and the stand-in camera
    /// driver and ros2_control of the ROS 2 demo.
    Ros2(ros2::Args),
    /// Record Sightline's Zenoh traffic as MCAP (FlatBuffers channels with their schemas, and
    /// Foxglove channels for people).
    Record(record::Args),
    /// Republish an MCAP recording on Zenoh, or re-run the planner on a lock-step recording.
    Replay(replay::Args),
    /// Serve the live system to Foxglove over its WebSocket protocol.
    View(view::Args),
    /// Render the simulated scene in colour at one moment of a test, as a PNG.
    Render(render::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => demo::run(args),
        Command::Wire(args) => wire::run(args),
        Command::Robot(args) => robot::run(args),
        Command::Codec(args) => codec::run(args),
        Command::Reachability(args) => reach::run(args),
        Command::Detect(args) => detect::run(args),
        Command::Eval(args) => eval::run(args),
        Command::SimNode(args) => sim_node::run(args),
        Command::Ros2(args) => ros2::run(args),
        Command::Record(args) => record::run(args),
        Command::Replay(args) => replay::run(args),
        Command::View(args) => view::run(args),
        Command::Render(args) => render::run(args),
    };
    exit::report(result)
}
