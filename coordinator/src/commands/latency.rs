//! `coordfield latency` (CONTRACT.md): the control loop's hops and tick round trip at N agent
//! processes, next to a raw iceoryx2 ping-pong between two processes measured in the same
//! command ([`crate::latency`]).
//!
//! Every figure is a round trip or a one-way hop measured with the wall clock of one machine
//! (`CLOCK_REALTIME` stamps in the payloads for the hops, `Instant` for round trips).
//!
//! `--across-namespaces` then runs the same episode again with the world and the agents on
//! fake hosts joined by Zenoh, and measures the raw Zenoh round trip between them
//! ([`crate::latency_across`]); the `across_namespaces` object reports both next to the
//! same-host figures.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use citymap::hist::{Histogram, Quantiles};
use citymap::scenario::Scenario;
use serde_json::json;

use crate::args::{Override, ScenarioArgs};
use crate::commands::parse::BackendName;
use crate::episode::{self, ProcessOptions, SupervisionPlan};
use crate::latency::{PeerMode, raw_ping_pong};
use crate::latency_across::{self, Across};
use crate::outdir::OutDir;
use crate::output::{Out, OutputArgs, bad, note};

/// `coordfield latency`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("uavs", |a| a.default_value("20").help("Number of agent processes")))]
#[command(mut_arg("duration", |a| a.hide(true)))]
pub struct LatencyArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Ticks of the measured episode.
    #[arg(long, default_value_t = 1000)]
    pub ticks: u64,
    /// Tick on the wall clock (real-time mode) instead of lockstep.
    #[arg(long)]
    pub realtime: bool,
    /// Tick rate (Hz); the scenario's (10 Hz built in) if absent.
    #[arg(long, allow_negative_numbers = true)]
    pub hz: Option<f64>,
    /// Round trips of each raw ping-pong (after 200 warm-up ones).
    #[arg(long, default_value_t = 5000)]
    pub raw_samples: u64,
    /// Also run the episode with the world and the agents on three fake hosts (network
    /// namespaces: the world on one, the agents split over two) and measure the raw Zenoh
    /// round trip between them (root only).
    #[arg(long)]
    pub across_namespaces: bool,
    /// Output folder (default `out/latency-<timestamp>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub output: OutputArgs,
}

/// The hops the agents measured (`logs/agent-<i>.stats.json`), merged.
#[derive(Debug, Default)]
struct AgentHops {
    world_to_agent: Histogram,
    agent_to_agent: Histogram,
    neighbour_read: Histogram,
}

/// Measure the raw ping-pongs, then the episode, and report both.
pub fn run(args: LatencyArgs) -> Result<()> {
    let mut sc = scenario_of(&args)?;
    if args.across_namespaces {
        check_across(sc.n_uavs())?;
    }
    let specs = crate::instructions::resolve_instructions(&mut sc, &[], BackendName::Embedded)?;
    let out = OutDir::claim(args.out.as_deref(), "latency")?;
    out.discard("latency.json")?;
    let quiet = args.output.json;
    if !quiet {
        note(format_args!("coordfield latency: raw ping-pong ({} round trips each)", args.raw_samples));
    }
    let wake = raw_ping_pong(PeerMode::Wake, args.raw_samples)?;
    let poll = raw_ping_pong(PeerMode::Poll, args.raw_samples)?;
    if !quiet {
        note(format_args!(
            "coordfield latency: {} agent processes, {} ticks at {:.0} Hz, {}",
            sc.n_uavs(),
            args.ticks,
            1.0 / sc.tick_s,
            if args.realtime { "real time" } else { "lockstep" }
        ));
    }
    let plan = SupervisionPlan { agent_stats: true, ..Default::default() };
    let opts = ProcessOptions { realtime: args.realtime, ..Default::default() };
    let o = episode::run_supervised(&sc, specs, &out, &opts, &plan)?;
    let across = match args.across_namespaces {
        true => Some(latency_across::measure(&sc, args.realtime, args.raw_samples, &out.join("across"), quiet)?),
        false => None,
    };
    let Some(w) = o.world.as_deref() else { bail!("the world wrote no result") };
    let hops = agent_hops(&out, sc.n_uavs());
    let period_ns = (sc.tick_s * 1e9) as u64;
    let missed = if args.realtime { w.missed_deadlines } else { w.round_trip.count_above(period_ns) };
    let (rt, wk, pl) = (w.round_trip.quantiles_us(), wake.quantiles_us(), poll.quantiles_us());
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let mut doc = json!({
        "uavs": sc.n_uavs(),
        "ticks": o.summary.ticks,
        "tick_round_trip_us": quantiles(&rt),
        "world_to_agent_us": quantiles(&hops.world_to_agent.quantiles_us()),
        "agent_to_world_us": quantiles(&w.agent_to_world.quantiles_us()),
        "agent_to_agent_us": quantiles(&hops.agent_to_agent.quantiles_us()),
        "neighbour_read_us": quantiles(&hops.neighbour_read.quantiles_us()),
        "raw_event_wake_us": quantiles(&wk),
        "raw_busy_poll_us": quantiles(&pl),
        "missed_deadlines": missed,
        "protocol_overhead_us": quantiles(&w.protocol_overhead.quantiles_us()),
        "realtime": args.realtime,
        "hz": 1.0 / sc.tick_s,
        "ratios": {
            "round_trip_p50_over_event_wake_p50": ratio(rt.p50, wk.p50),
            "round_trip_p99_over_event_wake_p99": ratio(rt.p99, wk.p99),
            "round_trip_p50_over_busy_poll_p50": ratio(rt.p50, pl.p50),
            "round_trip_p99_over_busy_poll_p99": ratio(rt.p99, pl.p99),
        },
        "incomplete_ticks": w.incomplete_ticks,
        "holds_realtime": holds(args.realtime, w.missed_deadlines, w.incomplete_ticks, o.summary.uavs_lost),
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
    if let Some(a) = &across {
        doc["across_namespaces"] = across_doc(a, &o.summary, &rt, args.realtime, sc.tick_s);
    }
    let written = out.join("latency.json");
    super::write_file(&written, serde_json::to_string_pretty(&doc)?)?;
    args.output.print(&doc, |out| print_human(out, &doc, args.realtime)).inspect_err(|_| {
        let _ = std::fs::remove_file(&written);
    })
}

/// Bad input unless `--across-namespaces` can run here with `n` UAVs.
fn check_across(n: usize) -> Result<()> {
    if latency_across::split(n).is_none() {
        return Err(bad(format!(
            "--across-namespaces splits the agents over two hosts: --uavs must be at least 2, got {n}"
        )));
    }
    crate::netns::available()
        .map_err(|why| bad(format!("--across-namespaces needs network namespaces, unavailable here: {why}")))
}

/// Real time held: no missed deadline, no incomplete tick, no UAV lost (`null` in lockstep).
fn holds(realtime: bool, missed: u64, incomplete: u64, lost: u64) -> Option<bool> {
    realtime.then_some(missed == 0 && incomplete == 0 && lost == 0)
}

/// The `across_namespaces` object: the episode across hosts next to the same-host one
/// (`same`, whose round trip was `same_rt`) and the raw Zenoh round trips.
fn across_doc(
    a: &Across,
    same: &world::metrics::Summary,
    same_rt: &Quantiles,
    realtime: bool,
    tick_s: f64,
) -> serde_json::Value {
    let w = &a.world;
    let rt = w.round_trip.quantiles_us();
    let period_ns = (tick_s * 1e9) as u64;
    let missed = if realtime { w.missed_deadlines } else { w.round_trip.count_above(period_ns) };
    let raw = |i: usize| a.zenoh.get(i).map(|z| (z.bytes, z.round_trip.quantiles_us()));
    let reference = raw(0).map(|(_, q)| q).unwrap_or_default();
    let ratio = |x: f64, y: f64| if y > 0.0 { x / y } else { f64::NAN };
    // Serialized, so that two NaNs (no task completed) compare equal.
    let same_metrics = serde_json::to_value(same).ok() == serde_json::to_value(&w.summary).ok();
    json!({
        "agent_hosts": a.split.iter().map(|r| json!([r.start(), r.end()])).collect::<Vec<_>>(),
        "ticks": w.summary.ticks,
        "tick_round_trip_us": quantiles(&rt),
        "agent_to_world_us": quantiles(&w.agent_to_world.quantiles_us()),
        "protocol_overhead_us": quantiles(&w.protocol_overhead.quantiles_us()),
        "raw_zenoh_bytes": raw(0).map(|(b, _)| b),
        "raw_zenoh_us": quantiles(&reference),
        "downlink_frame_bytes": a.downlink_frame_bytes,
        "raw_zenoh_frame_us": raw(1).map(|(_, q)| quantiles(&q)),
        "ratios": {
            "round_trip_p50_over_same_host_p50": ratio(rt.p50, same_rt.p50),
            "round_trip_p99_over_same_host_p99": ratio(rt.p99, same_rt.p99),
            "round_trip_p50_over_raw_zenoh_p50": ratio(rt.p50, reference.p50),
            "round_trip_p99_over_raw_zenoh_p99": ratio(rt.p99, reference.p99),
        },
        "missed_deadlines": missed,
        "incomplete_ticks": w.incomplete_ticks,
        "missing_commands": w.summary.missing_commands,
        "uavs_lost": w.summary.uavs_lost,
        "holds_realtime": holds(realtime, w.missed_deadlines, w.incomplete_ticks, w.summary.uavs_lost),
        "same_metrics_as_same_host": same_metrics,
        "tick_wall_us_p50": w.tick_wall_us_p50,
        "tick_wall_us_p99": w.tick_wall_us_p99,
        "shm_leftovers": a.shm_leftovers,
        "wall_time_s": a.wall_time_s,
        "out_dir": a.out.display().to_string(),
    })
}

/// The scenario of the measured episode: `--ticks` ticks at `--hz`.
fn scenario_of(args: &LatencyArgs) -> Result<Scenario> {
    if args.ticks == 0 || args.ticks > 1_000_000 {
        return Err(bad(format!("--ticks must be 1 to 1000000, got {}", args.ticks)));
    }
    if let Some(hz) = args.hz
        && !(hz.is_finite() && (1.0..=1000.0).contains(&hz))
    {
        return Err(bad(format!("--hz must be 1 to 1000, got {}", citymap::scenario::Num(hz))));
    }
    args.scenario.refuse("latency", &[Override::Duration], "the episode is --ticks ticks long")?;
    let mut sc = args.scenario.load()?;
    if let Some(hz) = args.hz {
        sc.tick_s = 1.0 / hz;
    }
    sc.duration_s = args.ticks as f64 * sc.tick_s;
    sc.validate(None).map_err(|e| bad(e.to_string()))?;
    Ok(sc)
}

/// The agents' hop histograms, merged (an agent whose file is missing adds nothing).
fn agent_hops(out: &Path, n: usize) -> AgentHops {
    let mut hops = AgentHops::default();
    for i in 0..n {
        let path = out.join("logs").join(format!("agent-{i}.stats.json"));
        let Ok(text) = ipc_types::files::read_text_capped(&path, "agent statistics", super::MAX_DOCUMENT_BYTES) else {
            continue;
        };
        if let Ok(s) = serde_json::from_str::<uav_agent::shell::AgentStats>(&text) {
            hops.world_to_agent.merge(&s.world_to_agent);
            hops.agent_to_agent.merge(&s.agent_to_agent);
            hops.neighbour_read.merge(&s.neighbour_read);
        }
    }
    hops
}

fn quantiles(x: &Quantiles) -> serde_json::Value {
    json!({ "p50": x.p50, "p99": x.p99, "p999": x.p999, "max": x.max, "count": x.count })
}

fn print_human(out: &mut Out<impl std::io::Write>, doc: &serde_json::Value, realtime: bool) -> Result<()> {
    out.line(format_args!(
        "CoordField latency — {} agent processes, {} ticks, {}",
        doc["uavs"],
        doc["ticks"],
        if realtime { "real time" } else { "lockstep" }
    ))?;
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
        quantile_line(out, k, &doc[k])?;
    }
    out.line(format_args!("  ratios {}", doc["ratios"]))?;
    out.line(format_args!(
        "  missed deadlines {}, incomplete ticks {}, missing commands {}",
        doc["missed_deadlines"], doc["incomplete_ticks"], doc["missing_commands"]
    ))?;
    let a = &doc["across_namespaces"];
    if a.is_null() {
        return Ok(());
    }
    let hosts = &a["agent_hosts"];
    out.line(format_args!(
        "Across namespaces — the world on the hub, UAVs {}-{} on host 1, {}-{} on host 2, over Zenoh",
        hosts[0][0], hosts[0][1], hosts[1][0], hosts[1][1]
    ))?;
    let raw_reference = format!("raw_zenoh_us ({} B)", a["raw_zenoh_bytes"]);
    let raw_frame = format!("raw_zenoh_frame_us ({} B)", a["downlink_frame_bytes"]);
    for (label, x) in [
        ("tick_round_trip_us", &a["tick_round_trip_us"]),
        ("agent_to_world_us", &a["agent_to_world_us"]),
        ("protocol_overhead_us", &a["protocol_overhead_us"]),
        (raw_reference.as_str(), &a["raw_zenoh_us"]),
        (raw_frame.as_str(), &a["raw_zenoh_frame_us"]),
    ] {
        quantile_line(out, label, x)?;
    }
    let r = &a["ratios"];
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    out.line(format_args!(
        "  round trip across / same host: p50 {:.2}, p99 {:.2};  across / raw zenoh: p50 {:.2}, p99 {:.2}",
        f(&r["round_trip_p50_over_same_host_p50"]),
        f(&r["round_trip_p99_over_same_host_p99"]),
        f(&r["round_trip_p50_over_raw_zenoh_p50"]),
        f(&r["round_trip_p99_over_raw_zenoh_p99"])
    ))?;
    out.line(format_args!(
        "  missed deadlines {}, incomplete ticks {}, missing commands {}, UAVs lost {}; metrics as on one host: {}",
        a["missed_deadlines"],
        a["incomplete_ticks"],
        a["missing_commands"],
        a["uavs_lost"],
        a["same_metrics_as_same_host"]
    ))
}

fn quantile_line(out: &mut Out<impl std::io::Write>, label: &str, x: &serde_json::Value) -> Result<()> {
    out.line(format_args!(
        "  {label:<27} p50 {:>9.1} µs  p99 {:>9.1} µs  p99.9 {:>9.1} µs  max {:>9.1} µs",
        x["p50"].as_f64().unwrap_or(f64::NAN),
        x["p99"].as_f64().unwrap_or(f64::NAN),
        x["p999"].as_f64().unwrap_or(f64::NAN),
        x["max"].as_f64().unwrap_or(f64::NAN)
    ))
}
