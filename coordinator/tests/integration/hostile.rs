//! The hostile-input and fault sweep of issue 15, end to end on the real binary: Ctrl-C in
//! every command (item 3), bounded reads (5), one-line errors and their exit codes (6), the
//! line of the value that failed (7) and the validation gaps (8). Items 1 and 4 (runs that
//! share a machine) are in `leftovers.rs`.
//!
//! Each test also runs against an older build, to show what it catches:
//! `COORDFIELD_BIN=/path/to/old/coordfield cargo test --release -p coordinator --test integration hostile`.
//! No assertion on wall-clock time: the waits below are patience, not measurements.

#![allow(clippy::unwrap_used)] // tests may panic on purpose

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use world::trace::Trace;

const DEFAULT: &str = include_str!("../../../scenarios/default.toml");

/// How long a test waits for an interrupted command to end before it gives up on it.
const PATIENCE: Duration = Duration::from_secs(20);

/// The binary under test (`$COORDFIELD_BIN` or cargo's), run in the temporary folder so
/// that a default `out/` never lands in the repository.
pub(super) fn coordfield() -> Command {
    let mut cmd = super::coordfield();
    cmd.current_dir(std::env::temp_dir());
    cmd
}

pub(super) fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cf-hostile-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn run(args: &[&str]) -> Output {
    coordfield().args(args).output().expect("spawn coordfield")
}

pub(super) fn stderr_of(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit 2 with one line on stderr that contains every one of `needles`.
pub(super) fn assert_bad_input(o: &Output, needles: &[&str], what: &str) {
    let err = stderr_of(o);
    assert_eq!(o.status.code(), Some(2), "{what}: exit {:?}, stderr {err}", o.status.code());
    assert_eq!(err.trim_end().lines().count(), 1, "{what}: more than one line: {err}");
    for n in needles {
        assert!(err.contains(n), "{what}: {n:?} missing from {err}");
    }
}

/// A scenario file `name` with `text`.
fn scenario_file(name: &str, text: &str) -> PathBuf {
    let dir = tmp(name);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The 1-based line of the first line of `text` that contains `needle`, after `after`.
fn line_of(text: &str, needle: &str, after: usize) -> usize {
    text.lines().enumerate().skip(after).find(|(_, l)| l.contains(needle)).map(|(i, _)| i + 1).unwrap()
}

/// The default scenario with `from` replaced by `to` (once; it must be there).
fn default_with(from: &str, to: &str) -> String {
    assert!(DEFAULT.contains(from), "{from:?} is not in the default scenario");
    DEFAULT.replacen(from, to, 1)
}

/// `coordfield <words> --out <out>` started with SIGINT *ignored*, as a background job of a
/// non-interactive shell starts it: only a handler of its own makes it listen to Ctrl-C.
fn spawn_ignoring_sigint(words: &str, out: &Path) -> Child {
    let mut cmd = coordfield();
    cmd.args(words.split_whitespace()).arg("--out").arg(out).stdout(Stdio::piped()).stderr(Stdio::piped());
    // SAFETY: signal(2) between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::signal(libc::SIGINT, libc::SIG_IGN);
            Ok(())
        });
    }
    cmd.spawn().expect("spawn coordfield")
}

fn sigint(child: &Child) {
    // SAFETY: SIGINT to our own child.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
}

/// Wait for `child` up to [`PATIENCE`]; a child still running then is killed and reported.
fn wait_patiently(mut child: Child, what: &str) -> Output {
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > PATIENCE {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what}: still running {} s after Ctrl-C", PATIENCE.as_secs());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// The lines of `child`'s stderr as they come (the child's stderr is taken).
fn stderr_lines(child: &mut Child) -> Receiver<String> {
    let (tx, rx) = channel();
    let err = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// Wait up to a minute for a line of `lines` that contains `needle`; every line read is
/// kept in `seen`.
fn wait_for_line(lines: &Receiver<String>, needle: &str, seen: &mut Vec<String>) {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(60) {
        if let Ok(l) = lines.recv_timeout(Duration::from_millis(100)) {
            let found = l.contains(needle);
            seen.push(l);
            if found {
                return;
            }
        }
    }
    panic!("no line with {needle:?} on stderr: {seen:?}");
}

fn wait_for_file(path: &Path) {
    let t0 = Instant::now();
    while !path.exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "{} never appeared", path.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The trace of one short inproc run, shared by the tests of this file.
fn recorded_trace() -> &'static Path {
    static TRACE: OnceLock<PathBuf> = OnceLock::new();
    TRACE.get_or_init(|| {
        let out = tmp("trace");
        let o = run(&[
            "run",
            "--mode",
            "inproc",
            "--uavs",
            "3",
            "--duration",
            "10",
            "--no-figures",
            "--json",
            "--out",
            &out.display().to_string(),
        ]);
        assert!(o.status.success(), "{}", stderr_of(&o));
        out.join("trace.cftrace")
    })
}

// ---- item 3: Ctrl-C stops every command, exit 130 -------------------------------------

#[test]
fn ctrl_c_stops_an_inproc_run_with_exit_130_even_when_sigint_was_ignored() {
    let out = tmp("int-inproc");
    let child = spawn_ignoring_sigint("run --mode inproc --duration 6000 --no-figures", &out);
    assert!(test_support::wait_for_output_begun(&out, "trajectories.csv", 60), "the episode never started");
    sigint(&child);
    let o = wait_patiently(child, "run --mode inproc");
    assert_eq!(o.status.code(), Some(130), "{}", stderr_of(&o));
    assert!(stderr_of(&o).contains("interrupted"), "{}", stderr_of(&o));
    assert!(!out.join("summary.json").exists(), "an interrupted run wrote a summary");
}

/// `words` (400 episodes, a progress line per tenth on the piped stderr) interrupted with
/// Ctrl-C once 40 are done: it must end with exit 130, saying where it kept the finished
/// episodes; the file `kept` (one row per finished episode) is returned.
fn interrupted_after_forty_of_400(words: &str, out: &Path, kept: &str) -> String {
    let mut child = spawn_ignoring_sigint(words, out);
    let lines = stderr_lines(&mut child);
    let mut seen = Vec::new();
    wait_for_line(&lines, "[40/400]", &mut seen);
    sigint(&child);
    let o = wait_patiently(child, words);
    seen.extend(lines.try_iter());
    assert_eq!(o.status.code(), Some(130), "{seen:?}");
    assert!(seen.iter().any(|l| l.contains("interrupted") && l.contains("kept in")), "{seen:?}");
    let rows = std::fs::read_to_string(out.join(kept)).unwrap_or_else(|e| panic!("the finished episodes' {kept}: {e}"));
    let n = rows.lines().count() - 1;
    assert!((40..400).contains(&n), "{n} episodes kept");
    rows
}

#[test]
fn ctrl_c_stops_a_bench_and_keeps_the_episodes_that_finished() {
    let out = tmp("int-bench");
    let words = "bench --rounds 400 --algorithms coordfield --uavs 3 --duration 20 --jobs 1";
    interrupted_after_forty_of_400(words, &out, "rounds.csv");
    assert!(!out.join("bench.json").exists(), "an interrupted bench wrote its document");
}

#[test]
fn ctrl_c_stops_a_tune_keeps_the_episodes_that_finished_and_writes_no_tuned_file() {
    let out = tmp("int-tune");
    let words = "tune --algorithm hungarian --trials 50 --keys planner.replan_s --uavs 3 --duration 20 --jobs 1";
    interrupted_after_forty_of_400(words, &out, "episodes.csv");
    assert!(!out.join("hungarian.toml").exists(), "an interrupted search wrote a tuned file");
}

/// The `latency-peer` child of process `parent`, with its run id.
fn peer_of(parent: u32) -> Option<(u32, String)> {
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        let ppid = stat.rsplit(") ").next().and_then(|r| r.split(' ').nth(1)).and_then(|p| p.parse::<u32>().ok());
        let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        let args: Vec<String> = cmd.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
        if ppid == Some(parent) && args.get(1).is_some_and(|a| a == "latency-peer") {
            let id = args.iter().skip_while(|a| *a != "--run-id").nth(1).cloned().unwrap_or_default();
            return Some((pid, id));
        }
    }
    None
}

#[test]
fn ctrl_c_stops_latencys_raw_ping_pong_and_its_peer_and_leaves_no_file() {
    let out = tmp("int-latency");
    let child = spawn_ignoring_sigint("latency --uavs 2 --ticks 20 --raw-samples 1000000000", &out);
    let t0 = Instant::now();
    let (peer, run_id) = loop {
        if let Some(p) = peer_of(child.id()) {
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the peer never started");
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(500));
    sigint(&child);
    let o = wait_patiently(child, "latency");
    assert_eq!(o.status.code(), Some(130), "{}", stderr_of(&o));
    let t1 = Instant::now();
    while Path::new(&format!("/proc/{peer}")).exists() && t1.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let stat = std::fs::read_to_string(format!("/proc/{peer}/stat")).unwrap_or_default();
    assert!(stat.is_empty() || stat.contains(") Z "), "the peer {peer} outlived the command: {stat}");
    let prefix = format!("cf_{run_id}_");
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn ctrl_c_during_the_figures_after_a_process_run_stops_them() {
    let out = tmp("int-figures");
    // A long episode of few UAVs: quick in lockstep, and the replay page's field frames take
    // a while. Ctrl-C lands as the supervisor winds the episode down.
    let child = spawn_ignoring_sigint("run --uavs 3 --duration 3000", &out);
    wait_for_file(&out.join("world-result.json"));
    sigint(&child);
    let o = wait_patiently(child, "run (figures)");
    assert_eq!(o.status.code(), Some(130), "{}", stderr_of(&o));
    assert!(!out.join("replay.html").exists(), "the page was written after Ctrl-C");
}

// ---- item 5: every read is capped ----------------------------------------------------

/// A command whose address space is capped at 4 GiB: reading an endless file whole fails.
fn run_capped(args: &[&str]) -> Output {
    let mut cmd = coordfield();
    cmd.args(args);
    // SAFETY: setrlimit(2) between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            let lim = libc::rlimit { rlim_cur: 4 << 30, rlim_max: 4 << 30 };
            libc::setrlimit(libc::RLIMIT_AS, &lim);
            Ok(())
        });
    }
    cmd.output().expect("spawn coordfield")
}

#[test]
fn inputs_larger_than_their_limit_are_refused_at_the_limit_without_being_read_whole() {
    // Sparse files, far larger than their limits, cost no disk (a device such as /dev/zero is
    // refused before any read now: hostile_files.rs).
    let dir = tmp("large-inputs");
    std::fs::create_dir_all(&dir).unwrap();
    let large = |name: &str, len: u64| {
        let p = dir.join(name);
        std::fs::File::create(&p).unwrap().set_len(len).unwrap();
        p.display().to_string()
    };
    let (scenario, dataset, trace) =
        (large("big.toml", 3 << 30), large("big.jsonl", 3 << 30), large("big.cftrace", 3 << 30));
    let page = dir.join("page.html").display().to_string();
    let cases: [(&[&str], &[&str]); 4] = [
        (&["run", "--mode", "inproc", "--scenario", &scenario], &[&scenario, "1 MiB"]),
        (&["map", "--gazetteer", "--scenario", &scenario], &[&scenario, "1 MiB"]),
        (&["replay", &trace, "--out", &page], &[&trace, "magic"]),
        (&["parse-bench", "--dataset", &dataset], &[&dataset, "64 MiB"]),
    ];
    for (args, needles) in cases {
        assert_bad_input(&run_capped(args), needles, &args.join(" "));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_string_field_beyond_its_limit_is_refused_naming_the_field_and_the_limit() {
    let name =
        scenario_file("long-name", &default_with("name = \"default\"", &format!("name = \"{}\"", "n".repeat(50_000))));
    assert_bad_input(
        &run(&["map", "--gazetteer", "--scenario", &name.display().to_string()]),
        &["`name`", "200"],
        "name",
    );
    let text = format!(
        "{DEFAULT}\n[[instruction]]\nat_s = 1.0\ntext = \"{}\"\ntasks = [{{ type = \"inspection\", target = \"point\", x = 10.0, y = 10.0, radius = 20.0, weight = 0.5 }}]\n",
        "patrol ".repeat(1000)
    );
    let long = scenario_file("long-text", &text);
    assert_bad_input(
        &run(&["map", "--gazetteer", "--scenario", &long.display().to_string()]),
        &["text", "4096"],
        "text",
    );
}

// ---- item 6: one line, the right exit code -------------------------------------------

#[test]
fn a_trace_whose_embedded_scenario_is_broken_is_bad_input_on_one_line() {
    let mut trace = Trace::decode(&std::fs::read(recorded_trace()).unwrap()).unwrap();
    trace.header.scenario_toml = "name = 3\n[fleet\n".into();
    let dir = tmp("broken-trace");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("trace.cftrace");
    std::fs::write(&path, trace.encode().unwrap()).unwrap();
    let o = run(&["replay", &path.display().to_string()]);
    assert_bad_input(&o, &["trace", "scenario"], "replay of a broken embedded scenario");
    assert!(!dir.join("replay.html").exists());
}

#[test]
fn errors_are_one_line_that_says_what_where_and_why_and_details_come_with_v() {
    let bad = default_with("tick_s = 0.1", "tick_s = \"fast\"");
    let line = line_of(&bad, "tick_s", 0).to_string();
    let f = scenario_file("toml-type", &bad);
    let f = f.display().to_string();
    let o = run(&["map", "--gazetteer", "--scenario", &f]);
    assert_bad_input(&o, &[&f, &format!("line {line}"), "tick_s"], "a TOML type error");
    let verbose = run(&["map", "--gazetteer", "--scenario", &f, "-v"]);
    assert_eq!(verbose.status.code(), Some(2));
    assert_bad_input(&run(&["run", "--uav", "3"]), &["--uav", "usage"], "a clap error");
    assert!(stderr_of(&run(&["run", "--uav", "3", "-v"])).lines().count() > 1, "-v shows clap's whole text");
    // One argument may hold 128 KiB on Linux.
    let huge = "patrol ".repeat(18_000);
    let o = run(&["parse", &huge]);
    assert_bad_input(&o, &["4096"], "a 126 KB instruction");
    assert!(o.stderr.len() < 1000, "the instruction was echoed: {} bytes on stderr", o.stderr.len());
    let file = f.clone();
    for out in [file.as_str(), "/proc", "/proc/cf-nope"] {
        let o = run(&["run", "--mode", "inproc", "--duration", "5", "--out", out]);
        assert_bad_input(&o, &[out], &format!("--out {out}"));
    }
}

// ---- item 7: the line of the value that failed ---------------------------------------

#[test]
fn a_bad_value_is_reported_at_the_line_of_that_value() {
    let pinned = format!(
        "{DEFAULT}\n[[instruction]]\nat_s = 1.0\ntext = \"inspect the corner\"\ntasks = [\n  {{ type = \"inspection\", target = \"point\", x = 10.0, y = 10.0, radius = 20.0,\n    weight = 0.0 }},\n]\n"
    );
    let want = line_of(&pinned, "weight = 0.0", DEFAULT.lines().count());
    let f = scenario_file("weight-line", &pinned).display().to_string();
    let o = run(&["map", "--gazetteer", "--scenario", &f]);
    assert_bad_input(&o, &[&format!("line {want})"), "weight"], "a task's weight");
    let second_fleet = DEFAULT.match_indices("[[fleet]]").nth(1).unwrap().0;
    let at = second_fleet + DEFAULT[second_fleet..].find("max_speed").unwrap();
    let end = at + DEFAULT[at..].find('\n').unwrap();
    let text = format!("{}max_speed = -4.0{}", &DEFAULT[..at], &DEFAULT[end..]);
    let want = DEFAULT[..at].lines().count() + 1;
    let f = scenario_file("fleet-line", &text).display().to_string();
    let o = run(&["map", "--gazetteer", "--scenario", &f]);
    assert_bad_input(&o, &[&format!("line {want})"), "max_speed"], "the second fleet's max_speed");
}

#[test]
fn an_instruction_from_the_command_line_is_named_by_its_flag() {
    // Two short of `MAX_SPECS` with the scenario alone; the instruction's four tip it over.
    let tasks: Vec<String> = (0..ipc_types::MAX_SPECS - 2)
        .map(|i| {
            format!(
                "{{ type = \"inspection\", target = \"point\", x = {}.0, y = {}.0, radius = 20.0, weight = 0.5 }}",
                i % 900 + 50,
                i / 900 * 100 + 100
            )
        })
        .collect();
    let text = format!("{DEFAULT}\n[[instruction]]\nat_s = 1.0\ntext = \"many\"\ntasks = [{}]\n", tasks.join(", "));
    let f = scenario_file("many-tasks", &text).display().to_string();
    let o = run(&[
        "run",
        "--mode",
        "inproc",
        "--duration",
        "5",
        "--scenario",
        &f,
        "--instruction",
        "inspect the north-west quadrant, the north-east quadrant, the south-west quadrant and the south-east quadrant",
        "--out",
        &tmp("many-tasks-out").display().to_string(),
    ]);
    assert_bad_input(&o, &["--instruction"], "too many tasks with --instruction");
    assert!(!stderr_of(&o).contains("key `instruction`"), "{}", stderr_of(&o));
}

// ---- item 8: the validation gaps -----------------------------------------------------

#[test]
fn values_that_were_accepted_and_misused_are_bad_input_naming_their_key() {
    let patrol_point = format!(
        "{DEFAULT}\n[[instruction]]\nat_s = 1.0\ntext = \"patrol a point\"\ntasks = [{{ type = \"patrol\", target = \"point\", x = 10.0, y = 10.0, radius = 20.0, weight = 0.5 }}]\n"
    );
    let cases = [
        (patrol_point, "target"),
        (default_with("green_s = 25.0", "green_s = nan"), "traffic.green_s"),
        (default_with("park_fraction = 0.15", "park_fraction = nan"), "city.park_fraction"),
        (default_with("vehicle_speed = 10.0", "vehicle_speed = inf"), "traffic.vehicle_speed"),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let f = scenario_file(&format!("gap-{i}"), text).display().to_string();
        assert_bad_input(&run(&["map", "--gazetteer", "--scenario", &f]), &[key], key);
    }
}

#[test]
fn a_run_shorter_than_one_tick_and_a_chaos_that_could_inject_nothing_are_refused() {
    let o = run(&["run", "--mode", "inproc", "--duration", "1e-9", "--out", &tmp("tiny-run").display().to_string()]);
    assert_bad_input(&o, &["--duration"], "run --duration 1e-9");
    let o = run(&[
        "chaos",
        "--uavs",
        "2",
        "--kill",
        "1",
        "--duration",
        "1e-9",
        "--out",
        &tmp("tiny-chaos").display().to_string(),
    ]);
    assert_bad_input(&o, &["--duration"], "chaos --duration 1e-9");
}

#[test]
fn parse_bench_on_an_empty_dataset_is_bad_input() {
    let dir = tmp("empty-dataset");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("empty.jsonl");
    std::fs::write(&path, "\n\n").unwrap();
    let p = path.display().to_string();
    assert_bad_input(&run(&["parse-bench", "--dataset", &p]), &[&p, "no labeled instruction"], "an empty dataset");
}

#[test]
fn replay_refuses_to_write_its_page_over_the_trace() {
    let dir = tmp("replay-self");
    std::fs::create_dir_all(&dir).unwrap();
    let trace = dir.join("t.cftrace");
    std::fs::copy(recorded_trace(), &trace).unwrap();
    let before = std::fs::read(&trace).unwrap();
    let t = trace.display().to_string();
    let alias = format!("{}/./t.cftrace", dir.display());
    assert_bad_input(&run(&["replay", &t, "--out", &alias]), &["overwritten"], "replay T --out T");
    assert_eq!(std::fs::read(&trace).unwrap(), before, "the trace was overwritten");
}

#[test]
fn bench_checks_its_markdown_path_before_running_any_episode() {
    let out = tmp("bench-md");
    let o = run(&[
        "bench",
        "--rounds",
        "30",
        "--algorithms",
        "coordfield",
        "--uavs",
        "3",
        "--duration",
        "20",
        "--markdown",
        "/proc/cf-nope/results.md",
        "--out",
        &out.display().to_string(),
    ]);
    assert_bad_input(&o, &["/proc/cf-nope"], "bench --markdown /proc/...");
    assert!(!out.join("rounds.csv").exists(), "the episodes ran before the output was checked");
}

// ---- beyond the list: what the second sweep found -------------------------------------

#[test]
fn a_stderr_whose_reader_has_gone_is_no_reason_to_panic() {
    let out = tmp("closed-stderr");
    let (read, write) = std::io::pipe().unwrap();
    drop(read);
    let o = coordfield()
        .args(["run", "--mode", "inproc", "--uavs", "2", "--duration", "3", "--no-figures", "--out"])
        .arg(&out)
        .stderr(write)
        .stdout(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "a run that printed its progress to a closed pipe failed");
}

#[test]
fn absurd_counts_and_numbers_are_bad_input_on_one_line_that_keeps_its_reason() {
    let deadline = scenario_file("deadline", &default_with("deadline_ms = 2000.0", "deadline_ms = 1e308"));
    let name = scenario_file("escape-name", &default_with("name = \"default\"", "name = \"\\u001b[2Jpwned\""));
    let report = tmp("report-only");
    std::fs::create_dir_all(&report).unwrap();
    std::fs::write(report.join("bench.json"), "{\"algorithms\": 5}").unwrap();
    let long_out = format!("{}/{}", tmp("long").display(), "d/".repeat(3000));
    let (d, n, r) = (deadline.display().to_string(), name.display().to_string(), report.display().to_string());
    let md = format!("{r}/page.md");
    let cases: [(&[&str], &[&str]); 8] = [
        (&["bench", "--rounds", "1000000000000", "--algorithms", "coordfield"], &["--rounds", "100000"]),
        (&["bench", "--rounds", "1", "--jobs", "100000", "--algorithms", "coordfield"], &["--jobs", "256"]),
        // Accepted before, and then the world process panicked on it.
        (&["map", "--gazetteer", "--scenario", &d], &["lockstep.deadline_ms", "1e308"]),
        (&["map", "--gazetteer", "--scenario", &n], &["`name`", "control characters"]),
        (&["run", "--mode", "inproc", "--duration", "1e-300"], &["--duration", "1e-300"]),
        (
            &["bench", "--sweep", "--sweep-uavs", "2", "--sweep-arrivals", "1e308", "--rounds", "1", "--duration", "5"],
            &["--sweep-arrivals 1e308", "events.crowd_per_min"],
        ),
        (&["bench", "--report-only", "--out", &r, "--markdown", &md], &["--report-only", "without algorithms"]),
        (&["run", "--mode", "inproc", "--duration", "5", "--out", &long_out], &["File name too long"]),
    ];
    for (args, needles) in cases {
        assert_bad_input(&run_capped(args), needles, &args.join(" "));
    }
}
