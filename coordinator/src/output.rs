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

/// How a command ended: its exit code and what goes to stderr, if anything.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ending {
    pub code: u8,
    pub message: Option<String>,
}

/// Longest first line of an error, in characters: longer ones (an echoed 1 MB instruction)
/// are cut with an ellipsis, and `-v` prints the whole text after the line.
pub const MAX_LINE_CHARS: usize = 300;

/// The [`Ending`] of a command's result (CONTRACT.md): success and a closed stdout exit 0
/// without a word; an interrupt exits 130 ([`crate::interrupt`]); bad input exits 2 and
/// anything else 1, both with [`error_text`].
pub fn ending(result: &Result<()>, verbose: bool) -> Ending {
    let Err(e) = result else { return Ending { code: 0, message: None } };
    if e.downcast_ref::<StdoutClosed>().is_some() {
        return Ending { code: 0, message: None };
    }
    let code = if e.chain().any(|c| c.is::<crate::interrupt::Interrupted>()) {
        crate::interrupt::EXIT_CODE
    } else if e.chain().any(|c| c.is::<BadInput>()) {
        2
    } else {
        1
    };
    Ending { code, message: Some(error_text(e, verbose)) }
}

/// The one error formatter: `coordfield: ` and one self-sufficient line (every context
/// and cause, outermost first, each by its first line, joined with `: `), control
/// characters escaped and cut at [`MAX_LINE_CHARS`]. What was left out (later lines such as
/// a child's log tail, the uncut text) follows only with `verbose` (`-v`); without it a
/// note says that there is more.
pub fn error_text(e: &anyhow::Error, verbose: bool) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut details: Vec<String> = Vec::new();
    for cause in e.chain() {
        let text = cause.to_string();
        let mut lines = text.lines();
        let first = lines.next().unwrap_or_default().trim().to_owned();
        details.extend(lines.map(str::to_owned).filter(|l| !l.trim().is_empty()));
        // A cause whose message its wrapper already quotes adds nothing.
        if !first.is_empty() && !parts.last().is_some_and(|p| p.contains(&first)) {
            parts.push(first);
        }
    }
    let whole = escape_controls(&parts.join(": "));
    let line = cut(&shorten_words(&whole, MAX_WORD_CHARS), MAX_LINE_CHARS);
    if line.len() < whole.len() {
        details.insert(0, whole);
    }
    with_details(format!("coordfield: {line}"), &details, verbose)
}

/// Longest word of an error line (a path, a number, an echoed token) shown whole.
pub const MAX_WORD_CHARS: usize = 80;

/// Every word of `text` longer than `max` characters shortened to its start, `…` and its
/// end: a 4000-character path no longer pushes the reason out of the line.
fn shorten_words(text: &str, max: usize) -> String {
    let words: Vec<String> = text
        .split(' ')
        .map(|w| {
            let n = w.chars().count();
            if n <= max {
                return w.to_owned();
            }
            let head: String = w.chars().take(max / 2).collect();
            let tail: String = w.chars().skip(n - max / 4).collect();
            format!("{head}…{tail}")
        })
        .collect();
    words.join(" ")
}

/// `line`, then `details` one per line with `verbose`, or a note that there are some.
fn with_details(line: String, details: &[String], verbose: bool) -> String {
    match (details.is_empty(), verbose) {
        (true, _) => line,
        (false, false) => format!("{line} (more with -v)"),
        (false, true) => {
            let body: Vec<String> = details.iter().map(|d| format!("  {}", escape_controls(d))).collect();
            format!("{line}\n{}", body.join("\n"))
        }
    }
}

/// `text` cut to at most `max` characters, with `…` where it was cut.
pub fn cut(text: &str, max: usize) -> String {
    match text.char_indices().nth(max) {
        None => text.to_owned(),
        Some((at, _)) => format!("{}…", &text[..at]),
    }
}

/// `text` quoted for an error message: at most 60 characters of it (control characters
/// escaped), with its length when it was cut.
pub fn quote(text: &str) -> String {
    const MAX: usize = 60;
    let n = text.chars().count();
    let shown = escape_controls(&cut(text, MAX));
    if n > MAX { format!("\"{shown}\" ({} bytes)", text.len()) } else { format!("\"{shown}\"") }
}

/// Control characters (a terminal escape sequence in an echoed instruction, a carriage
/// return, a newline) as `\u{..}` escapes, so an echo cannot rewrite the user's terminal.
pub fn escape_controls(text: &str) -> String {
    if !text.chars().any(char::is_control) {
        return text.to_owned();
    }
    text.chars().map(|c| if c.is_control() { c.escape_unicode().to_string() } else { c.to_string() }).collect()
}

/// Print the [`Ending`] of `result` on stderr and return its exit code (`main` returns it).
pub fn exit(result: Result<()>, verbose: bool) -> ExitCode {
    let end = ending(&result, verbose);
    if let Some(m) = &end.message {
        note(m);
    }
    ExitCode::from(end.code)
}

/// A command line clap rejected (exit 2, one line as [`error_text`] makes it: the error,
/// clap's tip or possible values, the usage; the whole of clap's text with `verbose`) or answered itself
/// (`--help`, `--version`: exit 0, clap's text on stdout).
pub fn exit_clap(e: &clap::Error, verbose: bool) -> ExitCode {
    if !e.use_stderr() {
        let _ = e.print();
        return ExitCode::from(0);
    }
    note(clap_text(e, verbose));
    ExitCode::from(2)
}

/// The one line of a clap error (see [`exit_clap`]).
fn clap_text(e: &clap::Error, verbose: bool) -> String {
    let full = e.render().to_string();
    let lines: Vec<&str> = full.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    let first = if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
        "a subcommand (or an argument of it) is missing"
    } else {
        lines.first().map(|l| l.strip_prefix("error: ").unwrap_or(l)).unwrap_or("bad command line")
    };
    let mut line = first.to_owned();
    for tip in lines.iter().filter(|l| l.starts_with("tip:") || l.starts_with("[possible values:")) {
        line.push_str("; ");
        line.push_str(tip.trim_start_matches('[').trim_end_matches(']'));
    }
    if let Some(usage) = lines.iter().find_map(|l| l.strip_prefix("Usage: ")) {
        line.push_str(&format!(" (usage: {usage}; more with --help)"));
    }
    let whole = escape_controls(&line);
    let shown = cut(&shorten_words(&whole, MAX_WORD_CHARS), MAX_LINE_CHARS);
    // clap's own text is the detail: with -v it follows whole.
    let details: Vec<String> =
        if verbose || shown.len() < whole.len() { full.lines().map(str::to_owned).collect() } else { Vec::new() };
    with_details(format!("coordfield: {shown}"), &details, verbose)
}

/// One message on stderr; a stderr that cannot be written (a closed pipe) is no reason to
/// fail or to panic, as `eprintln!` would.
pub fn note(text: impl Display) {
    let _ = writeln!(io::stderr(), "{text}");
}

/// `-v` or `--verbose` among the arguments before a `--` (read before clap, so that clap's
/// own errors can be shown whole too).
pub fn verbose_requested(args: impl IntoIterator<Item = std::ffi::OsString>) -> bool {
    args.into_iter().skip(1).take_while(|a| a != "--").any(|a| a == "-v" || a == "--verbose")
}

/// The command line as it was typed (program name `coordfield`), quoted where needed: what a
/// page or a record prints as the command that regenerates it.
pub fn command_line() -> String {
    let quote = |a: String| {
        if !a.is_empty() && a.chars().all(|c| c.is_ascii_alphanumeric() || "-_./,=:".contains(c)) {
            a
        } else {
            format!("'{}'", a.replace('\'', r"'\''"))
        }
    };
    std::iter::once("coordfield".to_owned())
        .chain(std::env::args_os().skip(1).map(|a| quote(a.to_string_lossy().into_owned())))
        .collect::<Vec<_>>()
        .join(" ")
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
        assert_eq!(ending(&result, false), Ending { code: 0, message: None });
        // Also when a caller added context on its way up.
        let wrapped = sut.json(&[1, 2]).map_err(|e| e.context("printing the gazetteer"));
        assert_eq!(ending(&wrapped, false), Ending { code: 0, message: None });
    }

    #[test]
    fn another_write_failure_on_stdout_is_an_internal_error() {
        let result = Out::new(FullDisk).line("x");
        let end = ending(&result, false);
        assert_eq!(end.code, 1);
        assert!(end.message.unwrap().contains("no space left on device"));
    }

    #[test]
    fn bad_input_exits_two_with_one_line_and_the_rest_only_with_verbose() {
        let e = || {
            bad("line 9, column 17: invalid type: string \"x\", expected f64\n  |\n9 | comm_radius_m = \"x\"")
                .context("scenario bad.toml")
        };
        let end = ending(&Err(e()), false);
        assert_eq!(end.code, 2);
        assert_eq!(
            end.message.unwrap(),
            "coordfield: scenario bad.toml: line 9, column 17: invalid type: string \"x\", expected f64 (more with -v)"
        );
        let verbose = ending(&Err(e()), true).message.unwrap();
        assert_eq!(verbose.lines().count(), 3, "{verbose}");
        assert!(verbose.lines().nth(2).unwrap().contains("comm_radius_m"), "{verbose}");
    }

    #[test]
    fn an_internal_error_exits_one_with_its_causes_on_one_line() {
        let e = anyhow::anyhow!("the world process died").context("episode");
        assert_eq!(
            ending(&Err(e), false),
            Ending { code: 1, message: Some("coordfield: episode: the world process died".into()) }
        );
        assert_eq!(ending(&Ok(()), false), Ending { code: 0, message: None });
    }

    #[test]
    fn an_interrupt_exits_130_whatever_context_it_carries() {
        let e = anyhow::Error::new(crate::interrupt::Interrupted).context("bench round 3");
        let end = ending(&Err(e), false);
        assert_eq!(end.code, 130);
        assert!(end.message.unwrap().starts_with("coordfield: bench round 3: interrupted"));
    }

    #[test]
    fn a_huge_echo_is_cut_and_control_characters_are_escaped() {
        let text = format!("\u{1b}[2J{}", "x".repeat(1_000_000));
        let e = bad(format!("no task in the instruction {text:?}"));
        let line = ending(&Err(e), false).message.unwrap();
        assert_eq!(line.lines().count(), 1);
        assert!(line.chars().count() < MAX_LINE_CHARS + 40, "{} characters", line.len());
        assert!(!line.contains('\u{1b}'), "a raw escape reached the terminal");
        assert_eq!(quote("short"), "\"short\"");
        assert!(quote(&"y".repeat(500)).ends_with("…\" (500 bytes)"), "{}", quote(&"y".repeat(500)));
        assert_eq!(escape_controls("a\rb"), "a\\u{d}b");
        let path = format!("/{}", "d/".repeat(2000));
        let line = ending(&Err(bad(format!("cannot create output folder {path}: File name too long"))), false);
        assert!(line.message.unwrap().ends_with(": File name too long (more with -v)"), "the reason was cut off");
    }

    #[test]
    fn a_clap_error_is_one_line_with_its_tip_and_usage() {
        use clap::Parser as _;
        let e = crate::cli::Cli::try_parse_from(["coordfield", "run", "--uav", "3"]).unwrap_err();
        let sut = clap_text(&e, false);
        assert_eq!(sut.lines().count(), 1, "{sut}");
        assert!(sut.starts_with("coordfield: unexpected argument '--uav' found"), "{sut}");
        assert!(sut.contains("usage: coordfield run"), "{sut}");
        assert!(clap_text(&e, true).lines().count() > 2, "-v shows clap's whole text");
        let e = crate::cli::Cli::try_parse_from(["coordfield", "run", "--algorithm", "magic"]).unwrap_err();
        let sut = clap_text(&e, false);
        assert_eq!(sut.lines().count(), 1, "{sut}");
        assert!(sut.contains("possible values: coordfield"), "{sut}");
    }

    #[test]
    fn verbose_is_seen_before_a_double_dash_only() {
        let args = |a: &[&str]| a.iter().map(std::ffi::OsString::from).collect::<Vec<_>>();
        assert!(verbose_requested(args(&["coordfield", "-v", "run"])));
        assert!(verbose_requested(args(&["coordfield", "parse", "--verbose", "x"])));
        assert!(!verbose_requested(args(&["coordfield", "parse", "--", "-v"])));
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
