//! Placeholder: being built.

use anyhow::anyhow;
use clap::Args as ClapArgs;

use crate::exit::CliError;

#[derive(Debug, ClapArgs)]
pub struct Args {}

pub fn run(_: Args) -> Result<(), CliError> {
    Err(CliError::failure(anyhow!("not built yet")))
}
