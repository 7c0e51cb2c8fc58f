//! The `coordfield` command as a library: the command line ([`cli`], [`commands`]), episodes
//! in both modes ([`episode`]), the supervisor, the bench, and what they report ([`report`],
//! [`output`]). `main.rs` only calls [`run`].

use std::process::ExitCode;

use clap::Parser as _;

pub mod args;
pub mod bench;
pub mod chaos;
pub mod charts;
pub mod cli;
pub mod commands;
pub mod episode;
pub mod figures;
pub mod instructions;
pub mod latency;
pub mod output;
pub mod params;
pub mod planner;
pub mod progress;
pub mod replay;
pub mod report;
pub mod semantic;
pub mod supervisor;
pub mod tune;

/// Parse the command line, run the command, and end as CONTRACT.md says: 0 success, 2 bad
/// input, 1 internal failure ([`output::ending`]).
pub fn run() -> ExitCode {
    match cli::Cli::try_parse() {
        Ok(cli) => output::exit(commands::run(cli)),
        Err(e) => output::exit_clap(&e),
    }
}
