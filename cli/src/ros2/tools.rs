//! `sightline ros2 decode | encode | key | echo`.

use anyhow::anyhow;
use clap::Args;

use crate::exit::CliError;

#[derive(Debug, Args)]
pub struct DecodeArgs {
    /// The message type, e.g. sensor_msgs/msg/JointState.
    pub r#type: String,
}

#[derive(Debug, Args)]
pub struct EncodeArgs {
    /// The message type, e.g. sensor_msgs/msg/JointState.
    pub r#type: String,
}

#[derive(Debug, Args)]
pub struct KeyArgs {}

#[derive(Debug, Args)]
pub struct EchoArgs {}

pub fn decode(_: DecodeArgs) -> Result<(), CliError> {
    Err(CliError::failure(anyhow!("not built yet")))
}

pub fn encode(_: EncodeArgs) -> Result<(), CliError> {
    Err(CliError::failure(anyhow!("not built yet")))
}

pub fn key(_: KeyArgs) -> Result<(), CliError> {
    Err(CliError::failure(anyhow!("not built yet")))
}

pub fn echo(_: EchoArgs) -> Result<(), CliError> {
    Err(CliError::failure(anyhow!("not built yet")))
}
