//! What leaves the program, in one place: the one JSON document or the human text on stdout
//! ([`OutputArgs`], `--json`), and how a command's end becomes an exit code (CONTRACT.md):
//! 0 success, 2 bad input (one line on stderr naming what was wrong), 1 internal failure
//! (`{:#}`: the error with its causes).
//!
//! A reader that closes stdout early (`coordfield map --gazetteer | head -3`) is not an
//! error: the failed write becomes [`StdoutClosed`], travels up to `main` like any error, and
//! ends the program quietly with 0. Nothing here calls `process::exit`.

use std::fmt::Display;
use std::io::{self, Write};
use std::process::ExitCode;

use anyhow::Result;
use serde::Serialize;

/// `--json`, the same for every command.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct OutputArgs {
    /// Print exactly one JSON document on stdout (progress and logs stay on stderr).
    #[arg(long)]
    pub json: bool,
}

impl OutputArgs {
    /// Print `doc` as one JSON line with `--json`, else what `human` writes.
    pub fn print<T: Serialize + ?Sized>(
        &self,
        doc: &T,
        human: impl FnOnce(&mut Out<io::StdoutLock<'static>>) -> Result<()>,
    ) -> Result<()> {
        let mut out = Out::stdout();
        if self.json { out.json(doc) } else { human(&mut out) }
    }
}

/// Bad input from the user (a flag, a file, an instruction): exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// A [`BadInput`] error saying `msg`.
pub fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

/// Stdout was closed by its reader: the output ends there, and the program with 0.
#[derive(Debug, thiserror::Error)]
#[error("stdout was closed by its reader")]
pub struct StdoutClosed;

/// Lines and JSON documents to a writer (stdout in the program, a buffer in tests); a closed
/// pipe comes back as [`StdoutClosed`].
#[derive(Debug)]
pub struct Out<W: Write> {
    w: W,
}

impl Out<io::StdoutLock<'static>> {
    /// The program's stdout, locked while this lives.
    pub fn stdout() -> Self {
        Self::new(io::stdout().lock())
    }
}

impl<W: Write> Out<W> {
    /// Output to `w`.
    pub fn new(w: W) -> Self {
        Self { w }
    }

    /// One line of text.
    pub fn line(&mut self, text: impl Display) -> Result<()> {
        let written = writeln!(self.w, "{text}").and_then(|()| self.w.flush());
        match written {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Err(StdoutClosed.into()),
            Err(e) => Err(anyhow::Error::new(e).context("cannot write to stdout")),
        }
    }

    /// An empty line.
    pub fn blank(&mut self) -> Result<()> {
        self.line("")
    }

    /// `doc` as one line of JSON.
    pub fn json<T: Serialize + ?Sized>(&mut self, doc: &T) -> Result<()> {
        let text = serde_json::to_string(doc)?;
        self.line(text)
    }

    /// The writer back (tests read what was written).
    pub fn into_inner(self) -> W {
        self.w
    }
}

/// How a command ended: its exit code and the line for stderr, if any.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ending {
    pub code: u8,
    pub message: Option<String>,
}

/// The [`Ending`] of a command's result: success and a closed stdout exit 0 without a
/// word; bad input exits 2 with one line (the error and its context, line breaks folded);
/// anything else exits 1 with the error and its causes.
pub fn ending(result: &Result<()>) -> Ending {
    match result {
        Ok(()) => Ending { code: 0, message: None },
        Err(e) if e.downcast_ref::<StdoutClosed>().is_some() => Ending { code: 0, message: None },
        Err(e) if e.downcast_ref::<BadInput>().is_some() => {
            Ending { code: 2, message: Some(format!("coordfield: {}", one_line(&format!("{e:#}")))) }
        }
        Err(e) => Ending { code: 1, message: Some(format!("coordfield: {e:#}")) },
    }
}

/// Print the [`Ending`] of `result` on stderr and return its exit code (`main` returns it).
pub fn exit(result: Result<()>) -> ExitCode {
    let end = ending(&result);
    if let Some(m) = &end.message {
        let _ = writeln!(io::stderr(), "{m}");
    }
    ExitCode::from(end.code)
}

/// A command line clap rejected (exit 2) or answered itself (`--help`, `--version`: exit 0).
pub fn exit_clap(e: &clap::Error) -> ExitCode {
    let _ = e.print();
    ExitCode::from(if e.use_stderr() { 2 } else { 0 })
}

/// `text` on one line: lines trimmed, lines without a letter or digit (the gutters and
/// carets of a quoted snippet) dropped, the rest joined with `; `.
fn one_line(text: &str) -> String {
    text.lines().map(str::trim).filter(|l| l.chars().any(char::is_alphanumeric)).collect::<Vec<_>>().join("; ")
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    /// A pipe whose reader has gone.
    struct ClosedPipe;

    impl Write for ClosedPipe {
        fn write(&mut self, _: &[u8]) -> io::Result<usize> {
            Err(io::ErrorKind::BrokenPipe.into())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    /// A disk that is full.
    struct FullDisk;

    impl Write for FullDisk {
        fn write(&mut self, _: &[u8]) -> io::Result<usize> {
            Err(io::Error::other("no space left on device"))
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_closed_stdout_ends_the_program_quietly_with_zero() {
        let mut sut = Out::new(ClosedPipe);
        let result = sut.line("a place");
        assert!(result.as_ref().unwrap_err().downcast_ref::<StdoutClosed>().is_some());
        assert_eq!(ending(&result), Ending { code: 0, message: None });
        // Also when a caller added context on its way up.
        let wrapped = sut.json(&[1, 2]).map_err(|e| e.context("printing the gazetteer"));
        assert_eq!(ending(&wrapped), Ending { code: 0, message: None });
    }

    #[test]
    fn another_write_failure_on_stdout_is_an_internal_error() {
        let result = Out::new(FullDisk).line("x");
        let end = ending(&result);
        assert_eq!(end.code, 1);
        assert!(end.message.unwrap().contains("no space left on device"));
    }

    #[test]
    fn bad_input_exits_two_with_one_line_that_keeps_its_context() {
        let e =
            bad("TOML parse error at line 9, column 17\n  |\n9 | comm_radius_m = \"x\"\n  |      ^^^\ninvalid type")
                .context("scenario bad.toml");
        let end = ending(&Err(e));
        assert_eq!(end.code, 2);
        let m = end.message.unwrap();
        assert_eq!(
            m,
            "coordfield: scenario bad.toml: TOML parse error at line 9, column 17; 9 | comm_radius_m = \"x\"; invalid type"
        );
    }

    #[test]
    fn an_internal_error_exits_one_with_its_causes() {
        let e = anyhow::anyhow!("the world process died").context("episode");
        assert_eq!(
            ending(&Err(e)),
            Ending { code: 1, message: Some("coordfield: episode: the world process died".into()) }
        );
        assert_eq!(ending(&Ok(())), Ending { code: 0, message: None });
    }

    #[test]
    fn a_document_is_one_line_of_json_and_text_lines_end_with_a_newline() {
        let mut sut = Out::new(Vec::new());
        sut.json(&serde_json::json!({ "tasks": [1, 2] })).unwrap();
        sut.line(format_args!("{} task(s)", 2)).unwrap();
        sut.blank().unwrap();
        assert_eq!(String::from_utf8(sut.into_inner()).unwrap(), "{\"tasks\":[1,2]}\n2 task(s)\n\n");
    }
}
