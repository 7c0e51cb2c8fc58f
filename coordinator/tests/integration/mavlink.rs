//! MAVLink end to end: the real `coordfield run --mavlink ...` against an independent MAVLink
//! peer written with pymavlink (`tests/mavlink/peer.py`), in the virtual environment that
//! `.ci/run` installs (`COORDFIELD_PYVENV`, default `target/pyvenv`).
//!
//! Without that Python the tests print a loud SKIPPED line and pass, unless
//! `COORDFIELD_REQUIRE_PYMAVLINK` is set (as in CI): then they fail.

use std::collections::{HashMap, HashSet};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use serde_json::Value;
use test_support::{SHORT_SCENARIO, fresh_dir, workspace_root};

use crate::{coordfield, coordfield_json};

/// The venv's Python, or `None` (after a loud note) when absent and not required.
fn python() -> Option<PathBuf> {
    let venv =
        std::env::var_os("COORDFIELD_PYVENV").map_or_else(|| workspace_root().join("target/pyvenv"), PathBuf::from);
    let py = venv.join("bin/python");
    if py.is_file() {
        return Some(py);
    }
    if std::env::var_os("COORDFIELD_REQUIRE_PYMAVLINK").is_some() {
        panic!("COORDFIELD_REQUIRE_PYMAVLINK is set but {} does not exist", py.display());
    }
    eprintln!(
        "\n*** SKIPPED: MAVLink end-to-end test: no pymavlink venv at {} (run .ci/run, or set COORDFIELD_PYVENV) ***\n",
        venv.display()
    );
    None
}

/// A fresh, existing folder for MAVLink test `name`.
fn mavlink_dir(name: &str) -> PathBuf {
    let d = fresh_dir(&format!("mavlink-{name}"));
    std::fs::create_dir_all(&d).expect("create out dir");
    d
}

/// The pymavlink peer, running until [`Peer::finish`] closes its stdin.
struct Peer {
    child: Child,
    stdin: Option<ChildStdin>,
    base_port: u16,
    report: PathBuf,
}

impl Peer {
    fn start(py: &Path, mode: &str, uavs: usize, dir: &Path, extra: &[&str]) -> Self {
        let report = dir.join(format!("peer-{mode}.json"));
        let mut child = Command::new(py)
            .arg(workspace_root().join("tests/mavlink/peer.py"))
            .args([mode, "--uavs", &uavs.to_string(), "--out"])
            .arg(&report)
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start the pymavlink peer");
        let stdin = child.stdin.take();
        let mut line = String::new();
        let mut out = BufReader::new(child.stdout.take().expect("peer stdout"));
        let _ = out.read_line(&mut line);
        let base_port = line
            .trim()
            .strip_prefix("READY ")
            .and_then(|p| p.parse().ok())
            .unwrap_or_else(|| panic!("the pymavlink peer did not start (said {line:?}); is pymavlink installed?"));
        Self { child, stdin, base_port, report }
    }

    fn finish(mut self) -> Value {
        drop(self.stdin.take());
        let status = self.child.wait().expect("wait for the peer");
        assert!(status.success(), "the pymavlink peer failed: {status}");
        let text = std::fs::read_to_string(&self.report).expect("peer report");
        serde_json::from_str(&text).expect("peer report is JSON")
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `coordfield run ... --json` with MAVLink to the peer; returns the summary.
fn run_with_mavlink(scenario: &Path, out: &Path, peer: &Peer, extra: &[&str]) -> Value {
    let link = format!("udpout:127.0.0.1:{}", peer.base_port);
    let scenario = scenario.to_str().expect("a UTF-8 scenario path");
    coordfield_json(&[&["run", "--scenario", scenario, "--mavlink", &link], extra].concat(), out)
}

fn num(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} missing in {v}"))
}

/// `mavlink-<i>.csv`: (sysid, time_boot_ms) -> the map-frame (vx, vy) the agent commanded.
fn commanded(out: &Path, uavs: usize) -> HashMap<(u64, u64), (f64, f64)> {
    let mut rows = HashMap::new();
    for i in 0..uavs {
        let path = out.join(format!("mavlink-{i}.csv"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let p = |k: usize| f[k].parse::<f64>().unwrap_or_else(|e| panic!("{line}: {e}"));
            rows.insert((p(1) as u64, p(0) as u64), (p(3), p(4)));
        }
    }
    rows
}

#[test]
fn every_uav_streams_heartbeats_and_velocity_setpoints_an_independent_peer_accepts() {
    let Some(py) = python() else { return };
    let out = mavlink_dir("stream");
    let uavs = 2;
    let peer = Peer::start(&py, "record", uavs, &out, &[]);
    let doc = run_with_mavlink(Path::new(SHORT_SCENARIO), &out, &peer, &["--uavs", "2", "--duration", "6"]);
    let seen = peer.finish();
    assert_eq!(doc["realtime"], Value::Bool(true), "--mavlink runs in real time");
    assert_eq!(num(&doc["mavlink"], "links"), 2.0);

    // A heartbeat per UAV, each from its own system id, as an onboard controller.
    let hbs = seen["heartbeats"].as_array().expect("heartbeats");
    let sysids: HashSet<u64> = hbs.iter().map(|h| h["sysid"].as_u64().expect("sysid")).collect();
    assert_eq!(sysids, HashSet::from([1, 2]), "sysid = 1 + UAV index");
    for h in hbs {
        assert_eq!(h["compid"], 191, "MAV_COMP_ID_ONBOARD_COMPUTER");
        assert_eq!(h["type"], 18, "MAV_TYPE_ONBOARD_CONTROLLER");
        assert_eq!(h["autopilot"], 8, "MAV_AUTOPILOT_INVALID");
        // UAV i's stream arrives on base port + i.
        assert_eq!(h["socket"].as_u64().map(|s| s + 1), h["sysid"].as_u64());
    }

    let sps = seen["setpoints"].as_array().expect("setpoints");
    let rows = commanded(&out, uavs);
    let mut moving = 0;
    for sysid in [1u64, 2] {
        let mine: Vec<&Value> = sps.iter().filter(|s| s["sysid"] == sysid).collect();
        assert!(mine.len() > 20, "sysid {sysid}: only {} setpoints", mine.len());
        // The promised rate is 20 Hz; ask for 10 Hz on average (the floor) to allow a
        // noisy machine.
        let t = |s: &Value| num(s, "t");
        let span = t(mine[mine.len() - 1]) - t(mine[0]);
        let rate = (mine.len() - 1) as f64 / span;
        assert!(rate >= 10.0, "sysid {sysid}: {rate:.1} setpoints/s over {span:.1} s");
        let beats = hbs.iter().filter(|h| h["sysid"] == sysid).count();
        assert!(beats as f64 >= (span * 0.5).floor().max(2.0), "sysid {sysid}: {beats} heartbeats in {span:.1} s");
        for s in mine {
            assert_eq!(s["type_mask"], 3527, "velocity only");
            assert_eq!(s["frame"], 1, "MAV_FRAME_LOCAL_NED");
            assert_eq!((s["target_system"].as_u64(), s["target_component"].as_u64()), (Some(sysid), Some(1)));
            assert_eq!((num(s, "vz"), num(s, "z")), (0.0, -20.0), "fixed altitude");
            let key = (sysid, s["time_boot_ms"].as_u64().expect("time_boot_ms"));
            let (vx, vy) = *rows.get(&key).unwrap_or_else(|| panic!("setpoint {key:?} is not in the agent's log"));
            // NED north = map y (north), NED east = map x (east).
            assert!((num(s, "vx") - vy).abs() < 1e-4 && (num(s, "vy") - vx).abs() < 1e-4, "{s} vs ({vx}, {vy})");
            moving += usize::from(vx.hypot(vy) > 0.5);
        }
    }
    assert!(moving > 20, "the agents commanded motion in only {moving} setpoints");
    assert!(sps.len() as f64 >= 0.9 * rows.len() as f64, "{} of {} setpoints arrived", sps.len(), rows.len());
}

/// The short scenario for 2 UAVs, without random events, and with `tasks` as its only
/// instruction (none when empty).
fn vehicle_scenario(tasks: &str) -> String {
    let text = std::fs::read_to_string(SHORT_SCENARIO).expect("short.toml");
    let mut head = text.split("# ---- timed instructions").next().expect("head").to_owned();
    for key in ["crowd_per_min", "incident_per_min", "signal_fault_per_min", "suspect_per_min"] {
        let at = head.find(&format!("{key} = ")).expect("event key");
        let end = at + head[at..].find('\n').expect("line end");
        head.replace_range(at..end, &format!("{key} = 0.0"));
    }
    if tasks.is_empty() {
        head
    } else {
        format!("{head}\n[[instruction]]\nat_s = 0.0\ntext = \"inspect\"\ntasks = [{tasks}]\n")
    }
}

/// UAV 0's spawn point: an in-process run of one tick, read back from `trajectories.csv`.
fn spawn_of_uav0(scenario: &Path, out: &Path) -> (f64, f64) {
    let status = coordfield()
        .arg("run")
        .arg("--scenario")
        .arg(scenario)
        .args(["--uavs", "2", "--duration", "0.1", "--mode", "inproc", "--json", "--out"])
        .arg(out)
        .stdout(Stdio::null())
        .status()
        .expect("spawn coordfield");
    assert!(status.success());
    let text = std::fs::read_to_string(out.join("trajectories.csv")).expect("trajectories");
    let row = text.lines().nth(1).expect("first row");
    let f: Vec<f64> = row.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
    assert_eq!(f[1], 0.0, "first row is UAV 0: {row}");
    (f[4], f[5])
}

#[test]
fn a_fake_vehicle_closes_the_loop_and_serves_a_task_and_a_silent_vehicle_is_lost() {
    let Some(py) = python() else { return };
    let out = mavlink_dir("vehicle");
    let probe = out.join("probe.toml");
    std::fs::write(&probe, vehicle_scenario("")).expect("write");
    let (x0, y0) = spawn_of_uav0(&probe, &out.join("probe"));
    // One inspection task 50 m along UAV 0's road (streets every 100 m).
    let tx = if x0 < 500.0 { x0 + 50.0 } else { x0 - 50.0 };
    let scenario = out.join("vehicle.toml");
    let task = format!(
        "{{ type = \"inspection\", target = \"point\", x = {tx:.1}, y = {y0:.1}, radius = 30.0, weight = 1.0, service_s = 3.0 }}"
    );
    std::fs::write(&scenario, vehicle_scenario(&task)).expect("write");

    // A vehicle with a 0.3 s first-order lag; vehicle 1 goes silent 2 s in.
    let flags = ["--lag-s", "0.3", "--silent-uav", "1", "--silent-after", "2"];
    let peer = Peer::start(&py, "vehicle", 2, &out, &flags);
    let args = ["--uavs", "2", "--duration", "24", "--pose-source", "mavlink", "--mavlink-timeout-s", "2"];
    let doc = run_with_mavlink(&scenario, &out, &peer, &args);
    let vehicles = peer.finish();
    let m = &doc["mavlink"];
    assert_eq!(num(&doc, "tasks_released"), 1.0);
    assert_eq!(num(&doc, "tasks_completed"), 1.0, "the task is served through the fake vehicle: {doc}");
    assert!(num(m, "external_poses_applied") > 50.0, "{m}");
    assert_eq!(num(m, "external_poses_rejected"), 0.0, "{m}");
    assert_eq!((num(m, "vehicles_lost"), num(&doc, "uavs_lost")), (1.0, 1.0), "the silent vehicle is lost: {m}");
    assert!(vehicles["accepted"][0].as_u64().unwrap_or(0) > 50, "{vehicles}");
    assert_eq!(vehicles["rejected"], serde_json::json!([0, 0]), "every setpoint had the right target, mask, frame");

    // The world's last pose of UAV 0 is the vehicle's: its origin is UAV 0's spawn point.
    let ned = &vehicles["ned"][0];
    let (vx, vy) = (x0 + ned[1].as_f64().expect("e"), y0 + ned[0].as_f64().expect("n"));
    let text = std::fs::read_to_string(out.join("trajectories.csv")).expect("trajectories");
    let last = text.lines().rev().find(|l| l.split(',').nth(1) == Some("0")).expect("a row of UAV 0");
    let f: Vec<f64> = last.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
    let gap = (f[4] - vx).hypot(f[5] - vy);
    assert!(gap < 5.0, "world ({:.1}, {:.1}) vs vehicle ({vx:.1}, {vy:.1})", f[4], f[5]);
    assert!((f[4] - tx).hypot(f[5] - y0) < 35.0, "UAV 0 ended near the task: {last}");
}

#[test]
fn bad_mavlink_flags_are_bad_input_that_names_the_flag() {
    let cases: &[(&[&str], &str)] = &[
        (&["--mavlink", "tcp:127.0.0.1:5760"], "--mavlink"),
        (&["--mavlink", "udpout:127.0.0.1:65535", "--uavs", "2"], "--mavlink"),
        (
            &["--mavlink", "udpout:127.0.0.1:14550", "--mavlink-sysid-base", "255", "--uavs", "2"],
            "--mavlink-sysid-base",
        ),
        (&["--mavlink", "udpout:127.0.0.1:14550", "--mode", "inproc"], "--mavlink"),
        (&["--mavlink", "udpout:127.0.0.1:14550", "--mavlink-timeout-s", "0"], "--mavlink-timeout-s"),
        (&["--pose-source", "mavlink"], "--pose-source"),
    ];
    let out = mavlink_dir("bad-flags");
    for (args, flag) in cases {
        let output = coordfield()
            .arg("run")
            .args(["--scenario", SHORT_SCENARIO])
            .args(*args)
            .arg("--out")
            .arg(&out)
            .output()
            .expect("spawn coordfield");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(flag) && stderr.lines().count() == 1, "{args:?}: {stderr}");
    }
}
