//! Runs spread over hosts: the hub gateway of `run --listen`, and the whole of one agents
//! host (`coordfield agents --connect`): its set-up from the hub, its gateway, its
//! supervised agents and its clean-up.

use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use citymap::scenario::Scenario;
use gateway::StatsSnapshot;
use gateway::host::{Host, HostConfig};
use gateway::hub::{Hub, HubConfig};
use ipc_types::ServiceNames;
use ipc_types::channels::{self, RunConfig};
use serde::{Deserialize, Serialize};

use super::supervised::{Health, RunFiles, spawn_agents, wait_for_children_gone};
use super::{ProcessOptions, RemoteAgents, SupervisionPlan};
use crate::output::note;
use crate::supervisor::{self, SupervisionReport, Supervisor};

/// What the hub tells a host that asks for the run's set-up.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Setup {
    pub protocol: u32,
    pub coordfield_version: String,
    pub run_id: String,
    /// The resolved scenario, as the world reads it.
    pub scenario: String,
    pub realtime: bool,
    /// Extra arguments of every agent process.
    pub agent_args: Vec<String>,
}

/// The gateway counters of a run's network (`gateway.json`).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
pub struct GatewayReport {
    pub frames_out: u64,
    pub frames_in: u64,
    pub bytes_out: u64,
    pub bytes_in: u64,
    pub rejected: u64,
    pub unproxied_commands: u64,
    pub proxies_created: u64,
    pub proxies_dropped: u64,
    pub hosts_lost: u64,
    pub hosts_rejoined: u64,
    pub ticks: u64,
}

impl From<StatsSnapshot> for GatewayReport {
    fn from(s: StatsSnapshot) -> Self {
        Self {
            frames_out: s.frames_out,
            frames_in: s.frames_in,
            bytes_out: s.bytes_out,
            bytes_in: s.bytes_in,
            rejected: s.rejected,
            unproxied_commands: s.unproxied_commands,
            proxies_created: s.proxies_created,
            proxies_dropped: s.proxies_dropped,
            hosts_lost: s.hosts_lost,
            hosts_rejoined: s.hosts_rejoined,
            ticks: s.ticks,
        }
    }
}

/// Start the hub gateway of a run whose `remote` agents run elsewhere.
pub(super) fn start_hub(
    scenario: &Scenario,
    files: &RunFiles,
    opts: &ProcessOptions,
    remote: &RemoteAgents,
) -> Result<Hub> {
    let setup = Setup {
        protocol: ipc_types::PROTOCOL_VERSION,
        coordfield_version: env!("CARGO_PKG_VERSION").to_owned(),
        run_id: files.run_id.clone(),
        scenario: scenario.to_toml(),
        realtime: opts.realtime,
        agent_args: opts.agent_args.clone(),
    };
    let cfg = HubConfig {
        run_id: files.run_id.clone(),
        n_uavs: scenario.n_uavs(),
        latency_ticks: scenario.radio.longest_latency_ticks(),
        centralized: scenario.algorithm.is_centralized(),
        remote: remote.uavs.clone(),
        listen: remote.listen.clone(),
        setup: serde_json::to_vec(&setup)?,
        host_timeout: remote.host_timeout,
    };
    let hub = Hub::start(cfg).with_context(|| format!("cannot start the hub on {}", remote.listen))?;
    note(format_args!(
        "coordfield: run {} listens on {} for UAVs {}-{} (`coordfield agents --connect ENDPOINT --run-id {} --uavs A-B` on each host)",
        files.run_id,
        remote.listen,
        remote.uavs.start(),
        remote.uavs.end(),
        files.run_id
    ));
    Ok(hub)
}

/// Stop the hub (after a moment, so that the world's stop reaches every host) and write its
/// counters to `out/gateway.json`.
pub(super) fn stop_hub(hub: Hub, out: &Path) -> Result<()> {
    std::thread::sleep(Duration::from_millis(200));
    let stats = GatewayReport::from(hub.stop()?);
    crate::commands::write_file(&out.join("gateway.json"), serde_json::to_string_pretty(&stats)?)
}

/// One agents host: the hub's run, the UAVs run here, and when to give the hub up.
#[derive(Debug)]
pub struct HostRun {
    pub endpoint: String,
    pub run_id: String,
    pub uavs: RangeInclusive<u32>,
    /// Give the hub up when no frame came for this long once the run is under way.
    pub hub_timeout: Duration,
    /// Wait this long for the hub to answer, and for the first tick.
    pub connect_timeout: Duration,
}

/// How an agents host's part of the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum HostEnd {
    /// The world said stop.
    Stopped,
    /// The hub went silent for longer than the hub timeout.
    HubLost,
}

/// What an agents host reports (`agents-result.json`, `--json`).
#[derive(Debug, Clone, Serialize)]
pub struct HostOutcome {
    pub run_id: String,
    /// This host's own iceoryx2 namespace.
    pub local_run_id: String,
    pub uavs: [u32; 2],
    pub ended: HostEnd,
    /// The newest tick seen.
    pub last_tick: Option<u64>,
    pub supervision: SupervisionReport,
    pub gateway: GatewayReport,
    pub shm_leftovers: usize,
    pub orphan_processes: usize,
    pub wall_time_s: f64,
    pub out_dir: PathBuf,
}

/// Ask the hub for the run's set-up: the session to it and the checked set-up.
pub fn join(host: &HostRun) -> Result<(Arc<gateway::net::Session>, Setup, Scenario)> {
    let (session, bytes) = gateway::host::connect(&host.endpoint, &host.run_id, &host.uavs, host.connect_timeout)?;
    let setup: Setup = serde_json::from_slice(&bytes).context("the hub's set-up is not a CoordField set-up")?;
    if setup.protocol != ipc_types::PROTOCOL_VERSION {
        bail!(
            "the hub speaks protocol {}, this coordfield speaks {} (run the same build on every host)",
            setup.protocol,
            ipc_types::PROTOCOL_VERSION
        );
    }
    let scenario = Scenario::parse(&setup.scenario).context("the hub's scenario")?;
    if *host.uavs.end() as usize >= scenario.n_uavs() {
        bail!("--uavs {}-{} is outside the run's {} UAVs", host.uavs.start(), host.uavs.end(), scenario.n_uavs());
    }
    Ok((session, setup, scenario))
}

/// Run this host's agents of the hub's run to its end: a local namespace and lease, the
/// gateway, the agents supervised under `plan`, then the clean-up, whatever happened.
pub fn run_host(
    host: &HostRun,
    session: Arc<gateway::net::Session>,
    setup: &Setup,
    scenario: &Scenario,
    out: &Path,
    plan: &SupervisionPlan,
) -> Result<HostOutcome> {
    let started = Instant::now();
    let _critical = crate::interrupt::Critical::enter();
    let files = RunFiles::prepare(scenario, out, None)?;
    let mut report = SupervisionReport::default();
    let result = supervise_host(host, session, setup, scenario, &files, plan, &mut report);
    supervisor::wipe_prefix(&files.prefix);
    let left = supervisor::leftovers(&files.prefix);
    drop(files.lease);
    let (ended, last_tick, gateway) = result?;
    Ok(HostOutcome {
        run_id: host.run_id.clone(),
        local_run_id: files.run_id,
        uavs: [*host.uavs.start(), *host.uavs.end()],
        ended,
        last_tick,
        supervision: report,
        gateway,
        shm_leftovers: left,
        orphan_processes: report.orphan_processes as usize,
        wall_time_s: started.elapsed().as_secs_f64(),
        out_dir: out.to_path_buf(),
    })
}

/// The supervised part of [`run_host`].
fn supervise_host(
    host: &HostRun,
    session: Arc<gateway::net::Session>,
    setup: &Setup,
    scenario: &Scenario,
    files: &RunFiles,
    plan: &SupervisionPlan,
    report: &mut SupervisionReport,
) -> Result<(HostEnd, Option<u64>, GatewayReport)> {
    let n = scenario.n_uavs();
    let rc = RunConfig::new(&files.run_id, n)?;
    let (ended, last_tick, stats, failed) = {
        let node = rc.node(ServiceNames::COORDINATOR_NODE)?;
        let tick_sub = channels::subscriber(&rc.tick(&node)?, &rc.names.tick)?;
        let fleet_sub = channels::subscriber(&rc.fleet(&node)?, &rc.names.fleet)?;
        let cfg = HostConfig {
            run_id: host.run_id.clone(),
            local_run_id: files.run_id.clone(),
            n_uavs: n,
            latency_ticks: scenario.radio.longest_latency_ticks(),
            centralized: scenario.algorithm.is_centralized(),
            uavs: host.uavs.clone(),
        };
        let gw = Host::start(cfg, session)?;
        let opts =
            ProcessOptions { realtime: setup.realtime, agent_args: setup.agent_args.clone(), ..Default::default() };
        let mut sup = Supervisor::default();
        spawn_agents(&mut sup, files, host.uavs.clone(), &opts, plan)?;
        let mut health = Health::new(sup.children.len(), n, plan);
        let watched = watch_host(host, &gw, &mut sup, &mut health, (&tick_sub, &fleet_sub), plan, &rc, report);
        sup.kill_hung();
        sup.shutdown(Duration::from_secs(3));
        health.on_shut_down(&sup, plan);
        let stats = gw.stop()?;
        let failed = health.no_agent_failed(&sup);
        (watched?, health.seen.map(|(t, _)| t), stats, failed)
    };
    wait_for_children_gone(&files.run_id, &rc, report);
    if ended == HostEnd::Stopped {
        failed?;
    }
    Ok((ended, last_tick, stats.into()))
}

/// The health loop of an agents host: until the world's stop (and the agents' exit) or the
/// hub's silence.
#[allow(clippy::too_many_arguments)]
fn watch_host(
    host: &HostRun,
    gw: &Host,
    sup: &mut Supervisor,
    health: &mut Health,
    (tick_sub, fleet_sub): (&channels::Sub<ipc_types::TickMsg>, &channels::Sub<ipc_types::FleetMsg>),
    plan: &SupervisionPlan,
    rc: &RunConfig,
    report: &mut SupervisionReport,
) -> Result<HostEnd> {
    let mut stopped_at: Option<Instant> = None;
    loop {
        crate::interrupt::check()?;
        health.read_ticks(tick_sub, fleet_sub);
        let ended = sup.reap();
        let now = Instant::now();
        health.on_ended(sup, &ended, now, plan, rc, report);
        if let Some((tick, t)) = health.seen {
            health.fire_chaos(sup, tick, t);
            health.judge_hangs(sup, plan, report);
        }
        health.restart_due(sup, now, report)?;
        if health.stopped {
            let at = *stopped_at.get_or_insert(now);
            if sup.running() == 0 || at.elapsed() > Duration::from_secs(3) {
                return Ok(HostEnd::Stopped);
            }
        }
        let limit = if health.seen.is_some() { host.hub_timeout } else { host.connect_timeout };
        if !health.stopped && gw.silent_for() > limit {
            note(format_args!(
                "coordfield agents: no frame from the hub for {:.1} s: giving the run up",
                gw.silent_for().as_secs_f64()
            ));
            return Ok(HostEnd::HubLost);
        }
        if gw.failed() {
            bail!("the gateway to the hub stopped");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}
