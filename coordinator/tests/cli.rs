//! The `coordfield` binary's command-line contract (this test also makes cargo build it for
//! the end-to-end tests).

use std::process::Command;

fn coordfield() -> Command {
    Command::new(env!("CARGO_BIN_EXE_coordfield"))
}

#[test]
fn bad_input_exits_with_code_two_and_names_what_was_wrong() {
    let out = coordfield().args(["run", "--uavs", "0", "--json"]).output().expect("spawn");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--uavs"), "{err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn a_scenario_file_error_names_the_key_and_the_line() {
    let dir = std::env::temp_dir().join(format!("cf-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let path = dir.join("bad.toml");
    std::fs::write(&path, citymap::scenario::DEFAULT_SCENARIO.replace("comm_radius_m = 400.0", "comm_radius_m = -5.0"))
        .expect("write");
    let out = coordfield().args(["run", "--mode", "inproc", "--scenario"]).arg(&path).output().expect("spawn");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("comm_radius_m") && err.contains("line"), "{err}");
}

#[test]
fn an_unknown_algorithm_is_bad_input() {
    let out = coordfield().args(["run", "--algorithm", "magic"]).output().expect("spawn");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("magic"));
}
