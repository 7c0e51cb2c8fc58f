//! The agent's integration tests in one test binary: the `uav-agent` binary as a process,
//! and the information rule and the paper's control on hand-made observations. (The decision
//! in a real world episode is tested in `coordinator/tests/integration/`, which may link the
//! world; this crate may not.)

mod information;
mod process;
