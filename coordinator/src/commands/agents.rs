//! `coordfield agents` (CONTRACT.md): run some of a run's agents on this host, for a world
//! that runs elsewhere (`coordfield run --listen … --remote-uavs …` there).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;

use crate::episode::{self, HostEnd, HostRun, SupervisionPlan};
use crate::outdir::OutDir;
use crate::output::{OutputArgs, bad, note};

/// `coordfield agents`.
#[derive(Debug, clap::Args)]
pub struct AgentsArgs {
    /// The hub's endpoint (`tcp/HOST:PORT`, as `run --listen` was given, with a reachable host).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: String,
    /// The run to join (printed by `run --listen`, or given to it with `--run-id`).
    #[arg(long)]
    pub run_id: String,
    /// The UAVs whose agents run here, `A-B` (within the run's `--remote-uavs`).
    #[arg(long, value_name = "A-B")]
    pub uavs: String,
    /// Give the run up when the hub sends nothing for this long once it is under way (s).
    #[arg(long, default_value_t = 10.0)]
    pub hub_timeout_s: f64,
    /// Wait this long for the hub to answer and for the first tick (s).
    #[arg(long, default_value_t = 60.0)]
    pub connect_timeout_s: f64,
    /// Output folder: the agents' logs (default `out/agents-<timestamp>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub supervision: crate::supervisor::SupervisionArgs,
    #[command(flatten)]
    pub output: OutputArgs,
}

/// A duration option of 0.1 s to a day.
fn seconds(name: &str, s: f64) -> Result<Duration> {
    Duration::try_from_secs_f64(s)
        .ok()
        .filter(|d| (Duration::from_millis(100)..=Duration::from_secs(86_400)).contains(d))
        .ok_or_else(|| bad(format!("--{name} must be 0.1 to 86400 s, got {}", citymap::scenario::Num(s))))
}

/// Join the run, supervise this host's agents to its end, and report.
pub fn run(args: AgentsArgs) -> Result<()> {
    gateway::net::check_endpoint(&args.connect).map_err(|e| bad(format!("--connect: {e}")))?;
    ipc_types::channels::RunConfig::new(&args.run_id, 1).map_err(|e| bad(format!("--run-id: {e}")))?;
    let uavs = gateway::parse_range(&args.uavs).map_err(|e| bad(format!("--uavs: {e}")))?;
    let host = HostRun {
        endpoint: args.connect.clone(),
        run_id: args.run_id.clone(),
        uavs,
        hub_timeout: seconds("hub-timeout-s", args.hub_timeout_s)?,
        connect_timeout: seconds("connect-timeout-s", args.connect_timeout_s)?,
    };
    if let Some((id, _)) = args.supervision.agent_faults.iter().find(|(id, _)| !host.uavs.contains(id)) {
        return Err(bad(format!("--agent-fault names agent {id}, which does not run on this host")));
    }
    let quiet = args.output.json;
    if !quiet {
        note(format_args!(
            "coordfield agents: joining run {} at {} for UAVs {}",
            host.run_id, host.endpoint, args.uavs
        ));
    }
    let (session, setup, scenario) = episode::join(&host).map_err(|e| bad(format!("{e:#}")))?;
    let out = OutDir::claim(args.out.as_deref(), "agents")?;
    if !quiet {
        note(format_args!(
            "coordfield agents: {} of the run's {} UAVs here, algorithm {}, logs in {}",
            host.uavs.end() - host.uavs.start() + 1,
            scenario.n_uavs(),
            scenario.algorithm.name(),
            out.display()
        ));
    }
    let plan = SupervisionPlan {
        policy: args.supervision.policy(),
        faults: args.supervision.agent_faults.clone(),
        ..Default::default()
    };
    let outcome = episode::run_host(&host, session, &setup, &scenario, &out, &plan)?;
    super::write_file(&out.join("agents-result.json"), serde_json::to_string_pretty(&outcome)?)?;
    args.output.print(&outcome, |o| {
        o.line(format_args!(
            "agents {}-{} of run {}: {} at tick {}; {} crashes, {} restarts; {} frames in, {} out; {} files left",
            outcome.uavs[0],
            outcome.uavs[1],
            outcome.run_id,
            match outcome.ended {
                HostEnd::Stopped => "the world said stop",
                HostEnd::HubLost => "the hub was lost",
            },
            outcome.last_tick.map_or("-".to_owned(), |t| t.to_string()),
            outcome.supervision.crashes,
            outcome.supervision.restarts,
            outcome.gateway.frames_in,
            outcome.gateway.frames_out,
            outcome.shm_leftovers
        ))
    })?;
    if outcome.ended == HostEnd::HubLost {
        anyhow::bail!("lost the hub at {}: no frame for {:.0} s", host.endpoint, host.hub_timeout.as_secs_f64());
    }
    Ok(())
}
