//! Issue 28, end to end on the real binary: files that are not files (a FIFO, a device, a
//! folder given as an input, or planted in the output folder), links planted in the output
//! folder, a disk that fills mid-run, a run that fails late, an output folder whose name is
//! not UTF-8.
//!
//! Each test also runs against an older build, to show what it catches:
//! `COORDFIELD_BIN=/path/to/old/coordfield cargo test --release -p coordinator --test integration hostile_files`.
//! A hang is a failure: every command gets [`PATIENCE`], then it is killed and the test fails.

#![allow(clippy::unwrap_used)] // tests may panic on purpose

use std::ffi::OsStr;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use super::hostile::{assert_bad_input, coordfield, stderr_of, tmp};

/// How long a command may take before it counts as hung (the runs below take seconds).
const PATIENCE: Duration = Duration::from_secs(60);

/// What outside the output folder a planted link points at.
const PRECIOUS: &str = "precious: must not be overwritten\n";

/// `cmd`'s output; a panic naming `what` when it has not ended within [`PATIENCE`] (it is
/// killed first).
fn output_within(mut cmd: Command, what: &str) -> Output {
    let child = cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let pid = child.id() as libc::pid_t;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(PATIENCE) {
        Ok(o) => o.unwrap(),
        Err(_) => {
            // SAFETY: SIGKILL to our own child, which has not been reaped (its waiter still waits).
            unsafe {
                libc::kill(pid, libc::SIGKILL);
            }
            let o = rx.recv().unwrap().unwrap();
            panic!("{what}: hung, killed after {} s; stderr: {}", PATIENCE.as_secs(), stderr_of(&o));
        }
    }
}

/// `coordfield ARGS` within [`PATIENCE`].
fn run_within(args: &[&OsStr], what: &str) -> Output {
    let mut cmd = coordfield();
    cmd.args(args);
    output_within(cmd, what)
}

fn mkfifo(path: &Path) {
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).unwrap();
    // SAFETY: mkfifo reads a NUL-terminated path we own.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo {}", path.display());
}

/// A fresh folder `name` with the file `outside` (holding [`PRECIOUS`]) and the output folder
/// `out/` (with `out/logs/`).
fn planted(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = tmp(name);
    let out = dir.join("out");
    std::fs::create_dir_all(out.join("logs")).unwrap();
    let outside = dir.join("outside.txt");
    std::fs::write(&outside, PRECIOUS).unwrap();
    (dir, out, outside)
}

/// A short run (3 UAVs, 5 s) in `mode` into `out`, with `extra` options.
fn short_run(mode: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args: Vec<&OsStr> = ["run", "--mode", mode, "--uavs", "3", "--duration", "5"].map(OsStr::new).to_vec();
    args.extend(extra.iter().map(OsStr::new));
    args.extend([OsStr::new("--out"), out.as_os_str()]);
    run_within(&args, &format!("run --mode {mode} {}", extra.join(" ")))
}

fn is_regular(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_file())
}

#[test]
fn inputs_that_are_not_regular_files_are_refused_by_what_they_are_without_blocking() {
    let dir = tmp("not-files");
    std::fs::create_dir_all(dir.join("params")).unwrap();
    let fifo = dir.join("input.fifo");
    mkfifo(&fifo);
    mkfifo(&dir.join("params").join("coordfield.toml"));
    let (f, params, page) = (fifo.display().to_string(), dir.join("params"), dir.join("page.html"));
    let (p, page, d) = (params.display().to_string(), page.display().to_string(), dir.display().to_string());
    let tuned = format!("{p}/coordfield.toml");
    let inproc = ["run", "--mode", "inproc", "--duration", "5", "--no-figures"];
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        ([&inproc[..], &["--scenario", &f]].concat(), vec![&f, "is a FIFO, not a regular file"]),
        ([&inproc[..], &["--params", &f]].concat(), vec![&f, "is a FIFO"]),
        ([&inproc[..], &["--params", &p]].concat(), vec![&tuned, "is a FIFO"]),
        (vec!["replay", &f, "--out", &page], vec![&f, "is a FIFO"]),
        (vec!["parse-bench", "--dataset", &f], vec![&f, "is a FIFO"]),
        ([&inproc[..], &["--scenario", "/dev/zero"]].concat(), vec!["/dev/zero is a character device"]),
        (vec!["map", "--gazetteer", "--scenario", &d], vec![&d, "is a folder, not a regular file"]),
    ];
    for (args, needles) in cases {
        let what = args.join(" ");
        let o = run_within(&args.iter().map(OsStr::new).collect::<Vec<_>>(), &what);
        assert_bad_input(&o, &needles, &what);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Plant a link to `outside` at each of `names` under `out`.
fn plant_links(out: &Path, outside: &Path, names: &[&str]) {
    for name in names {
        std::os::unix::fs::symlink(outside, out.join(name)).unwrap();
    }
}

/// `outside` still holds [`PRECIOUS`] (`who` wrote through a link otherwise).
fn assert_untouched(outside: &Path, who: &str) {
    let now = std::fs::read(outside).unwrap();
    assert!(
        now == PRECIOUS.as_bytes(),
        "{who} wrote through a link: {} now holds {} bytes",
        outside.display(),
        now.len()
    );
}

/// A short run in `mode` (with `extra`) into a folder where every one of `names` is a link
/// to a file outside: it must succeed, leave that file as it was and put a file of its own
/// at every name.
fn assert_links_replaced(mode: &str, extra: &[&str], names: &[&str]) {
    let (dir, out, outside) = planted(&format!("links-{mode}"));
    plant_links(&out, &outside, names);
    let o = short_run(mode, &out, extra);
    assert!(o.status.success(), "{mode} run: {}", stderr_of(&o));
    assert_untouched(&outside, &format!("the {mode} run"));
    for name in names {
        assert!(is_regular(&out.join(name)), "{mode} run: {name} is still a link");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn links_planted_in_the_output_folder_are_replaced_and_what_they_point_to_is_untouched() {
    let outputs = ["summary.json", "tasks.csv", "scenario.toml", "trace.cftrace"];
    let figures = ["trajectories.csv", "replay.html", "map.png", "map.svg"];
    assert_links_replaced("inproc", &["--json"], &[&outputs[..], &figures].concat());
    let children = ["world-result.json", "run-id", "logs/world.log", "logs/agent-0.log"];
    assert_links_replaced("process", &["--no-figures", "--json"], &[&outputs[..], &children].concat());

    // The folder's lock file is written too: a link there must not clear the file outside.
    let (dir, out, outside) = planted("links-lock");
    plant_links(&out, &outside, &[".coordfield.lock"]);
    let o = short_run("inproc", &out, &["--no-figures", "--json"]);
    assert_untouched(&outside, "the lock file");
    if !o.status.success() {
        assert_bad_input(&o, &[".coordfield.lock"], "a link as the lock file");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fifos_planted_in_the_output_folder_are_replaced_without_hanging_the_run() {
    for (mode, names) in [
        ("inproc", ["trace.cftrace", "trajectories.csv", "tasks.csv", "summary.json"]),
        ("process", ["trace.cftrace", "world-result.json", "logs/world.log", "logs/agent-1.log"]),
    ] {
        let (dir, out, _) = planted(&format!("fifos-{mode}"));
        for name in names {
            mkfifo(&out.join(name));
        }
        let o = short_run(mode, &out, &["--no-figures", "--json"]);
        assert!(o.status.success(), "{mode} run: {}", stderr_of(&o));
        for name in names {
            assert!(is_regular(&out.join(name)), "{mode} run: {name} is still a FIFO");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn a_run_or_a_bench_that_fails_at_its_last_output_leaves_no_summary_not_even_an_earlier_one() {
    let (dir, out, _) = planted("late-failure");
    std::fs::write(out.join("summary.json"), "{\"from\": \"an earlier run\"}").unwrap();
    // The page is written last but one: a folder in its place makes the run fail there.
    std::fs::create_dir_all(out.join("replay.html")).unwrap();
    let o = short_run("inproc", &out, &["--json"]);
    assert!(!o.status.success(), "the run succeeded: {}", stderr_of(&o));
    assert!(stderr_of(&o).contains("replay.html"), "{}", stderr_of(&o));
    assert!(!out.join("summary.json").exists(), "a run that failed left a summary.json");

    let bench_out = dir.join("bench");
    std::fs::create_dir_all(bench_out.join("bench.png")).unwrap();
    let words = "bench --mode inproc --rounds 1 --algorithms coordfield --uavs 3 --duration 5 --json --out";
    let mut args: Vec<&OsStr> = words.split_whitespace().map(OsStr::new).collect();
    args.push(bench_out.as_os_str());
    let o = run_within(&args, "bench");
    assert!(!o.status.success(), "the bench succeeded: {}", stderr_of(&o));
    assert!(!bench_out.join("bench.json").exists(), "a bench that failed left a bench.json");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A small tmpfs mounted at a fresh folder for the life of the value (unmounted on drop).
struct SmallDisk(PathBuf);

impl SmallDisk {
    /// `None` (and why, on stderr) when this machine does not let the test mount one.
    fn mount(name: &str, size: &str) -> Option<Self> {
        let dir = tmp(name);
        std::fs::create_dir_all(&dir).unwrap();
        let o = Command::new("mount").args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"]).arg(&dir).output();
        match o {
            Ok(o) if o.status.success() => Some(Self(dir)),
            Ok(o) => {
                eprintln!("skipped: cannot mount a {size} tmpfs here: {}", String::from_utf8_lossy(&o.stderr).trim());
                None
            }
            Err(e) => {
                eprintln!("skipped: cannot run mount: {e}");
                None
            }
        }
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn a_disk_that_fills_mid_run_leaves_no_summary_and_no_half_written_file_under_its_name() {
    let Some(disk) = SmallDisk::mount("full-disk", "300k") else { return };
    let out = disk.0.join("out");
    let mut args: Vec<&OsStr> =
        ["run", "--mode", "inproc", "--uavs", "3", "--duration", "10", "--json", "--out"].map(OsStr::new).to_vec();
    args.push(out.as_os_str());
    let o = run_within(&args, "a run on a full disk");
    assert!(!o.status.success(), "a run on a full disk succeeded");
    let err = stderr_of(&o);
    assert!(err.contains("No space left"), "{err}");
    assert!(!out.join("summary.json").exists(), "a run that filled its disk left a summary.json");
    // Whatever is there was written whole: the trace decodes.
    let trace = out.join("trace.cftrace");
    if trace.exists() {
        let bytes = std::fs::read(&trace).unwrap();
        assert!(world::trace::Trace::decode(&bytes).is_ok(), "a half-written trace under its own name");
    }
}

#[test]
fn an_output_folder_whose_name_is_not_utf8_works_in_both_modes() {
    let dir = tmp("not-utf8");
    std::fs::create_dir_all(&dir).unwrap();
    for mode in ["inproc", "process"] {
        let out = dir.join(format!("out-{mode}")).join(OsStr::from_bytes(b"\xff\xfe"));
        let o = short_run(mode, &out, &["--no-figures", "--json"]);
        assert!(o.status.success(), "--mode {mode}: exit {:?}: {}", o.status.code(), stderr_of(&o));
        assert!(is_regular(&out.join("summary.json")), "--mode {mode}: no summary");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
