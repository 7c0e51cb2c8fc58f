//! `coordfield tune` and `--params` end to end: the real binary on the short scenario, few
//! and short episodes.

#![allow(clippy::unwrap_used)] // tests may panic on purpose

use std::path::Path;
use std::process::Output;

use citymap::scenario::Scenario;
use coordinator::params::Params;
use serde_json::Value;
use test_support::{SHORT_SCENARIO, fresh_dir};

use crate::coordfield;

/// A one-round bench of Hungarian on the short scenario (6 UAVs, 40 s), with `extra`.
fn tiny_bench(out: &Path, extra: &[&str]) -> Output {
    coordfield()
        .args(["bench", "--rounds", "1", "--algorithms", "hungarian", "--scenario", SHORT_SCENARIO])
        .args(["--uavs", "6", "--duration", "40", "--json", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .expect("spawn coordfield")
}

/// The one line on stderr of a command that failed with bad input.
fn bad_input_line(out: &Output) -> String {
    assert_eq!(out.status.code(), Some(2), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let err = String::from_utf8_lossy(&out.stderr).trim_end().to_owned();
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    err
}

#[test]
fn bench_params_changes_a_metric_relative_to_no_params_and_the_document_names_the_file() {
    let dir = fresh_dir("tune-bench-params");
    std::fs::create_dir_all(&dir).unwrap();
    // A horizon this short makes every assignment cost more than leaving a UAV idle.
    let params = dir.join("hungarian.toml");
    std::fs::write(&params, "[planner]\nhorizon_s = 20.0\n").unwrap();

    let plain = test_support::json_of(&tiny_bench(&dir.join("plain"), &[]));
    let tuned = test_support::json_of(&tiny_bench(&dir.join("tuned"), &["--params", dir.to_str().unwrap()]));

    assert!(plain.get("params").is_none(), "no params key without --params");
    assert_eq!(tuned["params"]["hungarian"], params.display().to_string());
    let cr = |d: &Value| d["algorithms"]["hungarian"]["completion_rate"]["mean"].as_f64().unwrap();
    let uur = |d: &Value| d["algorithms"]["hungarian"]["utilization"]["mean"].as_f64().unwrap();
    assert!(uur(&plain) > 0.0, "the plain run serves tasks");
    assert_ne!((cr(&plain), uur(&plain)), (cr(&tuned), uur(&tuned)), "the params file changed nothing");
}

#[test]
fn a_bad_params_file_is_one_line_of_bad_input_naming_the_file_and_the_key() {
    let dir = fresh_dir("tune-bad-params");
    std::fs::create_dir_all(&dir).unwrap();
    let unknown = dir.join("unknown.toml");
    std::fs::write(&unknown, "[planner]\nreplan_s = 3.0\nreplan_ss = 4.0\n").unwrap();
    let problem = dir.join("problem.toml");
    std::fs::write(&problem, "[tasks]\ndeadline_s = 10.0\n").unwrap();

    let err = bad_input_line(&tiny_bench(&dir.join("b1"), &["--params", unknown.to_str().unwrap()]));
    assert!(err.contains("unknown.toml") && err.contains("planner.replan_ss") && err.contains("line 3"), "{err}");
    let err = bad_input_line(&tiny_bench(&dir.join("b2"), &["--params", problem.to_str().unwrap()]));
    assert!(err.contains("problem.toml") && err.contains("tasks.deadline_s"), "{err}");
    assert!(!dir.join("b1").exists() && !dir.join("b2").exists(), "nothing written for bad input");

    let run = coordfield()
        .args(["run", "--mode", "inproc", "--algorithm", "hungarian", "--duration", "5", "--params"])
        .arg(&unknown)
        .arg("--out")
        .arg(dir.join("r"))
        .output()
        .unwrap();
    assert!(bad_input_line(&run).contains("planner.replan_ss"));
}

#[test]
fn tune_with_two_trials_on_two_seeds_writes_the_tuned_file_and_its_records_and_the_file_reads_back() {
    let out = fresh_dir("tune-two-trials");
    let keys = "planner.replan_s,planner.horizon_s";
    let output = coordfield()
        .args(["tune", "--algorithm", "hungarian", "--trials", "2", "--seeds", "1-2", "--scenario", SHORT_SCENARIO])
        .args(["--uavs", "6", "--duration", "30", "--keys", keys, "--json", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let doc = test_support::json_of(&output);
    let h = &doc["algorithms"]["hungarian"];
    assert_eq!(
        (doc["trials"].as_u64(), doc["episodes"].as_u64(), h["dimensions"].as_u64()),
        (Some(2), Some(4), Some(2))
    );

    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("hungarian-search.json")).unwrap()).unwrap();
    let trials = record["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 2);
    assert_eq!(trials[0]["params"]["planner.replan_s"], 5.0, "trial 0 is the scenario's value");
    for t in trials {
        let eps = t["episodes"].as_array().unwrap();
        assert_eq!(eps.iter().map(|e| e["seed"].as_u64().unwrap()).collect::<Vec<_>>(), [1, 2]);
        let mean = eps
            .iter()
            .map(|e| (e["completion_rate"].as_f64().unwrap() + e["coverage_efficiency"].as_f64().unwrap()) / 2.0)
            .sum::<f64>()
            / 2.0;
        assert!((t["objective"].as_f64().unwrap() - mean).abs() < 1e-12, "objective = mean of (CR + CE) / 2");
    }
    let csv = std::fs::read_to_string(out.join("hungarian-search.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(csv.starts_with("trial,planner.replan_s,planner.horizon_s,cr_1,ce_1,cr_2,ce_2,objective,best"), "{csv}");

    let text = std::fs::read_to_string(out.join("hungarian.toml")).unwrap();
    assert!(text.starts_with("# coordfield tune") && text.contains("Command: coordfield tune"), "{text}");
    let best = Params::parse(&text).unwrap();
    assert_eq!(best.keys(), ["planner.horizon_s", "planner.replan_s"]);
    let sc = best.apply(&Scenario::parse(&std::fs::read_to_string(SHORT_SCENARIO).unwrap()).unwrap()).unwrap();
    assert_eq!(sc.planner.replan_s, h["params"]["planner.replan_s"].as_f64().unwrap());
    assert_eq!(sc.planner.horizon_s, h["params"]["planner.horizon_s"].as_f64().unwrap());
}

#[test]
fn tune_refuses_a_key_that_is_not_declared_for_the_algorithm_and_the_benchmark_seeds_warn() {
    let out = fresh_dir("tune-bad-keys");
    let run = |extra: &[&str]| {
        coordfield()
            .args(["tune", "--algorithm", "hungarian", "--trials", "1", "--scenario", SHORT_SCENARIO])
            .args(["--uavs", "4", "--duration", "5", "--out"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let err = bad_input_line(&run(&["--keys", "field.k"]));
    assert!(err.contains("field.k") && err.contains("hungarian"), "{err}");
    let warned = run(&["--keys", "planner.replan_s", "--seeds", "101"]);
    assert!(warned.status.success(), "{}", String::from_utf8_lossy(&warned.stderr));
    assert!(String::from_utf8_lossy(&warned.stderr).contains("benchmark seeds"));
}
