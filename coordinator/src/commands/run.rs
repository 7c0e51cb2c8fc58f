//! `coordfield run` (CONTRACT.md): one episode, in one process or as a world process plus one
//! process per UAV; its report (`summary.json`, `--json`), figures and replay page.

use std::path::{Path, PathBuf};

use anyhow::Result;
use citymap::scenario::{Algorithm, Scenario};

use crate::args::{AlgorithmArg, Mode, ScenarioArgs};
use crate::commands::parse::BackendName;
use crate::episode::{self, Outcome, ProcessOptions};
use crate::interrupt;
use crate::outdir::OutDir;
use crate::output::{Out, OutputArgs, bad, note};
use crate::params::ParamsArg;
use crate::report::RunReport;

/// `coordfield run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Allocation algorithm.
    #[arg(long, value_enum, default_value_t = AlgorithmArg(Algorithm::Coordfield))]
    pub algorithm: AlgorithmArg,
    /// Process layout.
    #[arg(long, value_enum, default_value_t = Mode::Process)]
    pub mode: Mode,
    /// Tick on the wall clock instead of lockstep (process mode).
    #[arg(long)]
    pub realtime: bool,
    /// Parameters laid over the scenario (a file written by `coordfield tune`, or a folder
    /// with `<algorithm>.toml`).
    #[arg(long, value_name = "FILE|DIR")]
    pub params: Option<PathBuf>,
    /// Output folder (default `out/run-<timestamp>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// An instruction released at the start (repeatable); parsed by `--backend`.
    #[arg(long = "instruction", value_name = "TEXT")]
    pub instructions: Vec<String>,
    /// Parser backend for `--instruction` and for scenario instructions without tasks.
    #[arg(long, value_enum, default_value_t = BackendName::Embedded)]
    pub backend: BackendName,
    #[command(flatten)]
    pub output: OutputArgs,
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
    #[command(flatten)]
    pub network: NetworkArgs,
}

/// Agents on other hosts (`coordfield agents --connect` there; docs/guide/hosts.md).
#[derive(Debug, Clone, clap::Args)]
pub struct NetworkArgs {
    /// Listen for agents hosts at this Zenoh endpoint (`tcp/0.0.0.0:7447`).
    #[arg(long, value_name = "ENDPOINT", requires = "remote_uavs")]
    pub listen: Option<String>,
    /// The UAVs whose agents run on other hosts, `A-B`: not started here, waited for.
    #[arg(long, value_name = "A-B", requires = "listen")]
    pub remote_uavs: Option<String>,
    /// The run id (default: a fresh one), so that other hosts can be told it beforehand.
    #[arg(long)]
    pub run_id: Option<String>,
    /// Give up an agents host that sends nothing for this long (ms): its UAVs are lost.
    #[arg(long, default_value_t = 1500)]
    pub host_timeout_ms: u64,
}

impl NetworkArgs {
    /// The remote agents these options declare, checked against a fleet of `n` UAVs.
    fn remote(&self, n: usize) -> Result<Option<episode::RemoteAgents>> {
        let (Some(listen), Some(uavs)) = (&self.listen, &self.remote_uavs) else { return Ok(None) };
        gateway::net::check_endpoint(listen).map_err(|e| bad(format!("--listen: {e}")))?;
        let uavs = gateway::parse_range(uavs).map_err(|e| bad(format!("--remote-uavs: {e}")))?;
        if *uavs.end() as usize >= n {
            return Err(bad(format!("--remote-uavs {}-{} is outside the fleet of {n}", uavs.start(), uavs.end())));
        }
        if !(100..=600_000).contains(&self.host_timeout_ms) {
            return Err(bad(format!("--host-timeout-ms must be 100 to 600000, got {}", self.host_timeout_ms)));
        }
        Ok(Some(episode::RemoteAgents {
            listen: listen.clone(),
            uavs,
            host_timeout: std::time::Duration::from_millis(self.host_timeout_ms),
        }))
    }
}

/// Run one episode and report on it.
pub fn run(mut args: RunArgs) -> Result<()> {
    let (mut sc, params) = scenario_of(&mut args)?;
    let specs = crate::instructions::resolve_instructions(&mut sc, &args.instructions, args.backend)?;
    let out = OutDir::claim(args.out.as_deref(), "run")?;
    // An earlier run's summary in this folder must not pass for this one's if this one fails.
    out.discard("summary.json")?;
    if !args.output.json {
        note(format_args!(
            "coordfield: {} UAVs, {} s, seed {}, mode {}, {} timed tasks -> {}",
            sc.n_uavs(),
            sc.duration_s,
            sc.seed,
            args.mode.name(),
            specs.len(),
            out.display()
        ));
    }
    let mut outcome = episode_of(&args, &sc, specs, &out)?;
    let mut report = RunReport::new(&sc, args.mode, args.realtime, &outcome, &out);
    report.params = params;
    if args.mavlink.mavlink.is_some() {
        report.mavlink = Some(mavlink_summary(&out));
    }
    if !args.no_figures {
        interrupt::check()?;
        // The same record in both modes: inproc hands it over, the world process wrote it.
        let trace = match outcome.trace.take() {
            Some(t) => *t,
            None => world::shell::read_trace(&out.join(world::shell::TRACE_FILE))?,
        };
        crate::figures::write_run_figures(&out, &trace)?;
        interrupt::check()?;
        crate::replay::write_replay(&trace, &out.join("replay.html"))?;
    }
    // Last, once everything else of the run is written: a run that failed leaves no summary.
    let summary = out.join("summary.json");
    super::write_file(&summary, serde_json::to_string_pretty(&report)?)?;
    args.output.print(&report, |out| print_human(out, &report)).inspect_err(|_| {
        let _ = std::fs::remove_file(&summary);
    })
}

/// The scenario with the command line's algorithm and `--params` (and the file used), the
/// options checked against each other (`--mavlink` switches to real time).
fn scenario_of(args: &mut RunArgs) -> Result<(Scenario, Option<String>)> {
    let algorithm = args.algorithm.available()?;
    if args.realtime && args.mode == Mode::Inproc {
        return Err(bad("--realtime needs --mode process"));
    }
    let mut sc = args.scenario.load()?;
    let mut used = None;
    if let Some(path) = &args.params {
        let Some(applied) = ParamsArg::open(path)?.for_algorithm(algorithm)? else {
            return Err(bad(format!("--params {} has no {}.toml", path.display(), algorithm.name())));
        };
        sc = applied.apply(&sc)?;
        used = Some(applied.path.display().to_string());
    }
    sc.algorithm = algorithm;
    if args.mavlink.mavlink.is_some() || args.mavlink.pose_source == uav_agent::mavlink::PoseSource::Mavlink {
        if args.mode == Mode::Inproc {
            return Err(bad("--mavlink needs --mode process (each agent process owns its link)"));
        }
        args.mavlink.validate(sc.n_uavs()).map_err(bad)?;
        args.realtime = true; // vehicles live in wall-clock time
    }
    if let Some((id, _)) = args.supervision.agent_faults.iter().find(|(id, _)| *id as usize >= sc.n_uavs()) {
        return Err(bad(format!("--agent-fault names agent {id}, but the run has {}", sc.n_uavs())));
    }
    if args.network.listen.is_some() && args.mavlink.mavlink.is_some() {
        return Err(bad("--mavlink with --listen is not supported: an agents host has no MAVLink options yet"));
    }
    if args.mode == Mode::Inproc && (args.network.listen.is_some() || args.network.run_id.is_some()) {
        return Err(bad("--listen and --run-id need --mode process"));
    }
    if let Some(id) = &args.network.run_id {
        ipc_types::channels::RunConfig::new(id, 1).map_err(|e| bad(format!("--run-id: {e}")))?;
    }
    if let Some(remote) = args.network.remote(sc.n_uavs())?
        && let Some((id, _)) = args.supervision.agent_faults.iter().find(|(id, _)| remote.uavs.contains(id))
    {
        return Err(bad(format!(
            "--agent-fault names agent {id}, which runs on another host (give it to `agents` there)"
        )));
    }
    if args.mode == Mode::Inproc && !args.supervision.agent_faults.is_empty() {
        return Err(bad("--agent-fault needs --mode process (it is a misbehaving agent process)"));
    }
    Ok((sc, used))
}

/// The episode in the layout of `--mode`.
fn episode_of(args: &RunArgs, sc: &Scenario, specs: Vec<world::sim::Pending>, out: &Path) -> Result<Outcome> {
    match args.mode {
        Mode::Inproc => {
            super::write_file(&out.join("scenario.toml"), sc.to_toml())?;
            episode::run_inproc(sc, specs, Some(out))
        }
        Mode::Process => {
            let mut agent_args = args.mavlink.to_args();
            if args.mavlink.mavlink.is_some() {
                let dir = out.to_str().ok_or_else(|| {
                    bad(format!("--mavlink needs an --out whose name is UTF-8, got {}", out.display()))
                })?;
                agent_args.extend(["--mavlink-out".to_owned(), dir.to_owned()]);
            }
            let opts = ProcessOptions {
                realtime: args.realtime,
                agent_args,
                run_id: args.network.run_id.clone(),
                remote: args.network.remote(sc.n_uavs())?,
            };
            let plan = episode::SupervisionPlan {
                policy: args.supervision.policy(),
                faults: args.supervision.agent_faults.clone(),
                ..Default::default()
            };
            // A real-time run lasts its duration in wall time: show how far it is.
            let _clock = args.realtime.then(|| crate::progress::WallClock::start(sc.duration_s, !args.output.json));
            episode::run_supervised(sc, specs, out, &opts, &plan)
        }
    }
}

/// The `mavlink` object of a `--mavlink` run: every link's counters summed
/// (`mavlink-<i>.json`), plus what the world did with the vehicles' poses.
fn mavlink_summary(out: &Path) -> serde_json::Value {
    let mut doc = uav_agent::mavlink_link::collect_stats(out);
    let world: serde_json::Value = ipc_types::files::read_text_capped(
        &out.join("world-result.json"),
        "the world's result",
        super::MAX_DOCUMENT_BYTES,
    )
    .ok()
    .and_then(|t| serde_json::from_str(&t).ok())
    .unwrap_or_default();
    for key in ["external_poses_applied", "external_poses_rejected", "vehicles_lost"] {
        doc[key] = world.get(key).cloned().unwrap_or(serde_json::Value::Null);
    }
    doc
}

/// The run's report for a reader.
fn print_human(out: &mut Out<impl std::io::Write>, r: &RunReport) -> Result<()> {
    let m = &r.metrics;
    out.line(format_args!("CoordField run — scenario {}, algorithm {}, mode {}", r.scenario, r.algorithm, r.mode))?;
    out.line(format_args!(
        "  UAVs {}   seed {}   {} s simulated in {:.1} s wall ({} ticks)",
        r.uavs, r.seed, r.duration_s, m.wall_time_s, r.ticks
    ))?;
    out.line(format_args!(
        "  tasks: {} released, {} completed, {} expired, {} live at the end, {} never served",
        r.tasks_released, r.tasks_completed, r.tasks_expired, r.tasks_live_at_end, m.tasks_never_served
    ))?;
    out.line(format_args!("  completion rate (CR)      {:>7.3}", m.completion_rate))?;
    out.line(format_args!("  coverage efficiency (CE)  {:>7.3}", m.coverage_efficiency))?;
    out.line(format_args!("  load balance (TLB, CV)    {:>7.3}   Jain {:.3}", m.load_balance_cv, m.jain_index))?;
    out.line(format_args!("  utilization (UUR)         {:>7.3}", m.utilization))?;
    out.line(format_args!(
        "  response time             mean {:.1} s, p95 {:.1} s",
        m.response_time_mean_s, m.response_time_p95_s
    ))?;
    out.line(format_args!("  distance per completed task {:.0} m", m.distance_per_completed_task_m))?;
    out.line(format_args!(
        "  min separation {:.1} m, building incursions {}",
        m.min_separation_m, m.building_incursions
    ))?;
    out.line(format_args!("  batteries: {} swapped, {} UAVs ran flat", m.battery_swaps, m.uavs_ran_flat))?;
    out.line(format_args!(
        "  tick wall time p50 {:.0} µs, p99 {:.0} µs; agent decision p50 {:.0} µs",
        r.tick_wall_us_p50, r.tick_wall_us_p99, r.decision_us_p50
    ))?;
    out.line(format_args!("  results in {}", r.out_dir))
}
