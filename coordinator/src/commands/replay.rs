//! `coordfield replay TRACE`: a recorded run as one self-contained HTML page that animates it
//! (the page is built by [`crate::replay`]).

use std::path::{Path, PathBuf};

use anyhow::Result;
use ipc_types::files::CappedFile;
use world::trace::{MAGIC, MAX_TRACE_BYTES, Trace};

use crate::outdir::check_output_file;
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

/// Write the page; a trace that cannot be read (cut, altered, not a trace, too large, its
/// embedded scenario broken) and a page that cannot be written are bad input (exit 2) naming
/// the defect, checked before the page is built.
pub fn run(args: ReplayArgs) -> Result<()> {
    let out = args.out.clone().unwrap_or_else(|| args.trace.with_file_name("replay.html"));
    check_output_file(&out, "the page", &[&args.trace])?;
    let trace = read_trace(&args.trace)?;
    let size = crate::replay::write_replay(&trace, &out)?;
    Out::stdout().line(format_args!(
        "replay page {} ({:.1} MB); open it in a browser",
        out.display(),
        size as f64 / 1e6
    ))
}

/// The trace at `path`: its magic bytes checked before the body is read, the body capped at
/// [`MAX_TRACE_BYTES`], the embedded scenario parsed. Every defect is bad input.
fn read_trace(path: &Path) -> Result<Trace> {
    let what = |e: &dyn std::fmt::Display| bad(format!("trace {}: {e}", path.display()));
    let mut file = CappedFile::open(path, "trace", MAX_TRACE_BYTES).map_err(|e| bad(e.to_string()))?;
    let mut bytes = file.head(MAGIC.len()).map_err(|e| bad(e.to_string()))?;
    if bytes != MAGIC {
        return Err(what(&world::trace::TraceError::NotATrace));
    }
    file.rest(&mut bytes).map_err(|e| bad(e.to_string()))?;
    let trace = Trace::decode(&bytes).map_err(|e| what(&e))?;
    // The page regenerates the city from the embedded scenario: it must parse and match,
    // and the header's name (shown on the page) is the scenario's.
    crate::figures::city_of(&trace).map_err(|e| what(&format!("{e:#}")))?;
    let embedded = citymap::scenario::Scenario::parse(&trace.header.scenario_toml).map(|s| s.name).unwrap_or_default();
    if trace.header.scenario != embedded {
        return Err(what(&format!(
            "its header names scenario {} but its embedded scenario is {embedded:?}",
            crate::output::quote(&trace.header.scenario)
        )));
    }
    Ok(trace)
}
