//! Files are the other channel between the processes of a run (the resolved scenario every
//! process reads, the world's result and trace, the agents' statistics) and between a user and
//! the program (a scenario, a dataset, a trace to replay). Every such read goes through
//! [`read_capped`] or [`CappedFile`], which stop at a limit instead of growing without bound:
//! `/dev/zero` as a scenario is a "larger than the limit of 1 MiB" error, not 9 GB of memory.
//! Each error names what the file is for (`scenario`, `trace`), where it is and why it failed.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Why a file could not be read; `what` is what the file was read as (`scenario`, `trace`).
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// Opening or reading failed (no such file, a folder, no permission).
    #[error("cannot read {what} {}: {error}", .path.display())]
    Io { what: &'static str, path: PathBuf, error: std::io::Error },
    /// The file holds more than the caller's limit.
    #[error("{what} {} is larger than the limit of {}", .path.display(), size_text(*.limit))]
    TooLarge { what: &'static str, path: PathBuf, limit: u64 },
    /// The file should be text but is not UTF-8.
    #[error("{what} {} is not UTF-8 text (at byte {at})", .path.display())]
    NotText { what: &'static str, path: PathBuf, at: usize },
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
    /// Open `path`, read as `what`, to read at most `limit` bytes from it.
    pub fn open(path: &Path, what: &'static str, limit: u64) -> Result<Self, FileError> {
        let file = File::open(path).map_err(|error| FileError::Io { what, path: path.to_path_buf(), error })?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_endless_file_stops_at_the_limit_with_an_error_naming_it() {
        let sut = read_capped(Path::new("/dev/zero"), "scenario", 1 << 20);
        match sut {
            Err(FileError::TooLarge { limit, .. }) => assert_eq!(limit, 1 << 20),
            other => panic!("{other:?}"),
        }
        let msg = read_capped(Path::new("/dev/zero"), "scenario", 1 << 20).map(drop).err().map(|e| e.to_string());
        assert_eq!(msg.as_deref(), Some("scenario /dev/zero is larger than the limit of 1 MiB"));
    }

    #[test]
    fn a_file_within_the_limit_is_read_whole_and_its_head_first() {
        let path = std::env::temp_dir().join(format!("cf-files-{}", std::process::id()));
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
    }
}
