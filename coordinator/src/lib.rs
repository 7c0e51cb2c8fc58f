//! The `coordfield` command as a library: the command line, episodes in both modes, and
//! the supervisor. `main.rs` only calls [`cli::main_exit`].

pub mod bench;
pub mod chaos;
pub mod charts;
pub mod cli;
pub mod episode;
pub mod figures;
pub mod latency;
pub mod parse_cmd;
pub mod planner;
pub mod replay;
pub mod semantic;
pub mod supervisor;
