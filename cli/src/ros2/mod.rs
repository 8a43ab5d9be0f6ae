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
    Decode(tools::DecodeArgs),
    /// Read one message as JSON on stdin, write it as CDR on stdout.
    Encode(tools::EncodeArgs),
    /// Print the rmw_zenoh data key expression of a topic.
    Key(tools::KeyArgs),
    /// Print a live topic as JSON lines.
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
