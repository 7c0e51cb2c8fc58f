//! The world's integration tests in one test binary: the simulation core through its public
//! API, the information rule (what each reader of the world is told), the recorded trace, and
//! the `world` binary as a process.

mod information;
mod process;
mod sim;
mod trace;
