//! What the integration tests of several crates share, defined once: the workspace root, the
//! short and quiet scenario fixtures, fresh output folders, the JSON document of a command,
//! and what a run left behind (processes, iceoryx2 files). Fake hosts for multi-host tests
//! are `coordinator::netns` (the `latency` command uses them too).
//!
//! The `coordfield` binary itself is not found here: the tests that run it are integration
//! tests of the `coordinator` package, where cargo builds it first and names it in
//! `CARGO_BIN_EXE_coordfield` (`coordinator/tests/integration/main.rs`). A library cannot
//! know that path, and guessing it from `target/<profile>/` would run a stale binary
//! whenever only this package is tested.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use citymap::scenario::{EventRates, Scenario};
use serde_json::Value;

/// The workspace's root folder (this package lives in `tests/` under it).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf).unwrap_or_default()
}

/// Every file under `dir` (recursively) whose name ends in `.ext`, sorted.
///
/// # Panics
/// If a folder cannot be read.
pub fn files_under(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d).unwrap_or_else(|e| panic!("cannot list {}: {e}", d.display()));
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == ext) {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The end-to-end tests' short scenario file: 8 UAVs, 120 s, instructions that pin their
/// tasks (the world and the agents never parse text; the coordinator does).
pub const SHORT_SCENARIO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/short.toml");

/// [`SHORT_SCENARIO`] parsed, shortened to a minute and six UAVs (seed 1, as in the file).
///
/// # Panics
/// If the fixture does not parse.
///
/// In-process tests are about the simulation and the decision: this one has a perfect radio
/// and no battery (the radio and the batteries have their own tests, and the end-to-end runs
/// use the file as it is, lossy, late and on batteries).
pub fn short_scenario() -> Scenario {
    let mut sc = Scenario::parse(include_str!("../scenarios/short.toml")).expect("short scenario");
    sc.duration_s = 60.0;
    sc.set_uavs(6);
    sc.radio = citymap::scenario::RadioParams::default();
    for f in &mut sc.fleet {
        f.battery_kj = 0.0;
    }
    sc
}

/// [`short_scenario`] with `n_uavs` UAVs, no instructions and no emergent events: only the
/// tasks a test releases.
pub fn quiet_scenario(n_uavs: usize) -> Scenario {
    let mut sc = short_scenario();
    sc.set_uavs(n_uavs);
    sc.instructions.clear();
    sc.events = EventRates {
        crowd_per_min: 0.0,
        incident_per_min: 0.0,
        signal_fault_per_min: 0.0,
        suspect_per_min: 0.0,
        ..sc.events
    };
    sc
}

/// A fresh, empty (not yet created) folder for test `name` under the temp dir. The tests
/// of one binary share a process id, so two of them asking for the same name would write
/// into each other's folder: that is a panic here.
///
/// # Panics
/// If `name` was asked for before in this process.
pub fn fresh_dir(name: &str) -> PathBuf {
    static TAKEN: Mutex<Option<HashSet<String>>> = Mutex::new(None);
    let first = TAKEN.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert_with(HashSet::new).insert(name.into());
    assert!(first, "fresh_dir({name:?}) asked for twice in one test binary: give each test its own name");
    let d = std::env::temp_dir().join(format!("cf-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A fresh folder for test `name` holding the built-in scenario as `s.toml`; its path.
///
/// # Panics
/// If the file cannot be written.
pub fn builtin_scenario_file(name: &str) -> PathBuf {
    let dir = fresh_dir(name);
    std::fs::create_dir_all(&dir).expect("create the test folder");
    let path = dir.join("s.toml");
    std::fs::write(&path, citymap::scenario::DEFAULT_SCENARIO).expect("write the scenario");
    path
}

/// The one JSON document on the stdout of a command that succeeded.
///
/// # Panics
/// If the command failed (its stderr is shown) or stdout is not one JSON document.
pub fn json_of(output: &Output) -> Value {
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "the command failed: {}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("stdout is not one JSON document ({e}): {stdout}"))
}

/// Processes (other than this one) with `run_id` as one of their arguments: the world and
/// the agents of that run.
pub fn processes_of_run(run_id: &str) -> Vec<u32> {
    let mut found = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else { return found };
    for e in rd.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        if pid == std::process::id() {
            continue;
        }
        let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        if cmd.split(|b| *b == 0).any(|arg| arg == run_id.as_bytes()) {
            found.push(pid);
        }
    }
    found
}

/// A process of run `run_id` started as `coordfield <role> ...` (`world`, `agent`).
pub fn process_of_run(run_id: &str, role: &str) -> Option<u32> {
    processes_of_run(run_id).into_iter().find(|pid| {
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        cmd.split(|b| *b == 0).nth(1) == Some(role.as_bytes())
    })
}

/// Files of run `run_id` (by its iceoryx2 prefix) under `/dev/shm` and `/tmp/iceoryx2`.
pub fn iox2_files_of_run(run_id: &str) -> Vec<PathBuf> {
    let prefix = format!("cf_{run_id}_");
    let mut found = Vec::new();
    let mut dirs = vec![PathBuf::from("/dev/shm"), PathBuf::from("/tmp/iceoryx2")];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                dirs.push(e.path());
            } else if e.file_name().to_string_lossy().starts_with(&prefix) {
                found.push(e.path());
            }
        }
    }
    found
}

/// The id of the run writing into `out` (its `run-id` file), once it exists (up to `secs`).
pub fn run_id_of(out: &Path, secs: u64) -> Option<String> {
    let path = out.join("run-id");
    wait_for_file(&path, secs).then(|| std::fs::read_to_string(&path).ok()).flatten().map(|s| s.trim().to_owned())
}

/// Wait up to `secs` for the output `dir/name` to be begun: the file itself, or the
/// temporary it is written under until it is whole (`.<name>.<pid>.<n>.tmp`,
/// `ipc_types::files::AtomicFile`), such as `trajectories.csv` while the world runs.
pub fn wait_for_output_begun(dir: &Path, name: &str, secs: u64) -> bool {
    let t0 = Instant::now();
    let temporary = format!(".{name}.");
    let begun = || {
        dir.join(name).exists()
            || std::fs::read_dir(dir).into_iter().flatten().flatten().any(|e| {
                let n = e.file_name();
                let n = n.to_string_lossy();
                n.starts_with(&temporary) && n.ends_with(".tmp")
            })
    };
    while !begun() {
        if t0.elapsed() >= Duration::from_secs(secs) {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    true
}

/// Wait up to `secs` for `path` to exist.
pub fn wait_for_file(path: &Path, secs: u64) -> bool {
    let t0 = Instant::now();
    while !path.exists() {
        if t0.elapsed() >= Duration::from_secs(secs) {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    true
}
