//! `coordfield clean` (CONTRACT.md): remove every file of the runs on this machine that are no
//! longer alive ([`crate::runs::sweep_dead_runs`], which also runs at the start of every
//! process-mode run).

use anyhow::Result;

use crate::output::OutputArgs;
use crate::runs::sweep_dead_runs;

/// `coordfield clean`.
#[derive(Debug, clap::Args)]
pub struct CleanArgs {
    #[command(flatten)]
    pub output: OutputArgs,
}

/// Sweep, and say what went.
pub fn run(args: CleanArgs) -> Result<()> {
    let swept = sweep_dead_runs();
    let doc = serde_json::json!({
        "dead_runs": swept.dead_runs.len(),
        "files_removed": swept.files,
        "alive_runs": swept.alive_runs.len(),
        "removed_runs": swept.dead_runs,
    });
    args.output.print(&doc, |out| {
        out.line(format_args!(
            "removed {} files of {} dead runs; {} runs alive, left alone",
            swept.files,
            swept.dead_runs.len(),
            swept.alive_runs.len()
        ))
    })
}
