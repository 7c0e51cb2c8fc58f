//! The hidden `coordfield zenoh-echo` and `coordfield zenoh-ping`: the two ends of the raw
//! Zenoh round trip of `latency --across-namespaces` ([`crate::latency_across`]), each run on
//! its own fake host. The round trip itself is [`gateway::net::echo`] and
//! [`gateway::net::ping`], the network module's own.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use citymap::hist::Histogram;
use gateway::net::{self, Role, Session};

use crate::latency_across::{RAW_WARMUP, ZenohRoundTrip};
use crate::output::bad;

/// How long `zenoh-ping` tries to reach the echo before it gives up.
const REACH_TIMEOUT: Duration = Duration::from_secs(20);
/// A ping unanswered for this long ends a measurement (which is then tried again).
const PONG_TIMEOUT: Duration = Duration::from_secs(1);
/// Tries of each measurement: a pong can be lost while a fresh subscriber's declaration is
/// still on its way to the echo.
const TRIES: usize = 3;

/// `coordfield zenoh-echo`.
#[derive(Debug, clap::Args)]
pub struct EchoArgs {
    /// Listen at this Zenoh endpoint (`tcp/0.0.0.0:PORT`).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: String,
    /// The keys' run id (`cf/<run>/ping`, `cf/<run>/pong`).
    #[arg(long)]
    pub run_id: String,
    /// Stop after this many seconds, whatever happens.
    #[arg(long, default_value_t = 600.0)]
    pub for_s: f64,
}

/// `coordfield zenoh-ping`.
#[derive(Debug, clap::Args)]
pub struct PingArgs {
    /// The echo's endpoint (`tcp/HOST:PORT`).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: String,
    /// The keys' run id, as the echo was given.
    #[arg(long)]
    pub run_id: String,
    /// Measured round trips per payload size (after the warm-up ones).
    #[arg(long, default_value_t = 5000)]
    pub samples: u64,
    /// Payload sizes (bytes), comma-separated; each measured in turn.
    #[arg(long, value_delimiter = ',', default_value = "256")]
    pub bytes: Vec<usize>,
    /// Where to write the round trips (JSON: a list of `{bytes, round_trip}`).
    #[arg(long)]
    pub out: PathBuf,
}

/// Answer every ping until `--for-s` passed (or the process is killed).
pub fn echo(args: EchoArgs) -> Result<()> {
    net::check_endpoint(&args.listen).map_err(|e| bad(format!("--listen: {e}")))?;
    let for_s = Duration::try_from_secs_f64(args.for_s)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| bad(format!("--for-s must be a positive number of seconds, got {}", args.for_s)))?;
    let session = Session::open(Role::Hub, &args.listen)?;
    let stop = Arc::new(AtomicBool::new(false));
    let timer = Arc::clone(&stop);
    std::thread::spawn(move || {
        std::thread::sleep(for_s);
        timer.store(true, Ordering::Relaxed);
    });
    Ok(net::echo(&session, &args.run_id, &stop)?)
}

/// Reach the echo, measure each payload size and write the round trips.
pub fn ping(args: PingArgs) -> Result<()> {
    net::check_endpoint(&args.connect).map_err(|e| bad(format!("--connect: {e}")))?;
    if args.samples == 0 || args.bytes.is_empty() || args.bytes.iter().any(|b| *b > ipc_types::net::MAX_FRAME_BYTES) {
        return Err(bad(format!(
            "--samples must be positive and --bytes 0 to {} each",
            ipc_types::net::MAX_FRAME_BYTES
        )));
    }
    let session = Session::open(Role::Host, &args.connect)?;
    let t0 = Instant::now();
    while net::ping(&session, &args.run_id, 0, 1, 8, Duration::from_millis(200))?.is_empty() {
        if t0.elapsed() > REACH_TIMEOUT {
            bail!("no answer from the zenoh echo at {} within {} s", args.connect, REACH_TIMEOUT.as_secs());
        }
    }
    let mut results = Vec::with_capacity(args.bytes.len());
    for &bytes in &args.bytes {
        let mut got = Vec::new();
        for _ in 0..TRIES {
            got = net::ping(&session, &args.run_id, RAW_WARMUP, args.samples, bytes, PONG_TIMEOUT)?;
            if got.len() as u64 == args.samples {
                break;
            }
        }
        if got.len() as u64 != args.samples {
            bail!(
                "the zenoh echo stopped answering {bytes}-byte pings ({} of {} round trips, {TRIES} tries)",
                got.len(),
                args.samples
            );
        }
        let mut round_trip = Histogram::new();
        for ns in got {
            round_trip.record(ns);
        }
        results.push(ZenohRoundTrip { bytes, round_trip });
    }
    super::write_file(&args.out, serde_json::to_string(&results)?)
}
