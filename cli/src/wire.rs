//! `sightline wire decode FILE...`: verify and print Sightline messages saved to files
//! (for example with `z_sub`'s raw output), naming the type and the first bad field.

use std::path::PathBuf;

use sightline_schemas::AnyMessage;

use crate::exit::CliError;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Verify, validate and print each file's message (any Sightline type).
    Decode {
        /// Files holding one FlatBuffers message each.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
}

pub fn run(args: Args) -> Result<(), CliError> {
    match args.command {
        Command::Decode { files } => {
            for file in files {
                let bytes = std::fs::read(&file)
                    .map_err(|e| CliError::usage(anyhow::anyhow!("{}: {e}", file.display())))?;
                let message = AnyMessage::decode(&bytes)
                    .map_err(|e| CliError::usage(anyhow::anyhow!("{}: {e}", file.display())))?;
                println!(
                    "{}: {} ({} bytes)",
                    file.display(),
                    message.type_name(),
                    bytes.len()
                );
                match &message {
                    AnyMessage::DepthFrame(frame) => {
                        // The payload is large and binary: print its size, not its bytes.
                        println!(
                            "  header {:?}\n  camera {} {}x{} codec {} payload {} bytes",
                            frame.header,
                            frame.camera_id,
                            frame.intrinsics.width,
                            frame.intrinsics.height,
                            frame.codec,
                            frame.payload.len()
                        );
                    }
                    other => println!("  {other:#?}"),
                }
            }
            Ok(())
        }
    }
}
