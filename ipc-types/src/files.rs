//! Files are the other channel between the processes of a run (the resolved scenario every
//! process reads, the world's result and trace, the agents' statistics) and between a user and
//! the program (a scenario, a dataset, a trace to replay). This module is the one way to open
//! an input and the one way to write an output.
//!
//! * Every read goes through [`read_capped`] or [`CappedFile`]: the file is opened without
//!   blocking (`O_NONBLOCK`, so a FIFO with no writer cannot hang the open), the opened
//!   descriptor is `fstat`ed (no window between the check and the use) and anything but a
//!   regular file is refused by what it is (`scenario /tmp/x is a FIFO, not a regular file`);
//!   then the read stops at a limit instead of growing without bound.
//! * Every write goes through [`write_atomic`] or, for a file written as it goes (a trace, a
//!   log of setpoints), [`AtomicFile`]: the bytes go to a fresh temporary name in the same
//!   folder, created with `O_EXCL` (it never follows a link), and are renamed into place only
//!   once whole. `rename(2)` replaces whatever stands at the name (a planted symbolic link, a
//!   FIFO) instead of following or opening it, and a disk that fills mid-write leaves no file
//!   that looks complete.
//! * A log a child process writes as it runs is opened by [`open_log`]: never through a link,
//!   never a FIFO or a device.
//!
//! Each error names what the file is for (`scenario`, `trace`), where it is and why it failed.

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Why a file could not be read or written; `what` is what the file is (`scenario`, `trace`).
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// Opening or reading failed (no such file, no permission).
    #[error("cannot read {what} {}: {error}", .path.display())]
    Io { what: &'static str, path: PathBuf, error: std::io::Error },
    /// The file holds more than the caller's limit.
    #[error("{what} {} is larger than the limit of {}", .path.display(), size_text(*.limit))]
    TooLarge { what: &'static str, path: PathBuf, limit: u64 },
    /// The file should be text but is not UTF-8.
    #[error("{what} {} is not UTF-8 text (at byte {at})", .path.display())]
    NotText { what: &'static str, path: PathBuf, at: usize },
    /// The path names something that is not a regular file (`kind`: "a FIFO", "a folder").
    #[error("{what} {} is {kind}, not a regular file", .path.display())]
    NotRegular { what: &'static str, path: PathBuf, kind: &'static str },
    /// Creating, writing or renaming an output failed (a full disk, no permission).
    #[error("cannot write {what} {}: {error}", .path.display())]
    Write { what: &'static str, path: PathBuf, error: std::io::Error },
}

/// `bytes` for a message: `1 MiB`, `64 MiB`, `2 GiB`, `512 bytes`.
pub fn size_text(bytes: u64) -> String {
    match bytes {
        b if b >= 1 << 30 && b % (1 << 30) == 0 => format!("{} GiB", b >> 30),
        b if b >= 1 << 20 && b % (1 << 20) == 0 => format!("{} MiB", b >> 20),
        b if b >= 1 << 10 && b % (1 << 10) == 0 => format!("{} KiB", b >> 10),
        b => format!("{b} bytes"),
    }
}

/// What a file of type `t` is, for a message: "a FIFO", "a folder", "a character device".
pub fn kind_of(t: std::fs::FileType) -> &'static str {
    type Is = fn(&std::fs::FileType) -> bool;
    let kinds: [(Is, &'static str); 7] = [
        (std::fs::FileType::is_file, "a regular file"),
        (std::fs::FileType::is_dir, "a folder"),
        (FileTypeExt::is_fifo, "a FIFO"),
        (FileTypeExt::is_char_device, "a character device"),
        (FileTypeExt::is_block_device, "a block device"),
        (FileTypeExt::is_socket, "a socket"),
        (std::fs::FileType::is_symlink, "a symbolic link"),
    ];
    kinds.iter().find(|(is, _)| is(&t)).map_or("of an unknown type", |&(_, kind)| kind)
}

/// `file` (opened from `path`) if it is a regular file, told apart by `fstat` of the
/// descriptor itself; its `O_NONBLOCK` (needed only for the open) cleared again.
fn regular(file: File, path: &Path, what: &'static str) -> Result<File, FileError> {
    let meta = file.metadata().map_err(|error| FileError::Io { what, path: path.to_path_buf(), error })?;
    if !meta.file_type().is_file() {
        return Err(FileError::NotRegular { what, path: path.to_path_buf(), kind: kind_of(meta.file_type()) });
    }
    let fd = file.as_raw_fd();
    // SAFETY: fcntl on a descriptor we own; F_GETFL and F_SETFL take and give plain ints.
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        if flags >= 0 {
            libc::fcntl(fd, libc::F_SETFL, flags & !libc::O_NONBLOCK);
        }
    }
    Ok(file)
}

/// The error of an `open` of `path` that failed with `error`: what the path names when that
/// is not a regular file (a socket cannot be opened at all, a FIFO with no reader not for
/// writing), the plain error otherwise. An output is never opened through a link, so for a
/// `write` the link itself is what the path names.
fn open_failed(path: &Path, what: &'static str, error: std::io::Error, write: bool) -> FileError {
    let named = if write { std::fs::symlink_metadata(path) } else { std::fs::metadata(path) };
    match named.map(|m| m.file_type()) {
        Ok(t) if !t.is_file() => FileError::NotRegular { what, path: path.to_path_buf(), kind: kind_of(t) },
        _ if write => FileError::Write { what, path: path.to_path_buf(), error },
        _ => FileError::Io { what, path: path.to_path_buf(), error },
    }
}

/// Open `path` (read as `what`) for reading: the one way to open an input file. A FIFO, a
/// folder, a device or a socket is [`FileError::NotRegular`], found without blocking.
pub fn open_input(path: &Path, what: &'static str) -> Result<File, FileError> {
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|error| open_failed(path, what, error, false))?;
    regular(file, path, what)
}

/// A file being read under a limit: first a head (a format's magic bytes, checked before the
/// body is read at all), then the rest.
#[derive(Debug)]
pub struct CappedFile {
    file: File,
    what: &'static str,
    path: PathBuf,
    limit: u64,
    read: u64,
}

impl CappedFile {
    /// Open `path`, read as `what`, to read at most `limit` bytes from it ([`open_input`]).
    pub fn open(path: &Path, what: &'static str, limit: u64) -> Result<Self, FileError> {
        let file = open_input(path, what)?;
        Ok(Self { file, what, path: path.to_path_buf(), limit, read: 0 })
    }

    /// Up to `n` bytes from where the reading stands (fewer only at the end of the file).
    pub fn head(&mut self, n: usize) -> Result<Vec<u8>, FileError> {
        let mut buf = Vec::with_capacity(n);
        self.take_into(&mut buf, n as u64)?;
        Ok(buf)
    }

    /// Everything that is left, appended to `buf`; [`FileError::TooLarge`] as soon as the
    /// file proves longer than the limit.
    pub fn rest(mut self, buf: &mut Vec<u8>) -> Result<(), FileError> {
        let left = self.limit.saturating_sub(self.read);
        self.take_into(buf, left + 1)?;
        if self.read > self.limit {
            return Err(FileError::TooLarge { what: self.what, path: self.path, limit: self.limit });
        }
        Ok(())
    }

    fn take_into(&mut self, buf: &mut Vec<u8>, n: u64) -> Result<(), FileError> {
        let got = (&mut self.file).take(n).read_to_end(buf).map_err(|error| FileError::Io {
            what: self.what,
            path: self.path.clone(),
            error,
        })?;
        self.read += got as u64;
        Ok(())
    }
}

/// The bytes of `path` (read as `what`), at most `limit` of them ([`FileError::TooLarge`]
/// beyond).
pub fn read_capped(path: &Path, what: &'static str, limit: u64) -> Result<Vec<u8>, FileError> {
    let mut buf = Vec::new();
    CappedFile::open(path, what, limit)?.rest(&mut buf)?;
    Ok(buf)
}

/// The text of `path` (read as `what`), at most `limit` bytes of UTF-8.
pub fn read_text_capped(path: &Path, what: &'static str, limit: u64) -> Result<String, FileError> {
    let bytes = read_capped(path, what, limit)?;
    String::from_utf8(bytes).map_err(|e| FileError::NotText {
        what,
        path: path.to_path_buf(),
        at: e.utf8_error().valid_up_to(),
    })
}

/// Distinguishes the temporary names one process makes at the same time.
static TMP_SERIAL: AtomicU64 = AtomicU64::new(0);

/// Most temporary names tried (each taken already) before an output is given up.
const TMP_TRIES: u32 = 64;

/// An output file being written under a temporary name beside it (`.<name>.<pid>.<n>.tmp`,
/// created with `O_EXCL`, so never through a link), renamed into place by
/// [`AtomicFile::commit`] once whole. A symbolic link, a FIFO or a socket that stands at the
/// name is replaced; a folder or a device there is refused ([`FileError::NotRegular`]). Dropped without a commit, it removes the temporary:
/// a write that failed halfway leaves nothing under the real name.
#[derive(Debug)]
pub struct AtomicFile {
    file: Option<File>,
    tmp: PathBuf,
    path: PathBuf,
    what: &'static str,
}

impl AtomicFile {
    /// Start writing `path` (written as `what`, for messages).
    pub fn create(path: &Path, what: &'static str) -> Result<Self, FileError> {
        let err = |error| FileError::Write { what, path: path.to_path_buf(), error };
        let Some(name) = path.file_name() else {
            return Err(err(std::io::Error::new(std::io::ErrorKind::InvalidInput, "the path names no file")));
        };
        // A link, a FIFO or a socket at the name is replaced by the rename; a folder or a
        // device (`--out /dev/null`) is refused, never replaced.
        if let Ok(t) = std::fs::symlink_metadata(path).map(|m| m.file_type())
            && (t.is_dir() || t.is_block_device() || t.is_char_device())
        {
            return Err(FileError::NotRegular { what, path: path.to_path_buf(), kind: kind_of(t) });
        }
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        for _ in 0..TMP_TRIES {
            let mut tmp_name = std::ffi::OsString::from(".");
            tmp_name.push(name);
            tmp_name.push(format!(".{}.{}.tmp", std::process::id(), TMP_SERIAL.fetch_add(1, Ordering::Relaxed)));
            let tmp = dir.join(tmp_name);
            let opened =
                std::fs::OpenOptions::new().write(true).create_new(true).custom_flags(libc::O_NOFOLLOW).open(&tmp);
            match opened {
                Ok(file) => return Ok(Self { file: Some(file), tmp, path: path.to_path_buf(), what }),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(err(e)),
            }
        }
        Err(err(std::io::Error::new(std::io::ErrorKind::AlreadyExists, "no free temporary name beside it")))
    }

    /// The real name the file gets on [`AtomicFile::commit`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Put the file, now whole, in place of whatever stands at its name (a link or a FIFO
    /// there is replaced, not followed).
    pub fn commit(mut self) -> Result<(), FileError> {
        let err = |error| FileError::Write { what: self.what, path: self.path.clone(), error };
        // Closed before the rename (a write error shows at write(2) already: the filesystems
        // of Linux reserve the blocks of a write when it is made).
        drop(self.file.take());
        if let Err(error) = std::fs::rename(&self.tmp, &self.path) {
            return Err(match std::fs::symlink_metadata(&self.path).map(|m| m.file_type()) {
                Ok(t) if t.is_dir() => {
                    FileError::NotRegular { what: self.what, path: self.path.clone(), kind: kind_of(t) }
                }
                _ => err(error),
            });
        }
        self.tmp = PathBuf::new();
        Ok(())
    }

    fn file(&mut self) -> std::io::Result<&mut File> {
        self.file.as_mut().ok_or_else(|| std::io::Error::other("the file is committed"))
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file()?.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file()?.flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if !self.tmp.as_os_str().is_empty() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Is `name` the temporary name of an [`AtomicFile`] (`.<name>.<pid>.<n>.tmp`)?
pub fn is_temporary(name: &std::ffi::OsStr) -> bool {
    let name = name.to_string_lossy();
    let Some(inner) = name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) else { return false };
    let mut parts = inner.rsplitn(3, '.');
    let numeric = |p: Option<&str>| p.is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()));
    numeric(parts.next()) && numeric(parts.next()) && parts.next().is_some_and(|p| !p.is_empty())
}

/// Remove from `dir` the temporaries of [`AtomicFile`]s whose writer died before it could
/// commit or remove them (a process killed with SIGKILL); only for a folder no live writer
/// uses (an output folder its command has just locked). Returns how many were removed.
pub fn remove_stale_temporaries(dir: &Path) -> usize {
    let stale = std::fs::read_dir(dir).into_iter().flatten().flatten().filter(|e| is_temporary(&e.file_name()));
    stale.filter(|e| e.file_type().is_ok_and(|t| t.is_file()) && std::fs::remove_file(e.path()).is_ok()).count()
}

/// Write `bytes` as the file `path` (written as `what`): the one way to write an output
/// whole ([`AtomicFile`]).
pub fn write_atomic(path: &Path, what: &'static str, bytes: &[u8]) -> Result<(), FileError> {
    let mut file = AtomicFile::create(path, what)?;
    file.write_all(bytes).map_err(|error| FileError::Write { what, path: path.to_path_buf(), error })?;
    file.commit()
}

/// Open the log `path` (written as `what`) that a child process writes as it runs: created
/// afresh (what stood at the name removed first), or with `append` added to, but never
/// through a symbolic link and never a FIFO, a folder or a device.
pub fn open_log(path: &Path, what: &'static str, append: bool) -> Result<File, FileError> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK);
    if append {
        options.append(true).create(true);
    } else {
        if std::fs::symlink_metadata(path).is_ok_and(|m| !m.is_dir()) {
            let _ = std::fs::remove_file(path);
        }
        options.create_new(true);
    }
    let file = options.open(path).map_err(|error| open_failed(path, what, error, true))?;
    regular(file, path, what)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::ffi::OsStrExt;
    use std::time::Duration;

    /// A fresh, empty scratch folder for test `name`.
    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cf-files-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch folder");
        d
    }

    fn mkfifo(path: &Path) {
        let c = std::ffi::CString::new(path.as_os_str().as_bytes()).expect("a path without NUL");
        // SAFETY: mkfifo reads a NUL-terminated path we own.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo {}", path.display());
    }

    /// A fresh scratch folder for test `name` with a FIFO `file` in it.
    fn with_fifo(name: &str, file: &str) -> (PathBuf, PathBuf) {
        let dir = scratch(name);
        let path = dir.join(file);
        mkfifo(&path);
        (dir, path)
    }

    /// A file `outside.txt` in `dir` holding "precious", and a link to it at `dir/link`.
    fn planted_link(dir: &Path, link: &str) -> (PathBuf, PathBuf) {
        let outside = dir.join("outside.txt");
        std::fs::write(&outside, "precious").expect("write");
        let link = dir.join(link);
        std::os::unix::fs::symlink(&outside, &link).expect("symlink");
        (outside, link)
    }

    /// `f()` on another thread; a panic naming `what` when it takes longer than 5 s.
    fn within_seconds<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(f());
        });
        rx.recv_timeout(Duration::from_secs(5)).unwrap_or_else(|_| panic!("{what} blocked"))
    }

    #[test]
    fn a_file_larger_than_the_limit_stops_at_the_limit_with_an_error_naming_it() {
        let dir = scratch("large");
        let path = dir.join("sparse.toml");
        File::create(&path).and_then(|f| f.set_len(3 << 20)).expect("a sparse file");
        let sut = read_capped(&path, "scenario", 1 << 20).map(drop).err().map(|e| e.to_string());
        assert_eq!(sut, Some(format!("scenario {} is larger than the limit of 1 MiB", path.display())));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_endless_device_is_refused_as_a_character_device() {
        let sut = read_capped(Path::new("/dev/zero"), "scenario", 1 << 20).map(drop).err().map(|e| e.to_string());
        assert_eq!(sut.as_deref(), Some("scenario /dev/zero is a character device, not a regular file"));
    }

    #[test]
    fn a_fifo_with_no_writer_is_refused_without_blocking() {
        let (dir, path) = with_fifo("fifo-in", "scenario.toml");
        let p = path.clone();
        let sut = within_seconds("reading a FIFO", move || read_text_capped(&p, "scenario", 1 << 20).map(drop));
        let msg = sut.err().map(|e| e.to_string());
        assert_eq!(msg, Some(format!("scenario {} is a FIFO, not a regular file", path.display())));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_folder_is_refused_by_what_it_is() {
        let dir = scratch("folder-in");
        let sut = CappedFile::open(&dir, "trace", 10).map(drop).err().map(|e| e.to_string());
        assert_eq!(sut, Some(format!("trace {} is a folder, not a regular file", dir.display())));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_file_within_the_limit_is_read_whole_and_its_head_first() {
        let dir = scratch("within");
        let path = dir.join("t");
        std::fs::write(&path, b"CFTRACE\nrest").expect("write");
        let mut sut = CappedFile::open(&path, "trace", 12).expect("open");
        assert_eq!(sut.head(8).expect("head"), b"CFTRACE\n");
        let mut rest = Vec::new();
        sut.rest(&mut rest).expect("rest");
        assert_eq!(rest, b"rest");
        assert!(matches!(read_capped(&path, "trace", 11), Err(FileError::TooLarge { .. })));
        std::fs::write(&path, [0xff, 0xfe]).expect("write");
        assert!(matches!(read_text_capped(&path, "scenario", 10), Err(FileError::NotText { at: 0, .. })));
        let _ = std::fs::remove_file(&path);
        let missing = read_capped(&path, "scenario", 10).map(drop).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(missing.starts_with(&format!("cannot read scenario {}: ", path.display())), "{missing}");
        assert_eq!(size_text(2 << 30), "2 GiB");
        assert_eq!(size_text(1000), "1000 bytes");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_symlink_planted_at_an_output_is_replaced_and_its_target_left_untouched() {
        let dir = scratch("link-out");
        let (outside, path) = planted_link(&dir, "summary.json");
        write_atomic(&path, "summary", b"{}").expect("write_atomic");
        assert_eq!(std::fs::read_to_string(&outside).expect("outside"), "precious");
        assert!(std::fs::symlink_metadata(&path).expect("summary").file_type().is_file());
        assert_eq!(std::fs::read_to_string(&path).expect("summary"), "{}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_fifo_planted_at_an_output_is_replaced_without_blocking_and_a_device_is_never_replaced() {
        let (dir, path) = with_fifo("fifo-out", "trace.cftrace");
        let p = path.clone();
        within_seconds("writing over a FIFO", move || write_atomic(&p, "trace", b"CFTRACE")).expect("write_atomic");
        assert_eq!(std::fs::read(&path).expect("trace"), b"CFTRACE");
        let sut = write_atomic(Path::new("/dev/null"), "page", b"x").map(drop).err().map(|e| e.to_string());
        assert_eq!(sut.as_deref(), Some("page /dev/null is a character device, not a regular file"));
        assert!(std::fs::metadata("/dev/null").is_ok_and(|m| m.file_type().is_char_device()));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_writer_dropped_without_commit_leaves_nothing() {
        let dir = scratch("drop-out");
        let path = dir.join("trace.cftrace");
        let mut sut = AtomicFile::create(&path, "trace").expect("create");
        sut.write_all(b"half a trace").expect("write");
        drop(sut);
        let left: Vec<_> = std::fs::read_dir(&dir).expect("list").flatten().map(|e| e.file_name()).collect();
        assert!(left.is_empty(), "{left:?}");
        let mut sut = AtomicFile::create(&path, "trace").expect("create");
        sut.write_all(b"whole").expect("write");
        assert!(!path.exists(), "the real name appeared before the commit");
        sut.commit().expect("commit");
        assert_eq!(std::fs::read(&path).expect("trace"), b"whole");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_temporaries_a_killed_writer_left_are_swept_and_nothing_else() {
        let dir = scratch("stale");
        for name in [".trace.cftrace.4242.7.tmp", ".summary.json.1.0.tmp", "trace.cftrace", ".x.1.tmp", ".a.b.tmp"] {
            std::fs::write(dir.join(name), "x").expect("write");
        }
        let sut = remove_stale_temporaries(&dir);
        assert_eq!(sut, 2);
        let mut left: Vec<_> = std::fs::read_dir(&dir).expect("list").flatten().map(|e| e.file_name()).collect();
        left.sort();
        assert_eq!(left, [".a.b.tmp", ".x.1.tmp", "trace.cftrace"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_log_is_never_opened_through_a_link_or_as_a_fifo() {
        let dir = scratch("log");
        let (outside, link) = planted_link(&dir, "agent-0.log");
        let sut = open_log(&link, "log", true).map(drop).err().map(|e| e.to_string());
        assert_eq!(sut, Some(format!("log {} is a symbolic link, not a regular file", link.display())));
        open_log(&link, "log", false).expect("a fresh log in place of the link");
        assert_eq!(std::fs::read_to_string(&outside).expect("outside"), "precious");
        let fifo = dir.join("world.log");
        mkfifo(&fifo);
        let f = fifo.clone();
        let sut = within_seconds("opening a FIFO log", move || open_log(&f, "log", true).map(drop));
        assert!(matches!(sut, Err(FileError::NotRegular { kind: "a FIFO", .. })), "{sut:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
