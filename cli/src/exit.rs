//! Exit statuses and error reporting, shared by every subcommand.

use std::process::ExitCode;

/// An error from a subcommand, with the exit status it maps to.
#[derive(Debug)]
pub enum CliError {
    /// Bad input: a missing file, malformed data, an unknown name, a wrong argument. Exit 2.
    Usage(anyhow::Error),
    /// The work itself failed. Exit 1.
    Failure(anyhow::Error),
}

impl CliError {
    pub fn usage(error: impl Into<anyhow::Error>) -> Self {
        Self::Usage(error.into())
    }

    pub fn failure(error: impl Into<anyhow::Error>) -> Self {
        Self::Failure(error.into())
    }
}

/// Prints the error chain to stderr and maps the result to an exit status.
pub fn report(result: Result<(), CliError>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError::Usage(error)) => {
            eprintln!("error: {error:#}");
            ExitCode::from(2)
        }
        Err(CliError::Failure(error)) => {
            eprintln!("error: {error:#}");
            ExitCode::from(1)
        }
    }
}
