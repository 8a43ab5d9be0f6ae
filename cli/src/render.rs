//! `sightline render` (being written).

use crate::exit::CliError;

#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::failure(anyhow::anyhow!("sightline render is not built yet")))
}
