//! The hidden `coordfield agent`: one agent process of a run (started by `run`'s supervisor;
//! also the `uav-agent` binary).

use anyhow::{Context, Result};

/// The agent process's options.
pub type AgentArgs = uav_agent::shell::AgentArgs;

/// Run one agent process.
pub fn run(args: AgentArgs) -> Result<()> {
    let id = args.id;
    uav_agent::shell::run(&args).with_context(|| format!("uav-agent {id}"))
}
