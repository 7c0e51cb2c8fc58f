//! Runs that share a machine, end to end (issue 15, items 1 and 4): two runs never share an
//! output folder, an agent that dies without an injected fault fails its run, and what a
//! `kill -9`ed supervisor leaves in shared memory is swept by the next run or by
//! `coordfield clean`, while a live run is left alone.
//!
//! Every test also runs against an older build (`COORDFIELD_BIN=/path/to/coordfield`) to
//! show what it catches. No assertion on wall-clock time: the waits below are patience, not
//! measurements.

#![allow(clippy::unwrap_used)] // tests may panic on purpose

use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde_json::Value;
use test_support::{
    SHORT_SCENARIO as SHORT, fresh_dir as fresh_out, iox2_files_of_run, process_of_run, processes_of_run, wait_for_file,
};

use super::coordfield;

/// Every process-mode run sweeps dead runs when it starts: the tests of this file take turns,
/// so that one test's sweep does not take the dead run another test is about to look at.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn spawn(args: &[&str]) -> Child {
    coordfield().args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn coordfield")
}

fn stderr_of(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json_of(o: &Output) -> Value {
    assert!(o.status.success(), "coordfield failed ({}): {}", o.status, stderr_of(o));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("stdout is not one JSON document: {e}"))
}

/// The run id a process-mode run wrote into its output folder, once it has.
fn run_id_in(out: &Path) -> String {
    assert!(wait_for_file(&out.join("run-id"), 60), "no run-id in {}", out.display());
    let t0 = Instant::now();
    loop {
        let id = std::fs::read_to_string(out.join("run-id")).unwrap_or_default().trim().to_owned();
        if !id.is_empty() || t0.elapsed() > Duration::from_secs(10) {
            return id;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn sigkill(pid: u32) {
    // SAFETY: SIGKILL to a process this test started.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGKILL);
    }
}

/// Wait (up to `secs`) until no process names `run_id`.
fn wait_until_gone(run_id: &str, secs: u64) {
    let t0 = Instant::now();
    while !processes_of_run(run_id).is_empty() && t0.elapsed() < Duration::from_secs(secs) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(processes_of_run(run_id).is_empty(), "processes of {run_id} left: {:?}", processes_of_run(run_id));
}

/// A process-mode run of the short scenario on the wall clock (so that it lasts `secs`
/// seconds) with `uavs` agents into `out`, once its world ticks; with its run id.
fn start_realtime(out: &Path, uavs: &str, secs: &str, extra: &[&str]) -> (Child, String) {
    let o = out.display().to_string();
    let mut args = vec!["run", "--scenario", SHORT, "--uavs", uavs, "--realtime", "--duration", secs];
    args.extend_from_slice(extra);
    args.extend(["--no-figures", "--json", "--out", &o]);
    let child = spawn(&args);
    let run_id = run_id_in(out);
    assert!(test_support::wait_for_output_begun(out, "trajectories.csv", 60), "the world of {run_id} never started");
    (child, run_id)
}

/// A process-mode run on the wall clock (so it lasts), its supervisor killed with SIGKILL once
/// its agents are up; returns the dead run's id, after checking that it did leave files.
fn kill_9_a_supervisor(name: &str) -> String {
    let (mut child, run_id) = start_realtime(&fresh_out(name), "3", "600", &[]);
    std::thread::sleep(Duration::from_millis(500));
    sigkill(child.id());
    let _ = child.wait();
    wait_until_gone(&run_id, 10);
    assert!(!iox2_files_of_run(&run_id).is_empty(), "the killed run left nothing to sweep: the test proves nothing");
    run_id
}

#[test]
fn two_runs_given_the_same_out_never_mix_one_is_refused_with_exit_2() {
    let _turn = one_at_a_time();
    let out = fresh_out("same-out");
    // B starts while A runs: A's world ticks, so A owns the folder (B is refused at once).
    let (a, _) = start_realtime(&out, "3", "4", &["--seed", "21"]);
    let b = spawn(&[
        "run",
        "--scenario",
        SHORT,
        "--uavs",
        "3",
        "--realtime",
        "--duration",
        "8",
        "--seed",
        "22",
        "--no-figures",
        "--json",
        "--out",
        &out.display().to_string(),
    ]);
    let (oa, ob) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    assert_eq!(ob.status.code(), Some(2), "B must be refused while A owns the folder: {}", stderr_of(&ob));
    assert!(stderr_of(&ob).contains("in use"), "{}", stderr_of(&ob));
    assert_eq!(stderr_of(&ob).trim_end().lines().count(), 1, "{}", stderr_of(&ob));
    let ra = json_of(&oa);
    assert_eq!(ra["seed"], 21);
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["seed"], 21, "the folder holds another run's summary");
    assert_eq!(summary["run_id"], ra["run_id"]);
}

#[test]
fn two_runs_started_in_the_same_second_without_out_get_a_folder_each() {
    let cwd = fresh_out("same-second");
    std::fs::create_dir_all(&cwd).unwrap();
    // Start both just after a second begins, so that both names carry the same timestamp.
    let now = SystemTime::now().duration_since(UNIX_EPOCH).unwrap();
    std::thread::sleep(Duration::from_nanos(u64::from(1_000_000_000 - now.subsec_nanos())) + Duration::from_millis(20));
    let args = |seed: &'static str| {
        ["run", "--mode", "inproc", "--uavs", "3", "--duration", "20", "--seed", seed, "--no-figures", "--json"]
    };
    let a =
        coordfield().args(args("31")).current_dir(&cwd).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let b =
        coordfield().args(args("32")).current_dir(&cwd).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let (ra, rb) = (json_of(&a.wait_with_output().unwrap()), json_of(&b.wait_with_output().unwrap()));
    assert_ne!(ra["out_dir"], rb["out_dir"], "two runs wrote into one folder");
    for (r, seed) in [(&ra, 31), (&rb, 32)] {
        let dir = cwd.join(r["out_dir"].as_str().unwrap());
        let summary: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["seed"], seed, "{} holds another run's summary", dir.display());
    }
}

#[test]
fn an_agent_that_dies_without_an_injected_fault_fails_the_run() {
    let _turn = one_at_a_time();
    // The run ends on its own and only then reports the dead agent: 6 s is ample to find
    // and kill one first.
    let (child, run_id) = start_realtime(&fresh_out("agent-dies"), "3", "6", &[]);
    let agent = process_of_run(&run_id, "agent").expect("an agent process");
    sigkill(agent);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(1), "a run that lost an agent it did not mean to lose succeeded");
    assert!(stderr_of(&o).contains("failed without an injected fault"), "{}", stderr_of(&o));
    assert!(o.stdout.is_empty(), "no result document for a failed run");
    assert!(iox2_files_of_run(&run_id).is_empty(), "leftovers: {:?}", iox2_files_of_run(&run_id));
}

#[test]
fn after_kill_9_of_a_supervisor_the_next_run_sweeps_every_file_of_the_dead_run() {
    let _turn = one_at_a_time();
    let dead = kill_9_a_supervisor("kill9-next");
    let next = coordfield()
        .args(["run", "--scenario", SHORT, "--uavs", "2", "--duration", "5", "--no-figures", "--json", "--out"])
        .arg(fresh_out("kill9-next-run"))
        .output()
        .unwrap();
    json_of(&next);
    assert!(
        iox2_files_of_run(&dead).is_empty(),
        "the next run left the dead run's files: {:?}",
        iox2_files_of_run(&dead)
    );
}

#[test]
fn clean_removes_every_file_of_a_dead_run_and_nothing_of_a_live_one() {
    let _turn = one_at_a_time();
    let (live, live_id) = start_realtime(&fresh_out("clean-live"), "3", "15", &[]);
    let dead = kill_9_a_supervisor("clean-dead");
    let live_files = iox2_files_of_run(&live_id).len();
    assert!(live_files > 0);
    let clean = coordfield().args(["clean", "--json"]).output().unwrap();
    let doc = json_of(&clean);
    assert!(iox2_files_of_run(&dead).is_empty(), "clean left the dead run's files: {:?}", iox2_files_of_run(&dead));
    assert!(
        !doc["removed_runs"].as_array().unwrap().iter().any(|r| r == live_id.as_str()),
        "clean took a live run: {doc}"
    );
    assert_eq!(iox2_files_of_run(&live_id).len(), live_files, "clean touched the live run's files");
    let r = json_of(&live.wait_with_output().unwrap());
    assert_eq!(r["uavs_lost"], 0, "the live run was disturbed: {r}");
    assert!(iox2_files_of_run(&live_id).is_empty());
}

/// Where the leases of live runs are kept (the test only reads it).
fn lease_of(run_id: &str) -> PathBuf {
    PathBuf::from("/dev/shm/coordfield-runs").join(format!("{run_id}.lock"))
}

#[test]
fn a_live_process_run_holds_a_lease_and_gives_it_back_at_its_end() {
    let _turn = one_at_a_time();
    let (child, run_id) = start_realtime(&fresh_out("lease"), "2", "3", &[]);
    assert!(wait_for_file(&lease_of(&run_id), 30), "no lease for the live run {run_id}");
    json_of(&child.wait_with_output().unwrap());
    assert!(!lease_of(&run_id).exists(), "the lease outlived its run");
}

#[test]
fn a_kill_9_of_latency_takes_its_ping_pong_peer_with_it() {
    let _turn = one_at_a_time();
    let out = fresh_out("latency-kill9");
    let mut child = spawn(&[
        "latency",
        "--uavs",
        "2",
        "--ticks",
        "20",
        "--raw-samples",
        "1000000000",
        "--out",
        &out.display().to_string(),
    ]);
    let t0 = Instant::now();
    let peer = loop {
        let found = std::fs::read_dir("/proc").unwrap().flatten().find_map(|e| {
            let pid = e.file_name().to_string_lossy().parse::<u32>().ok()?;
            let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
            let stat = std::fs::read_to_string(e.path().join("stat")).ok()?;
            let ppid = stat.rsplit(") ").next()?.split(' ').nth(1)?.parse::<u32>().ok()?;
            (ppid == child.id() && cmd.split(|b| *b == 0).nth(1) == Some(b"latency-peer".as_slice())).then_some(pid)
        });
        if let Some(p) = found {
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the peer never started");
        std::thread::sleep(Duration::from_millis(20));
    };
    sigkill(child.id());
    let _ = child.wait();
    let t1 = Instant::now();
    let alive = || {
        let stat = std::fs::read_to_string(format!("/proc/{peer}/stat")).unwrap_or_default();
        !stat.is_empty() && !stat.contains(") Z ")
    };
    while alive() && t1.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let still = alive();
    if still {
        sigkill(peer); // not to leave it spinning for ever
    }
    assert!(!still, "the peer {peer} outlived its killed parent");
}
