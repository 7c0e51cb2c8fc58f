//! The command line (CONTRACT.md) and what each command does.

use std::path::PathBuf;

use anyhow::{Context, Result};
use citymap::scenario::Scenario;
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::json;
use world::sim;

use crate::episode::{self, Outcome, ProcessOptions};

/// Print a line on stdout; a closed pipe (`coordfield ... | head`) ends the output quietly
/// instead of panicking like `println!`.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let mut out = std::io::stdout().lock();
        match writeln!(out, $($arg)*) {
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
            _ => {}
        }
    }};
}

/// Print one line on stdout (see `outln!`).
pub fn print_line(text: &str) {
    outln!("{text}");
}

/// Bad input from the user: exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

pub(crate) fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

#[derive(Debug, Parser)]
#[command(
    name = "coordfield",
    version,
    about = "CoordField: coordination-field task allocation for a heterogeneous UAV swarm"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run one episode: the world process plus one process per UAV (or all in one process).
    Run(RunArgs),
    /// The semantic module alone: an instruction to task tuples.
    Parse(crate::parse_cmd::ParseArgs),
    /// The semantic module's accuracy on a labeled dataset (TPA).
    ParseBench(crate::parse_cmd::ParseBenchArgs),
    /// The city's named places (the gazetteer instructions can name).
    Map(MapArgs),
    /// Many rounds of many algorithms, with confidence intervals.
    Bench(crate::bench::BenchArgs),
    /// A recorded run (its trace) as one self-contained HTML page that animates it.
    Replay(crate::replay::ReplayArgs),
    /// Fault injection: kill or hang agents mid-run, compare with the no-fault baseline.
    Chaos(crate::chaos::ChaosArgs),
    /// The IPC and control loop, measured against raw iceoryx2 on this machine.
    Latency(crate::latency::LatencyArgs),
    /// The peer process of `latency`'s raw ping-pong.
    #[command(hide = true)]
    LatencyPeer(crate::latency::PeerArgs),
    /// The world process of a run (started by `run`; also the `world` binary).
    #[command(hide = true)]
    World(world::shell::WorldArgs),
    /// One agent process of a run (started by `run`; also the `uav-agent` binary).
    #[command(hide = true)]
    Agent(uav_agent::shell::AgentArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// One OS process per UAV plus the world process, over iceoryx2.
    Process,
    /// The same world and agent code in this process, without IPC.
    Inproc,
}

impl Mode {
    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Process => "process",
            Mode::Inproc => "inproc",
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Scenario file (TOML); the built-in default when absent.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Number of UAVs (the fleet's type shares are kept).
    #[arg(long)]
    pub uavs: Option<usize>,
    /// Seed of the city, traffic and events.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Episode length in seconds of simulated time.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Allocation algorithm.
    #[arg(long, default_value = "coordfield")]
    pub algorithm: String,
    /// Process layout.
    #[arg(long, value_enum, default_value_t = Mode::Process)]
    pub mode: Mode,
    /// Tick on the wall clock instead of lockstep (process mode).
    #[arg(long)]
    pub realtime: bool,
    /// Output folder (default `out/run-<timestamp>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// An instruction released at the start (repeatable); parsed by `--backend`.
    #[arg(long = "instruction", value_name = "TEXT")]
    pub instructions: Vec<String>,
    /// Parser backend for `--instruction` and for scenario instructions without tasks.
    #[arg(long, value_enum, default_value_t = crate::parse_cmd::BackendName::Embedded)]
    pub backend: crate::parse_cmd::BackendName,
    /// Print exactly one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub mavlink: uav_agent::mavlink_link::MavlinkArgs,
    /// Write the replay page `replay.html` (on by default; see `--no-figures`).
    #[arg(long, conflicts_with = "no_figures")]
    pub replay: bool,
    /// Skip the figures and the replay page (the trace is still written).
    #[arg(long)]
    pub no_figures: bool,
    #[command(flatten)]
    pub supervision: crate::supervisor::SupervisionArgs,
}

#[derive(Debug, clap::Args)]
pub struct MapArgs {
    /// List every named place with its coordinates.
    #[arg(long)]
    pub gazetteer: bool,
    /// Scenario whose city to describe (the built-in default when absent).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// City seed (default: the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print exactly one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
}

fn cmd_map(args: MapArgs) -> Result<()> {
    if !args.gazetteer {
        return Err(bad("map needs --gazetteer (the only view so far)"));
    }
    let sc = load_scenario(args.scenario.as_ref(), None, args.seed, None)?;
    let city = citymap::city::City::generate(&sc.city, sc.seed);
    let places: Vec<serde_json::Value> = city
        .places
        .iter()
        .map(|p| {
            json!({
                "name": p.name,
                "kind": format!("{:?}", p.kind).to_lowercase(),
                "x": (p.pos.x * 10.0).round() / 10.0,
                "y": (p.pos.y * 10.0).round() / 10.0,
                "radius": p.radius,
            })
        })
        .collect();
    if args.json {
        outln!("{}", serde_json::to_string(&json!({ "seed": sc.seed, "size_m": sc.city.size_m, "places": places }))?);
    } else {
        outln!("{} named places in the {} m city of seed {}:", places.len(), sc.city.size_m, sc.seed);
        for p in &places {
            outln!(
                "  {:<34} {:<12} ({:>6.1}, {:>6.1})  r {:>4}",
                p["name"].as_str().unwrap_or(""),
                p["kind"].as_str().unwrap_or(""),
                p["x"].as_f64().unwrap_or(0.0),
                p["y"].as_f64().unwrap_or(0.0),
                p["radius"]
            );
        }
    }
    Ok(())
}

/// Algorithms this build can run (the others of CONTRACT.md are not built yet).
pub fn available_algorithms() -> Vec<citymap::scenario::Algorithm> {
    citymap::scenario::Algorithm::ALL
        .into_iter()
        .filter(|a| !a.is_centralized() || crate::planner::allocator_for(*a).is_some())
        .collect()
}

/// Load the scenario of `path` (or the built-in) and apply the command-line overrides.
pub fn load_scenario(
    path: Option<&PathBuf>,
    uavs: Option<usize>,
    seed: Option<u64>,
    duration: Option<f64>,
) -> Result<Scenario> {
    let mut sc = match path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).map_err(|e| bad(format!("cannot read scenario {}: {e}", p.display())))?;
            Scenario::parse(&text).map_err(|e| bad(format!("scenario {}: {e}", p.display())))?
        }
        None => Scenario::builtin(),
    };
    if let Some(n) = uavs {
        if n == 0 || n > ipc_types::MAX_UAVS {
            return Err(bad(format!("--uavs must be 1 to {}, got {n}", ipc_types::MAX_UAVS)));
        }
        sc.set_uavs(n);
    }
    if let Some(s) = seed {
        sc.seed = s;
    }
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(bad(format!("--duration must be a positive number of seconds, got {d}")));
        }
        sc.duration_s = d;
    }
    sc.validate(None).map_err(|e| bad(e.to_string()))?;
    Ok(sc)
}

/// `YYYYMMDD-HHMMSS` (UTC) for default output folder names.
pub fn timestamp() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!("{y:04}{m:02}{d:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// Days since 1970-01-01 to (year, month, day) (Howard Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// Parse the command line, run it, print errors with their causes (`{:#}`), and map them
/// to the exit codes of CONTRACT.md: 0 success, 2 bad input, 1 internal failure.
pub fn main_exit() -> std::process::ExitCode {
    use std::process::ExitCode;
    let args = match Cli::try_parse() {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coordfield: {e:#}");
            if e.downcast_ref::<BadInput>().is_some() { ExitCode::from(2) } else { ExitCode::from(1) }
        }
    }
}

/// Turn the scenario's instructions that carry no task list, and the command line's
/// `--instruction`s (released at t = 0), into tasks with the semantic parser; then expand the
/// timed releases. An instruction with no task, or naming a place outside the map, is bad
/// input that names it.
pub fn resolve_instructions(
    sc: &mut Scenario,
    extra: &[String],
    backend: crate::parse_cmd::BackendName,
) -> Result<Vec<sim::Pending>> {
    let needs_parser = !extra.is_empty() || sc.instructions.iter().any(|i| i.tasks.is_empty());
    if needs_parser {
        let city = citymap::city::City::generate(&sc.city, sc.seed);
        let parser = crate::parse_cmd::Parser::new(backend, &city)?;
        for text in extra {
            sc.instructions.push(citymap::scenario::Instruction {
                at_s: 0.0,
                text: text.clone(),
                repeat_every_s: None,
                deadline_s: None,
                service_s: None,
                tasks: Vec::new(),
            });
        }
        for ins in sc.instructions.iter_mut().filter(|i| i.tasks.is_empty()) {
            let parsed = parser.parse(&city, &ins.text).result.map_err(|e| match e {
                crate::semantic::ParseError::Backend(m) => {
                    anyhow::anyhow!("instruction {:?}: the parser failed: {m}", ins.text)
                }
                e => bad(format!("instruction {:?}: {e}", ins.text)),
            })?;
            ins.tasks = parsed
                .iter()
                .map(|t| {
                    let mut spec = t.to_spec();
                    spec.deadline_s = ins.deadline_s;
                    spec.service_s = ins.service_s;
                    spec
                })
                .collect();
        }
        sc.validate(None).map_err(|e| bad(e.to_string()))?;
    }
    Ok(sim::scenario_specs(sc))
}

/// Run the parsed command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(args) => cmd_run(args),
        Command::Map(args) => cmd_map(args),
        Command::Parse(args) => crate::parse_cmd::cmd_parse(args),
        Command::ParseBench(args) => crate::parse_cmd::cmd_parse_bench(args),
        Command::Bench(args) => crate::bench::cmd_bench(args),
        Command::Replay(args) => crate::replay::cmd_replay(args),
        Command::Chaos(args) => crate::chaos::cmd_chaos(args),
        Command::Latency(args) => crate::latency::cmd_latency(args),
        Command::LatencyPeer(args) => crate::latency::cmd_peer(args),
        Command::World(args) => world::shell::run(&args),
        Command::Agent(args) => {
            let id = args.id;
            uav_agent::shell::run(&args).with_context(|| format!("uav-agent {id}"))
        }
    }
}

fn cmd_run(mut args: RunArgs) -> Result<()> {
    let available = available_algorithms();
    let algorithm = match citymap::scenario::Algorithm::from_name(&args.algorithm) {
        Some(a) if available.contains(&a) => a,
        _ => {
            let names: Vec<&str> = available.iter().map(|a| a.name()).collect();
            return Err(bad(format!(
                "unknown or unavailable algorithm {:?}; this build has: {}",
                args.algorithm,
                names.join(", ")
            )));
        }
    };
    if args.realtime && args.mode == Mode::Inproc {
        return Err(bad("--realtime needs --mode process"));
    }
    let mut sc = load_scenario(args.scenario.as_ref(), args.uavs, args.seed, args.duration)?;
    sc.algorithm = algorithm;
    let mavlink = args.mavlink.mavlink.is_some();
    if mavlink || args.mavlink.pose_source == uav_agent::mavlink::PoseSource::Mavlink {
        if args.mode == Mode::Inproc {
            return Err(bad("--mavlink needs --mode process (each agent process owns its link)"));
        }
        args.mavlink.validate(sc.n_uavs()).map_err(bad)?;
        args.realtime = true; // vehicles live in wall-clock time
    }
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("out").join(format!("run-{}", timestamp())));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create output folder {}", out.display()))?;
    let specs = resolve_instructions(&mut sc, &args.instructions, args.backend)?;
    if !args.json {
        eprintln!(
            "coordfield: {} UAVs, {} s, seed {}, mode {}, {} timed tasks -> {}",
            sc.n_uavs(),
            sc.duration_s,
            sc.seed,
            args.mode.name(),
            specs.len(),
            out.display()
        );
    }
    let mut outcome = match args.mode {
        Mode::Inproc => {
            std::fs::write(out.join("scenario.toml"), sc.to_toml())
                .with_context(|| format!("cannot write {}", out.join("scenario.toml").display()))?;
            episode::run_inproc(&sc, specs, Some(&out))?
        }
        Mode::Process => {
            let mut agent_args = args.mavlink.to_args();
            if mavlink {
                agent_args.extend(["--mavlink-out".to_owned(), out.display().to_string()]);
            }
            let opts = ProcessOptions { realtime: args.realtime, agent_args };
            let plan = episode::SupervisionPlan {
                policy: args.supervision.policy(),
                faults: args.supervision.agent_faults.clone(),
                ..Default::default()
            };
            if let Some((id, _)) = plan.faults.iter().find(|(id, _)| *id as usize >= sc.n_uavs()) {
                return Err(bad(format!("--agent-fault names agent {id}, but the run has {}", sc.n_uavs())));
            }
            episode::run_supervised(&sc, specs, &out, &opts, &plan)?
        }
    };
    let mut doc = run_json(&args, &sc, &outcome, &out);
    if mavlink {
        doc["mavlink"] = mavlink_summary(&out);
    }
    let path = out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    if !args.no_figures {
        // The same record in both modes: inproc hands it over, the world process wrote it.
        let trace = match outcome.trace.take() {
            Some(t) => *t,
            None => world::shell::read_trace(&out.join(world::shell::TRACE_FILE))?,
        };
        crate::figures::write_run_figures(&out, &trace)?;
        crate::replay::write_replay(&trace, &out.join("replay.html"))?;
    }
    if args.json {
        outln!("{}", serde_json::to_string(&doc)?);
    } else {
        print_human(&doc);
    }
    Ok(())
}

/// The `mavlink` object of a `--mavlink` run: every link's counters summed
/// (`mavlink-<i>.json`), plus what the world did with the vehicles' poses.
fn mavlink_summary(out: &std::path::Path) -> serde_json::Value {
    let mut doc = uav_agent::mavlink_link::collect_stats(out);
    let world: serde_json::Value = std::fs::read_to_string(out.join("world-result.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    for key in ["external_poses_applied", "external_poses_rejected", "vehicles_lost"] {
        doc[key] = world.get(key).cloned().unwrap_or(serde_json::Value::Null);
    }
    doc
}

/// The `run --json` document (CONTRACT.md keys first, extras after).
pub fn run_json(args: &RunArgs, sc: &Scenario, o: &Outcome, out: &std::path::Path) -> serde_json::Value {
    let s = &o.summary;
    let mut doc = json!({
        "algorithm": args.algorithm,
        "mode": args.mode.name(),
        "uavs": sc.n_uavs(),
        "seed": sc.seed,
        "duration_s": sc.duration_s,
        "ticks": s.ticks,
        "tasks_released": s.tasks_released,
        "tasks_completed": s.tasks_completed,
        "completion_rate": s.completion_rate,
        "coverage_efficiency": s.coverage_efficiency,
        "load_balance_cv": s.load_balance_cv,
        "jain_index": s.jain_index,
        "utilization": s.utilization,
        "response_time_mean_s": s.response_time_mean_s,
        "response_time_p95_s": s.response_time_p95_s,
        "tasks_never_served": s.tasks_never_served,
        "distance_per_completed_task_m": s.distance_per_completed_task_m,
        "min_separation_m": s.min_separation_m,
        "building_incursions": s.building_incursions,
        "wall_time_s": o.wall_time_s,
        "out_dir": out.display().to_string(),
        "scenario": sc.name,
        "realtime": args.realtime,
        "tasks_expired": s.tasks_expired,
        "tasks_live_at_end": s.tasks_live_at_end,
        "quarantined_commands": s.quarantined_commands,
        "missing_commands": s.missing_commands,
        "uavs_lost": s.uavs_lost,
        "tick_wall_us_p50": o.tick_wall_us_p50,
        "tick_wall_us_p99": o.tick_wall_us_p99,
        "decision_us_p50": o.decision_us_p50,
        "decision_us_p99": o.decision_us_p99,
        "decision_us_mean": o.decision_us_mean,
        "shm_leftovers": o.shm_leftovers,
        "run_id": o.run_id,
        "replans": o.plan_ms.len(),
        "plan_ms_p50": world::metrics::quantile(&o.plan_ms, 0.5),
        "plan_ms_p99": world::metrics::quantile(&o.plan_ms, 0.99),
        "plan_ms_mean": world::metrics::mean(&o.plan_ms),
    });
    // Supervision and IPC health (process mode).
    doc["supervision"] = json!(o.supervision);
    doc["ipc"] = json!(o.world.as_ref().map(|w| w.ipc));
    doc["agents_detected_dead"] = json!(o.world.as_ref().map(|w| w.agents_detected_dead));
    doc["agents_rejoined"] = json!(o.world.as_ref().map(|w| w.agents_rejoined));
    doc["orphan_processes"] = json!(o.orphan_processes);
    doc
}

fn print_human(doc: &serde_json::Value) {
    let g = |k: &str| doc.get(k).cloned().unwrap_or(serde_json::Value::Null);
    let f = |k: &str| g(k).as_f64().unwrap_or(f64::NAN);
    outln!("CoordField run — scenario {}, algorithm {}, mode {}", g("scenario"), g("algorithm"), g("mode"));
    outln!(
        "  UAVs {}   seed {}   {} s simulated in {:.1} s wall ({} ticks)",
        g("uavs"),
        g("seed"),
        f("duration_s"),
        f("wall_time_s"),
        g("ticks")
    );
    outln!(
        "  tasks: {} released, {} completed, {} expired, {} live at the end, {} never served",
        g("tasks_released"),
        g("tasks_completed"),
        g("tasks_expired"),
        g("tasks_live_at_end"),
        g("tasks_never_served")
    );
    outln!("  completion rate (CR)      {:>7.3}", f("completion_rate"));
    outln!("  coverage efficiency (CE)  {:>7.3}", f("coverage_efficiency"));
    outln!("  load balance (TLB, CV)    {:>7.3}   Jain {:.3}", f("load_balance_cv"), f("jain_index"));
    outln!("  utilization (UUR)         {:>7.3}", f("utilization"));
    outln!(
        "  response time             mean {:.1} s, p95 {:.1} s",
        f("response_time_mean_s"),
        f("response_time_p95_s")
    );
    outln!("  distance per completed task {:.0} m", f("distance_per_completed_task_m"));
    outln!("  min separation {:.1} m, building incursions {}", f("min_separation_m"), g("building_incursions"));
    outln!(
        "  tick wall time p50 {:.0} µs, p99 {:.0} µs; agent decision p50 {:.0} µs",
        f("tick_wall_us_p50"),
        f("tick_wall_us_p99"),
        f("decision_us_p50")
    );
    outln!("  results in {}", g("out_dir").as_str().unwrap_or(""));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_definition_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }

    #[test]
    fn civil_dates_are_right() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(20_800), (2026, 12, 13));
    }
}
