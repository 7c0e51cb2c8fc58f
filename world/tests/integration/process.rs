//! The `world` binary as a process.

use std::process::Command;

#[test]
fn the_world_process_rejects_a_missing_scenario_with_a_clear_message() {
    let out = Command::new(env!("CARGO_BIN_EXE_world"))
        .args(["--run-id", "t1", "--scenario", "/nonexistent/scenario.toml", "--out", "/tmp"])
        .output()
        .expect("spawn world");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot read scenario"), "{err}");
}

#[test]
fn the_world_process_rejects_a_bad_run_id() {
    let path = test_support::builtin_scenario_file("world-bad-run-id");
    let dir = path.parent().expect("the scenario's folder");
    let out = Command::new(env!("CARGO_BIN_EXE_world"))
        .args(["--run-id", "bad/id", "--scenario"])
        .arg(&path)
        .args(["--out"])
        .arg(dir)
        .output()
        .expect("spawn world");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("run id"), "{err}");
}
