//! `coordfield latency` (CONTRACT.md): the control loop's hops and tick round trip at N agent
//! processes, next to a raw iceoryx2 ping-pong between two processes measured in the same
//! command ([`crate::latency`]).
//!
//! Every figure is a round trip or a one-way hop measured with the wall clock of one machine
//! (`CLOCK_REALTIME` stamps in the payloads for the hops, `Instant` for round trips).

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use citymap::hist::{Histogram, Quantiles};
use citymap::scenario::Scenario;
use serde_json::json;

use crate::args::{Override, ScenarioArgs};
use crate::commands::parse::BackendName;
use crate::episode::{self, ProcessOptions, SupervisionPlan};
use crate::latency::{PeerMode, raw_ping_pong};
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
    let specs = crate::instructions::resolve_instructions(&mut sc, &[], BackendName::Embedded)?;
    let out = OutDir::claim(args.out.as_deref(), "latency")?;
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
    let Some(w) = o.world.as_deref() else { bail!("the world wrote no result") };
    let hops = agent_hops(&out, sc.n_uavs());
    let period_ns = (sc.tick_s * 1e9) as u64;
    let missed = if args.realtime { w.missed_deadlines } else { w.round_trip.count_above(period_ns) };
    let (rt, wk, pl) = (w.round_trip.quantiles_us(), wake.quantiles_us(), poll.quantiles_us());
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let doc = json!({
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
    super::write_file(&out.join("latency.json"), serde_json::to_string_pretty(&doc)?)?;
    args.output.print(&doc, |out| print_human(out, &doc, args.realtime))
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
        let x = &doc[k];
        out.line(format_args!(
            "  {k:<22} p50 {:>9.1} µs  p99 {:>9.1} µs  p99.9 {:>9.1} µs  max {:>9.1} µs",
            x["p50"].as_f64().unwrap_or(f64::NAN),
            x["p99"].as_f64().unwrap_or(f64::NAN),
            x["p999"].as_f64().unwrap_or(f64::NAN),
            x["max"].as_f64().unwrap_or(f64::NAN)
        ))?;
    }
    out.line(format_args!("  ratios {}", doc["ratios"]))?;
    out.line(format_args!(
        "  missed deadlines {}, incomplete ticks {}, missing commands {}",
        doc["missed_deadlines"], doc["incomplete_ticks"], doc["missing_commands"]
    ))
}
