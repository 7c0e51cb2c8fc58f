//! Which runs on this machine are alive, and the sweep of the dead ones' files.
//!
//! Every process-mode episode (and `latency`'s raw ping-pong) takes a [`Lease`] before it
//! creates any shared memory: the file `<RUNS_DIR>/<run-id>.lock`, `flock`ed by the
//! supervisor for as long as the run lives. The kernel drops the lock when the supervisor
//! dies, however it dies (`kill -9` included), so a lease that can be locked belongs to a
//! dead run.
//!
//! [`sweep_dead_runs`] runs at the start of every lease (so at the start of every
//! process-mode run) and is all that `coordfield clean` does. It reads the run id out of
//! every iceoryx2 file (`cf_<run-id>_…`, in `/dev/shm`, in its records under
//! [`ipc_types::channels::IOX2_ROOT`] and in `/tmp/iceoryx2`) and removes every file of a
//! run that is not alive. A run is alive when any of these holds:
//!
//! * its lease is locked;
//! * a process's command line names its run id (the world and the agents get `--run-id`);
//! * one of its iceoryx2 nodes is alive (`Node::list`, `NodeState::Alive`) or cannot be
//!   judged (`Inaccessible`: another user's);
//! * it has no lease (a run of an older build, a test's own nodes) and its newest file is
//!   younger than [`UNLEASED_GRACE`]: it may be starting.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::Write as _;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use anyhow::{Context, Result};
use ipc_types::channels::{RunConfig, Svc};

use crate::supervisor::{IOX2_DIRS, wipe_prefix};

/// Where the leases live: on tmpfs beside the shared memory (or in `/tmp` without it).
pub fn runs_dir() -> PathBuf {
    if Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm/coordfield-runs")
    } else {
        std::env::temp_dir().join("coordfield-runs")
    }
}

/// A run without a lease whose newest file is younger than this is left alone.
pub const UNLEASED_GRACE: Duration = Duration::from_secs(10);

/// The lease of a live run: its lock is held while this lives; dropping it removes the file.
#[derive(Debug)]
pub struct Lease {
    path: PathBuf,
    _file: File,
}

impl Lease {
    /// Sweep the dead runs, then lease `run_id` (whose outputs go to `out`): the lock file is
    /// written and locked under a temporary name and then renamed, so that nobody ever sees
    /// it unlocked.
    pub fn take(run_id: &str, out: &Path) -> Result<Lease> {
        let swept = sweep_dead_runs();
        if swept.files > 0 {
            crate::output::note(format_args!(
                "coordfield: removed {} leftover files of {} dead runs",
                swept.files,
                swept.dead_runs.len()
            ));
        }
        let dir = runs_dir();
        if !dir.is_dir() {
            std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
            // Shared by every user's runs, like /tmp (only the owner may change it).
            let _ = std::fs::set_permissions(&dir, std::os::unix::fs::PermissionsExt::from_mode(0o1777));
        }
        let path = dir.join(format!("{run_id}.lock"));
        let tmp = dir.join(format!(".{run_id}.{}.tmp", std::process::id()));
        let mut file = File::create_new(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        if !try_lock(&file) {
            anyhow::bail!("cannot lock {}", tmp.display());
        }
        writeln!(file, "pid {}\nout {}", std::process::id(), out.display())
            .and_then(|()| std::fs::rename(&tmp, &path))
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(Lease { path, _file: file })
    }
}

impl Drop for Lease {
    fn drop(&mut self) {
        // Removed while still locked: a sweeper that opened it a moment ago finds it unlocked
        // only once the run's files are gone.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// `flock(LOCK_EX | LOCK_NB)`: true when this process now holds the lock.
fn try_lock(file: &File) -> bool {
    // SAFETY: flock on a descriptor we own.
    unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) == 0 }
}

/// What a sweep did.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct Swept {
    /// Runs judged dead, whose files were removed.
    pub dead_runs: Vec<String>,
    /// Files removed (shared memory, iceoryx2 records, leases).
    pub files: usize,
    /// Runs judged alive, left alone.
    pub alive_runs: Vec<String>,
}

/// What the sweep knows of one run id.
#[derive(Debug, Default)]
struct Seen {
    /// The newest modification time of its files.
    newest: Option<SystemTime>,
    lease: Option<PathBuf>,
}

/// Remove every file of every run that is not alive (see the module documentation).
pub fn sweep_dead_runs() -> Swept {
    let mut runs: BTreeMap<String, Seen> = BTreeMap::new();
    for (id, modified) in iox2_files() {
        let seen = runs.entry(id).or_default();
        seen.newest = seen.newest.max(modified);
    }
    for (id, path) in leases() {
        runs.entry(id).or_default().lease = Some(path);
    }
    let named = run_ids_on_command_lines();
    let mut swept = Swept { files: remove_orphaned_temporaries(), ..Swept::default() };
    for (id, seen) in runs {
        // A lease locked here stays locked (by this process) until its file is removed.
        let lease = seen.lease.as_ref().and_then(|p| File::options().read(true).write(true).open(p).ok());
        let dead = match &lease {
            Some(f) => try_lock(f),
            None => seen.newest.and_then(|t| t.elapsed().ok()).is_some_and(|age| age >= UNLEASED_GRACE),
        };
        if !dead || named.contains(&id) || has_live_node(&id) {
            swept.alive_runs.push(id);
            continue;
        }
        swept.files += wipe_prefix(&RunConfig::file_prefix(&id));
        if let Some(p) = &seen.lease
            && std::fs::remove_file(p).is_ok()
        {
            swept.files += 1;
        }
        swept.dead_runs.push(id);
    }
    swept
}

/// Remove the temporary lease files (`.<run-id>.<pid>.tmp`) whose process is gone (it died
/// between creating and renaming one); returns how many.
fn remove_orphaned_temporaries() -> usize {
    let mut n = 0;
    for e in std::fs::read_dir(runs_dir()).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = name.strip_prefix('.').and_then(|r| r.strip_suffix(".tmp")).and_then(|r| r.rsplit('.').next())
        else {
            continue;
        };
        if pid.parse::<u32>().is_ok()
            && !Path::new("/proc").join(pid).exists()
            && std::fs::remove_file(e.path()).is_ok()
        {
            n += 1;
        }
    }
    n
}

/// The run id of a file name `cf_<run-id>_…`, if it is one.
pub fn run_id_of(name: &str) -> Option<&str> {
    let rest = name.strip_prefix("cf_")?;
    let id = &rest[..rest.find('_')?];
    RunConfig::new(id, 1).is_ok().then_some(id)
}

/// Every iceoryx2 file of a run, as (run id, modification time).
fn iox2_files() -> Vec<(String, Option<SystemTime>)> {
    let mut found = Vec::new();
    let mut dirs: Vec<PathBuf> = IOX2_DIRS.iter().map(PathBuf::from).collect();
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let Ok(kind) = e.file_type() else { continue };
            if kind.is_dir() {
                // `/dev/shm` itself is read flat; iceoryx2's folders in depth.
                if d != Path::new("/dev/shm")
                    || e.path() == Path::new(ipc_types::channels::IOX2_ROOT.trim_end_matches('/'))
                {
                    dirs.push(e.path());
                }
                continue;
            }
            let name = e.file_name();
            if let Some(id) = run_id_of(&name.to_string_lossy()) {
                found.push((id.to_owned(), e.metadata().ok().and_then(|m| m.modified().ok())));
            }
        }
    }
    found
}

/// Every lease file, as (run id, path).
fn leases() -> Vec<(String, PathBuf)> {
    std::fs::read_dir(runs_dir())
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let id = name.strip_suffix(".lock")?;
            RunConfig::new(id, 1).is_ok().then(|| (id.to_owned(), e.path()))
        })
        .collect()
}

/// Every argument of every process's command line that could be a run id.
fn run_ids_on_command_lines() -> BTreeSet<String> {
    let mut ids = BTreeSet::new();
    let me = std::process::id().to_string();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let name = e.file_name();
        let name = name.to_string_lossy();
        if !name.bytes().all(|b| b.is_ascii_digit()) || name == me {
            continue;
        }
        let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        ids.extend(
            cmd.split(|b| *b == 0)
                .filter(|a| !a.is_empty() && a.len() <= ipc_types::channels::MAX_RUN_ID_LEN)
                .filter_map(|a| std::str::from_utf8(a).ok())
                .map(str::to_owned),
        );
    }
    ids
}

/// Does run `id` have an iceoryx2 node that is alive (or that this user cannot judge)?
fn has_live_node(id: &str) -> bool {
    use iceoryx2::prelude::*;
    let Ok(rc) = RunConfig::new(id, 1) else { return false };
    let mut live = false;
    let listed = Node::<Svc>::list(&rc.config, |state| {
        live |= matches!(state, NodeState::Alive(_) | NodeState::Inaccessible(_));
        if live { CallbackProgression::Stop } else { CallbackProgression::Continue }
    });
    live || listed.is_err()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn a_file_name_gives_back_its_run_id() {
        assert_eq!(run_id_of("cf_r0123abcd4567_9204dd18_node.0_10_0.global_mgmt"), Some("r0123abcd4567"));
        assert_eq!(run_id_of("cf_nb1234_158456657071842166100574869343.port_tag"), Some("nb1234"));
        assert_eq!(run_id_of("cf_rXYZ"), None, "no end of the run id");
        assert_eq!(run_id_of("coordfield-iox2"), None);
        assert_eq!(run_id_of("cf__x"), None, "an empty run id");
    }

    #[test]
    fn a_lease_is_locked_while_it_lives_and_gone_after() {
        let id = format!("t{}lease", std::process::id());
        let sut = Lease::take(&id, Path::new("/tmp/out")).unwrap();
        let path = runs_dir().join(format!("{id}.lock"));
        let other = File::options().read(true).write(true).open(&path).unwrap();
        assert!(!try_lock(&other), "a live lease could be locked");
        assert!(std::fs::read_to_string(&path).unwrap().contains(&format!("pid {}", std::process::id())));
        drop(sut);
        assert!(!path.exists());
    }
}
