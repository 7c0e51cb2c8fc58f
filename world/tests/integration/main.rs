//! The world's integration tests in one test binary: the simulation core through its public
//! API, the recorded trace, and the `world` binary as a process.

mod process;
mod sim;
mod trace;
