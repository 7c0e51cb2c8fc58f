//! The supervisor: spawns the world and the agents as child processes, watches them, and on
//! exit, error or Ctrl-C leaves no orphan process and no shared-memory file of the run.
//!
//! Children are put in their own process group (Ctrl-C in a terminal reaches only the
//! supervisor, which then shuts them down in order) and get `PR_SET_PDEATHSIG = SIGKILL`, so
//! they die even if the supervisor itself is killed.

use std::ffi::OsString;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

/// Which kind of process a child is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    World,
    Agent(u32),
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Role::World => write!(f, "world"),
            Role::Agent(i) => write!(f, "agent {i}"),
        }
    }
}

/// One supervised child.
#[derive(Debug)]
pub struct Supervised {
    pub role: Role,
    pub child: Child,
    pub log: PathBuf,
    pub exit: Option<ExitStatus>,
    /// How to start it again (program and arguments, without any injected fault).
    pub program: PathBuf,
    pub restart_args: Vec<OsString>,
    /// Restarts so far (of this role).
    pub restarts: u32,
    /// Judged hung (its UAV went on hold while the process was alive), or stopped on purpose.
    pub hung: bool,
    /// Killed by the supervisor itself (a hung agent being replaced): not a crash.
    pub killed_by_us: bool,
}

/// What a restarted child is allowed: `never`, or `on-failure` up to `max_restarts` times per
/// agent, each after `delay`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RestartPolicy {
    Never,
    OnFailure { max_restarts: u32, delay: Duration },
}

impl RestartPolicy {
    /// May a child restarted `restarts` times so far be restarted again?
    pub fn allows(&self, restarts: u32) -> bool {
        match self {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure { max_restarts, .. } => restarts < *max_restarts,
        }
    }

    /// Wait before a restart.
    pub fn delay(&self) -> Duration {
        match self {
            RestartPolicy::Never => Duration::ZERO,
            RestartPolicy::OnFailure { delay, .. } => *delay,
        }
    }
}

/// Policy names on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyName {
    /// A failed agent stays dead; its UAV is marked lost.
    Never,
    /// A crashed or hung agent is started again, up to --max-restarts times.
    OnFailure,
}

/// Supervision options shared by `run` and `chaos`.
#[derive(Debug, Clone, clap::Args)]
pub struct SupervisionArgs {
    /// Per-agent restart policy.
    #[arg(long, value_enum, default_value_t = PolicyName::Never)]
    pub restart_policy: PolicyName,
    /// Most restarts per agent under `on-failure`.
    #[arg(long, default_value_t = 3)]
    pub max_restarts: u32,
    /// Wait before restarting a failed agent (ms).
    #[arg(long, default_value_t = 500)]
    pub restart_delay_ms: u64,
    /// Purpose-built misbehaving agent for fault tests, `ID=FAULT` (e.g. `3=crash-after:50`;
    /// faults: crash-after, hang-after, nan-after, garbage-after). Repeatable.
    #[arg(long = "agent-fault", hide = true, value_name = "ID=FAULT", value_parser = parse_agent_fault)]
    pub agent_faults: Vec<(u32, String)>,
}

impl SupervisionArgs {
    /// The policy these options declare.
    pub fn policy(&self) -> RestartPolicy {
        match self.restart_policy {
            PolicyName::Never => RestartPolicy::Never,
            PolicyName::OnFailure => RestartPolicy::OnFailure {
                max_restarts: self.max_restarts,
                delay: Duration::from_millis(self.restart_delay_ms),
            },
        }
    }
}

/// `3=crash-after:50` → (3, "crash-after:50"), the fault checked here already.
pub fn parse_agent_fault(text: &str) -> Result<(u32, String), String> {
    let (id, fault) = text.split_once('=').ok_or_else(|| format!("{text:?} must look like ID=FAULT"))?;
    let id = id.parse::<u32>().map_err(|_| format!("{text:?}: {id:?} is not an agent id"))?;
    uav_agent::shell::Fault::parse(fault)?;
    Ok((id, fault.to_owned()))
}

/// The health counters of one run (the `supervision` object of the run's summary).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SupervisionReport {
    /// Agent processes that ended before the world said stop (any cause, SIGKILL included).
    pub crashes: u64,
    /// Agents judged hung: alive, but their UAV went on hold for want of commands.
    pub hangs: u64,
    /// Agent processes started again under the restart policy.
    pub restarts: u64,
    /// Dead iceoryx2 nodes of the run whose stale resources the supervisor removed.
    pub cleanups: u64,
    /// The world process died before the end of the episode.
    pub world_died: bool,
    /// Processes of the run still alive after shutdown.
    pub orphan_processes: u64,
}

/// The children of one run.
#[derive(Debug, Default)]
pub struct Supervisor {
    pub children: Vec<Supervised>,
}

impl Supervisor {
    /// Spawn `program args...` as `role`, its stdout and stderr to `log`. `extra` (an injected
    /// fault) is passed to this first start only.
    pub fn spawn(&mut self, role: Role, program: &Path, args: &[OsString], log: &Path) -> Result<()> {
        self.spawn_with(role, program, args, &[], log)
    }

    /// As [`Self::spawn`], with `extra` arguments for this start only.
    pub fn spawn_with(
        &mut self,
        role: Role,
        program: &Path,
        args: &[OsString],
        extra: &[OsString],
        log: &Path,
    ) -> Result<()> {
        let child = Self::start(role, program, &[args, extra].concat(), log, false)?;
        self.children.push(Supervised {
            role,
            child,
            log: log.to_path_buf(),
            exit: None,
            program: program.to_path_buf(),
            restart_args: args.to_vec(),
            restarts: 0,
            hung: false,
            killed_by_us: false,
        });
        Ok(())
    }

    /// Start child `index` again (it has ended), appending to its log.
    pub fn restart(&mut self, index: usize) -> Result<()> {
        let c = &mut self.children[index];
        let child = Self::start(c.role, &c.program, &c.restart_args, &c.log, true)?;
        c.child = child;
        c.exit = None;
        c.restarts += 1;
        c.hung = false;
        c.killed_by_us = false;
        Ok(())
    }

    fn start(role: Role, program: &Path, args: &[OsString], log: &Path, append: bool) -> Result<Child> {
        // Never through a link planted in the output folder, never a FIFO there.
        let out = ipc_types::files::open_log(log, "log", append)?;
        let err = out.try_clone()?;
        let mut cmd = child_command(program);
        cmd.args(args).stdin(Stdio::null()).stdout(out).stderr(err);
        cmd.spawn().with_context(|| format!("cannot start {role} ({})", program.display()))
    }

    /// Index of the child of `role`.
    pub fn index_of(&self, role: Role) -> Option<usize> {
        self.children.iter().position(|c| c.role == role)
    }

    /// SIGKILL every child judged hung (they would only sit out the shutdown grace).
    pub fn kill_hung(&mut self) {
        for c in self.children.iter_mut().filter(|c| c.exit.is_none() && c.hung) {
            c.killed_by_us = true;
            // SAFETY: kill(2) on our own unreaped child.
            unsafe {
                libc::kill(c.child.id() as libc::pid_t, libc::SIGKILL);
            }
        }
    }

    /// Collect exit statuses of children that have ended; returns the roles that ended now.
    pub fn reap(&mut self) -> Vec<(Role, ExitStatus)> {
        let mut ended = Vec::new();
        for c in self.children.iter_mut().filter(|c| c.exit.is_none()) {
            if let Ok(Some(status)) = c.child.try_wait() {
                c.exit = Some(status);
                ended.push((c.role, status));
            }
        }
        ended
    }

    /// Children still running.
    pub fn running(&self) -> usize {
        self.children.iter().filter(|c| c.exit.is_none()).count()
    }

    /// Send `signal` to one child.
    pub fn signal(&self, role: Role, signal: i32) -> bool {
        self.children.iter().filter(|c| c.role == role && c.exit.is_none()).any(|c| {
            // SAFETY: plain kill(2) on a child we spawned and have not reaped.
            unsafe { libc::kill(c.child.id() as libc::pid_t, signal) == 0 }
        })
    }

    /// Wait up to `grace` for every child to end, then SIGTERM, then SIGKILL; reap all.
    pub fn shutdown(&mut self, grace: Duration) {
        let until = Instant::now() + grace;
        while self.running() > 0 && Instant::now() < until {
            self.reap();
            std::thread::sleep(Duration::from_millis(10));
        }
        for sig in [libc::SIGTERM, libc::SIGKILL] {
            if self.running() == 0 {
                break;
            }
            for c in self.children.iter().filter(|c| c.exit.is_none()) {
                // SAFETY: kill(2) on our own unreaped child.
                unsafe {
                    libc::kill(c.child.id() as libc::pid_t, sig);
                }
            }
            let until = Instant::now() + Duration::from_millis(500);
            while self.running() > 0 && Instant::now() < until {
                self.reap();
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        for c in self.children.iter_mut().filter(|c| c.exit.is_none()) {
            if let Ok(status) = c.child.wait() {
                c.exit = Some(status);
            }
        }
    }

    /// The last lines of a child's log (for error messages).
    pub fn log_tail(&self, role: Role, lines: usize) -> String {
        let Some(c) = self.children.iter().find(|c| c.role == role) else { return String::new() };
        let text = tail_of(&c.log, 64 << 10);
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(lines)..].join("\n")
    }
}

/// The last `max` bytes of the file at `path`, as text (empty when it cannot be read): a
/// child that logged gigabytes costs no more to quote than one that logged a line.
pub(crate) fn tail_of(path: &Path, max: u64) -> String {
    use std::io::{Read, Seek, SeekFrom};
    let Ok(mut f) = ipc_types::files::open_input(path, "log") else { return String::new() };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let _ = f.seek(SeekFrom::Start(len.saturating_sub(max)));
    let mut bytes = Vec::new();
    let _ = f.take(max).read_to_end(&mut bytes);
    String::from_utf8_lossy(&bytes).into_owned()
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        if self.running() > 0 {
            self.shutdown(Duration::from_millis(0));
        }
    }
}

/// A command for a child process of a run: in its own process group (a terminal's Ctrl-C
/// reaches only the supervisor, which stops its children in order) and killed by the kernel
/// when the thread that started it dies (`PR_SET_PDEATHSIG = SIGKILL`), so that a killed
/// supervisor leaves no child running.
pub fn child_command(program: &Path) -> Command {
    let mut cmd = Command::new(program);
    cmd.process_group(0);
    // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0);
            Ok(())
        });
    }
    cmd
}

/// Remove the stale resources of every dead iceoryx2 node of the run (`config` carries its
/// file prefix). Returns how many dead nodes were cleaned up.
pub fn sweep_dead_nodes(config: &iceoryx2::prelude::Config) -> u64 {
    use iceoryx2::prelude::*;
    let mut cleaned = 0;
    let _ = Node::<ipc_types::channels::Svc>::list(config, |state| {
        if let NodeState::Dead(dead) = state
            && dead.try_remove_stale_resources().is_ok()
        {
            cleaned += 1;
        }
        CallbackProgression::Continue
    });
    cleaned
}

/// Processes (other than this one) whose command line names run `run_id`.
pub fn processes_of_run(run_id: &str) -> Vec<u32> {
    let me = std::process::id();
    let needle = format!("\0{run_id}\0");
    let mut found = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else { return found };
    for e in rd.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        if pid == me {
            continue;
        }
        if let Ok(cmd) = std::fs::read(e.path().join("cmdline"))
            && format!("\0{}", String::from_utf8_lossy(&cmd)).contains(&needle)
        {
            found.push(pid);
        }
    }
    found
}

/// The folders where iceoryx2 keeps a run's files: shared memory in `/dev/shm`, its
/// bookkeeping in [`ipc_types::channels::IOX2_ROOT`] (inside `/dev/shm`) and, on machines
/// without `/dev/shm`, in iceoryx2's default `/tmp/iceoryx2`.
pub const IOX2_DIRS: [&str; 2] = ["/dev/shm", "/tmp/iceoryx2"];

/// Remove every file of the run whose name starts with `prefix` (only safe once no process
/// of the run is alive). Returns how many were removed.
pub fn wipe_prefix(prefix: &str) -> usize {
    let mut n = 0;
    let mut dirs: Vec<PathBuf> = IOX2_DIRS.iter().map(PathBuf::from).collect();
    while let Some(d) = dirs.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        let mut removed_here = false;
        for e in rd.flatten() {
            let p = e.path();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                dirs.push(p);
                continue;
            }
            if e.file_name().to_string_lossy().starts_with(prefix) && std::fs::remove_file(&p).is_ok() {
                n += 1;
                removed_here = true;
            }
        }
        let nodes_dir = |root: &str| Path::new(root).join("nodes");
        if removed_here
            && d.parent()
                .is_some_and(|p| p == nodes_dir(ipc_types::channels::IOX2_ROOT) || p == nodes_dir("/tmp/iceoryx2"))
        {
            let _ = std::fs::remove_dir(&d);
        }
    }
    n
}

/// How many files of the run (by prefix) remain.
pub fn leftovers(prefix: &str) -> usize {
    let mut n = 0;
    let mut dirs: Vec<PathBuf> = IOX2_DIRS.iter().map(PathBuf::from).collect();
    while let Some(d) = dirs.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                dirs.push(e.path());
            } else if e.file_name().to_string_lossy().starts_with(prefix) {
                n += 1;
            }
        }
    }
    n
}
