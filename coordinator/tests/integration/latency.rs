//! `coordfield latency --across-namespaces` (issue 17): the episode with the world and the
//! agents on fake hosts, next to the same-host one and the raw Zenoh round trip. Only the
//! shape and the sanity of the figures are checked, never their size (a shared machine).

use std::process::Command;

use coordinator::netns::{self, netns_or_skip};
use serde_json::{Value, json};
use test_support::fresh_dir;

use super::coordfield;

/// A `{p50, p99, p999, max, count}` object of `count` positive samples, in order.
fn assert_sane_quantiles(doc: &Value, key: &str, count: u64) {
    let q = &doc[key];
    let f = |k: &str| q[k].as_f64().unwrap_or_else(|| panic!("{key}.{k} is not a number: {q}"));
    assert_eq!(q["count"], count, "{key}: {q}");
    assert!(f("p50") > 0.0, "{key}: {q}");
    assert!(f("p50") <= f("p99") && f("p99") <= f("p999") && f("p999") <= f("max"), "{key}: {q}");
}

/// The namespaces that coordfield process `pid` made and left.
fn namespaces_of(pid: u32) -> Vec<String> {
    let mark = format!("-{pid}-");
    netns::namespaces().expect("list the namespaces").into_iter().filter(|n| n.contains(&mark)).collect()
}

/// `coordfield latency ARGS --across-namespaces --json --out OUT` that must succeed: its
/// document, after checking that it left no namespace and wrote the same `latency.json`.
fn latency_across(name: &str, args: &[&str]) -> Value {
    let out = fresh_dir(name);
    let child = coordfield()
        .arg("latency")
        .args(args)
        .args(["--across-namespaces", "--json", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn coordfield");
    let pid = child.id();
    let doc = test_support::json_of(&child.wait_with_output().expect("wait for coordfield"));
    assert_eq!(namespaces_of(pid), Vec::<String>::new(), "fake hosts left behind");
    let file: Value = serde_json::from_str(&std::fs::read_to_string(out.join("latency.json")).expect("latency.json"))
        .expect("latency.json is JSON");
    assert_eq!(file, doc, "latency.json is the printed document");
    doc
}

#[test]
fn latency_across_namespaces_in_lockstep_reports_the_round_trip_beside_the_same_host_one_and_raw_zenoh() {
    if !netns_or_skip("latency_across_namespaces_in_lockstep_reports_the_round_trip") {
        return;
    }
    let doc = latency_across("latency-across", &["--uavs", "5", "--ticks", "40", "--raw-samples", "300"]);
    let sut = &doc["across_namespaces"];
    assert_eq!(sut["agent_hosts"], json!([[0, 2], [3, 4]]), "the odd UAV goes to host 1: {sut}");
    assert_eq!(sut["ticks"], 40);
    assert_sane_quantiles(sut, "tick_round_trip_us", 40);
    assert_sane_quantiles(sut, "agent_to_world_us", 5 * 40);
    assert_sane_quantiles(sut, "raw_zenoh_us", 300);
    assert_sane_quantiles(sut, "raw_zenoh_frame_us", 300);
    assert_eq!(sut["raw_zenoh_bytes"], 256);
    let frame = sut["downlink_frame_bytes"].as_u64().expect("a downlink frame size");
    assert!(frame > 256, "a downlink frame of 5 UAVs carries their poses and states: {frame} bytes");
    for (k, r) in sut["ratios"].as_object().expect("ratios") {
        assert!(r.as_f64().is_some_and(|r| r.is_finite() && r > 0.0), "{k}: {r}");
    }
    assert_eq!(sut["ratios"].as_object().map(|r| r.len()), Some(4), "{sut}");
    let same_p50 = doc["tick_round_trip_us"]["p50"].as_f64().expect("same-host p50");
    let across_p50 = sut["tick_round_trip_us"]["p50"].as_f64().expect("across p50");
    let ratio = sut["ratios"]["round_trip_p50_over_same_host_p50"].as_f64().expect("ratio");
    assert!((ratio - across_p50 / same_p50).abs() < 1e-9 * ratio, "{ratio} vs {across_p50} / {same_p50}");
    assert_eq!(sut["same_metrics_as_same_host"], true, "lockstep across hosts gives the same metrics: {sut}");
    for k in ["incomplete_ticks", "missing_commands", "uavs_lost", "shm_leftovers"] {
        assert_eq!(sut[k], 0, "{k}: {sut}");
    }
    assert!(sut["missed_deadlines"].is_u64(), "{sut}");
    assert_eq!(sut["holds_realtime"], Value::Null, "lockstep has no deadline to hold");
    assert_eq!(doc["holds_realtime"], Value::Null);
}

#[test]
fn latency_across_namespaces_in_real_time_counts_missed_deadlines_and_incomplete_ticks() {
    if !netns_or_skip("latency_across_namespaces_in_real_time_counts_missed_deadlines") {
        return;
    }
    let args = ["--uavs", "4", "--ticks", "30", "--realtime", "--hz", "20", "--raw-samples", "100"];
    let doc = latency_across("latency-across-rt", &args);
    let sut = &doc["across_namespaces"];
    assert_eq!(sut["ticks"], 30);
    let (missed, incomplete, lost) =
        (sut["missed_deadlines"].as_u64(), sut["incomplete_ticks"].as_u64(), sut["uavs_lost"].as_u64());
    let (Some(missed), Some(incomplete), Some(lost)) = (missed, incomplete, lost) else { panic!("counts: {sut}") };
    assert!(missed <= 30 && incomplete <= 30, "{sut}");
    assert_eq!(sut["holds_realtime"], json!(missed == 0 && incomplete == 0 && lost == 0), "{sut}");
    assert!(doc["holds_realtime"].is_boolean(), "{doc}");
    assert_sane_quantiles(sut, "raw_zenoh_us", 100);
}

#[test]
fn latency_across_namespaces_refuses_a_fleet_it_cannot_split_and_a_user_who_is_not_root() {
    let out = coordfield().args(["latency", "--uavs", "1", "--across-namespaces"]).output().expect("spawn");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--uavs must be at least 2") && err.lines().count() == 1, "{err}");
    let args = ["latency", "--uavs", "4", "--ticks", "5", "--across-namespaces"];
    let is_root = std::fs::read_to_string("/proc/self/status")
        .is_ok_and(|s| s.lines().any(|l| l.starts_with("Uid:") && l.split_whitespace().nth(2) == Some("0")));
    let out = if is_root {
        // As nobody, through util-linux's setpriv (the binary must be readable by nobody).
        let bin = std::env::var_os("COORDFIELD_BIN").unwrap_or_else(|| env!("CARGO_BIN_EXE_coordfield").into());
        let out = Command::new("setpriv")
            .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
            .arg(bin)
            .args(args)
            .output();
        match out {
            Ok(o) if !String::from_utf8_lossy(&o.stderr).contains("setpriv:") => o,
            other => {
                eprintln!("not checked as nobody: setpriv cannot run coordfield here: {other:?}");
                return;
            }
        }
    } else {
        coordfield().args(args).output().expect("spawn")
    };
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--across-namespaces needs network namespaces") && err.lines().count() == 1, "{err}");
    assert!(err.contains("not root"), "{err}");
}

#[test]
fn ctrl_c_across_namespaces_stops_every_program_on_the_fake_hosts_and_removes_the_hosts() {
    if !netns_or_skip("ctrl_c_across_namespaces_stops_every_program_on_the_fake_hosts") {
        return;
    }
    let out = fresh_dir("latency-across-ctrl-c");
    // Long enough in lockstep that the run across hosts is still going when the signal comes.
    let mut child = coordfield()
        .args(["latency", "--uavs", "4", "--ticks", "30000", "--raw-samples", "100", "--across-namespaces", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn coordfield");
    let across = out.join("across");
    let ids: Vec<String> = ["hub", "host1", "host2"]
        .iter()
        .map(|h| test_support::run_id_of(&across.join(h), 300).unwrap_or_else(|| panic!("{h} never started its run")))
        .collect();
    let t0 = std::time::Instant::now();
    while test_support::processes_of_run(&ids[1]).len() < 2 {
        assert!(t0.elapsed().as_secs() < 60, "host 1's agents never started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // SAFETY: SIGINT to our own child.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let t1 = std::time::Instant::now();
    while child.try_wait().expect("wait").is_none() {
        assert!(t1.elapsed().as_secs() < 30, "latency still runs 30 s after Ctrl-C");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let pid = child.id();
    let o = child.wait_with_output().expect("wait");
    assert_eq!(o.status.code(), Some(130), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(namespaces_of(pid), Vec::<String>::new(), "fake hosts left behind");
    for id in &ids {
        assert_eq!(test_support::processes_of_run(id), Vec::<u32>::new(), "processes of run {id} outlived latency");
    }
}
