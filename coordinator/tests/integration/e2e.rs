//! End-to-end: the real `coordfield` binary spawning the real world and agent processes.

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use coordinator::report::METRICS;
use serde_json::Value;
use test_support::{SHORT_SCENARIO, fresh_dir, iox2_files_of_run, json_of, processes_of_run, run_id_of};

use crate::{coordfield, coordfield_json};

/// `coordfield run ARGS --out OUT --json`; its JSON document.
fn run_json(args: &[&str], out: &Path) -> Value {
    coordfield_json(&[&["run"], args].concat(), out)
}

/// The episode's counts and every metric that is not a timing: what must not depend on
/// where the agents run.
fn allocation_keys() -> impl Iterator<Item = &'static str> {
    ["ticks", "tasks_released", "tasks_completed"]
        .into_iter()
        .chain(METRICS.iter().filter(|m| !m.is_timing()).map(|m| m.key))
}

/// The keys CONTRACT.md promises in every `run --json` document.
fn contract_keys() -> impl Iterator<Item = &'static str> {
    ["algorithm", "mode", "uavs", "seed", "duration_s", "ticks", "tasks_released", "tasks_completed"]
        .into_iter()
        .chain(METRICS.iter().map(|m| m.key))
        .chain(["out_dir"])
}

/// No process and no iceoryx2 file of run `run_id` is left.
fn assert_clean_after(run_id: &str) {
    assert!(iox2_files_of_run(run_id).is_empty(), "leftover files: {:?}", iox2_files_of_run(run_id));
    assert!(processes_of_run(run_id).is_empty(), "orphans: {:?}", processes_of_run(run_id));
}

/// The run id of a finished run's document.
fn run_id(doc: &Value) -> &str {
    doc["run_id"].as_str().expect("run_id")
}

#[test]
fn a_process_run_completes_tasks_and_matches_the_inproc_run_exactly() {
    let args = ["--scenario", SHORT_SCENARIO, "--seed", "3"];
    let out_p = fresh_dir("e2e-proc");
    let process = run_json(&[&args[..], &["--mode", "process"]].concat(), &out_p);
    let inproc = run_json(&[&args[..], &["--mode", "inproc"]].concat(), &fresh_dir("e2e-inproc"));
    for k in contract_keys() {
        assert!(process.get(k).is_some(), "missing key {k}");
    }
    assert_eq!(process["mode"], "process");
    assert_eq!(process["uavs"], 8);
    assert!(process["tasks_completed"].as_u64().unwrap_or(0) > 0, "{process}");
    assert_eq!(process["building_incursions"], 0, "{process}");
    for k in allocation_keys() {
        assert_eq!(process[k], inproc[k], "metric {k} differs between process and inproc");
    }
    assert_clean_after(run_id(&process));
    assert!(out_p.join("logs").join("agent-7.log").is_file());
    assert!(out_p.join("trajectories.csv").is_file());
}

#[test]
fn a_centralized_baseline_runs_its_planner_over_ipc_with_the_same_result_as_inproc() {
    let args = ["--scenario", SHORT_SCENARIO, "--seed", "5", "--algorithm", "hungarian"];
    let out_p = fresh_dir("e2e-hung");
    let process = run_json(&[&args[..], &["--mode", "process"]].concat(), &out_p);
    let inproc = run_json(&[&args[..], &["--mode", "inproc"]].concat(), &fresh_dir("e2e-hung-in"));
    assert_eq!(process["algorithm"], "hungarian");
    assert!(process["tasks_completed"].as_u64().unwrap_or(0) > 0, "{process}");
    assert!(process["replans"].as_u64().unwrap_or(0) > 0, "{process}");
    assert_eq!(process["building_incursions"], 0);
    for k in allocation_keys() {
        assert_eq!(process[k], inproc[k], "metric {k} differs between process and inproc");
    }
    assert_clean_after(run_id(&process));
}

#[test]
fn two_runs_at_once_do_not_cross_talk() {
    let spawn = |seed: &str, out: &Path| {
        coordfield()
            .args(["run", "--uavs", "6", "--duration", "40", "--seed", seed, "--json", "--out"])
            .arg(out)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn")
    };
    let (oa, ob) = (fresh_dir("e2e-xa"), fresh_dir("e2e-xb"));
    let a = spawn("11", &oa);
    let b = spawn("12", &ob);
    let parse = |c: std::process::Child| json_of(&c.wait_with_output().expect("wait"));
    let (ra, rb) = (parse(a), parse(b));
    assert_ne!(ra["run_id"], rb["run_id"]);
    let ia = run_json(&["--uavs", "6", "--duration", "40", "--seed", "11", "--mode", "inproc"], &fresh_dir("e2e-ia"));
    let ib = run_json(&["--uavs", "6", "--duration", "40", "--seed", "12", "--mode", "inproc"], &fresh_dir("e2e-ib"));
    for k in allocation_keys() {
        assert_eq!(ra[k], ia[k], "run A's {k} was disturbed");
        assert_eq!(rb[k], ib[k], "run B's {k} was disturbed");
    }
    assert_clean_after(run_id(&ra));
    assert_clean_after(run_id(&rb));
}

#[test]
fn ctrl_c_stops_the_run_and_leaves_no_process_and_no_shared_memory_behind() {
    let out = fresh_dir("e2e-int");
    let mut child = coordfield()
        .args(["run", "--uavs", "8", "--duration", "6000", "--json", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    // Wait until the agents are up (their logs exist), then interrupt.
    let t0 = Instant::now();
    while !out.join("logs").join("agent-7.log").exists() && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(1500));
    let run_id = run_id_of(&out, 20).expect("the run id file names the run");
    // SAFETY: SIGINT to our own child.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let status = child.wait().expect("wait");
    assert!(!status.success());
    let t1 = Instant::now();
    while !processes_of_run(&run_id).is_empty() && t1.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_clean_after(&run_id);
}
