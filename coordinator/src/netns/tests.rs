//! The fake hosts, tested for what multi-host tests rely on: links that carry TCP and can be
//! cut, a private `/dev/shm` per host, nothing left after drop, no collisions. Each test skips
//! loudly without network namespaces (fails under `COORDFIELD_REQUIRE_NETNS`).

use std::io::{BufRead, BufReader};
use std::net::Ipv4Addr;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use super::*;
use test_support::fresh_dir;

/// A TCP server: `python3 -c SERVER ADDR PORT GREETING` answers every connection with GREETING.
const SERVER: &str = r#"
import socket, sys
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind((sys.argv[1], int(sys.argv[2])))
s.listen()
print("listening", flush=True)
while True:
    c, _ = s.accept()
    c.sendall(sys.argv[3].encode())
    c.close()
"#;

/// A TCP client: `python3 -c CLIENT ADDR PORT` prints what the server says, or exits 3 with
/// the connection error on stderr.
const CLIENT: &str = r#"
import socket, sys
try:
    c = socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=5)
except OSError as e:
    print(f"connect failed: {e}", file=sys.stderr)
    sys.exit(3)
print(c.recv(100).decode(), end="")
"#;

const PORT: &str = "7447";

/// Starts [`SERVER`] on host `i` (all its addresses), once it listens.
fn serve(sut: &Hosts, i: usize, greeting: &str) -> Child {
    let mut server = sut
        .command(i, "python3")
        .args(["-c", SERVER, "0.0.0.0", PORT, greeting])
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the server");
    let mut line = String::new();
    BufReader::new(server.stdout.take().expect("server stdout")).read_line(&mut line).expect("read the server");
    assert_eq!(line.trim(), "listening", "the server on host {i} did not start");
    server
}

/// What the server at `addr` says to [`CLIENT`] on host `i`, or the client's error.
fn fetch(sut: &Hosts, i: usize, addr: Ipv4Addr) -> Result<String, String> {
    let out = sut.command(i, "python3").args(["-c", CLIENT, &addr.to_string(), PORT]).output().expect("run the client");
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!("{}: {}", out.status, String::from_utf8_lossy(&out.stderr).trim()))
    }
}

/// The namespaces that exist now ([`namespaces`]).
fn namespaces_now() -> Vec<String> {
    namespaces().expect("list the namespaces")
}

/// Waits (up to 20 s: a hang guard, not a timing claim) until `done` holds.
fn wait_until(what: &str, mut done: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !done() {
        assert!(t0.elapsed() < Duration::from_secs(20), "gave up waiting until {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `n` fake hosts tagged `tag` for the calling test, or `None` when it is skipped
/// ([`netns_or_skip`], told the test's name: the harness names its thread after it).
fn hosts(tag: &str, n: usize) -> Option<Hosts> {
    let thread = std::thread::current();
    let test = thread.name().unwrap_or(tag);
    netns_or_skip(test).then(|| Hosts::create(tag, n).expect("create the fake hosts"))
}

/// Asserts that a [`fetch`] failed because the network was unreachable.
fn assert_unreachable(fetched: Result<String, String>, why: &str) {
    let err = fetched.expect_err(why);
    assert!(err.contains("unreachable"), "{why}, but not unreachable: {err}");
}

/// The exit status of `child`, which must end within [`wait_until`]'s bound (the fake hosts
/// kill what runs in them when dropped: a drop that does not fails here instead of hanging).
fn reaped(mut child: Child) -> std::process::ExitStatus {
    let mut status = None;
    wait_until("a process of the fake hosts ends", || {
        status = child.try_wait().expect("try_wait");
        status.is_some()
    });
    status.expect("it ended")
}

#[test]
fn hosts_reach_the_hub_across_their_links_but_not_each_other() {
    let Some(sut) = hosts("reach", 3) else { return };
    let server = serve(&sut, 0, "hub here");
    assert_eq!(fetch(&sut, 1, sut.hub_addr(1)).as_deref(), Ok("hub here"));
    assert_eq!(fetch(&sut, 2, sut.hub_addr(2)).as_deref(), Ok("hub here"));
    let spoke = serve(&sut, 2, "host 2 here");
    assert_unreachable(fetch(&sut, 1, sut.addr(2)), "the hub must not forward between hosts");
    assert_eq!(fetch(&sut, 0, sut.addr(2)).as_deref(), Ok("host 2 here"));
    drop(sut);
    reaped(server);
    reaped(spoke);
}

#[test]
fn a_cut_link_refuses_connections_until_restored_and_leaves_other_links_alone() {
    let Some(sut) = hosts("cut", 3) else { return };
    let server = serve(&sut, 0, "hub here");
    assert_eq!(fetch(&sut, 1, sut.hub_addr(1)).as_deref(), Ok("hub here"));
    sut.cut(1).expect("cut");
    assert_unreachable(fetch(&sut, 1, sut.hub_addr(1)), "the link is cut");
    assert_eq!(fetch(&sut, 2, sut.hub_addr(2)).as_deref(), Ok("hub here"), "host 2's link is not cut");
    sut.restore(1).expect("restore");
    assert_eq!(fetch(&sut, 1, sut.hub_addr(1)).as_deref(), Ok("hub here"));
    drop(sut);
    reaped(server);
}

#[test]
fn each_host_has_its_own_dev_shm_shared_by_its_programs_and_listed_after_they_exit() {
    let Some(sut) = hosts("shm", 3) else { return };
    let dir = fresh_dir("netns-shm");
    std::fs::create_dir_all(&dir).expect("create the test folder");
    let file = format!("cf-netns-probe-{}", std::process::id());
    let log = dir.join("writer.log");
    let script =
        "mkdir /dev/shm/coordfield-iox2 && echo written > /dev/shm/coordfield-iox2/$PROBE && echo done; exit 7";
    let mut writer = sut.spawn(1, "sh", ["-c", script], [("PROBE", &file)], &log).expect("spawn the writer");
    let status = writer.wait().expect("wait for the writer");
    assert_eq!(status.code(), Some(7), "the program's exit status comes through");
    assert_eq!(std::fs::read_to_string(&log).expect("the log").trim(), "done");
    let left = sut.shm_entries(1).expect("list host 1");
    let expected = [PathBuf::from("coordfield-iox2"), Path::new("coordfield-iox2").join(&file)];
    assert_eq!(left, expected);
    assert_eq!(sut.shm_entries(0).expect("list the hub"), Vec::<PathBuf>::new());
    assert_eq!(sut.shm_entries(2).expect("list host 2"), Vec::<PathBuf>::new());
    assert!(!Path::new("/dev/shm/coordfield-iox2").join(&file).exists(), "the file leaked into the root namespace");
    let probe = format!("/dev/shm/coordfield-iox2/{file}");
    let seen_on = |i: usize| sut.command(i, "test").args(["-e", &probe]).status().expect("run test -e").success();
    assert!(seen_on(1), "another program on host 1 sees host 1's /dev/shm");
    assert!(!seen_on(2), "host 2 sees host 1's /dev/shm");
    assert!(!seen_on(0), "the hub sees host 1's /dev/shm");
}

#[test]
fn a_spawned_programs_pid_is_the_childs_and_it_runs_in_the_tests_folder_with_its_environment() {
    let Some(sut) = hosts("pid", 2) else { return };
    let out = sut
        .command(1, "sh")
        .args(["-c", "echo $$; pwd; echo $CF_NETNS_VALUE"])
        .env("CF_NETNS_VALUE", "a b; $(c)")
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn");
    let pid = out.id();
    let text = out.wait_with_output().expect("wait").stdout;
    let cwd = std::env::current_dir().expect("cwd");
    assert_eq!(String::from_utf8_lossy(&text), format!("{pid}\n{}\na b; $(c)\n", cwd.display()));
}

#[test]
fn dropping_the_hosts_kills_their_processes_and_deletes_their_namespaces() {
    let Some(sut) = hosts("drop", 3) else { return };
    let names: Vec<String> = (0..sut.len()).map(|i| sut.name(i).to_owned()).collect();
    assert!(names.iter().all(|n| namespaces_now().contains(n)));
    // On each host, a child of ours and an orphan that is not.
    let children: Vec<Child> = (0..sut.len())
        .map(|i| sut.command(i, "sh").args(["-c", "setsid sleep 1000 & exec sleep 1000"]).spawn().expect("spawn"))
        .collect();
    let mut pids = Vec::new();
    for i in 0..sut.len() {
        wait_until("both sleeps run", || sut.pids(i).expect("pids").len() == 2);
        pids.extend(sut.pids(i).expect("pids"));
    }
    drop(sut);
    for c in children {
        let status = reaped(c);
        assert!(!status.success(), "the sleep was killed, not finished: {status}");
    }
    let left: Vec<u32> = pids.into_iter().filter(|p| is_alive(*p)).collect();
    assert_eq!(left, Vec::<u32>::new(), "processes of the fake hosts survived");
    let now = namespaces_now();
    assert!(names.iter().all(|n| !now.contains(n)), "namespaces survived: {now:?}");
    assert!(now.iter().all(|n| !n.starts_with("cfns-drop-")), "namespaces survived: {now:?}");
}

#[test]
fn hosts_made_at_once_with_the_same_or_other_tags_do_not_collide() {
    if !netns_or_skip("hosts_made_at_once_with_the_same_or_other_tags_do_not_collide") {
        return;
    }
    let sets = [("twin", "first twin"), ("twin", "second twin"), ("other", "other")];
    let suts: Vec<Hosts> = sets.iter().map(|(tag, _)| Hosts::create(tag, 2).expect("create")).collect();
    let mut names: Vec<&str> = suts.iter().flat_map(|s| [s.name(0), s.name(1)]).collect();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), 6, "namespace names collide: {names:?}");
    // The same address and port in each set, each answered by its own hub.
    let servers: Vec<Child> = suts.iter().zip(&sets).map(|(s, (_, greeting))| serve(s, 0, greeting)).collect();
    for (sut, (_, greeting)) in suts.iter().zip(&sets) {
        assert_eq!(fetch(sut, 1, sut.hub_addr(1)).as_deref(), Ok(*greeting));
    }
    drop(suts);
    for s in servers {
        reaped(s);
    }
}

#[test]
fn namespaces_left_by_a_dead_test_process_are_swept_when_hosts_are_made() {
    if !netns_or_skip("namespaces_left_by_a_dead_test_process_are_swept_when_hosts_are_made") {
        return;
    }
    let mut gone = std::process::Command::new("true").spawn().expect("spawn true");
    let dead = gone.id();
    gone.wait().expect("wait for true");
    let stale = format!("{PREFIX}-sweep-{dead}-0-0");
    {
        let _guard = NETNS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        ip(&["netns", "add", &stale]).expect("add the stale namespace");
    }
    let orphan = std::process::Command::new("ip")
        .args(["netns", "exec", &stale, "sleep", "1000"])
        .spawn()
        .expect("a process in the stale namespace");
    wait_until("the orphan runs", || netns_pids(&stale).expect("pids") == [orphan.id()]);
    let sut = Hosts::create("sweep", 1).expect("create");
    assert!(!namespaces_now().contains(&stale), "the stale namespace was not swept");
    assert!(!reaped(orphan).success(), "its process was killed");
    assert!(namespaces_now().contains(&sut.name(0).to_owned()), "the new one is there");
}

#[test]
fn bad_tags_and_counts_are_refused_before_anything_is_made() {
    for tag in ["", "Upper", "with-dash", "seventeen17chars_", "a b"] {
        assert!(matches!(Hosts::create(tag, 2), Err(NetnsError::BadTag { .. })), "{tag:?}");
    }
    for n in [0, MAX_HOSTS + 1] {
        assert!(matches!(Hosts::create("count", n), Err(NetnsError::BadCount { .. })), "{n}");
    }
}

#[test]
fn only_names_of_the_form_prefix_tag_pid_seq_index_carry_an_owner() {
    assert_eq!(owner_pid("cfns-reach-4242-3-0"), Some(4242));
    for name in ["cfns-reach-4242-3", "cfns-reach-x-3-0", "cfns-a-1-2-3-4", "other-reach-4242-3-0", "cfnsreach-1-2-3"] {
        assert_eq!(owner_pid(name), None, "{name}");
    }
}
