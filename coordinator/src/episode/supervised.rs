//! A process-mode episode under the supervisor, in named stages: the run's files
//! ([`RunFiles::prepare`]), the task specs and the planner ([`publish_specs`],
//! [`PlannerThread`]), the children ([`spawn_children`]), the health loop ([`watch`]: read
//! the ticks, reap, judge hangs, fire chaos actions, restart), and the finish (shutdown,
//! orphans, the world's result, the shared memory wiped).

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use citymap::scenario::Scenario;
use iceoryx2::port::update_connections::UpdateConnections;
use ipc_types::channels::{self, RunConfig};
use ipc_types::{FleetMsg, ServiceNames, TaskSpecMsg, TickMsg, uav_status};
use world::shell::WorldResult;
use world::sim::Pending;

use super::{ChaosAction, ChaosFired, ChaosKind, Outcome, ProcessOptions, SupervisionPlan};
use crate::output::note;
use crate::supervisor::{self, Role, SupervisionReport, Supervisor};

/// An agent is judged hung only once its current process has run this long (a restarted
/// agent needs a moment before its first command).
const HANG_GRACE: Duration = Duration::from_secs(2);

/// The world's result in the output folder.
const WORLD_RESULT: &str = "world-result.json";

/// How often the supervisor looks at its children and at the newest tick.
const POLL: Duration = Duration::from_millis(10);

/// Run an episode as a world process plus one agent process per UAV, supervised. The
/// resolved scenario is written to `out/scenario.toml` and every child logs to `out/logs/`.
pub fn run_process(scenario: &Scenario, specs: Vec<Pending>, out: &Path, opts: &ProcessOptions) -> Result<Outcome> {
    run_supervised(scenario, specs, out, opts, &SupervisionPlan::default())
}

/// [`run_process`] with a supervision plan: restart policy, injected faults, chaos actions.
pub fn run_supervised(
    scenario: &Scenario,
    specs: Vec<Pending>,
    out: &Path,
    opts: &ProcessOptions,
    plan: &SupervisionPlan,
) -> Result<Outcome> {
    let started = Instant::now();
    // From here to the wipe, an interrupt waits for this function to clean up.
    let _critical = crate::interrupt::Critical::enter();
    let files = RunFiles::prepare(scenario, out, opts.run_id.as_deref())?;
    let mut report = SupervisionReport::default();
    let result = supervise(scenario, specs, &files, opts, plan, &mut report);
    if result.is_err() {
        // The world may have written its result before the run failed: it must not pass for
        // the result of a run that succeeded.
        let _ = std::fs::remove_file(out.join(WORLD_RESULT));
    }
    // Whatever happened, the run's shared memory goes, and then its lease.
    supervisor::wipe_prefix(&files.prefix);
    let left = supervisor::leftovers(&files.prefix);
    drop(files.lease);
    if report.world_died {
        note(format_args!("coordfield: supervision: {report:?}"));
    }
    let Finished { world: r, plan_ms, fired } = result?;
    Ok(Outcome {
        summary: r.summary.clone(),
        wall_time_s: started.elapsed().as_secs_f64(),
        tick_wall_us_p50: r.tick_wall_us_p50,
        tick_wall_us_p99: r.tick_wall_us_p99,
        tick_wall_us_mean: r.tick_wall_us_mean,
        decision_us_p50: r.decision_us_p50,
        decision_us_p99: r.decision_us_p99,
        decision_us_mean: r.decision_us_mean,
        shm_leftovers: left,
        orphan_processes: report.orphan_processes as usize,
        run_id: Some(files.run_id),
        plan_ms,
        trace: None,
        supervision: report,
        world: Some(Box::new(r)),
        chaos_fired: fired,
    })
}

/// The files of a run, written before any child starts.
#[derive(Debug)]
pub(super) struct RunFiles {
    /// This executable: the world and the agents are it, run with the hidden `world` and
    /// `agent` subcommands (one binary to build and ship, always of one version).
    pub(super) me: PathBuf,
    pub(super) run_id: String,
    /// The prefix of every shared-memory file of the run.
    pub(super) prefix: String,
    pub(super) out: PathBuf,
    pub(super) logs: PathBuf,
    pub(super) scenario: PathBuf,
    /// Held for the life of the run: it tells a sweep that the run is alive.
    pub(super) lease: crate::runs::Lease,
}

impl RunFiles {
    /// A fresh run id (or `run_id`) and its lease (after the sweep of dead runs' leftovers); `out/logs/`,
    /// `out/scenario.toml` and `out/run-id` written, and what an earlier run in the same
    /// folder left of the world's outputs removed, so that nothing of it can pass for this
    /// run's.
    pub(super) fn prepare(scenario: &Scenario, out: &Path, run_id: Option<&str>) -> Result<Self> {
        let me = std::env::current_exe().context("cannot locate the coordfield executable")?;
        super::raise_fd_limit(scenario.n_uavs());
        let run_id = run_id.map_or_else(super::new_run_id, str::to_owned);
        let lease = crate::runs::Lease::take(&run_id, out)?;
        let prefix = RunConfig::file_prefix(&run_id);
        for stale in [WORLD_RESULT, world::shell::TRACE_FILE, "trajectories.csv", "tasks.csv"] {
            let _ = std::fs::remove_file(out.join(stale));
        }
        let logs = out.join("logs");
        if logs.symlink_metadata().is_ok_and(|m| m.file_type().is_symlink()) {
            // A link planted in place of the folder would put the logs outside `out`.
            std::fs::remove_file(&logs).with_context(|| format!("cannot remove the link {}", logs.display()))?;
        }
        std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
        let scenario_path = out.join("scenario.toml");
        crate::commands::write_file(&scenario_path, scenario.to_toml())?;
        crate::commands::write_file(&out.join("run-id"), format!("{run_id}\n"))?;
        Ok(Self { me, run_id, prefix, out: out.to_path_buf(), logs, scenario: scenario_path, lease })
    }

    /// The arguments every child gets, then `extra`.
    /// Paths go as they are (an `--out` whose name is not UTF-8 included).
    pub(super) fn common_args(&self, extra: &[OsString]) -> Vec<OsString> {
        let mut a: Vec<OsString> =
            vec!["--run-id".into(), self.run_id.clone().into(), "--scenario".into(), self.scenario.clone().into()];
        a.extend_from_slice(extra);
        a
    }
}

/// What a supervised episode that ran to its end leaves.
#[derive(Debug)]
struct Finished {
    world: WorldResult,
    plan_ms: Vec<f64>,
    fired: Vec<ChaosFired>,
}

/// The episode from the task specs to the world's result; `report` collects the health
/// counters whatever happens.
fn supervise(
    scenario: &Scenario,
    specs: Vec<Pending>,
    files: &RunFiles,
    opts: &ProcessOptions,
    plan: &SupervisionPlan,
    report: &mut SupervisionReport,
) -> Result<Finished> {
    let n = scenario.n_uavs();
    let rc = RunConfig::new(&files.run_id, n)?;
    let (world_end, plan_ms, fired) = {
        let node = rc.node(ServiceNames::COORDINATOR_NODE)?;
        let spec_pub = publish_specs(&rc, &node, &specs)?;
        let planner = PlannerThread::start(scenario, &files.run_id)?;
        let tick_sub = channels::subscriber(&rc.tick(&node)?, &rc.names.tick)?;
        let fleet_sub = channels::subscriber(&rc.fleet(&node)?, &rc.names.fleet)?;
        let hub = match &opts.remote {
            Some(remote) => Some(super::remote::start_hub(scenario, files, opts, remote)?),
            None => None,
        };
        let mut sup = spawn_children(files, n, opts, plan)?;
        let mut health = Health::new(sup.children.len(), n, plan);
        let ports = Ports { tick_sub: &tick_sub, fleet_sub: &fleet_sub, spec_pub: &spec_pub, rc: &rc };
        let world_end = match watch(&mut sup, &mut health, &ports, plan, report) {
            Watched::WorldEnded(r) => r,
            Watched::Abort(e) => return Err(e),
        };
        sup.kill_hung();
        sup.shutdown(Duration::from_secs(3));
        health.on_shut_down(&sup, plan);
        if let Some(hub) = hub {
            super::remote::stop_hub(hub, &files.out)?;
        }
        let world_end = world_end.and_then(|()| health.no_agent_failed(&sup));
        (world_end, planner.stop(), health.fired)
    };
    wait_for_children_gone(&files.run_id, &rc, report);
    world_end?;
    let path = files.out.join(WORLD_RESULT);
    let text = ipc_types::files::read_text_capped(&path, "the world's result", crate::commands::MAX_DOCUMENT_BYTES)?;
    let world = serde_json::from_str(&text).with_context(|| format!("{} is not a world result", path.display()))?;
    Ok(Finished { world, plan_ms, fired })
}

/// Publish the run's task specs, then the end marker (the service keeps them for a late
/// world).
fn publish_specs(
    rc: &RunConfig,
    node: &iceoryx2::prelude::Node<channels::Svc>,
    specs: &[Pending],
) -> Result<channels::Pub<TaskSpecMsg>> {
    let spec_pub = channels::publisher(&rc.task_spec(node)?, &rc.names.task_spec)?;
    let total = specs.len() as u32;
    for (i, p) in specs.iter().enumerate() {
        channels::send_copy(&spec_pub, world::wire::spec_to_msg(p, i as u32, total))
            .context("cannot publish task spec")?;
    }
    channels::send_copy(&spec_pub, world::wire::spec_end(total)).context("cannot publish task specs")?;
    Ok(spec_pub)
}

/// The planning agent of a centralized baseline, in its own thread of this process.
#[derive(Debug)]
struct PlannerThread {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<Vec<f64>>>>,
}

impl PlannerThread {
    /// The planner of `scenario`'s algorithm, if it is centralized.
    fn start(scenario: &Scenario, run_id: &str) -> Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let handle = match super::allocator_of(scenario)? {
            Some(alloc) => {
                let (sc, rid, flag) = (scenario.clone(), run_id.to_owned(), Arc::clone(&stop));
                Some(std::thread::spawn(move || {
                    super::planner_loop::run(&sc, &rid, alloc, &flag, sc.planner.kill_at_s)
                }))
            }
            None => None,
        };
        Ok(Self { stop, handle })
    }

    /// Stop the planner; its re-plan compute times (ms), none if it failed.
    fn stop(self) -> Vec<f64> {
        self.stop.store(true, Ordering::SeqCst);
        match self.handle.map(JoinHandle::join) {
            None => Vec::new(),
            Some(Ok(Ok(ms))) => ms,
            Some(Ok(Err(e))) => {
                note(format_args!("coordfield: planner: {e:#}"));
                Vec::new()
            }
            Some(Err(_)) => {
                note("coordfield: the planner thread panicked");
                Vec::new()
            }
        }
    }
}

/// Start the world, then one agent per UAV (with its injected fault, if any).
fn spawn_children(files: &RunFiles, n: usize, opts: &ProcessOptions, plan: &SupervisionPlan) -> Result<Supervisor> {
    let mut sup = Supervisor::default();
    let mut world_args: Vec<OsString> = vec!["world".into()];
    world_args.extend(files.common_args(&["--out".into(), files.out.clone().into()]));
    if opts.realtime {
        world_args.push("--realtime".into());
    }
    sup.spawn(Role::World, &files.me, &world_args, &files.logs.join("world.log"))?;
    let remote = opts.remote.as_ref().map(|r| r.uavs.clone());
    let local = (0..n as u32).filter(|i| !remote.as_ref().is_some_and(|r| r.contains(i)));
    spawn_agents(&mut sup, files, local, opts, plan)?;
    Ok(sup)
}

/// Start one agent per id of `ids` (each with its injected fault, if any).
pub(super) fn spawn_agents(
    sup: &mut Supervisor,
    files: &RunFiles,
    ids: impl Iterator<Item = u32>,
    opts: &ProcessOptions,
    plan: &SupervisionPlan,
) -> Result<()> {
    for i in ids {
        let mut agent_args: Vec<OsString> = vec!["agent".into()];
        agent_args.extend(files.common_args(&["--id".into(), i.to_string().into()]));
        agent_args.extend(opts.agent_args.iter().map(OsString::from));
        if plan.agent_stats {
            agent_args.push("--stats".into());
            agent_args.push(files.logs.join(format!("agent-{i}.stats.json")).into());
        }
        let fault: Vec<OsString> = plan
            .faults
            .iter()
            .filter(|(id, _)| *id == i)
            .flat_map(|(_, f)| [OsString::from("--fault"), f.into()])
            .collect();
        sup.spawn_with(Role::Agent(i), &files.me, &agent_args, &fault, &files.logs.join(format!("agent-{i}.log")))?;
    }
    Ok(())
}

/// The ports the health loop reads and keeps connected.
struct Ports<'a> {
    tick_sub: &'a channels::Sub<TickMsg>,
    fleet_sub: &'a channels::Sub<FleetMsg>,
    spec_pub: &'a channels::Pub<TaskSpecMsg>,
    rc: &'a RunConfig,
}

/// How the health loop ended.
enum Watched {
    /// The world process ended (`Err`: it died); the children are shut down next.
    WorldEnded(Result<()>),
    /// Ctrl-C, or a replacement that could not start: leave at once.
    Abort(anyhow::Error),
}

/// What the supervisor knows of its children while the episode runs.
#[derive(Debug)]
pub(super) struct Health {
    /// Per child: when its current process started, and whether it has flown its UAV yet.
    started_at: Vec<Instant>,
    seen_alive: Vec<bool>,
    /// Children to restart, and when at the earliest.
    pending: Vec<(usize, Instant)>,
    /// Per UAV: its status in the newest tick.
    statuses: Vec<u8>,
    /// The newest tick and its sim time.
    pub(super) seen: Option<(u64, f64)>,
    /// The world's stop tick has been seen.
    pub(super) stopped: bool,
    /// The chaos plan, and whether each action has fired.
    chaos: Vec<(ChaosAction, bool)>,
    fired: Vec<ChaosFired>,
    /// Agents without an injected fault that ended with a failure: they fail the run.
    failed: Vec<(u32, std::process::ExitStatus)>,
}

/// The health loop: until the world ends, read the newest tick, reap the children that
/// ended, fire the chaos actions that are due, judge hangs, start replacements.
fn watch(
    sup: &mut Supervisor,
    health: &mut Health,
    ports: &Ports<'_>,
    plan: &SupervisionPlan,
    report: &mut SupervisionReport,
) -> Watched {
    loop {
        if crate::interrupt::requested() {
            sup.shutdown(Duration::from_millis(200));
            return Watched::Abort(crate::interrupt::Interrupted.into());
        }
        let _ = ports.spec_pub.update_connections();
        health.read_ticks(ports.tick_sub, ports.fleet_sub);
        let ended = sup.reap();
        if let Some((_, status)) = ended.iter().find(|(r, _)| *r == Role::World) {
            if status.success() {
                return Watched::WorldEnded(Ok(()));
            }
            report.world_died = true;
            let tail = sup.log_tail(Role::World, 5);
            let e = anyhow::anyhow!("the world process died ({status}); every agent was stopped:\n{tail}");
            return Watched::WorldEnded(Err(e));
        }
        let now = Instant::now();
        health.on_ended(sup, &ended, now, plan, ports.rc, report);
        if let Some((tick, t)) = health.seen {
            health.fire_chaos(sup, tick, t);
            health.judge_hangs(sup, plan, report);
        }
        if let Err(e) = health.restart_due(sup, now, report) {
            return Watched::Abort(e);
        }
        // Polled, not woken by every tick: the supervisor should not compete with the
        // agents for the CPU at each tick. Faster while a chaos plan is pending.
        std::thread::sleep(if health.chaos.iter().any(|(_, f)| !*f) { Duration::from_millis(1) } else { POLL });
    }
}

impl Health {
    pub(super) fn new(children: usize, n_uavs: usize, plan: &SupervisionPlan) -> Self {
        Self {
            started_at: vec![Instant::now(); children],
            seen_alive: vec![false; children],
            pending: Vec::new(),
            statuses: vec![uav_status::ALIVE; n_uavs],
            seen: None,
            stopped: false,
            chaos: plan.chaos.iter().map(|a| (*a, false)).collect(),
            fired: Vec::new(),
            failed: Vec::new(),
        }
    }

    /// After the shutdown: an agent without an injected fault that exited with an error code
    /// of its own (not by the supervisor's signals) failed too.
    pub(super) fn on_shut_down(&mut self, sup: &Supervisor, plan: &SupervisionPlan) {
        for c in &sup.children {
            let (Role::Agent(id), Some(status)) = (c.role, c.exit) else { continue };
            let own_error = status.code().is_some_and(|code| code != 0);
            if own_error
                && !c.killed_by_us
                && !plan.injects_a_fault_into(id)
                && !self.failed.iter().any(|(i, _)| *i == id)
            {
                self.failed.push((id, status));
            }
        }
    }

    /// `Err` naming the agents that failed without an injected fault, with the last line of
    /// the first one's log: the run's results cannot be trusted.
    pub(super) fn no_agent_failed(&self, sup: &Supervisor) -> Result<()> {
        let Some((first, status)) = self.failed.first() else { return Ok(()) };
        let ids: Vec<String> = self.failed.iter().map(|(id, _)| id.to_string()).collect();
        let last = sup.log_tail(Role::Agent(*first), 1);
        let why = if last.trim().is_empty() { String::new() } else { format!("; agent {first}: {}", last.trim()) };
        anyhow::bail!(
            "{} agent process(es) failed without an injected fault (agents {}; agent {first}: {status}){why}",
            self.failed.len(),
            ids.join(", ")
        )
    }

    /// Take every tick published since the last look (the newest tick, the stop) and the
    /// UAVs' statuses from the fleet's view (the world's, or on an agents host its gateway's
    /// for its own UAVs).
    pub(super) fn read_ticks(&mut self, tick_sub: &channels::Sub<TickMsg>, fleet_sub: &channels::Sub<FleetMsg>) {
        while let Ok(Some(sample)) = tick_sub.receive() {
            let m: &TickMsg = &sample;
            if m.version == ipc_types::PROTOCOL_VERSION && m.flags & ipc_types::tick_flags::STOP != 0 {
                self.stopped = true;
            } else if m.version == ipc_types::PROTOCOL_VERSION {
                self.seen = Some((m.tick, m.sim_time));
            }
        }
        while let Ok(Some(sample)) = fleet_sub.receive() {
            if sample.version != ipc_types::PROTOCOL_VERSION {
                continue;
            }
            for u in sample.entries() {
                if let Some(s) = self.statuses.get_mut(u.id as usize) {
                    *s = u.status;
                }
            }
        }
    }

    /// Agents that ended without the world's stop tick: count the crash, sweep the dead
    /// nodes, schedule a restart if the policy allows one.
    pub(super) fn on_ended(
        &mut self,
        sup: &Supervisor,
        ended: &[(Role, std::process::ExitStatus)],
        now: Instant,
        plan: &SupervisionPlan,
        rc: &RunConfig,
        report: &mut SupervisionReport,
    ) {
        for (role, status) in ended {
            let Some(idx) = sup.index_of(*role) else { continue };
            let c = &sup.children[idx];
            if status.success() {
                continue; // it saw the world's stop tick
            }
            if !c.killed_by_us {
                report.crashes += 1;
                note(format_args!("coordfield: {role} ended ({status})"));
                if let Role::Agent(id) = role
                    && !plan.injects_a_fault_into(*id)
                {
                    self.failed.push((*id, *status));
                }
            }
            report.cleanups += supervisor::sweep_dead_nodes(&rc.config);
            if plan.policy.allows(c.restarts) {
                self.pending.push((idx, now + plan.policy.delay()));
            }
        }
    }

    /// Signal the agents whose chaos action is due at sim time `t` (tick `tick`).
    pub(super) fn fire_chaos(&mut self, sup: &Supervisor, tick: u64, t: f64) {
        for (a, fired) in self.chaos.iter_mut().filter(|(a, f)| !*f && t >= a.at_s) {
            let sig = match a.kind {
                ChaosKind::Kill => libc::SIGKILL,
                ChaosKind::Stop => libc::SIGSTOP,
            };
            sup.signal(Role::Agent(a.id), sig);
            *fired = true;
            self.fired.push(ChaosFired { id: a.id, kind: a.kind, tick, t });
        }
    }

    /// Health from the world's per-tick deadline: an agent whose process is alive but whose
    /// UAV the world put on hold (or gave up) is hung; it is killed when it may be replaced.
    pub(super) fn judge_hangs(&mut self, sup: &mut Supervisor, plan: &SupervisionPlan, report: &mut SupervisionReport) {
        for (i, &st) in self.statuses.iter().enumerate() {
            let Some(idx) = sup.index_of(Role::Agent(i as u32)) else { continue };
            let c = &mut sup.children[idx];
            if st == uav_status::ALIVE && c.exit.is_none() {
                self.seen_alive[idx] = true;
            }
            let unhealthy = st == uav_status::HOLDING || st == uav_status::LOST;
            // Judged only once this incarnation flew its UAV (a restarted agent starts on a
            // lost UAV) and had time to start.
            if unhealthy
                && c.exit.is_none()
                && !c.hung
                && self.seen_alive[idx]
                && self.started_at[idx].elapsed() > HANG_GRACE
            {
                c.hung = true;
                report.hangs += 1;
                note(format_args!("coordfield: agent {i} is hung (its UAV is on hold)"));
                if plan.policy.allows(c.restarts) {
                    c.killed_by_us = true;
                    // SAFETY: kill(2) on our own unreaped child.
                    unsafe {
                        libc::kill(c.child.id() as libc::pid_t, libc::SIGKILL);
                    }
                }
            }
        }
    }

    /// Start the replacements that are due. A replacement starts once the delay has passed
    /// *and* the world has given the UAV up: it then rejoins a lost UAV, never races its dead
    /// predecessor for a live one.
    pub(super) fn restart_due(
        &mut self,
        sup: &mut Supervisor,
        now: Instant,
        report: &mut SupervisionReport,
    ) -> Result<()> {
        let lost = |idx: usize| match sup.children[idx].role {
            Role::Agent(i) => self.statuses.get(i as usize) == Some(&uav_status::LOST),
            Role::World => false,
        };
        let due: Vec<usize> = self.pending.iter().filter(|(i, at)| *at <= now && lost(*i)).map(|(i, _)| *i).collect();
        self.pending.retain(|(i, _)| !due.contains(i));
        for idx in due {
            sup.restart(idx)?;
            self.started_at[idx] = Instant::now();
            self.seen_alive[idx] = false;
            report.restarts += 1;
            note(format_args!("coordfield: {} restarted", sup.children[idx].role));
        }
        Ok(())
    }
}

/// After the shutdown: wait up to 2 s for every process of the run to be gone, count the
/// orphans, sweep the dead nodes.
pub(super) fn wait_for_children_gone(run_id: &str, rc: &RunConfig, report: &mut SupervisionReport) {
    let t_wait = Instant::now();
    while !supervisor::processes_of_run(run_id).is_empty() && t_wait.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(20));
    }
    report.orphan_processes = supervisor::processes_of_run(run_id).len() as u64;
    report.cleanups += supervisor::sweep_dead_nodes(&rc.config);
}
