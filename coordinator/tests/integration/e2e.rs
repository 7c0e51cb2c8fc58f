//! End-to-end: the real `coordfield` binary spawning the real world and agent processes.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

/// `target/<profile>/`, where cargo put the workspace's binaries.
fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    exe.parent().and_then(|p| p.parent()).expect("target dir").to_path_buf()
}

fn coordfield() -> Command {
    let path = bin_dir().join("coordfield");
    assert!(path.is_file(), "{} missing: run the tests with `cargo test --workspace`", path.display());
    Command::new(path)
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cf-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Run `coordfield run ... --json` and parse its one JSON document.
fn run_json(args: &[&str], out: &PathBuf) -> Value {
    let output =
        coordfield().arg("run").args(args).arg("--out").arg(out).arg("--json").output().expect("spawn coordfield");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "coordfield failed: {stderr}");
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("stdout is not one JSON document ({e}): {stdout}"))
}

const METRIC_KEYS: &[&str] = &[
    "ticks",
    "tasks_released",
    "tasks_completed",
    "completion_rate",
    "coverage_efficiency",
    "load_balance_cv",
    "jain_index",
    "utilization",
    "response_time_mean_s",
    "response_time_p95_s",
    "tasks_never_served",
    "distance_per_completed_task_m",
    "min_separation_m",
    "building_incursions",
];

const CONTRACT_KEYS: &[&str] = &[
    "algorithm",
    "mode",
    "uavs",
    "seed",
    "duration_s",
    "ticks",
    "tasks_released",
    "tasks_completed",
    "completion_rate",
    "coverage_efficiency",
    "load_balance_cv",
    "jain_index",
    "utilization",
    "response_time_mean_s",
    "response_time_p95_s",
    "tasks_never_served",
    "distance_per_completed_task_m",
    "min_separation_m",
    "building_incursions",
    "wall_time_s",
    "out_dir",
];

/// Processes whose command line mentions `needle` (our children carry the run's out dir).
fn processes_mentioning(needle: &str) -> Vec<u32> {
    let mut found = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else { return found };
    for e in rd.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        if pid == std::process::id() {
            continue;
        }
        if let Ok(cmd) = std::fs::read(e.path().join("cmdline"))
            && String::from_utf8_lossy(&cmd).contains(needle)
        {
            found.push(pid);
        }
    }
    found
}

/// Files of run `run_id` left in iceoryx2's folders.
fn shm_files_of(run_id: &str) -> Vec<String> {
    let prefix = format!("cf_{run_id}_");
    let mut found = Vec::new();
    let mut dirs = vec![PathBuf::from("/dev/shm"), PathBuf::from("/tmp/iceoryx2")];
    while let Some(d) = dirs.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                dirs.push(e.path());
            } else if e.file_name().to_string_lossy().starts_with(&prefix) {
                found.push(e.path().display().to_string());
            }
        }
    }
    found
}

fn assert_clean_after(doc: &Value, out: &std::path::Path) {
    let run_id = doc["run_id"].as_str().expect("run_id");
    assert!(shm_files_of(run_id).is_empty(), "leftover files: {:?}", shm_files_of(run_id));
    let needle = out.display().to_string();
    assert!(processes_mentioning(&needle).is_empty(), "orphans: {:?}", processes_mentioning(&needle));
}

#[test]
fn a_process_run_completes_tasks_and_matches_the_inproc_run_exactly() {
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/scenarios/short.toml");
    let args = ["--scenario", scenario, "--seed", "3"];
    let out_p = out_dir("proc");
    let process = run_json(&[&args[..], &["--mode", "process"]].concat(), &out_p);
    let inproc = run_json(&[&args[..], &["--mode", "inproc"]].concat(), &out_dir("inproc"));
    for k in CONTRACT_KEYS {
        assert!(process.get(*k).is_some(), "missing key {k}");
    }
    assert_eq!(process["mode"], "process");
    assert_eq!(process["uavs"], 8);
    assert!(process["tasks_completed"].as_u64().unwrap_or(0) > 0, "{process}");
    assert_eq!(process["building_incursions"], 0, "{process}");
    for k in METRIC_KEYS {
        assert_eq!(process[*k], inproc[*k], "metric {k} differs between process and inproc");
    }
    assert_clean_after(&process, &out_p);
    assert!(out_p.join("logs").join("agent-7.log").is_file());
    assert!(out_p.join("trajectories.csv").is_file());
}

#[test]
fn a_centralized_baseline_runs_its_planner_over_ipc_with_the_same_result_as_inproc() {
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/scenarios/short.toml");
    let args = ["--scenario", scenario, "--seed", "5", "--algorithm", "hungarian"];
    let out_p = out_dir("hung");
    let process = run_json(&[&args[..], &["--mode", "process"]].concat(), &out_p);
    let inproc = run_json(&[&args[..], &["--mode", "inproc"]].concat(), &out_dir("hung-in"));
    assert_eq!(process["algorithm"], "hungarian");
    assert!(process["tasks_completed"].as_u64().unwrap_or(0) > 0, "{process}");
    assert!(process["replans"].as_u64().unwrap_or(0) > 0, "{process}");
    assert_eq!(process["building_incursions"], 0);
    for k in METRIC_KEYS {
        assert_eq!(process[*k], inproc[*k], "metric {k} differs between process and inproc");
    }
    assert_clean_after(&process, &out_p);
}

#[test]
fn two_runs_at_once_do_not_cross_talk() {
    let spawn = |seed: &str, out: &PathBuf| {
        coordfield()
            .args(["run", "--uavs", "6", "--duration", "40", "--seed", seed, "--json", "--out"])
            .arg(out)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn")
    };
    let (oa, ob) = (out_dir("xa"), out_dir("xb"));
    let a = spawn("11", &oa);
    let b = spawn("12", &ob);
    let parse = |c: std::process::Child| {
        let o = c.wait_with_output().expect("wait");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<Value>(&o.stdout).expect("json")
    };
    let (ra, rb) = (parse(a), parse(b));
    assert_ne!(ra["run_id"], rb["run_id"]);
    let ia = run_json(&["--uavs", "6", "--duration", "40", "--seed", "11", "--mode", "inproc"], &out_dir("ia"));
    let ib = run_json(&["--uavs", "6", "--duration", "40", "--seed", "12", "--mode", "inproc"], &out_dir("ib"));
    for k in METRIC_KEYS {
        assert_eq!(ra[*k], ia[*k], "run A's {k} was disturbed");
        assert_eq!(rb[*k], ib[*k], "run B's {k} was disturbed");
    }
    assert_clean_after(&ra, &oa);
    assert_clean_after(&rb, &ob);
}

#[test]
fn ctrl_c_stops_the_run_and_leaves_no_process_and_no_shared_memory_behind() {
    let out = out_dir("int");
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
    // SAFETY: SIGINT to our own child.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let status = child.wait().expect("wait");
    assert!(!status.success());
    let needle = out.display().to_string();
    let t1 = Instant::now();
    while !processes_mentioning(&needle).is_empty() && t1.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(processes_mentioning(&needle).is_empty(), "orphans: {:?}", processes_mentioning(&needle));
    let leftovers: Vec<String> = ["/dev/shm", "/tmp/iceoryx2"]
        .iter()
        .flat_map(|d| std::fs::read_dir(d).into_iter().flatten().flatten())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("cf_r"))
        .filter(|n| {
            let id = std::fs::read_to_string(out.join("run-id")).unwrap_or_default();
            !id.is_empty() && n.starts_with(&format!("cf_{}_", id.trim()))
        })
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    assert!(out.join("run-id").is_file(), "the run id file names the run");
}
