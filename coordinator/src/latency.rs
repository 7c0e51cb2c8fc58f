//! `coordfield latency`: the control loop's hops and tick round trip at N agent processes,
//! next to a raw iceoryx2 ping-pong between two processes measured in the same command, so
//! the loop's cost reads as a ratio to the raw transport on this machine at this moment.
//!
//! Every figure is a round trip or a one-way hop measured with the wall clock of one machine
//! (`CLOCK_REALTIME` stamps in the payloads for the hops, `Instant` for round trips).

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use citymap::hist::{Histogram, Quantiles};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use ipc_types::channels::{self, RunConfig, Svc};
use serde_json::json;

use crate::cli::{BadInput, load_scenario, print_line, resolve_instructions, timestamp};
use crate::episode::{self, ProcessOptions, SupervisionPlan};

/// Options of `coordfield latency`.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// Number of agent processes.
    #[arg(long, default_value_t = 20)]
    pub uavs: usize,
    /// Ticks of the measured episode.
    #[arg(long, default_value_t = 1000)]
    pub ticks: u64,
    /// Tick on the wall clock (real-time mode) instead of lockstep.
    #[arg(long)]
    pub realtime: bool,
    /// Tick rate (Hz); the scenario's (10 Hz built in) if absent.
    #[arg(long)]
    pub hz: Option<f64>,
    /// Scenario file (TOML); the built-in default when absent.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Round trips of each raw ping-pong (after 200 warm-up ones).
    #[arg(long, default_value_t = 5000)]
    pub raw_samples: u64,
    /// Output folder (default `out/latency-<timestamp>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print exactly one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
}

/// How the raw ping-pong peer waits for a ping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PeerMode {
    /// Sleep on an iceoryx2 event, like the agents.
    Wake,
    /// Spin on `receive()` (one core busy).
    Poll,
}

/// Options of the hidden `latency-peer` subcommand.
#[derive(Debug, clap::Args)]
pub struct PeerArgs {
    #[arg(long)]
    pub run_id: String,
    #[arg(long, value_enum)]
    pub mode: PeerMode,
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

/// The peer: answer every ping with a pong of the same number until STOP.
pub fn cmd_peer(args: PeerArgs) -> Result<()> {
    let rc = RunConfig::new(&args.run_id, 1)?;
    let node = rc.node("cf-latency-peer")?;
    let p = raw_ports(&rc, &node)?;
    let started = Instant::now();
    let mut got_ping = false;
    let mut last_ready = Instant::now() - Duration::from_secs(1);
    loop {
        if !got_ping && last_ready.elapsed() > Duration::from_millis(10) {
            channels::send_copy(&p.pong_pub, READY).map_err(|e| anyhow::anyhow!("ready: {e}"))?;
            let _ = p.pong_notifier.notify();
            last_ready = Instant::now();
        }
        if !got_ping && started.elapsed() > Duration::from_secs(20) {
            bail!("no ping within 20 s");
        }
        if args.mode == PeerMode::Wake {
            let _ = p.ping_listener.timed_wait(|_| {}, Duration::from_millis(10));
        }
        while let Ok(Some(s)) = p.ping_sub.receive() {
            let v = *s;
            if v == STOP {
                return Ok(());
            }
            got_ping = true;
            channels::send_copy(&p.pong_pub, v).map_err(|e| anyhow::anyhow!("pong: {e}"))?;
            if args.mode == PeerMode::Wake {
                let _ = p.pong_notifier.notify();
            }
        }
    }
}

/// Round trips of `samples` pings answered by a peer process in `mode`.
fn raw_ping_pong(mode: PeerMode, samples: u64) -> Result<Histogram> {
    let run_id = format!("{}p", episode::new_run_id());
    let rc = RunConfig::new(&run_id, 1)?;
    let prefix = RunConfig::file_prefix(&run_id);
    let result = (|| -> Result<Histogram> {
        let node = rc.node("cf-latency")?;
        let p = raw_ports(&rc, &node)?;
        let me = std::env::current_exe().context("cannot locate the coordfield executable")?;
        let mode_name = match mode {
            PeerMode::Wake => "wake",
            PeerMode::Poll => "poll",
        };
        let mut cmd = Command::new(me);
        cmd.args(["latency-peer", "--run-id", &run_id, "--mode", mode_name])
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
                std::thread::sleep(Duration::from_millis(1));
            }
            let mut h = Histogram::new();
            let warmup = 200;
            for i in 0..warmup + samples {
                let start = Instant::now();
                channels::send_copy(&p.ping_pub, i).map_err(|e| anyhow::anyhow!("ping: {e}"))?;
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
    result
}

fn q(h: &Histogram) -> Quantiles {
    h.quantiles_us()
}

fn qjson(x: &Quantiles) -> serde_json::Value {
    json!({ "p50": x.p50, "p99": x.p99, "p999": x.p999, "max": x.max, "count": x.count })
}

/// Run `coordfield latency`.
pub fn cmd_latency(args: LatencyArgs) -> Result<()> {
    let bad = |m: String| anyhow::Error::new(BadInput(m));
    if args.ticks == 0 || args.ticks > 1_000_000 {
        return Err(bad(format!("--ticks must be 1 to 1000000, got {}", args.ticks)));
    }
    if let Some(hz) = args.hz
        && !(hz.is_finite() && (1.0..=1000.0).contains(&hz))
    {
        return Err(bad(format!("--hz must be 1 to 1000, got {hz}")));
    }
    let mut sc = load_scenario(args.scenario.as_ref(), Some(args.uavs), None, None)?;
    if let Some(hz) = args.hz {
        sc.tick_s = 1.0 / hz;
    }
    sc.duration_s = args.ticks as f64 * sc.tick_s;
    sc.validate(None).map_err(|e| bad(e.to_string()))?;
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("out").join(format!("latency-{}", timestamp())));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create output folder {}", out.display()))?;
    if !args.json {
        eprintln!("coordfield latency: raw ping-pong ({} round trips each)", args.raw_samples);
    }
    let wake = raw_ping_pong(PeerMode::Wake, args.raw_samples)?;
    let poll = raw_ping_pong(PeerMode::Poll, args.raw_samples)?;
    if !args.json {
        eprintln!(
            "coordfield latency: {} agent processes, {} ticks at {:.0} Hz, {}",
            sc.n_uavs(),
            args.ticks,
            1.0 / sc.tick_s,
            if args.realtime { "real time" } else { "lockstep" }
        );
    }
    let specs = resolve_instructions(&mut sc, &[], crate::parse_cmd::BackendName::Embedded)?;
    let plan = SupervisionPlan { agent_stats: true, ..Default::default() };
    let o = episode::run_supervised(
        &sc,
        specs,
        &out,
        &ProcessOptions { realtime: args.realtime, ..Default::default() },
        &plan,
    )?;
    let Some(w) = o.world.as_deref() else { bail!("the world wrote no result") };
    let mut world_to_agent = Histogram::new();
    let mut agent_to_agent = Histogram::new();
    let mut neighbour_read = Histogram::new();
    for i in 0..sc.n_uavs() {
        let path = out.join("logs").join(format!("agent-{i}.stats.json"));
        let Ok(text) = std::fs::read_to_string(&path) else { continue };
        if let Ok(s) = serde_json::from_str::<uav_agent::shell::AgentStats>(&text) {
            world_to_agent.merge(&s.world_to_agent);
            agent_to_agent.merge(&s.agent_to_agent);
            neighbour_read.merge(&s.neighbour_read);
        }
    }
    let period_ns = (sc.tick_s * 1e9) as u64;
    let missed = if args.realtime { w.missed_deadlines } else { w.round_trip.count_above(period_ns) };
    let (rt, wk, pl) = (q(&w.round_trip), q(&wake), q(&poll));
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let doc = json!({
        "uavs": sc.n_uavs(),
        "ticks": o.summary.ticks,
        "tick_round_trip_us": qjson(&rt),
        "world_to_agent_us": qjson(&q(&world_to_agent)),
        "agent_to_world_us": qjson(&q(&w.agent_to_world)),
        "agent_to_agent_us": qjson(&q(&agent_to_agent)),
        "neighbour_read_us": qjson(&q(&neighbour_read)),
        "raw_event_wake_us": qjson(&wk),
        "raw_busy_poll_us": qjson(&pl),
        "missed_deadlines": missed,
        "protocol_overhead_us": qjson(&q(&w.protocol_overhead)),
        "realtime": args.realtime,
        "hz": 1.0 / sc.tick_s,
        "ratios": {
            "round_trip_p50_over_event_wake_p50": ratio(rt.p50, wk.p50),
            "round_trip_p99_over_event_wake_p99": ratio(rt.p99, wk.p99),
            "round_trip_p50_over_busy_poll_p50": ratio(rt.p50, pl.p50),
            "round_trip_p99_over_busy_poll_p99": ratio(rt.p99, pl.p99),
        },
        "incomplete_ticks": w.incomplete_ticks,
        "decision_us_p50": w.decision_us_p50,
        "decision_us_p99": w.decision_us_p99,
        "tick_wall_us_p50": w.tick_wall_us_p50,
        "tick_wall_us_p99": w.tick_wall_us_p99,
        "missing_commands": o.summary.missing_commands,
        "uavs_lost": o.summary.uavs_lost,
        "wall_time_s": o.wall_time_s,
        "shm_leftovers": o.shm_leftovers,
        "out_dir": out.display().to_string(),
    });
    let path = out.join("latency.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    if args.json {
        print_line(&serde_json::to_string(&doc)?);
    } else {
        let line = |name: &str, x: &serde_json::Value| {
            print_line(&format!(
                "  {name:<22} p50 {:>9.1} µs  p99 {:>9.1} µs  p99.9 {:>9.1} µs  max {:>9.1} µs",
                x["p50"].as_f64().unwrap_or(f64::NAN),
                x["p99"].as_f64().unwrap_or(f64::NAN),
                x["p999"].as_f64().unwrap_or(f64::NAN),
                x["max"].as_f64().unwrap_or(f64::NAN)
            ))
        };
        print_line(&format!(
            "CoordField latency — {} agent processes, {} ticks, {}",
            doc["uavs"],
            doc["ticks"],
            if args.realtime { "real time" } else { "lockstep" }
        ));
        for k in [
            "tick_round_trip_us",
            "world_to_agent_us",
            "agent_to_world_us",
            "agent_to_agent_us",
            "neighbour_read_us",
            "raw_event_wake_us",
            "raw_busy_poll_us",
            "protocol_overhead_us",
        ] {
            line(k, &doc[k]);
        }
        print_line(&format!("  ratios {}", doc["ratios"]));
        print_line(&format!(
            "  missed deadlines {}, incomplete ticks {}, missing commands {}",
            doc["missed_deadlines"], doc["incomplete_ticks"], doc["missing_commands"]
        ));
    }
    Ok(())
}
