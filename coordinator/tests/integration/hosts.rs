//! Agents on other hosts (issue 17): three network namespaces stand in for the world's host
//! and two agents hosts, each with its own `/dev/shm`, joined to the hub by veth pairs. The
//! agents reach the world only through the Zenoh gateways.
//!
//! These tests need root and iproute2; without them they skip with a banner (CI sets
//! `COORDFIELD_REQUIRE_NETNS=1`, which makes a skip a failure).

use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

use coordinator::netns::{Hosts, netns_or_skip};
use serde_json::Value;

/// The keys of a run's summary that are wall-clock measurements, not outcomes.
const TIMING: &[&str] = &[
    "wall_time_s",
    "decision_us_mean",
    "decision_us_p50",
    "decision_us_p99",
    "tick_wall_us_p50",
    "tick_wall_us_p99",
    "tick_wall_us_mean",
    "plan_ms_mean",
    "plan_ms_p50",
    "plan_ms_p99",
    "out_dir",
    "run_id",
];

const PORT: u16 = 7447;

fn binary() -> PathBuf {
    std::env::var_os("COORDFIELD_BIN").unwrap_or_else(|| env!("CARGO_BIN_EXE_coordfield").into()).into()
}

/// A run's summary without its timing keys and names.
fn metrics_of(summary: &Value) -> Value {
    let mut m = summary.clone();
    let obj = m.as_object_mut().expect("a summary is an object");
    for k in TIMING {
        obj.remove(*k);
    }
    m
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Wait for `child` at most `secs`; kill it (and fail) when it takes longer.
fn wait(child: &mut Child, what: &str, secs: u64, log: &Path) -> ExitStatus {
    let until = Instant::now() + Duration::from_secs(secs);
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            return status;
        }
        if Instant::now() > until {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not end within {secs} s:\n{}", std::fs::read_to_string(log).unwrap_or_default());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `coordfield run` on the hub, listening for the agents of `remote` (`A-B`).
fn spawn_hub(hosts: &Hosts, dir: &Path, run_id: &str, run: &[&str], remote: &str, port: u16) -> Child {
    let out = dir.join("hub");
    let mut args: Vec<String> = run.iter().map(|s| (*s).to_owned()).collect();
    args.extend(
        [
            "--listen",
            &format!("tcp/0.0.0.0:{port}"),
            "--remote-uavs",
            remote,
            "--run-id",
            run_id,
            "--host-timeout-ms",
            "1000",
            "--no-figures",
            "--out",
        ]
        .map(str::to_owned),
    );
    args.push(out.display().to_string());
    hosts.spawn(0, binary(), &args, [("COORDFIELD_NO_PROGRESS", "1")], &dir.join("hub.log")).expect("hub")
}

/// `coordfield agents` on host `i` for `uavs`.
fn spawn_agents(
    hosts: &Hosts,
    dir: &Path,
    i: usize,
    run_id: &str,
    uavs: &str,
    hub_timeout_s: &str,
    port: u16,
) -> Child {
    let out = dir.join(format!("agents-{i}"));
    let connect = format!("tcp/{}:{port}", hosts.hub_addr(i));
    let args = [
        "agents",
        "--connect",
        &connect,
        "--run-id",
        run_id,
        "--uavs",
        uavs,
        "--hub-timeout-s",
        hub_timeout_s,
        "--connect-timeout-s",
        "60",
        "--out",
        &out.display().to_string(),
    ];
    let log = dir.join(format!("agents-{i}.log"));
    hosts.spawn(i, binary(), args, [("COORDFIELD_NO_PROGRESS", "1")], &log).expect("agents")
}

/// Nothing of the run on any host: no process, no file in its `/dev/shm`.
fn assert_nothing_left(hosts: &Hosts) {
    for i in 0..hosts.len() {
        let pids = hosts.pids(i).expect("pids");
        assert!(pids.is_empty(), "host {i} still runs processes {pids:?}");
        let left = hosts.shm_entries(i).expect("shm");
        let ours: Vec<_> = left.iter().filter(|p| p.to_string_lossy().contains("cf_")).collect();
        assert!(ours.is_empty(), "host {i} left {ours:?} in /dev/shm");
    }
}

#[test]
fn agents_split_over_two_other_hosts_give_the_metrics_of_one_host() {
    if !netns_or_skip("agents_split_over_two_other_hosts_give_the_metrics_of_one_host") {
        return;
    }
    let dir = test_support::fresh_dir("hosts-same-metrics");
    let sut = Hosts::create("same", 3).expect("fake hosts");
    // The decentralized allocator, and a centralized one (its plans cross the network too).
    for (k, algorithm) in ["coordfield", "hungarian"].into_iter().enumerate() {
        let dir = dir.join(algorithm);
        std::fs::create_dir_all(&dir).expect("dir");
        let run = ["run", "--seed", "5", "--uavs", "6", "--duration", "150", "--algorithm", algorithm];
        let single = super::coordfield_json(&[&run[..], &["--no-figures"]].concat(), &dir.join("single"));
        let run_id = format!("rs{}-{k}", std::process::id());
        let port = PORT + k as u16;
        let mut hub = spawn_hub(&sut, &dir, &run_id, &run, "2-5", port);
        let mut a1 = spawn_agents(&sut, &dir, 1, &run_id, "2-3", "10", port);
        let mut a2 = spawn_agents(&sut, &dir, 2, &run_id, "4-5", "10", port);
        let hub_status = wait(&mut hub, "the hub's run", 180, &dir.join("hub.log"));
        let s1 = wait(&mut a1, "agents host 1", 30, &dir.join("agents-1.log"));
        let s2 = wait(&mut a2, "agents host 2", 30, &dir.join("agents-2.log"));
        let log = |n: &str| std::fs::read_to_string(dir.join(n)).unwrap_or_default();
        assert!(hub_status.success(), "{algorithm} hub: {hub_status}\n{}", log("hub.log"));
        assert!(
            s1.success() && s2.success(),
            "agents hosts: {s1}, {s2}\n{}\n{}",
            log("agents-1.log"),
            log("agents-2.log")
        );
        let across = read_json(&dir.join("hub").join("summary.json"));
        assert!(across["tasks_completed"].as_u64() > Some(0), "{algorithm}: the episode completes tasks: {across}");
        assert_eq!(
            metrics_of(&across),
            metrics_of(&single),
            "{algorithm}: lockstep across hosts gives the one-host metrics"
        );
        let gateway = read_json(&dir.join("hub").join("gateway.json"));
        assert_eq!(gateway["proxies_created"], 4, "one proxy per remote agent: {gateway}");
        assert_eq!(gateway["hosts_lost"], 0, "{gateway}");
        assert_eq!(gateway["rejected"], 0, "{gateway}");
        for i in [1, 2] {
            let r = read_json(&dir.join(format!("agents-{i}")).join("agents-result.json"));
            assert_eq!(r["ended"], "stopped", "host {i}: {r}");
            assert_eq!(r["shm_leftovers"], 0, "host {i}: {r}");
        }
        assert_nothing_left(&sut);
    }
}

/// The `uav_events` of `kind` in a world result, as (id, t).
fn events(world: &Value, kind: &str) -> Vec<(u64, f64)> {
    world["uav_events"]
        .as_array()
        .expect("uav_events")
        .iter()
        .filter(|e| e["kind"] == kind)
        .map(|e| (e["id"].as_u64().expect("id"), e["t"].as_f64().expect("t")))
        .collect()
}

#[test]
fn a_host_cut_off_mid_run_has_its_uavs_lost_the_others_fly_on_and_it_rejoins_when_the_link_returns() {
    if !netns_or_skip("a_host_cut_off_mid_run_has_its_uavs_lost_the_others_fly_on_and_it_rejoins_when_the_link_returns")
    {
        return;
    }
    let dir = test_support::fresh_dir("hosts-cut");
    std::fs::create_dir_all(&dir).expect("dir");
    let sut = Hosts::create("cut", 3).expect("fake hosts");
    let run_id = format!("rc{}", std::process::id());
    // Long enough in sim time that the cut falls mid-run on any machine: checked below.
    let run = ["run", "--seed", "7", "--uavs", "6", "--duration", "900"];
    let mut hub = spawn_hub(&sut, &dir, &run_id, &run, "2-5", PORT);
    let mut a1 = spawn_agents(&sut, &dir, 1, &run_id, "2-3", "10", PORT);
    let mut a2 = spawn_agents(&sut, &dir, 2, &run_id, "4-5", "30", PORT);
    std::thread::sleep(Duration::from_secs(3));
    sut.cut(2).expect("cut host 2's link");
    std::thread::sleep(Duration::from_secs(3));
    sut.restore(2).expect("restore host 2's link");
    let hub_status = wait(&mut hub, "the hub's run", 240, &dir.join("hub.log"));
    let s1 = wait(&mut a1, "agents host 1", 30, &dir.join("agents-1.log"));
    let s2 = wait(&mut a2, "agents host 2", 60, &dir.join("agents-2.log"));
    let log = |n: &str| std::fs::read_to_string(dir.join(n)).unwrap_or_default();
    assert!(hub_status.success(), "hub: {hub_status}\n{}", log("hub.log"));
    assert!(s1.success(), "agents host 1: {s1}\n{}", log("agents-1.log"));
    assert!(s2.success(), "agents host 2 (rejoined): {s2}\n{}", log("agents-2.log"));
    let world = read_json(&dir.join("hub").join("world-result.json"));
    let dead = events(&world, "dead");
    let mut dead_ids: Vec<u64> = dead.iter().map(|(id, _)| *id).collect();
    dead_ids.sort_unstable();
    dead_ids.dedup();
    assert_eq!(dead_ids, vec![4, 5], "the cut host's UAVs, and only they, are lost: {:?}", world["uav_events"]);
    let lost_at = dead.iter().map(|(_, t)| *t).fold(f64::INFINITY, f64::min);
    let end = world["summary"]["ticks"].as_f64().unwrap_or(0.0) * world["tick_s"].as_f64().unwrap_or(0.1);
    assert!(lost_at > 0.0 && lost_at < end * 0.9, "the cut must fall mid-run: lost at {lost_at} s of {end} s");
    let rejoined = events(&world, "rejoined");
    let back_at = rejoined.iter().map(|(_, t)| *t).fold(f64::INFINITY, f64::min);
    assert!(
        rejoined.iter().any(|(id, _)| *id == 4) && rejoined.iter().any(|(id, _)| *id == 5),
        "the host's agents take their UAVs back when the link returns: {:?}",
        world["uav_events"]
    );
    let done: Vec<f64> =
        world["completed_at_s"].as_array().expect("completed_at_s").iter().filter_map(Value::as_f64).collect();
    assert!(
        done.iter().any(|t| *t > lost_at && *t < back_at),
        "the other UAVs complete tasks while the host is cut off (lost {lost_at} s, back {back_at} s): {done:?}"
    );
    let gateway = read_json(&dir.join("hub").join("gateway.json"));
    assert!(gateway["hosts_lost"].as_u64() >= Some(1) && gateway["hosts_rejoined"].as_u64() >= Some(1), "{gateway}");
    for i in [1, 2] {
        let r = read_json(&dir.join(format!("agents-{i}")).join("agents-result.json"));
        assert_eq!(r["shm_leftovers"], 0, "host {i}: {r}");
    }
    assert_nothing_left(&sut);
}

/// `coordfield ARGS`: its exit code and stderr.
fn fails(args: &[&str]) -> (Option<i32>, String) {
    let out = super::coordfield().args(args).output().expect("spawn coordfield");
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn bad_network_options_are_refused_on_one_line_naming_the_option() {
    for (args, names) in [
        (&["agents", "--connect", "127.0.0.1:7447", "--run-id", "r1", "--uavs", "1-2"][..], "--connect"),
        (&["agents", "--connect", "tcp/127.0.0.1:7447", "--run-id", "r_1", "--uavs", "1-2"][..], "--run-id"),
        (&["agents", "--connect", "tcp/127.0.0.1:7447", "--run-id", "r1", "--uavs", "5..2"][..], "--uavs"),
        (
            &["agents", "--connect", "tcp/127.0.0.1:7447", "--run-id", "r1", "--uavs", "1-2", "--hub-timeout-s", "0"][..],
            "--hub-timeout-s",
        ),
        (&["run", "--uavs", "6", "--listen", "tcp/0.0.0.0:7447", "--remote-uavs", "4..9"][..], "--remote-uavs"),
        (&["run", "--uavs", "6", "--listen", "tcp:7447", "--remote-uavs", "4..5"][..], "--listen"),
        (&["run", "--mode", "inproc", "--listen", "tcp/0.0.0.0:7447", "--remote-uavs", "4..5"][..], "--listen"),
    ] {
        let (code, stderr) = fails(args);
        assert_eq!(code, Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: one line: {stderr}");
        assert!(stderr.contains(names), "{args:?} must name {names}: {stderr}");
    }
}

#[test]
fn an_agents_host_with_no_hub_gives_up_after_its_connect_timeout_naming_the_endpoint() {
    let dir = test_support::fresh_dir("hosts-no-hub");
    let out = dir.join("agents");
    let (code, stderr) = fails(&[
        "agents",
        "--connect",
        "tcp/127.0.0.1:9",
        "--run-id",
        "rnobody",
        "--uavs",
        "0..1",
        "--connect-timeout-s",
        "1",
        "--out",
        &out.display().to_string(),
        "--json",
    ]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("no hub of run rnobody answered at tcp/127.0.0.1:9"), "{stderr}");
    assert!(!out.exists(), "nothing is written for a run never joined");
}
