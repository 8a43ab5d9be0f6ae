//! The `robot-bridge` binary: a thin shell over the library (see `robot_bridge::service`).

use clap::Parser;
use robot_bridge::service::{Cli, describe, prepare, run};

fn main() {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .init();
    if cli.check {
        match prepare(&cli) {
            Ok(prepared) => {
                print!("{}", describe(&prepared));
                return;
            }
            Err(e) => {
                eprintln!("robot-bridge: {e}");
                std::process::exit(e.exit_code());
            }
        }
    }
    let runtime = match sightline_transport::process::runtime() {
        Ok(runtime) => runtime,
        Err(e) => {
            eprintln!("robot-bridge: starting the async runtime: {e}");
            std::process::exit(1);
        }
    };
    if let Err(e) = runtime.block_on(run(cli)) {
        eprintln!("robot-bridge: {e:#}");
        std::process::exit(e.exit_code());
    }
}
