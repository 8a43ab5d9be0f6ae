//! `sightline record` (being written).

use crate::exit::CliError;

#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::failure(anyhow::anyhow!("sightline record is not built yet")))
}
