//! `sightline`: the one user-facing command-line tool.
//!
//! Each subcommand group lives in its own module and is a thin shell over a library
//! crate. Exit status: 0 on success, 1 when the work itself failed, 2 on bad input
//! (a missing file, a malformed URDF, an unknown link, a wrong argument).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod exit;

use exit::CliError;

/// Sightline: keep a moving target in view of an arm-mounted camera, dodging obstacles.
#[derive(Debug, Parser)]
#[command(name = "sightline", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Check wire buffers: decode a file holding one Sightline message and print it.
    Wire(WireArgs),
}

#[derive(Debug, clap::Args)]
struct WireArgs {
    /// A file holding one FlatBuffers message (any Sightline type).
    file: std::path::PathBuf,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Wire(args) => wire(args),
    };
    exit::report(result)
}

fn wire(args: WireArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::usage(anyhow::anyhow!("not built yet")))
}
