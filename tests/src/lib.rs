//! Helpers shared by the end-to-end tests: where the binaries are, and what a run left behind.

use std::path::{Path, PathBuf};
use std::process::Command;

/// `target/<profile>/`, where cargo put the workspace's binaries (from a test executable in
/// `target/<profile>/deps/`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    exe.parent().and_then(|p| p.parent()).map(Path::to_path_buf).unwrap_or_default()
}

/// The `coordfield` binary under test: `$COORDFIELD_BIN` when set (to show that a test fails
/// on an older build: `COORDFIELD_BIN=/path/to/old/coordfield cargo test ...`), else the one
/// cargo built (`cargo test --workspace`).
pub fn coordfield_path() -> PathBuf {
    std::env::var_os("COORDFIELD_BIN").map_or_else(|| bin_dir().join("coordfield"), PathBuf::from)
}

/// A `coordfield` command ([`coordfield_path`]).
pub fn coordfield() -> Command {
    Command::new(coordfield_path())
}

/// A fresh, empty output folder for test `name`.
pub fn fresh_out(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cf-chaos-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Processes (other than this one) whose command line names run `run_id`.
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

/// Wait up to `secs` for `path` to exist.
pub fn wait_for_file(path: &Path, secs: u64) -> bool {
    let t0 = std::time::Instant::now();
    while !path.exists() {
        if t0.elapsed().as_secs() >= secs {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    true
}
