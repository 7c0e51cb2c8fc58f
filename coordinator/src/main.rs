//! `coordfield`: run the decentralized CoordField swarm and report on it.
//! See `../shared/CONTRACT.md` for what users and scripts rely on.

use std::process::ExitCode;

use clap::Parser;

mod cli;
mod episode;
mod supervisor;

fn main() -> ExitCode {
    let args = match cli::Cli::try_parse() {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coordfield: {e:#}");
            if e.downcast_ref::<cli::BadInput>().is_some() { ExitCode::from(2) } else { ExitCode::from(1) }
        }
    }
}
