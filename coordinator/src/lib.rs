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
pub mod interrupt;
pub mod latency;
pub mod latency_across;
pub mod netns;
pub mod outdir;
pub mod output;
pub mod params;
pub mod planner;
pub mod progress;
pub mod replay;
pub mod report;
pub mod runs;
pub mod supervisor;
pub mod tune;

/// Parse the command line, run the command, and end as CONTRACT.md says: 0 success, 2 bad
/// input, 1 internal failure, 130 interrupted ([`output::ending`]). First the standard
/// streams are made safe ([`open_standard_streams`]) and, for every command a user starts,
/// the signal handler installed ([`interrupt`]).
pub fn run() -> ExitCode {
    open_standard_streams();
    let verbose = output::verbose_requested(std::env::args_os());
    match cli::Cli::try_parse() {
        Ok(cli) => {
            if !cli.command.is_child() {
                interrupt::install();
            }
            output::exit(cli.command.run(), verbose)
        }
        Err(e) => output::exit_clap(&e, verbose),
    }
}

/// A standard stream the program was started without (`coordfield run >&-`) is opened on
/// `/dev/null`: otherwise the next file opened would take its number, and the JSON document
/// meant for stdout would land in a log or a lock file.
fn open_standard_streams() {
    for fd in 0..3 {
        // SAFETY: fcntl(F_GETFD) only queries; open() returns the lowest free descriptor,
        // which is `fd` when it was closed.
        unsafe {
            if libc::fcntl(fd, libc::F_GETFD) == -1 {
                let null = libc::open(c"/dev/null".as_ptr(), libc::O_RDWR);
                if null >= 0 && null != fd {
                    libc::close(null);
                }
            }
        }
    }
}
