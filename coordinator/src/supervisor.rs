//! The supervisor: spawns the world and the agents as child processes, watches them, and on
//! exit, error or Ctrl-C leaves no orphan process and no shared-memory file of the run.
//!
//! Children are put in their own process group (Ctrl-C in a terminal reaches only the
//! supervisor, which then shuts them down in order) and get `PR_SET_PDEATHSIG = SIGKILL`, so
//! they die even if the supervisor itself is killed.

use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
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
}

/// The children of one run.
#[derive(Debug, Default)]
pub struct Supervisor {
    pub children: Vec<Supervised>,
}

impl Supervisor {
    /// Spawn `program args...` as `role`, its stdout and stderr to `log`.
    pub fn spawn(&mut self, role: Role, program: &Path, args: &[String], log: &Path) -> Result<()> {
        let out = File::create(log).with_context(|| format!("cannot create log {}", log.display()))?;
        let err = out.try_clone()?;
        let mut cmd = Command::new(program);
        cmd.args(args).stdin(Stdio::null()).stdout(out).stderr(err).process_group(0);
        // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0);
                Ok(())
            });
        }
        let child = cmd.spawn().with_context(|| format!("cannot start {role} ({})", program.display()))?;
        self.children.push(Supervised { role, child, log: log.to_path_buf(), exit: None });
        Ok(())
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
        let text = std::fs::read_to_string(&c.log).unwrap_or_default();
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(lines)..].join("\n")
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        if self.running() > 0 {
            self.shutdown(Duration::from_millis(0));
        }
    }
}

/// Set by Ctrl-C (SIGINT) or SIGTERM.
pub fn interrupt_flag() -> Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let f = flag.clone();
        let _ = ctrlc::set_handler(move || f.store(true, Ordering::SeqCst));
        flag
    })
    .clone()
}

/// The folders where iceoryx2 keeps a run's files.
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
        if removed_here && d.parent() == Some(Path::new("/tmp/iceoryx2/nodes")) {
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
