//! `sightline ros2`: ROS 2 messages and rmw_zenoh keys by hand, and the stand-ins that play a
//! ROS 2 camera driver and ros2_control for `sightline demo --ros2` and the system tests.

use clap::{Args as ClapArgs, Subcommand};

use crate::exit::CliError;

mod sim_camera;
mod sim_controller;
mod tools;

#[derive(Debug, ClapArgs)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Read one CDR message (with its encapsulation header) on stdin, print it as JSON.
    ///
    /// Field names are the .msg names, nested messages objects, arrays lists (uint8[] too).
    /// NaN and infinities print as null (JSON has no such numbers). A payload that is not
    /// the type is exit status 2.
    Decode(tools::DecodeArgs),
    /// Read one message as JSON on stdin, write it as CDR on stdout.
    ///
    /// The JSON is `decode`'s form: every field named, no others. JSON that is not the
    /// message (a missing or unknown field, a wrong type) is exit status 2.
    Encode(tools::EncodeArgs),
    /// Print the rmw_zenoh data key expression of a topic.
    Key(tools::KeyArgs),
    /// Print a live topic as JSON lines.
    ///
    /// One line per message: {"topic", "type", "sequence_number", "source_timestamp_ns",
    /// "message"}, the type learnt from each sample's key (or fixed with --type), the
    /// sequence number and source timestamp from its rmw_zenoh attachment. A
    /// sensor_msgs/msg/Image's `data` prints as its length in bytes unless --full, so that
    /// lines stay readable; NaN and infinities print as null. Bad samples (an unknown type,
    /// a missing attachment, a payload that is not the type) are counted and reported on
    /// stderr. Exits after --count messages or --timeout-s seconds (exit status 1 if nothing
    /// arrived by then), or at SIGINT/SIGTERM.
    Echo(tools::EchoArgs),
    /// A stand-in ROS 2 depth camera driver: renders the simulator's camera and publishes
    /// sensor_msgs/Image and CameraInfo (and a mono8 image for marker detection).
    SimCamera(sim_camera::Args),
    /// A stand-in ros2_control: a simulated arm that follows a joint_trajectory_controller's
    /// JointTrajectory topic and publishes /joint_states.
    SimController(sim_controller::Args),
}

pub fn run(args: Args) -> Result<(), CliError> {
    match args.command {
        Command::Decode(a) => tools::decode(a),
        Command::Encode(a) => tools::encode(a),
        Command::Key(a) => tools::key(a),
        Command::Echo(a) => tools::echo(a),
        Command::SimCamera(a) => sim_camera::run(a),
        Command::SimController(a) => sim_controller::run(a),
    }
}
