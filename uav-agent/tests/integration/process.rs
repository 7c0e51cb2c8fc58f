//! The `uav-agent` binary as a process.

use std::process::Command;

#[test]
fn an_agent_with_an_id_outside_the_fleet_refuses_to_start() {
    let path = test_support::builtin_scenario_file("agent-outside-fleet");
    let out = Command::new(env!("CARGO_BIN_EXE_uav-agent"))
        .args(["--run-id", "t2", "--id", "999", "--scenario"])
        .arg(&path)
        .output()
        .expect("spawn agent");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("outside the fleet"), "{err}");
}

#[test]
fn an_agent_without_a_world_gives_up_after_its_idle_timeout() {
    let path = test_support::builtin_scenario_file("agent-idle");
    let run_id = format!("t3{}", std::process::id());
    let out = Command::new(env!("CARGO_BIN_EXE_uav-agent"))
        .args(["--run-id", &run_id, "--id", "0", "--idle-timeout-s", "0.5", "--scenario"])
        .arg(&path)
        .output()
        .expect("spawn agent");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no tick from the world"), "{err}");
}
