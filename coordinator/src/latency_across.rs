//! `coordfield latency --across-namespaces` ([`crate::commands::latency`]): the same episode
//! with the world on one fake host and the agents split over two others, and the raw Zenoh
//! round trip between those hosts, so that the tick round trip across hosts reads next to the
//! same-host one and to the transport it runs on.
//!
//! The fake hosts are [`crate::netns::Hosts`]: three network namespaces in a star (host 0, the
//! hub, runs `coordfield run --listen … --remote-uavs 0-(N−1)`; host 1 runs `coordfield agents`
//! for UAVs `0..⌈N/2⌉`, host 2 for the rest), each with a private `/dev/shm`, so that every
//! message between the world and an agent crosses a veth pair through the Zenoh gateways.
//! No agent runs on the hub: the question measured is what the network costs, and a local
//! agent would only dilute it. The raw round trip is the hidden `zenoh-echo` on the hub and
//! `zenoh-ping` on host 1 ([`crate::commands::zenoh_peer`]), after the episode, with a
//! 256-byte payload and with the episode's mean downlink frame.
//!
//! Every program is this `coordfield` binary, started in its own process group (Ctrl-C
//! reaches only this command, which then drops the hosts: everything in them is killed and
//! the namespaces deleted) and with `PR_SET_PDEATHSIG` (a `kill -9` of this command takes them
//! along; the empty namespaces are swept by the next [`crate::netns::Hosts::create`]).

use std::ops::RangeInclusive;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use citymap::hist::Histogram;
use citymap::scenario::Scenario;
use serde::{Deserialize, Serialize};
use world::shell::WorldResult;

use crate::netns::Hosts;
use crate::output::note;

/// The port the episode's hub listens on, inside the hub's own namespace (nothing else
/// listens there, so it is always free; runs at the same time have other namespaces).
const RUN_PORT: u16 = 7447;
/// The port of the raw round trip's echo (also inside the hub's namespace).
const ECHO_PORT: u16 = 7448;
/// The folders a host's `/dev/shm` keeps after its runs ended cleanly (empty).
const SHM_LAYOUT: [&str; 4] =
    ["coordfield-iox2", "coordfield-iox2/nodes", "coordfield-iox2/services", "coordfield-runs"];
/// The payload of the raw round trip that the reference figure used.
pub const REFERENCE_BYTES: usize = 256;
/// Unmeasured round trips before each raw measurement.
pub const RAW_WARMUP: u64 = 200;

/// One raw Zenoh round trip measurement (`zenoh-ping` writes a list of them).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ZenohRoundTrip {
    /// Payload of each ping (and of its pong).
    pub bytes: usize,
    /// Round trips (ns).
    pub round_trip: Histogram,
}

/// What the run across namespaces produced.
#[derive(Debug)]
pub struct Across {
    /// The UAVs of agents host 1 and 2.
    pub split: [RangeInclusive<u32>; 2],
    /// The hub's world result (`world-result.json`).
    pub world: WorldResult,
    /// Mean bytes of a downlink frame (the hub's `gateway.json`), if it sent any.
    pub downlink_frame_bytes: Option<usize>,
    /// The raw round trips: [`REFERENCE_BYTES`] first, then the downlink frame's size.
    pub zenoh: Vec<ZenohRoundTrip>,
    /// Entries left in the three hosts' `/dev/shm` once their programs exited (besides the
    /// empty folders of [`SHM_LAYOUT`]).
    pub shm_leftovers: usize,
    /// Wall time of the episode (the three programs started to the last one ended).
    pub wall_time_s: f64,
    /// Where the hub's run, the hosts' outputs and the logs are.
    pub out: PathBuf,
}

/// The agents' split over the two agents hosts: `⌈n/2⌉` on host 1, the rest on host 2.
/// `None` when there are fewer than two UAVs.
pub fn split(n: usize) -> Option<[RangeInclusive<u32>; 2]> {
    let n = u32::try_from(n).ok().filter(|n| *n >= 2)?;
    let h = n.div_ceil(2);
    Some([0..=h - 1, h..=n - 1])
}

/// Run scenario `sc` (resolved, as the same-host episode ran it) across three fake hosts and
/// measure the raw Zenoh round trip between them; outputs under `out`. `raw_samples` round
/// trips per payload. Ctrl-C stops it (between two polls) with the hosts removed.
pub fn measure(sc: &Scenario, realtime: bool, raw_samples: u64, out: &Path, quiet: bool) -> Result<Across> {
    let Some(split) = split(sc.n_uavs()) else { bail!("cannot split {} UAVs over two hosts", sc.n_uavs()) };
    let _critical = crate::interrupt::Critical::enter();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let scenario = out.join("scenario.toml");
    crate::commands::write_file(&scenario, sc.to_toml())?;
    let hosts = Hosts::create("latency", 3).context("cannot make the fake hosts")?;
    let run_id = format!("{}x", crate::episode::new_run_id());
    let hub_out = out.join("hub");
    let realtime_flag = realtime.then_some("--realtime");
    let hub_args = [
        "run",
        "--scenario",
        path_str(&scenario)?,
        "--algorithm",
        sc.algorithm.name(),
        "--no-figures",
        "--json",
        "--out",
        path_str(&hub_out)?,
        "--listen",
        &format!("tcp/0.0.0.0:{RUN_PORT}"),
        "--remote-uavs",
        &format!("0-{}", sc.n_uavs() - 1),
        "--run-id",
        &run_id,
    ];
    if !quiet {
        note(format_args!(
            "coordfield latency: across namespaces: the world on {}, UAVs {}-{} on {}, {}-{} on {}",
            hosts.name(0),
            split[0].start(),
            split[0].end(),
            hosts.name(1),
            split[1].start(),
            split[1].end(),
            hosts.name(2)
        ));
    }
    let started = Instant::now();
    let mut programs = vec![Program::start(
        &hosts,
        0,
        "the world host",
        hub_args.iter().copied().chain(realtime_flag),
        &out.join("hub.log"),
    )?];
    for (i, uavs) in (1..).zip(&split) {
        let host_out = out.join(format!("host{i}"));
        let args = [
            "agents",
            "--connect",
            &format!("tcp/{}:{RUN_PORT}", hosts.hub_addr(i)),
            "--run-id",
            &run_id,
            "--uavs",
            &format!("{}-{}", uavs.start(), uavs.end()),
            "--json",
            "--out",
            path_str(&host_out)?,
        ];
        let log = out.join(format!("host{i}.log"));
        programs.push(Program::start(&hosts, i, if i == 1 { "agents host 1" } else { "agents host 2" }, args, &log)?);
    }
    wait_all(&mut programs)?;
    let wall_time_s = started.elapsed().as_secs_f64();
    let mut shm_leftovers = 0;
    for i in 0..hosts.len() {
        let left = hosts.shm_entries(i).context("cannot list a fake host's /dev/shm")?;
        let left: Vec<_> = left.iter().filter(|p| !SHM_LAYOUT.iter().any(|d| p.as_path() == Path::new(d))).collect();
        if !left.is_empty() {
            note(format_args!("coordfield latency: left in {}'s /dev/shm: {left:?}", hosts.name(i)));
        }
        shm_leftovers += left.len();
    }
    let world = read_json::<WorldResult>(&hub_out.join("world-result.json"), "the world host's result")?;
    let gateway = read_json::<serde_json::Value>(&hub_out.join("gateway.json"), "the hub's gateway counters")?;
    let downlink_frame_bytes = match (gateway["bytes_out"].as_u64(), gateway["frames_out"].as_u64()) {
        (Some(bytes), Some(frames)) if frames > 0 => Some((bytes / frames) as usize),
        _ => None,
    };
    let mut sizes = vec![REFERENCE_BYTES];
    sizes.extend(downlink_frame_bytes);
    let zenoh = raw_zenoh(&hosts, &run_id, raw_samples, &sizes, out)?;
    drop(hosts);
    Ok(Across { split, world, downlink_frame_bytes, zenoh, shm_leftovers, wall_time_s, out: out.to_path_buf() })
}

/// The raw round trips of payloads `sizes` between the hub (echo) and host 1 (ping).
fn raw_zenoh(hosts: &Hosts, run_id: &str, samples: u64, sizes: &[usize], out: &Path) -> Result<Vec<ZenohRoundTrip>> {
    let result = out.join("zenoh-ping.json");
    let sizes = sizes.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
    let echo_args = ["zenoh-echo", "--listen", &format!("tcp/0.0.0.0:{ECHO_PORT}"), "--run-id", run_id];
    let mut echo = Program::start(hosts, 0, "the zenoh echo", echo_args, &out.join("zenoh-echo.log"))?;
    let ping_args = [
        "zenoh-ping",
        "--connect",
        &format!("tcp/{}:{ECHO_PORT}", hosts.hub_addr(1)),
        "--run-id",
        run_id,
        "--samples",
        &samples.to_string(),
        "--bytes",
        &sizes,
        "--out",
        path_str(&result)?,
    ];
    let mut ping = vec![Program::start(hosts, 1, "the zenoh ping", ping_args, &out.join("zenoh-ping.log"))?];
    let waited = wait_all(&mut ping);
    echo.stop();
    waited?;
    read_json(&result, "the zenoh round trips")
}

/// A program on a fake host.
struct Program {
    what: &'static str,
    child: Child,
    log: PathBuf,
    status: Option<ExitStatus>,
}

impl Program {
    /// Start this `coordfield` with `args` on host `i`, stdout and stderr to `log`.
    fn start<'a>(
        hosts: &Hosts,
        i: usize,
        what: &'static str,
        args: impl IntoIterator<Item = &'a str>,
        log: &Path,
    ) -> Result<Self> {
        let me = std::env::current_exe().context("cannot locate the coordfield executable")?;
        let file = ipc_types::files::open_log(log, "log", false)?;
        let mut cmd = hosts.command(i, &me);
        cmd.args(args).stdin(Stdio::null()).stdout(file.try_clone()?).stderr(file).process_group(0);
        // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec, and
        // nsenter execs the program without forking, so the program keeps the setting.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0);
                Ok(())
            });
        }
        let child = cmd.spawn().with_context(|| format!("cannot start {what}"))?;
        Ok(Self { what, child, log: log.to_path_buf(), status: None })
    }

    /// Has it ended (its status kept)?
    fn poll(&mut self) -> Result<bool> {
        if self.status.is_none() {
            self.status = self.child.try_wait().with_context(|| format!("cannot wait for {}", self.what))?;
        }
        Ok(self.status.is_some())
    }

    /// Kill it (if it still runs) and reap it.
    fn stop(&mut self) {
        if self.status.is_none() {
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }

    /// The failure of a program that ended with `status`: its last log line.
    fn failure(&self, status: ExitStatus) -> anyhow::Error {
        let text = crate::supervisor::tail_of(&self.log, 64 << 10);
        let last = text.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("(no output)");
        anyhow::anyhow!("{} failed ({status}): {} (log {})", self.what, last.trim(), self.log.display())
    }
}

/// Wait until every program ended. The first that fails ends the wait with its failure (the
/// others are killed when the hosts go); so does Ctrl-C.
fn wait_all(programs: &mut [Program]) -> Result<()> {
    loop {
        crate::interrupt::check()?;
        let mut running = 0;
        for p in programs.iter_mut() {
            if !p.poll()? {
                running += 1;
            } else if let Some(status) = p.status.filter(|s| !s.success()) {
                return Err(p.failure(status));
            }
        }
        if running == 0 {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A JSON document another program wrote.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &'static str) -> Result<T> {
    let text = ipc_types::files::read_text_capped(path, what, crate::commands::MAX_DOCUMENT_BYTES)?;
    serde_json::from_str(&text).with_context(|| format!("{what} ({}) is not what this build writes", path.display()))
}

/// A path as an argument (the fake hosts see the same file tree); one whose name is not
/// UTF-8 is bad input (the hosts' command lines are text).
fn path_str(p: &Path) -> Result<&str> {
    p.to_str().ok_or_else(|| {
        crate::output::bad(format!("--across-namespaces needs an --out whose name is UTF-8, got {}", p.display()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fleet_is_split_in_two_halves_the_first_host_taking_the_odd_one() {
        assert_eq!(split(1), None);
        assert_eq!(split(0), None);
        assert_eq!(split(2), Some([0..=0, 1..=1]));
        assert_eq!(split(5), Some([0..=2, 3..=4]));
        assert_eq!(split(20), Some([0..=9, 10..=19]));
        assert_eq!(split(256), Some([0..=127, 128..=255]));
    }
}
