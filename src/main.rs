//! The `avs` binary.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    match cli::run(cli::Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("avs: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
