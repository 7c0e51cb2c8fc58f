//! `coordfield replay TRACE`: a recorded run as one self-contained HTML page that animates it
//! (the page is built by [`crate::replay`]).

use std::path::PathBuf;

use anyhow::Result;
use world::trace::Trace;

use crate::output::{Out, bad};

/// `coordfield replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The trace of a run (`trace.cftrace` in its output folder).
    pub trace: PathBuf,
    /// The page to write (default: `replay.html` next to the trace).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Write the page; a trace that cannot be read is bad input (exit 2) naming the defect.
pub fn run(args: ReplayArgs) -> Result<()> {
    let bytes =
        std::fs::read(&args.trace).map_err(|e| bad(format!("cannot read trace {}: {e}", args.trace.display())))?;
    let trace = Trace::decode(&bytes).map_err(|e| bad(format!("trace {}: {e}", args.trace.display())))?;
    let out = args.out.unwrap_or_else(|| args.trace.with_file_name("replay.html"));
    let size = crate::replay::write_replay(&trace, &out)?;
    Out::stdout().line(format_args!(
        "replay page {} ({:.1} MB); open it in a browser",
        out.display(),
        size as f64 / 1e6
    ))
}
