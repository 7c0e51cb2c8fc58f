//! The raw iceoryx2 ping-pong between two processes that `coordfield latency`
//! ([`crate::commands::latency`]) measures next to the control loop's hops and tick round
//! trip, so that the loop's cost reads as a ratio to the raw transport on this machine at
//! this moment.
//!
//! Every figure is a round trip or a one-way hop measured with the wall clock of one machine
//! (`CLOCK_REALTIME` stamps in the payloads for the hops, `Instant` for round trips).

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use citymap::hist::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use ipc_types::channels::{self, RunConfig, Svc};

use crate::episode;

/// How the raw ping-pong peer waits for a ping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PeerMode {
    /// Sleep on an iceoryx2 event, like the agents.
    Wake,
    /// Spin on `receive()` (one core busy).
    Poll,
}

impl PeerMode {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            PeerMode::Wake => "wake",
            PeerMode::Poll => "poll",
        }
    }
}

const READY: u64 = u64::MAX;
const STOP: u64 = u64::MAX - 1;

struct RawPorts {
    ping_pub: channels::Pub<u64>,
    pong_sub: channels::Sub<u64>,
    ping_sub: channels::Sub<u64>,
    pong_pub: channels::Pub<u64>,
    ping_notifier: Notifier<Svc>,
    pong_listener: Listener<Svc>,
    ping_listener: Listener<Svc>,
    pong_notifier: Notifier<Svc>,
}

/// The ping-pong's services; `side` true = the measuring side, false = the peer.
fn raw_ports(rc: &RunConfig, node: &Node<Svc>) -> Result<RawPorts> {
    let base = format!("cf/{}", rc.run_id);
    let pubsub = |name: &str| {
        let sn = ServiceName::new(&format!("{base}/{name}")).map_err(|e| anyhow::anyhow!("{name}: {e:?}"))?;
        node.service_builder(&sn)
            .publish_subscribe::<u64>()
            .max_publishers(2)
            .max_subscribers(2)
            .subscriber_max_buffer_size(4)
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("{name}: {e:?}"))
    };
    let event = |name: &str| {
        let sn = ServiceName::new(&format!("{base}/{name}")).map_err(|e| anyhow::anyhow!("{name}: {e:?}"))?;
        node.service_builder(&sn).event().open_or_create().map_err(|e| anyhow::anyhow!("{name}: {e:?}"))
    };
    let (ping, pong) = (pubsub("raw-ping")?, pubsub("raw-pong")?);
    let (ping_ev, pong_ev) = (event("raw-ping-ev")?, event("raw-pong-ev")?);
    Ok(RawPorts {
        ping_pub: channels::publisher(&ping, "raw-ping")?,
        pong_sub: channels::subscriber(&pong, "raw-pong")?,
        ping_sub: channels::subscriber(&ping, "raw-ping")?,
        pong_pub: channels::publisher(&pong, "raw-pong")?,
        ping_notifier: channels::notifier(&ping_ev, "raw-ping-ev")?,
        pong_listener: channels::listener(&pong_ev, "raw-pong-ev")?,
        ping_listener: channels::listener(&ping_ev, "raw-ping-ev")?,
        pong_notifier: channels::notifier(&pong_ev, "raw-pong-ev")?,
    })
}

/// The peer (the hidden `latency-peer` subcommand): answer every ping of run `run_id` with a
/// pong of the same number until STOP.
pub fn serve_peer(run_id: &str, mode: PeerMode) -> Result<()> {
    let rc = RunConfig::new(run_id, 1)?;
    let node = rc.node("cf-latency-peer")?;
    let p = raw_ports(&rc, &node)?;
    let started = Instant::now();
    let mut got_ping = false;
    let mut last_ready = Instant::now() - Duration::from_secs(1);
    loop {
        if !got_ping && last_ready.elapsed() > Duration::from_millis(10) {
            channels::send_copy(&p.pong_pub, READY).context("ready")?;
            let _ = p.pong_notifier.notify();
            last_ready = Instant::now();
        }
        if !got_ping && started.elapsed() > Duration::from_secs(20) {
            bail!("no ping within 20 s");
        }
        if mode == PeerMode::Wake {
            let _ = p.ping_listener.timed_wait(|_| {}, Duration::from_millis(10));
        }
        while let Ok(Some(s)) = p.ping_sub.receive() {
            let v = *s;
            if v == STOP {
                return Ok(());
            }
            got_ping = true;
            channels::send_copy(&p.pong_pub, v).context("pong")?;
            if mode == PeerMode::Wake {
                let _ = p.pong_notifier.notify();
            }
        }
    }
}

/// Round trips of `samples` pings answered by a peer process in `mode`. Ctrl-C stops it
/// between two round trips; the peer is stopped and the files removed either way.
pub fn raw_ping_pong(mode: PeerMode, samples: u64) -> Result<Histogram> {
    let _critical = crate::interrupt::Critical::enter();
    let run_id = format!("{}p", episode::new_run_id());
    let rc = RunConfig::new(&run_id, 1)?;
    let prefix = RunConfig::file_prefix(&run_id);
    let lease = crate::runs::Lease::take(&run_id, Path::new("-"))?;
    let result = (|| -> Result<Histogram> {
        let node = rc.node("cf-latency")?;
        let p = raw_ports(&rc, &node)?;
        let me = std::env::current_exe().context("cannot locate the coordfield executable")?;
        let mut cmd = crate::supervisor::child_command(&me);
        cmd.args(["latency-peer", "--run-id", &run_id, "--mode", mode.name()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        let mut peer = cmd.spawn().context("cannot start the latency peer")?;
        let outcome = (|| -> Result<Histogram> {
            let t0 = Instant::now();
            'ready: loop {
                while let Ok(Some(s)) = p.pong_sub.receive() {
                    if *s == READY {
                        break 'ready;
                    }
                }
                if t0.elapsed() > Duration::from_secs(20) {
                    bail!("the latency peer did not come up");
                }
                crate::interrupt::check()?;
                std::thread::sleep(Duration::from_millis(1));
            }
            let mut h = Histogram::new();
            let warmup = 200;
            for i in 0..warmup + samples {
                crate::interrupt::check()?;
                let start = Instant::now();
                channels::send_copy(&p.ping_pub, i).context("ping")?;
                if mode == PeerMode::Wake {
                    let _ = p.ping_notifier.notify();
                }
                'pong: loop {
                    if mode == PeerMode::Wake {
                        let _ = p.pong_listener.timed_wait(|_| {}, Duration::from_millis(100));
                    }
                    while let Ok(Some(s)) = p.pong_sub.receive() {
                        if *s == i {
                            break 'pong;
                        }
                    }
                    if start.elapsed() > Duration::from_secs(5) {
                        bail!("the latency peer stopped answering");
                    }
                    crate::interrupt::check()?;
                }
                if i >= warmup {
                    h.record(start.elapsed().as_nanos() as u64);
                }
            }
            let _ = channels::send_copy(&p.ping_pub, STOP);
            let _ = p.ping_notifier.notify();
            Ok(h)
        })();
        let until = Instant::now() + Duration::from_secs(2);
        while peer.try_wait().ok().flatten().is_none() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = peer.kill();
        let _ = peer.wait();
        outcome
    })();
    crate::supervisor::wipe_prefix(&prefix);
    drop(lease);
    result
}
