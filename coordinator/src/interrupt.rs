//! The one signal path of every command: Ctrl-C (SIGINT), SIGTERM and SIGHUP set one flag,
//! and every long loop looks at it ([`check`]) often enough to stop within a second: each
//! tick of an inproc episode, each episode of a bench, each round trip of `latency`'s raw
//! ping-pong, each figure and page after a run, each line of `parse-bench`, and the
//! supervisor's health loop. The command then ends with [`Interrupted`], which `main` turns
//! into exit code **130** (128 + SIGINT, whichever signal it was) and one line on stderr.
//!
//! What a loop cannot look at the flag from (a blocking read of a FIFO, an HTTP request
//! waiting for its timeout) is covered by a watchdog: one second after the signal, if the
//! command has not ended and no [`Critical`] section is open, the process exits 130 at once.
//! A critical section is code that must finish its own cleanup (the supervisor stopping its
//! children and wiping the run's shared memory, the raw ping-pong stopping its peer); the
//! watchdog waits for it (at most [`CRITICAL_WAIT`]). A second signal exits at once.
//!
//! The handler is installed by [`install`] for every user-facing command, whatever the
//! signal disposition it inherited: a command started in the background of a
//! non-interactive shell inherits SIGINT *ignored*, and would otherwise run to its end.
//! The hidden `world`, `agent`, `latency-peer`, `zenoh-echo` and `zenoh-ping` child
//! processes keep the default actions (their supervisor stops them).

use std::io::Write as _;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The exit code of an interrupted command.
pub const EXIT_CODE: u8 = 130;

/// How long after the signal the watchdog lets a command without an open [`Critical`]
/// section run before it ends the process.
pub const GRACE: Duration = Duration::from_secs(1);

/// Longest the watchdog waits for open critical sections before it ends the process anyway.
pub const CRITICAL_WAIT: Duration = Duration::from_secs(8);

static REQUESTED: AtomicBool = AtomicBool::new(false);
static CRITICAL: AtomicUsize = AtomicUsize::new(0);

/// The command was interrupted by a signal; `main` exits with [`EXIT_CODE`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("interrupted by a signal (Ctrl-C, SIGTERM or SIGHUP)")]
pub struct Interrupted;

/// Install the handler (once; later calls do nothing). Without it a signal does what its
/// inherited disposition says.
pub fn install() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = ctrlc::set_handler(on_signal);
    });
}

/// Has a signal asked the command to stop?
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// `Err(Interrupted)` once a signal asked the command to stop.
pub fn check() -> Result<(), Interrupted> {
    if requested() { Err(Interrupted) } else { Ok(()) }
}

/// Ask the command to stop as a signal would (tests; a supervisor whose child saw one).
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// While this lives, the watchdog does not end the process: the code holding it stops its
/// children or removes its files itself after an interrupt.
#[derive(Debug)]
pub struct Critical(());

impl Critical {
    /// Open a critical section.
    pub fn enter() -> Self {
        CRITICAL.fetch_add(1, Ordering::SeqCst);
        Critical(())
    }
}

impl Drop for Critical {
    fn drop(&mut self) {
        CRITICAL.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The handler (on ctrlc's own thread): the first signal sets the flag and arms the
/// watchdog, a second one ends the process at once.
fn on_signal() {
    if REQUESTED.swap(true, Ordering::SeqCst) {
        leave("interrupted twice; stopping at once");
    }
    let _ = std::thread::Builder::new().name("interrupt-watchdog".into()).spawn(watchdog);
}

/// End the process if the command has not ended by itself (see the module documentation).
fn watchdog() {
    std::thread::sleep(GRACE);
    let t0 = Instant::now();
    while CRITICAL.load(Ordering::SeqCst) > 0 && t0.elapsed() < CRITICAL_WAIT {
        std::thread::sleep(Duration::from_millis(20));
    }
    leave("interrupted; the command did not stop by itself within a second");
}

/// Say why on stderr (a stderr that cannot be written is no reason to panic) and exit 130.
fn leave(why: &str) -> ! {
    let _ = writeln!(std::io::stderr(), "coordfield: {why}");
    std::process::exit(i32::from(EXIT_CODE))
}
