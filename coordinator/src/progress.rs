//! Progress bars on stderr for long work, by `indicatif`: the episodes of a bench or a
//! sweep, and the simulated time of a real-time run. A bar is drawn only when stderr is a
//! terminal and the command was not given `--json`; piped stderr (a CI log) gets a line per
//! tenth of the steps instead (`[40/400] coordfield round 39`), and JSON consumers nothing.

use std::borrow::Cow;
use std::io::IsTerminal;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar of steps on stderr, a line per tenth of them, or nothing.
#[derive(Debug, Clone)]
pub struct Progress(ProgressBar, Option<Arc<Lines>>);

/// The lines of a [`Progress`] on a stderr that is not a terminal.
#[derive(Debug)]
pub struct Lines {
    total: u64,
    done: AtomicU64,
}

impl Progress {
    /// A bar of `total` steps labelled `what`, drawn when `show` and stderr is a terminal.
    pub fn new(total: u64, what: &str, show: bool) -> Self {
        if !show {
            return Self::hidden();
        }
        if !std::io::stderr().is_terminal() {
            return Self(ProgressBar::hidden(), Some(Arc::new(Lines { total, done: AtomicU64::new(0) })));
        }
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
        let style = ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed}, ~{eta} left)")
            .map(|s| s.progress_chars("=> "))
            .unwrap_or_else(|_| ProgressStyle::default_bar());
        bar.set_style(style);
        bar.set_prefix(what.to_owned());
        Self(bar, None)
    }

    /// A bar that draws nothing.
    pub fn hidden() -> Self {
        Self(ProgressBar::hidden(), None)
    }

    /// One step done; `msg` says which.
    pub fn step(&self, msg: impl Into<Cow<'static, str>>) {
        if let Some(lines) = &self.1 {
            let done = lines.done.fetch_add(1, Ordering::Relaxed) + 1;
            let total = lines.total.max(1);
            if done * 10 / total != (done - 1) * 10 / total || done == total {
                crate::output::note(format_args!("[{done}/{total}] {}", msg.into()));
            }
            return;
        }
        self.0.set_message(msg);
        self.0.inc(1);
    }

    /// A log line: above the bar when one is drawn, else on stderr as it would be without.
    pub fn note(&self, line: &str) {
        if self.0.is_hidden() { crate::output::note(line) } else { self.0.println(line) }
    }

    /// Take the bar off the terminal.
    pub fn finish(&self) {
        self.0.finish_and_clear();
    }

    /// Is no bar drawn (lines may still be written)?
    pub fn is_hidden(&self) -> bool {
        self.0.is_hidden()
    }
}

/// The simulated seconds of a real-time run, advanced by the wall clock (the world ticks on
/// it), from a thread of its own until this is dropped.
#[derive(Debug)]
pub struct WallClock {
    bar: Progress,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl WallClock {
    /// A bar of `duration_s` simulated seconds, drawn as [`Progress::new`] draws.
    pub fn start(duration_s: f64, show: bool) -> Self {
        let total = duration_s.max(0.0).ceil() as u64;
        let bar = Progress::new(total, "real time (s)", show);
        let stop = Arc::new(AtomicBool::new(false));
        let thread = (!bar.is_hidden()).then(|| {
            let (bar, stop) = (bar.0.clone(), Arc::clone(&stop));
            std::thread::spawn(move || {
                let t0 = Instant::now();
                while !stop.load(Ordering::Relaxed) {
                    bar.set_position((t0.elapsed().as_secs()).min(total));
                    std::thread::sleep(Duration::from_millis(200));
                }
            })
        });
        Self { bar, stop, thread }
    }
}

impl Drop for WallClock {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.bar.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bar_not_to_be_shown_draws_nothing_and_still_counts() {
        let sut = Progress::new(3, "bench", false);
        assert!(sut.is_hidden());
        sut.step("coordfield round 0");
        sut.finish();
        let clock = WallClock::start(5.0, false);
        assert!(clock.thread.is_none(), "no thread for a hidden bar");
    }
}
