//! The one place that owns output folders and checks output files, before any work starts.
//!
//! [`OutDir::claim`] gives a command its folder for as long as the command runs:
//!
//! * without `--out`, a fresh `out/<kind>-<timestamp>` created atomically (`mkdir`, which
//!   fails when the name exists): two commands started in the same second get `…-HHMMSS` and
//!   `…-HHMMSS-2`, never the same folder;
//! * with `--out DIR`, that folder, created if needed (an existing file, or a place that
//!   cannot be written, like `/proc`, is bad input: exit 2);
//! * either way the folder's lock file [`LOCK_FILE`] is `flock`ed for the life of the
//!   [`OutDir`]: a second command given the same `--out` while the first runs is refused with
//!   exit 2 and the first one's pid. The kernel drops the lock when the owner dies, so a
//!   folder left by a killed run can be used again.
//!
//! [`check_output_file`] checks a file a command will write at its end (`bench --markdown`,
//! `replay --out`) before the work, so that a bad path fails at once and by its name.

use std::fs::File;
use std::io::{Read as _, Seek as _, Write as _};
use std::os::fd::AsRawFd;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::output::bad;

/// The lock file in every output folder (kept after the run: removing it would let a later
/// command lock a new file while an old one still holds the removed one).
pub const LOCK_FILE: &str = ".coordfield.lock";

/// Most `-2`, `-3`, … suffixes tried for a default folder name taken in the same second.
const MAX_SUFFIX: u32 = 1000;

/// An output folder owned by this command (see the module documentation).
#[derive(Debug)]
pub struct OutDir {
    path: PathBuf,
    _lock: File,
}

impl OutDir {
    /// The folder of `--out` (`given`) or a fresh `out/<kind>-<timestamp>`, created and
    /// locked. Every failure is bad input naming the folder.
    pub fn claim(given: Option<&Path>, kind: &str) -> Result<OutDir> {
        let path = match given {
            Some(p) => {
                if let (Ok(_), Err(e)) = (p.symlink_metadata(), p.metadata()) {
                    return Err(bad(format!("--out {} is a link that leads nowhere: {e}", p.display())));
                }
                if p.exists() && !p.is_dir() {
                    return Err(bad(format!("--out {} is a file, not a folder", p.display())));
                }
                std::fs::create_dir_all(p)
                    .map_err(|e| bad(format!("cannot create output folder {}: {e}", p.display())))?;
                p.to_path_buf()
            }
            None => fresh_folder(Path::new("out"), &format!("{kind}-{}", crate::commands::timestamp()))?,
        };
        let lock = lock_folder(&path)?;
        // Locked: no live command writes here, so a temporary left is a killed writer's.
        ipc_types::files::remove_stale_temporaries(&path);
        Ok(OutDir { path, _lock: lock })
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Remove `name` from the folder, if it is there: what an earlier command left under a
    /// name this one writes last (its summary), so that it cannot pass for this one's.
    pub fn discard(&self, name: &str) -> Result<()> {
        let path = self.path.join(name);
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(bad(format!("cannot remove the earlier {}: {e}", path.display())))
            }
            _ => Ok(()),
        }
    }
}

impl std::ops::Deref for OutDir {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.path
    }
}

/// `parent/name`, or `parent/name-2`, `-3`, …: the first that `mkdir` could create.
fn fresh_folder(parent: &Path, name: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(parent)
        .map_err(|e| bad(format!("cannot create output folder {}: {e}", parent.display())))?;
    for n in 1..=MAX_SUFFIX {
        let p = if n == 1 { parent.join(name) } else { parent.join(format!("{name}-{n}")) };
        match std::fs::create_dir(&p) {
            Ok(()) => return Ok(p),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(bad(format!("cannot create output folder {}: {e}", p.display()))),
        }
    }
    Err(bad(format!(
        "{MAX_SUFFIX} output folders named {}/{name}* exist already; name one with --out",
        parent.display()
    )))
}

/// Lock `dir`'s [`LOCK_FILE`] and write this process's pid in it; bad input when another
/// live command holds it or the folder cannot be written.
fn lock_folder(dir: &Path) -> Result<File> {
    let path = dir.join(LOCK_FILE);
    // Never through a link planted under its name, never a FIFO (the lock file is truncated
    // below: through a link that would clear a file outside the folder).
    let file = File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
        .open(&path)
        .map_err(|e| bad(format!("cannot write in output folder {}: {} ({e})", dir.display(), LOCK_FILE)))?;
    let kind = file.metadata().map(|m| m.file_type()).ok().filter(|t| !t.is_file());
    if let Some(kind) = kind {
        return Err(bad(format!(
            "cannot write in output folder {}: {} is {}, not a regular file",
            dir.display(),
            LOCK_FILE,
            ipc_types::files::kind_of(kind)
        )));
    }
    let mut file = file;
    // SAFETY: flock on a descriptor we own.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let mut owner = String::new();
        let _ = file.read_to_string(&mut owner);
        let owner = owner.trim();
        return Err(bad(format!(
            "output folder {} is in use by another coordfield command{}; wait for it or choose another --out",
            dir.display(),
            if owner.is_empty() { String::new() } else { format!(" ({owner})") }
        )));
    }
    let mine = format!("pid {}", std::process::id());
    let written = file.set_len(0).and_then(|()| file.rewind()).and_then(|()| writeln!(file, "{mine}"));
    written.map_err(|e| bad(format!("cannot write in output folder {}: {e}", dir.display())))?;
    Ok(file)
}

/// Check, before any work, that `path` can be written as `what` (`--markdown`, `--out`):
/// not a folder, not one of `inputs` (the same file under another name included), its
/// folder creatable and writable. A file that does not exist yet is created and removed
/// again. Every failure is bad input naming the path.
pub fn check_output_file(path: &Path, what: &str, inputs: &[&Path]) -> Result<()> {
    if path.is_dir() {
        return Err(bad(format!("{what} {} is a folder, not a file", path.display())));
    }
    for input in inputs {
        if same_file(path, input) {
            return Err(bad(format!(
                "{what} {} is the input {}: it would be overwritten",
                path.display(),
                input.display()
            )));
        }
    }
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| bad(format!("cannot create {} for {what}: {e}", dir.display())))?;
    // The probe is the write's own first step (a temporary beside the file, removed again):
    // it neither opens what stands at the name (a FIFO there would block) nor follows a link.
    match ipc_types::files::AtomicFile::create(path, "output") {
        Ok(_) => Ok(()),
        Err(ipc_types::files::FileError::NotRegular { kind, .. }) => {
            Err(bad(format!("{what} {} is {kind}, not a regular file", path.display())))
        }
        Err(ipc_types::files::FileError::Write { error, .. }) => {
            Err(bad(format!("cannot write {what} {}: {error}", path.display())))
        }
        Err(e) => Err(bad(format!("{what}: {e}"))),
    }
}

/// Are `a` and `b` the same existing file (same device and inode)?
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;
    use crate::output::BadInput;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cf-outdir-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_folder_in_use_is_refused_and_free_again_once_its_owner_is_gone() {
        let dir = scratch("inuse");
        let sut = OutDir::claim(Some(&dir), "run").unwrap();
        let e = OutDir::claim(Some(&dir), "run").unwrap_err();
        assert!(e.downcast_ref::<BadInput>().is_some(), "{e}");
        assert!(
            e.to_string().contains("in use") && e.to_string().contains(&format!("pid {}", std::process::id())),
            "{e}"
        );
        drop(sut);
        assert!(OutDir::claim(Some(&dir), "run").is_ok());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn default_folders_of_the_same_second_get_fresh_names() {
        let parent = scratch("fresh");
        let a = fresh_folder(&parent, "run-20260101-000000").unwrap();
        let b = fresh_folder(&parent, "run-20260101-000000").unwrap();
        assert_ne!(a, b);
        assert!(b.ends_with("run-20260101-000000-2"), "{}", b.display());
        let _ = std::fs::remove_dir_all(&parent);
    }

    #[test]
    fn a_file_or_an_unwritable_place_is_bad_input_naming_it() {
        let dir = scratch("file");
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("f");
        std::fs::write(&file, "x").unwrap();
        for p in [file.clone(), PathBuf::from("/proc"), PathBuf::from("/proc/nope"), file.join("under")] {
            let e = OutDir::claim(Some(&p), "run").unwrap_err();
            assert!(e.downcast_ref::<BadInput>().is_some(), "{}: {e}", p.display());
            assert!(e.to_string().contains(&p.display().to_string()), "{e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_output_file_is_checked_before_the_work() {
        let dir = scratch("outfile");
        std::fs::create_dir_all(&dir).unwrap();
        let input = dir.join("trace.cftrace");
        std::fs::write(&input, "x").unwrap();
        let page = dir.join("new").join("page.md");
        assert!(check_output_file(&page, "--markdown", &[]).is_ok());
        assert!(!page.exists(), "the probe left the file behind");
        for (p, needle) in
            [(input.clone(), "overwritten"), (dir.clone(), "folder"), (PathBuf::from("/proc/x.md"), "/proc/x.md")]
        {
            let e = check_output_file(&p, "--out", &[&input]).unwrap_err();
            assert!(e.downcast_ref::<BadInput>().is_some() && e.to_string().contains(needle), "{e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
