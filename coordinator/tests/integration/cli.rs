//! The `coordfield` binary's command-line contract.

use crate::coordfield;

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
    let dir = test_support::fresh_dir("cli-bad-scenario");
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

#[test]
fn a_closed_stdout_ends_the_output_quietly_with_exit_zero() {
    // The reader is gone before the first line is written: every write meets EPIPE.
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = coordfield()
        .args(["map", "--gazetteer"])
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .expect("spawn");
    assert_eq!(out.status.code(), Some(0));
    assert!(out.stderr.is_empty(), "nothing on stderr: {}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn an_override_a_command_has_no_use_for_is_bad_input_naming_it() {
    for (args, named) in [
        (&["bench", "--seed", "3", "--rounds", "1"][..], "--seed"),
        (&["latency", "--duration", "5"][..], "--duration"),
        (&["parse", "--uavs", "3", "patrol downtown"][..], "--uavs"),
    ] {
        let out = coordfield().args(args).output().expect("spawn");
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(named) && err.lines().count() == 1, "{args:?}: {err}");
    }
}

#[test]
fn the_seed_override_reaches_the_parsed_city_of_the_gazetteer() {
    let doc = |extra: &[&str]| -> serde_json::Value {
        let out = coordfield().args(["map", "--gazetteer", "--json"]).args(extra).output().expect("spawn");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).expect("JSON")
    };
    let (builtin, seeded) = (doc(&[]), doc(&["--seed", "9"]));
    assert_eq!(builtin["seed"], 1);
    assert_eq!(seeded["seed"], 9);
    assert_ne!(builtin["places"], seeded["places"], "another seed, another city");
}
