//! The hidden `coordfield world`: the world process of a run (started by `run`'s supervisor;
//! also the `world` binary).

use anyhow::Result;

/// The world process's options.
pub type WorldArgs = world::shell::WorldArgs;

/// Run the world process.
pub fn run(args: WorldArgs) -> Result<()> {
    world::shell::run(&args)
}
