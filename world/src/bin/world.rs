//! The `world` process: see [`world::shell`].

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = world::shell::WorldArgs::parse();
    match world::shell::run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("world: {e:#}");
            ExitCode::FAILURE
        }
    }
}
