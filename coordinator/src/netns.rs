//! Fake hosts for multi-host tests: Linux network namespaces joined by veth pairs, each with
//! its own private `/dev/shm`, driven through iproute2's `ip` and util-linux's `nsenter`.
//!
//! [`Hosts::create`] makes `n` namespaces in a star: host 0 is the hub, and every other host
//! `i` has one veth link to it on its own subnet, `10.213.i.0/24`, the hub being
//! [`Hosts::hub_addr`]`(i)` = `10.213.i.1` and host `i` [`Hosts::addr`]`(i)` = `10.213.i.2`.
//! The hub does not forward: a host reaches the hub and nothing else.
//!
//! Each host also gets a private `/dev/shm` (a tmpfs), because iceoryx2 keeps its shared memory
//! there (`/dev/shm/coordfield-iox2/`): without it two "hosts" could talk through shared
//! memory and a network test would prove nothing. The tmpfs lives in a mount namespace that a
//! small keeper process (`cat`, reading a pipe from this process) holds open for the life of
//! the [`Hosts`]; every program spawned on the host enters that mount namespace and the
//! host's network namespace, so all programs of one host share one `/dev/shm` (as on a real
//! machine), and [`Hosts::shm_entries`] can list what is left in it at any time, after the
//! programs exited. Only `/dev/shm` is private: `/tmp`, the workspace and every other folder
//! are the same on all hosts, so give each program its own output folder.
//!
//! Dropping a [`Hosts`] kills (SIGKILL) every process still in its namespaces and deletes them
//! (which removes the veths). Namespaces are named `cfns-<tag>-<pid>-<seq>-<i>`: a test process
//! that was killed before it could drop them leaves names whose pid is dead, and the next
//! [`Hosts::create`] sweeps them ([`sweep_dead`]).
//!
//! Tests first call [`netns_or_skip`]: without root, `ip` or `nsenter` they skip with a loud
//! banner, unless `COORDFIELD_REQUIRE_NETNS` is set (as in CI), in which case they fail.
//!
//! ```no_run
//! // (the `coordfield` arguments are illustrative: issue 17 defines them)
//! use coordinator::netns::{Hosts, netns_or_skip};
//!
//! if netns_or_skip("agents_on_other_hosts_reach_the_hub") {
//!     let sut = Hosts::create("agents", 3).expect("fake hosts");
//!     let hub = sut.hub_addr(1); // where host 1 reaches the hub
//!     let mut run = sut.command(0, "coordfield").args(["run", "--listen", "0.0.0.0:7447"]).spawn().expect("hub");
//!     let log = std::path::Path::new("/tmp/agents-1.log");
//!     let mut agents = sut.spawn(1, "coordfield", ["agents", "--connect", &format!("{hub}:7447")], [("K", "V")], log)
//!         .expect("host 1");
//!     sut.cut(1).expect("cut"); // mid-run link cut ...
//!     sut.restore(1).expect("restore"); // ... and back
//!     let status = agents.wait().expect("agents end");
//!     assert!(status.success());
//!     assert!(sut.shm_entries(1).expect("list host 1").is_empty(), "host 1 left shared memory behind");
//!     drop(sut); // kills what is left, deletes the namespaces
//!     let _ = run.wait();
//! }
//! ```

use std::ffi::OsStr;
use std::fmt;
use std::io::{BufRead, BufReader, Read};
use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

/// The prefix of every namespace this module makes.
const PREFIX: &str = "cfns";
/// The longest tag [`Hosts::create`] accepts.
pub const MAX_TAG_LEN: usize = 16;
/// The most hosts (hub included) one [`Hosts`] can have: one `/24` per link in `10.213.0.0/16`.
pub const MAX_HOSTS: usize = 255;
/// Where `ip netns add` puts the named network namespaces.
const NETNS_DIR: &str = "/run/netns";
/// The size of each host's private `/dev/shm`.
const SHM_SIZE: &str = "256m";
/// The interface on host `i` (`i >= 1`) that leads to the hub.
const HOST_SIDE_LINK: &str = "cfhub";

/// What went wrong while making, using or listing fake hosts.
#[derive(Debug)]
pub enum NetnsError {
    /// The tag is empty, longer than [`MAX_TAG_LEN`] or not lowercase ASCII letters and digits.
    BadTag {
        /// The tag given.
        tag: String,
    },
    /// The number of hosts is 0 or more than [`MAX_HOSTS`].
    BadCount {
        /// The number given.
        n: usize,
    },
    /// A command (`ip ...`, `nsenter ...`, a spawned program) could not be started.
    Launch {
        /// The command line.
        command: String,
        /// Why it could not be started.
        error: std::io::Error,
    },
    /// A command ran and failed.
    Command {
        /// The command line.
        command: String,
        /// Its exit status.
        status: std::process::ExitStatus,
        /// Its stderr, trimmed.
        stderr: String,
    },
    /// The keeper of a host did not come up (mounting its private `/dev/shm` failed).
    Keeper {
        /// The host's namespace.
        namespace: String,
        /// The keeper's stderr, trimmed.
        stderr: String,
    },
    /// A file or folder (a log file, a host's `/dev/shm`) could not be created or read.
    Io {
        /// The path.
        path: PathBuf,
        /// The failure.
        error: std::io::Error,
    },
}

impl fmt::Display for NetnsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadTag { tag } => {
                write!(f, "netns tag {tag:?} must be 1 to {MAX_TAG_LEN} lowercase ASCII letters or digits")
            }
            Self::BadCount { n } => write!(f, "cannot make {n} fake hosts: 1 to {MAX_HOSTS}"),
            Self::Launch { command, error } => write!(f, "cannot start `{command}`: {error}"),
            Self::Command { command, status, stderr } => write!(f, "`{command}` failed ({status}): {stderr}"),
            Self::Keeper { namespace, stderr } => {
                write!(f, "cannot give namespace {namespace} a private /dev/shm: {stderr}")
            }
            Self::Io { path, error } => write!(f, "{}: {error}", path.display()),
        }
    }
}

impl std::error::Error for NetnsError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Launch { error, .. } | Self::Io { error, .. } => Some(error),
            _ => None,
        }
    }
}

/// Whether fake hosts can be made here: root, `ip` and `nsenter` present, and a trial
/// namespace with a private `/dev/shm` works. `Err` says why not. Checked once per process.
pub fn available() -> Result<(), String> {
    static RESULT: OnceLock<Result<(), String>> = OnceLock::new();
    RESULT.get_or_init(check_available).clone()
}

/// `true` when fake hosts can be made; otherwise a loud SKIPPED banner naming `test` and the
/// reason, and `false`.
///
/// # Panics
/// When they cannot be made and `COORDFIELD_REQUIRE_NETNS` is set (as in CI).
pub fn netns_or_skip(test: &str) -> bool {
    let Err(reason) = available() else { return true };
    if std::env::var_os("COORDFIELD_REQUIRE_NETNS").is_some() {
        panic!("COORDFIELD_REQUIRE_NETNS is set but network namespaces are unavailable: {reason}");
    }
    // Written to stderr itself, not through `eprintln!`, which the test harness captures and
    // shows only for failing tests: a skip must be seen in every run.
    let banner = format!(
        "\n*** SKIPPED: {test}: network namespaces are unavailable here: {reason} \
         (run as root with iproute2 and util-linux; set COORDFIELD_REQUIRE_NETNS=1 to make this a failure) ***\n\n"
    );
    let _ = std::io::Write::write_all(&mut std::io::stderr(), banner.as_bytes());
    false
}

fn check_available() -> Result<(), String> {
    let status =
        std::fs::read_to_string("/proc/self/status").map_err(|e| format!("cannot read /proc/self/status: {e}"))?;
    let euid = status.lines().find_map(|l| l.strip_prefix("Uid:")).and_then(|l| l.split_whitespace().nth(1));
    if euid != Some("0") {
        return Err(format!("not root (effective uid {})", euid.unwrap_or("unknown")));
    }
    for (tool, arg, package) in [("ip", "-V", "iproute2"), ("nsenter", "--version", "util-linux")] {
        run(Command::new(tool).arg(arg)).map_err(|e| format!("`{tool}` does not work ({e}); install {package}"))?;
    }
    // A trial host, named like the real ones so that a crash here is swept too.
    let trial = Hosts::create("probe", 1).map_err(|e| format!("a trial namespace failed: {e}"))?;
    drop(trial);
    Ok(())
}

/// Fake hosts: `n` network namespaces in a star around host 0 (the hub), each with a private
/// `/dev/shm`. Dropping it kills what runs in them and deletes them.
#[derive(Debug)]
pub struct Hosts {
    /// The namespace of each host, hub first.
    names: Vec<String>,
    /// The keeper of each host's mount namespace (same order; fewer while creating).
    keepers: Vec<Keeper>,
}

/// The process holding a host's mount namespace (and so its private `/dev/shm`) open; it
/// exits when its stdin closes, that is when the [`Hosts`] or this whole process goes.
#[derive(Debug)]
struct Keeper {
    child: Child,
    stdin: Option<ChildStdin>,
}

/// Serializes `ip netns add` and `del` in this process (the first `add` sets up `/run/netns`).
static NETNS_LOCK: Mutex<()> = Mutex::new(());
/// Tells apart the [`Hosts`] of one process.
static SEQ: AtomicU32 = AtomicU32::new(0);

impl Hosts {
    /// Makes `n` fake hosts (hub included) whose namespaces carry `tag` (1 to [`MAX_TAG_LEN`]
    /// lowercase letters and digits), after sweeping the namespaces of dead test processes
    /// ([`sweep_dead`]). On failure, what was already made is removed.
    pub fn create(tag: &str, n: usize) -> Result<Self, NetnsError> {
        if tag.is_empty()
            || tag.len() > MAX_TAG_LEN
            || !tag.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit())
        {
            return Err(NetnsError::BadTag { tag: tag.into() });
        }
        if n == 0 || n > MAX_HOSTS {
            return Err(NetnsError::BadCount { n });
        }
        sweep_dead()?;
        let seq = SEQ.fetch_add(1, Ordering::Relaxed);
        let mut sut = Self { names: Vec::with_capacity(n), keepers: Vec::with_capacity(n) };
        for i in 0..n {
            let name = format!("{PREFIX}-{tag}-{}-{seq}-{i}", std::process::id());
            {
                let _guard = NETNS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
                ip(&["netns", "add", &name])?;
            }
            sut.names.push(name);
            ip(&["-n", &sut.names[i], "link", "set", "lo", "up"])?;
        }
        for i in 1..n {
            let (hub, host) = (&sut.names[0], &sut.names[i]);
            let hub_side = hub_side_link(i);
            // Made directly inside the two namespaces: the names never meet in the root one.
            ip(&[
                "link",
                "add",
                &hub_side,
                "netns",
                hub,
                "type",
                "veth",
                "peer",
                "name",
                HOST_SIDE_LINK,
                "netns",
                host,
            ])?;
            ip(&["-n", hub, "addr", "add", &format!("{}/24", sut.hub_addr(i)), "dev", &hub_side])?;
            ip(&["-n", host, "addr", "add", &format!("{}/24", sut.addr(i)), "dev", HOST_SIDE_LINK])?;
            sut.restore(i)?;
        }
        for i in 0..n {
            let keeper = start_keeper(&sut.names[i])?;
            sut.keepers.push(keeper);
        }
        Ok(sut)
    }

    /// How many hosts there are (hub included).
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there are no hosts (never, once made).
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The network namespace of host `i` (for `ip -n NAME ...`).
    ///
    /// # Panics
    /// If there is no host `i`.
    pub fn name(&self, i: usize) -> &str {
        self.check(i);
        &self.names[i]
    }

    /// The hub's address on its link to host `i`: where host `i` reaches the hub.
    ///
    /// # Panics
    /// If `i` is 0 (the hub) or there is no host `i`.
    pub fn hub_addr(&self, i: usize) -> Ipv4Addr {
        self.check_spoke(i);
        Ipv4Addr::new(10, 213, link_octet(i), 1)
    }

    /// Host `i`'s address (on its link to the hub).
    ///
    /// # Panics
    /// If `i` is 0 (the hub has one address per link: [`Hosts::hub_addr`]) or there is no host `i`.
    pub fn addr(&self, i: usize) -> Ipv4Addr {
        self.check_spoke(i);
        Ipv4Addr::new(10, 213, link_octet(i), 2)
    }

    /// A command that runs `program` on host `i`: in its network namespace and with its
    /// `/dev/shm`, in this process's current folder (read now: a later `current_dir` on the
    /// command does not apply inside the host), with this process's environment plus whatever
    /// the caller adds. Add arguments, environment and stdio as to any `Command`; the spawned
    /// child's pid is the program's (`nsenter` execs it), so killing the child kills the program.
    ///
    /// # Panics
    /// If there is no host `i`.
    pub fn command(&self, i: usize, program: impl AsRef<OsStr>) -> Command {
        self.check(i);
        let mut cmd = Command::new("nsenter");
        cmd.arg("--target").arg(self.keepers[i].child.id().to_string()).args(["--mount", "--net"]);
        if let Ok(dir) = std::env::current_dir() {
            let mut wd = std::ffi::OsString::from("--wd=");
            wd.push(dir);
            cmd.arg(wd);
        }
        cmd.arg("--").arg(program);
        cmd
    }

    /// Starts `program args...` on host `i` ([`Hosts::command`]) with `envs` added to the
    /// environment, stdin empty and stdout and stderr both written to `log` (created, or
    /// emptied). Wait on the child for the program's exit status; [`Hosts::shm_entries`] then
    /// says what it left in the host's `/dev/shm`.
    ///
    /// # Panics
    /// If there is no host `i`.
    pub fn spawn<A, K, V>(
        &self,
        i: usize,
        program: impl AsRef<OsStr>,
        args: impl IntoIterator<Item = A>,
        envs: impl IntoIterator<Item = (K, V)>,
        log: &Path,
    ) -> Result<Child, NetnsError>
    where
        A: AsRef<OsStr>,
        K: AsRef<OsStr>,
        V: AsRef<OsStr>,
    {
        let io = |error| NetnsError::Io { path: log.to_path_buf(), error };
        let out =
            ipc_types::files::open_log(log, "log", false).map_err(|e| io(std::io::Error::other(e.to_string())))?;
        let err = out.try_clone().map_err(io)?;
        let mut cmd = self.command(i, program);
        cmd.args(args).envs(envs).stdin(Stdio::null()).stdout(out).stderr(err);
        cmd.spawn().map_err(|error| NetnsError::Launch { command: describe(&cmd), error })
    }

    /// Everything under host `i`'s `/dev/shm`, files and folders, as paths relative to it,
    /// sorted: empty when the programs of the host left nothing behind.
    ///
    /// # Panics
    /// If there is no host `i`.
    pub fn shm_entries(&self, i: usize) -> Result<Vec<PathBuf>, NetnsError> {
        self.check(i);
        // The keeper's root seen from here is the host's file tree, its /dev/shm included.
        let root = PathBuf::from(format!("/proc/{}/root/dev/shm", self.keepers[i].child.id()));
        let mut found = Vec::new();
        let mut dirs = vec![root.clone()];
        while let Some(d) = dirs.pop() {
            let entries = std::fs::read_dir(&d).map_err(|error| NetnsError::Io { path: d.clone(), error })?;
            for e in entries {
                let e = e.map_err(|error| NetnsError::Io { path: d.clone(), error })?;
                let path = e.path();
                if e.file_type().is_ok_and(|t| t.is_dir()) {
                    dirs.push(path.clone());
                }
                found.push(path.strip_prefix(&root).map(Path::to_path_buf).unwrap_or(path));
            }
        }
        found.sort();
        Ok(found)
    }

    /// Cuts host `i`'s link to the hub (both ends down): packets are dropped, connections
    /// stay open on both sides until their own timeouts, new ones fail with "network
    /// unreachable". [`Hosts::restore`] undoes it.
    ///
    /// # Panics
    /// If `i` is 0 (the hub) or there is no host `i`.
    pub fn cut(&self, i: usize) -> Result<(), NetnsError> {
        self.set_link(i, "down")
    }

    /// Brings host `i`'s link to the hub back up (both ends), with its addresses and routes.
    ///
    /// # Panics
    /// If `i` is 0 (the hub) or there is no host `i`.
    pub fn restore(&self, i: usize) -> Result<(), NetnsError> {
        self.set_link(i, "up")
    }

    /// The processes running on host `i` (in its network namespace), the keeper left out.
    ///
    /// # Panics
    /// If there is no host `i`.
    pub fn pids(&self, i: usize) -> Result<Vec<u32>, NetnsError> {
        self.check(i);
        let keeper = self.keepers[i].child.id();
        Ok(netns_pids(&self.names[i])?.into_iter().filter(|p| *p != keeper).collect())
    }

    fn set_link(&self, i: usize, state: &str) -> Result<(), NetnsError> {
        self.check_spoke(i);
        ip(&["-n", &self.names[0], "link", "set", &hub_side_link(i), state])?;
        ip(&["-n", &self.names[i], "link", "set", HOST_SIDE_LINK, state])?;
        Ok(())
    }

    fn check(&self, i: usize) {
        assert!(i < self.names.len(), "there is no host {i}: {} hosts", self.names.len());
    }

    fn check_spoke(&self, i: usize) {
        assert!(i != 0, "host 0 is the hub, which has no link of its own");
        self.check(i);
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for k in &mut self.keepers {
            drop(k.stdin.take());
        }
        for name in &self.names {
            kill_all_in(name);
        }
        for k in &mut self.keepers {
            let _ = k.child.kill();
            let _ = k.child.wait();
        }
        let _guard = NETNS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        for name in &self.names {
            if let Err(e) = ip(&["netns", "del", name]) {
                eprintln!("warning: fake host {name} not deleted: {e}");
            }
        }
    }
}

/// Kills what runs in, and deletes, every namespace of this module whose process is dead:
/// what test processes killed before they could drop their [`Hosts`] left behind. Any tag, not
/// only the caller's: a dead pid owns nothing, and the trial of [`available`] is swept too.
/// The names deleted. [`Hosts::create`] calls it.
pub fn sweep_dead() -> Result<Vec<String>, NetnsError> {
    let mut swept = Vec::new();
    for name in &namespaces()? {
        let Some(pid) = owner_pid(name) else { continue };
        if is_alive(pid) {
            continue;
        }
        kill_all_in(name);
        let _guard = NETNS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        match ip(&["netns", "del", name]) {
            Ok(_) => swept.push(name.clone()),
            // Another sweeper (a test in parallel) was faster.
            Err(_) if !Path::new(NETNS_DIR).join(name).exists() => {}
            Err(e) => return Err(e),
        }
    }
    Ok(swept)
}

/// The named network namespaces that exist now (what `ip netns list` lists, read directly:
/// `ip netns list` also asks the kernel about each, and complains when one goes meanwhile).
pub fn namespaces() -> Result<Vec<String>, NetnsError> {
    let entries = match std::fs::read_dir(NETNS_DIR) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(error) => return Err(NetnsError::Io { path: NETNS_DIR.into(), error }),
    };
    let mut names: Vec<String> = entries.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    Ok(names)
}

/// The pid in a name `cfns-<tag>-<pid>-<seq>-<i>`, if it is one.
fn owner_pid(name: &str) -> Option<u32> {
    let rest = name.strip_prefix(PREFIX)?.strip_prefix('-')?;
    let mut parts = rest.split('-');
    let (_tag, pid, seq, i) = (parts.next()?, parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() || seq.parse::<u32>().is_err() || i.parse::<usize>().is_err() {
        return None;
    }
    pid.parse().ok()
}

/// Whether process `pid` exists and is not a zombie.
fn is_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|stat| {
        // The state follows the command name, which is in parentheses and may hold anything.
        stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().next()).is_some_and(|s| s != "Z")
    })
}

/// SIGKILLs every live process in namespace `name`, until none is left (a few rounds, for
/// those that fork meanwhile).
fn kill_all_in(name: &str) {
    for _ in 0..50 {
        let pids: Vec<String> = match netns_pids(name) {
            Ok(p) => p.into_iter().filter(|p| is_alive(*p)).map(|p| p.to_string()).collect(),
            Err(e) => {
                eprintln!("warning: cannot list the processes of fake host {name}: {e}");
                return;
            }
        };
        if pids.is_empty() {
            return;
        }
        // The shell's own `kill` (no procps needed); some may be gone already.
        let _ = Command::new("sh").args(["-c", "kill -KILL \"$@\" 2>/dev/null", "sh"]).args(&pids).status();
        std::thread::sleep(Duration::from_millis(5));
    }
    eprintln!("warning: processes keep appearing in fake host {name}; gave up killing them");
}

/// `ip netns pids NAME`.
fn netns_pids(name: &str) -> Result<Vec<u32>, NetnsError> {
    Ok(ip(&["netns", "pids", name])?.split_whitespace().filter_map(|p| p.parse().ok()).collect())
}

/// Starts the keeper of namespace `name`: it mounts a private `/dev/shm`, says `ready` and
/// then waits for its stdin to close.
fn start_keeper(name: &str) -> Result<Keeper, NetnsError> {
    // `ip netns exec` gives it a mount namespace of its own whose mounts do not propagate back.
    let script =
        format!("mount -t tmpfs -o size={SHM_SIZE},mode=1777 cfshm /dev/shm && echo ready && exec cat >/dev/null");
    let mut cmd = Command::new("ip");
    cmd.args(["netns", "exec", name, "sh", "-c", &script]);
    cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = cmd.spawn().map_err(|error| NetnsError::Launch { command: describe(&cmd), error })?;
    let stdin = child.stdin.take();
    let mut line = String::new();
    if let Some(out) = child.stdout.take() {
        let _ = BufReader::new(out).read_line(&mut line);
    }
    if line.trim() != "ready" {
        let mut stderr = String::new();
        if let Some(mut err) = child.stderr.take() {
            let _ = err.read_to_string(&mut stderr);
        }
        let _ = child.kill();
        let _ = child.wait();
        return Err(NetnsError::Keeper { namespace: name.into(), stderr: stderr.trim().into() });
    }
    Ok(Keeper { child, stdin })
}

/// The interface on the hub that leads to host `i`.
fn hub_side_link(i: usize) -> String {
    format!("cfh{i}")
}

/// The third octet of link `i`'s subnet.
fn link_octet(i: usize) -> u8 {
    u8::try_from(i).unwrap_or_else(|_| unreachable!("at most {MAX_HOSTS} hosts"))
}

/// `ip ARGS...`, its stdout when it succeeds.
fn ip(args: &[&str]) -> Result<String, NetnsError> {
    run(Command::new("ip").args(args))
}

/// Runs `cmd` to the end; its stdout when it succeeds.
fn run(cmd: &mut Command) -> Result<String, NetnsError> {
    let out =
        cmd.stdin(Stdio::null()).output().map_err(|error| NetnsError::Launch { command: describe(cmd), error })?;
    if !out.status.success() {
        return Err(NetnsError::Command {
            command: describe(cmd),
            status: out.status,
            stderr: String::from_utf8_lossy(&out.stderr).trim().into(),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The command line of `cmd`, for messages.
fn describe(cmd: &Command) -> String {
    std::iter::once(cmd.get_program()).chain(cmd.get_args()).map(|a| a.to_string_lossy()).collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests;
