//! Every integration test of the workspace that runs the `coordfield` binary, the whole
//! swarm end to end, or checks the repository, in one test binary (as ripgrep and iceoryx2
//! do): one link instead of twelve, and `CARGO_BIN_EXE_coordfield` names the binary cargo
//! built for this very test run.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

mod agent_in_world;
mod bench;
mod chaos;
mod cli;
mod code_shape;
mod docs;
mod e2e;
mod figures;
mod hostile;
mod hostile_files;
mod hosts;
mod information;
mod inproc;
mod latency;
mod leftovers;
mod manifests;
mod mavlink;
mod parse;
mod tune;

/// A `coordfield` command: the binary cargo built for this test run, or `$COORDFIELD_BIN`
/// when set (to show that a test fails on an older build:
/// `COORDFIELD_BIN=/path/to/old/coordfield cargo test --release -p coordinator --test integration hostile`).
fn coordfield() -> Command {
    Command::new(std::env::var_os("COORDFIELD_BIN").unwrap_or_else(|| env!("CARGO_BIN_EXE_coordfield").into()))
}

/// `coordfield ARGS --out OUT --json`, which must succeed; its JSON document.
fn coordfield_json(args: &[&str], out: &Path) -> Value {
    let output = coordfield().args(args).arg("--out").arg(out).arg("--json").output().expect("spawn coordfield");
    test_support::json_of(&output)
}
