//! The `uav-agent` process: see [`uav_agent::shell`].

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = uav_agent::shell::AgentArgs::parse();
    match uav_agent::shell::run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("uav-agent {}: {e:#}", args.id);
            ExitCode::FAILURE
        }
    }
}
