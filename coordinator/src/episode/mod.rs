//! One episode, in one process (`inproc`) or as a world process plus one process per UAV
//! (`process`). Both run the very same world and agent code.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use citymap::geom::{Vec2, v2};
use citymap::scenario::Scenario;
use iceoryx2::port::update_connections::UpdateConnections;
use ipc_types::channels::{self, RunConfig};
use ipc_types::{AgentState, MAX_TASKS, ServiceNames, TickMsg};
use uav_agent::decide::{Agent, Observation, select_neighbours};
use world::metrics::{Summary, quantile};
use world::shell::WorldResult;
use world::sim::{self, Env, Pending};

use crate::supervisor::{self, RestartPolicy, Role, SupervisionReport, Supervisor};

/// What one episode produced.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub summary: Summary,
    pub wall_time_s: f64,
    pub tick_wall_us_p50: f64,
    pub tick_wall_us_p99: f64,
    pub decision_us_p50: f64,
    pub decision_us_p99: f64,
    pub decision_us_mean: f64,
    /// Process mode: files of the run left in shared memory after cleanup.
    pub shm_leftovers: usize,
    /// Process mode: children still alive after shutdown.
    pub orphan_processes: usize,
    /// Process mode: the run id (the namespace of its services and files).
    pub run_id: Option<String>,
    /// Centralized baselines: compute time of each re-plan (ms).
    pub plan_ms: Vec<f64>,
    /// Inproc runs with an output folder: the recorded trace (process mode: the world wrote it
    /// to `out/trace.cftrace`).
    pub trace: Option<Box<world::trace::Trace>>,
    /// Process mode: the supervisor's health counters.
    pub supervision: SupervisionReport,
    /// Process mode: the world's own result (IPC counters, UAV events, latency).
    pub world: Option<Box<WorldResult>>,
    /// Process mode: the faults the chaos plan injected, as they fired.
    pub chaos_fired: Vec<ChaosFired>,
}

/// Run an episode with every agent in this process (no IPC). Writes `trajectories.csv` and the
/// trace to `out` when given (and returns the trace in the outcome).
pub fn run_inproc(scenario: &Scenario, specs: Vec<Pending>, out: Option<&Path>) -> Result<Outcome> {
    let started = Instant::now();
    let env = Env::new(scenario.clone());
    let mut state = sim::init(&env);
    sim::queue_specs(&mut state, specs);
    let n = state.uavs.len();
    let mut agents: Vec<Agent> = (0..n as u32)
        .map(|i| Agent::new(i, scenario, Arc::clone(&env.city)).context("fleet entry"))
        .collect::<Result<_>>()?;
    let mut log = match out {
        Some(dir) => Some(world::shell::TrajectoryLog::new(dir, &env)?),
        None => None,
    };
    let mut msg = Box::new(TickMsg::EMPTY);
    let mut prev: Vec<AgentState> = Vec::new();
    let mut next: Vec<AgentState> = Vec::with_capacity(n);
    let mut cmds: Vec<Option<Vec2>> = vec![None; n];
    let mut tick_us = Vec::new();
    let mut decision_us = Vec::new();
    let mut planner = if scenario.algorithm.is_centralized() {
        let alloc = crate::planner::allocator_for(scenario.algorithm)
            .with_context(|| format!("algorithm {} is not built yet", scenario.algorithm.name()))?;
        Some(crate::planner::Planner::new(scenario, Arc::clone(&env.city), alloc))
    } else {
        None
    };
    let mut current_plan: Vec<u32> = vec![ipc_types::NONE_ID; n];
    let mut plan_ms: Vec<f64> = Vec::new();
    while !sim::finished(&state, &env) {
        let t0 = Instant::now();
        if let Some(l) = log.as_mut() {
            l.record(&state);
        }
        sim::fill_tick(&state, &env, false, &mut msg);
        let tasks = &msg.tasks[..(msg.n_tasks as usize).min(MAX_TASKS)];
        next.clear();
        for (i, agent) in agents.iter_mut().enumerate() {
            let me = msg.uavs[i];
            let neighbours = select_neighbours(
                prev.iter(),
                &me,
                msg.tick,
                scenario.comm_radius_m,
                scenario.packet_loss,
                scenario.seed,
            );
            let assignment = planner.as_ref().map(|_| current_plan.get(i).copied().unwrap_or(ipc_types::NONE_ID));
            let obs = Observation {
                tick: msg.tick,
                sim_time: msg.sim_time,
                dt: msg.dt,
                me,
                tasks,
                neighbours: &neighbours,
                assignment,
            };
            let d0 = Instant::now();
            let decision = agent.decide(&obs);
            decision_us.push(d0.elapsed().as_secs_f64() * 1e6);
            next.push(decision.state);
            cmds[i] = Some(v2(decision.command.vel[0], decision.command.vel[1]));
        }
        std::mem::swap(&mut prev, &mut next);
        if let Some(p) = planner.as_mut() {
            // Planned from this tick, used from the next (as in process mode).
            let p0 = Instant::now();
            let outcome = p.on_tick(&msg);
            if outcome.replanned {
                plan_ms.push(p0.elapsed().as_secs_f64() * 1e3);
            }
            current_plan = outcome.task_of;
        }
        sim::step(&mut state, &env, &cmds);
        tick_us.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    let trace = match log {
        Some(mut l) => {
            l.record(&state);
            Some(Box::new(l.finish()?))
        }
        None => None,
    };
    if let Some(dir) = out {
        let path = dir.join("tasks.csv");
        std::fs::write(&path, sim::task_csv(&sim::task_table(&state)))
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(Outcome {
        summary: sim::summary(&state, &env),
        wall_time_s: started.elapsed().as_secs_f64(),
        tick_wall_us_p50: quantile(&tick_us, 0.5),
        tick_wall_us_p99: quantile(&tick_us, 0.99),
        decision_us_p50: quantile(&decision_us, 0.5),
        decision_us_p99: quantile(&decision_us, 0.99),
        decision_us_mean: world::metrics::mean(&decision_us),
        shm_leftovers: 0,
        orphan_processes: 0,
        run_id: None,
        plan_ms,
        trace,
        supervision: SupervisionReport::default(),
        world: None,
        chaos_fired: Vec::new(),
    })
}

/// A run id unique on this machine (short: it becomes a file-name prefix).
pub fn new_run_id() -> String {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
    let mix = (nanos as u64) ^ (u64::from(std::process::id()) << 40);
    format!("r{:012x}", mix & 0xffff_ffff_ffff)
}

/// Options of a process-mode episode.
#[derive(Debug, Clone, Default)]
pub struct ProcessOptions {
    pub realtime: bool,
    /// Extra arguments for every agent process (the `--mavlink*` options).
    pub agent_args: Vec<String>,
}

/// What the supervisor does to an agent in a chaos plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ChaosKind {
    /// SIGKILL: the process dies at once, its iceoryx2 node is left dead.
    Kill,
    /// SIGSTOP: the process hangs, its node stays alive.
    Stop,
}

/// One fault of a chaos plan: do `kind` to agent `id` once the world's sim time reaches `at_s`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ChaosAction {
    pub at_s: f64,
    pub id: u32,
    pub kind: ChaosKind,
}

/// A chaos action as it fired: the newest tick the supervisor had seen at that moment.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ChaosFired {
    pub id: u32,
    pub kind: ChaosKind,
    pub tick: u64,
    pub t: f64,
}

/// How the supervisor looks after a process-mode episode.
#[derive(Debug, Clone, PartialEq)]
pub struct SupervisionPlan {
    pub policy: RestartPolicy,
    /// `(agent id, fault)` passed as `--fault` to that agent's first start.
    pub faults: Vec<(u32, String)>,
    pub chaos: Vec<ChaosAction>,
    /// Agents write latency histograms to `out/logs/agent-<id>.stats.json`.
    pub agent_stats: bool,
}

impl Default for SupervisionPlan {
    fn default() -> Self {
        Self { policy: RestartPolicy::Never, faults: Vec::new(), chaos: Vec::new(), agent_stats: false }
    }
}

/// An agent is judged hung only once its current process has run this long (a restarted
/// agent needs a moment before its first command).
const HANG_GRACE: Duration = Duration::from_secs(2);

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
    // The world and the agents are this same executable run with the hidden `world` and
    // `agent` subcommands: one binary to build and ship, always of one version.
    let me = std::env::current_exe().context("cannot locate the coordfield executable")?;
    let n = scenario.n_uavs();
    raise_fd_limit(n);
    let run_id = new_run_id();
    let prefix = RunConfig::file_prefix(&run_id);
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let scenario_path = out.join("scenario.toml");
    std::fs::write(&scenario_path, scenario.to_toml())
        .with_context(|| format!("cannot write {}", scenario_path.display()))?;
    std::fs::write(out.join("run-id"), format!("{run_id}\n"))
        .with_context(|| format!("cannot write {}", out.display()))?;
    let interrupted = supervisor::interrupt_flag();
    let plan_ms_out: std::sync::Mutex<Vec<f64>> = std::sync::Mutex::new(Vec::new());
    let mut report = SupervisionReport::default();
    let mut fired_out: Vec<ChaosFired> = Vec::new();

    let result = (|| -> Result<WorldResult> {
        let rc = RunConfig::new(&run_id, n)?;
        let node = rc.node(ServiceNames::COORDINATOR_NODE)?;
        let spec_pub = channels::publisher(&rc.task_spec(&node)?, &rc.names.task_spec)?;
        let total = specs.len() as u32;
        for (i, p) in specs.iter().enumerate() {
            channels::send_copy(&spec_pub, world::wire::spec_to_msg(p, i as u32, total))
                .map_err(|e| anyhow::anyhow!("cannot publish task spec: {e}"))?;
        }
        channels::send_copy(&spec_pub, world::wire::spec_end(total))
            .map_err(|e| anyhow::anyhow!("cannot publish task specs: {e}"))?;

        // Centralized baselines: the planning agent runs in its own thread of this process.
        let planner_stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let planner_thread = if scenario.algorithm.is_centralized() {
            let alloc = crate::planner::allocator_for(scenario.algorithm)
                .with_context(|| format!("algorithm {} is not built yet", scenario.algorithm.name()))?;
            let (sc, rid, stop) = (scenario.clone(), run_id.clone(), Arc::clone(&planner_stop));
            Some(std::thread::spawn(move || planner_loop(&sc, &rid, alloc, &stop)))
        } else {
            None
        };
        let tick_sub = channels::subscriber(&rc.tick(&node)?, &rc.names.tick)?;
        let mut sup = Supervisor::default();
        let common = |extra: &[String]| {
            let mut a = vec![
                "--run-id".to_owned(),
                run_id.clone(),
                "--scenario".to_owned(),
                scenario_path.display().to_string(),
            ];
            a.extend_from_slice(extra);
            a
        };
        let mut world_args = vec!["world".to_owned()];
        world_args.extend(common(&["--out".to_owned(), out.display().to_string()]));
        if opts.realtime {
            world_args.push("--realtime".to_owned());
        }
        sup.spawn(Role::World, &me, &world_args, &logs.join("world.log"))?;
        for i in 0..n as u32 {
            let mut agent_args = vec!["agent".to_owned()];
            agent_args.extend(common(&["--id".to_owned(), i.to_string()]));
            agent_args.extend_from_slice(&opts.agent_args);
            if plan.agent_stats {
                agent_args.push("--stats".to_owned());
                agent_args.push(logs.join(format!("agent-{i}.stats.json")).display().to_string());
            }
            let fault: Vec<String> = plan
                .faults
                .iter()
                .filter(|(id, _)| *id == i)
                .flat_map(|(_, f)| ["--fault".to_owned(), f.clone()])
                .collect();
            sup.spawn_with(Role::Agent(i), &me, &agent_args, &fault, &logs.join(format!("agent-{i}.log")))?;
        }
        let mut started_at: Vec<Instant> = vec![Instant::now(); sup.children.len()];
        let mut seen_alive: Vec<bool> = vec![false; sup.children.len()];
        let mut pending: Vec<(usize, Instant)> = Vec::new();
        let mut statuses: Vec<u8> = vec![ipc_types::uav_status::ALIVE; n];
        let mut seen: Option<(u64, f64)> = None;
        let mut chaos: Vec<(ChaosAction, bool)> = plan.chaos.iter().map(|a| (*a, false)).collect();
        let outcome = loop {
            if interrupted.load(std::sync::atomic::Ordering::SeqCst) {
                sup.shutdown(Duration::from_millis(200));
                bail!("interrupted");
            }
            let _ = spec_pub.update_connections();
            while let Ok(Some(sample)) = tick_sub.receive() {
                let m: &TickMsg = &sample;
                if m.version == ipc_types::PROTOCOL_VERSION && m.flags & ipc_types::tick_flags::STOP == 0 {
                    seen = Some((m.tick, m.sim_time));
                    for (s, u) in statuses.iter_mut().zip(&m.uavs) {
                        *s = u.status;
                    }
                }
            }
            let ended = sup.reap();
            if let Some((_, status)) = ended.iter().find(|(r, _)| *r == Role::World) {
                if status.success() {
                    break Ok(());
                }
                report.world_died = true;
                let tail = sup.log_tail(Role::World, 5);
                break Err(anyhow::anyhow!("the world process died ({status}); every agent was stopped:\n{tail}"));
            }
            let now = Instant::now();
            for (role, status) in &ended {
                let Some(idx) = sup.index_of(*role) else { continue };
                let c = &sup.children[idx];
                if status.success() {
                    continue; // it saw the world's stop tick
                }
                if !c.killed_by_us {
                    report.crashes += 1;
                    eprintln!("coordfield: {role} ended ({status})");
                }
                report.cleanups += supervisor::sweep_dead_nodes(&rc.config);
                if plan.policy.allows(c.restarts) {
                    pending.push((idx, now + plan.policy.delay()));
                }
            }
            if let Some((tick, t)) = seen {
                for (a, fired) in chaos.iter_mut().filter(|(a, f)| !*f && t >= a.at_s) {
                    let sig = match a.kind {
                        ChaosKind::Kill => libc::SIGKILL,
                        ChaosKind::Stop => libc::SIGSTOP,
                    };
                    sup.signal(Role::Agent(a.id), sig);
                    *fired = true;
                    fired_out.push(ChaosFired { id: a.id, kind: a.kind, tick, t });
                }
                // Health from the world's per-tick deadline: an agent whose process is alive
                // but whose UAV the world put on hold (or gave up) is hung.
                for (i, &st) in statuses.iter().enumerate() {
                    let Some(idx) = sup.index_of(Role::Agent(i as u32)) else { continue };
                    let c = &mut sup.children[idx];
                    if st == ipc_types::uav_status::ALIVE && c.exit.is_none() {
                        seen_alive[idx] = true;
                    }
                    let unhealthy = st == ipc_types::uav_status::HOLDING || st == ipc_types::uav_status::LOST;
                    // Judged only once this incarnation flew its UAV (a restarted agent starts
                    // on a lost UAV) and had time to start.
                    if unhealthy
                        && c.exit.is_none()
                        && !c.hung
                        && seen_alive[idx]
                        && started_at[idx].elapsed() > HANG_GRACE
                    {
                        c.hung = true;
                        report.hangs += 1;
                        eprintln!("coordfield: agent {i} is hung (its UAV is on hold)");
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
            // A replacement starts once the delay has passed *and* the world has given the UAV
            // up: it then rejoins a lost UAV, never races its dead predecessor for a live one.
            let lost = |idx: usize| match sup.children[idx].role {
                Role::Agent(i) => statuses.get(i as usize) == Some(&ipc_types::uav_status::LOST),
                Role::World => false,
            };
            let due: Vec<usize> = pending.iter().filter(|(i, at)| *at <= now && lost(*i)).map(|(i, _)| *i).collect();
            pending.retain(|(i, _)| !due.contains(i));
            for idx in due {
                sup.restart(idx)?;
                started_at[idx] = Instant::now();
                seen_alive[idx] = false;
                report.restarts += 1;
                eprintln!("coordfield: {} restarted", sup.children[idx].role);
            }
            // Polled, not woken by every tick: the supervisor should not compete with the
            // agents for the CPU at each tick. Faster while a chaos plan is pending.
            std::thread::sleep(if chaos.iter().any(|(_, f)| !*f) { Duration::from_millis(1) } else { POLL });
        };
        sup.kill_hung();
        sup.shutdown(Duration::from_secs(3));
        planner_stop.store(true, std::sync::atomic::Ordering::SeqCst);
        if let Some(h) = planner_thread {
            match h.join() {
                Ok(Ok(ms)) => *plan_ms_out.lock().unwrap_or_else(|e| e.into_inner()) = ms,
                Ok(Err(e)) => eprintln!("coordfield: planner: {e:#}"),
                Err(_) => eprintln!("coordfield: the planner thread panicked"),
            }
        }
        drop(spec_pub);
        drop(tick_sub);
        drop(node);
        let t_wait = Instant::now();
        while !supervisor::processes_of_run(&run_id).is_empty() && t_wait.elapsed() < Duration::from_secs(2) {
            std::thread::sleep(Duration::from_millis(20));
        }
        report.orphan_processes = supervisor::processes_of_run(&run_id).len() as u64;
        report.cleanups += supervisor::sweep_dead_nodes(&rc.config);
        outcome?;
        let path = out.join("world-result.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} is not a world result", path.display()))
    })();
    // Whatever happened, the run's shared memory goes.
    supervisor::wipe_prefix(&prefix);
    let left = supervisor::leftovers(&prefix);
    if report.world_died {
        eprintln!("coordfield: supervision: {report:?}");
    }
    let r = result?;
    Ok(Outcome {
        summary: r.summary.clone(),
        wall_time_s: started.elapsed().as_secs_f64(),
        tick_wall_us_p50: r.tick_wall_us_p50,
        tick_wall_us_p99: r.tick_wall_us_p99,
        decision_us_p50: r.decision_us_p50,
        decision_us_p99: r.decision_us_p99,
        decision_us_mean: r.decision_us_mean,
        shm_leftovers: left,
        orphan_processes: report.orphan_processes as usize,
        run_id: Some(run_id),
        plan_ms: plan_ms_out.into_inner().unwrap_or_else(|e| e.into_inner()),
        trace: None,
        supervision: report,
        world: Some(Box::new(r)),
        chaos_fired: fired_out,
    })
}

/// The planning agent of a centralized baseline, in process mode: plans from each tick,
/// publishes the assignment, wakes the world. Returns the re-plan compute times (ms).
fn planner_loop(
    scenario: &Scenario,
    run_id: &str,
    alloc: Box<dyn crate::planner::Allocator>,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Vec<f64>> {
    let n = scenario.n_uavs();
    let rc = RunConfig::new(run_id, n)?;
    let node = rc.node("cf-planner")?;
    let names = rc.names.clone();
    let tick_sub = channels::subscriber(&rc.tick(&node)?, &names.tick)?;
    let tick_listener = channels::listener(&rc.tick_event(&node)?, &names.tick_event)?;
    let assign_pub = channels::publisher(&rc.assignment(&node)?, &names.assignment)?;
    let notifier = channels::notifier(&rc.command_event(&node)?, &names.command_event)?;
    let city = Arc::new(citymap::city::City::generate(&scenario.city, scenario.seed));
    let mut planner = crate::planner::Planner::new(scenario, city, alloc);
    let mut plan_ms = Vec::new();
    let mut last: Option<u64> = None;
    let mut last_hello = Instant::now() - Duration::from_secs(1);
    while !stop.load(std::sync::atomic::Ordering::SeqCst) {
        if last.is_none() && last_hello.elapsed() > Duration::from_millis(100) {
            channels::send_with(&assign_pub, |slot| {
                let m = slot.write(ipc_types::AssignmentMsg::EMPTY);
                m.plan_tick = u64::MAX;
            })
            .map_err(|e| anyhow::anyhow!("planner hello: {e}"))?;
            let _ = notifier.notify();
            last_hello = Instant::now();
        }
        let mut planned = false;
        while let Some(sample) = tick_sub.receive().map_err(|e| anyhow::anyhow!("planner tick receive: {e:?}"))? {
            let msg: &TickMsg = &sample;
            if msg.version != ipc_types::PROTOCOL_VERSION || last.is_some_and(|t| msg.tick <= t) {
                continue;
            }
            if msg.flags & ipc_types::tick_flags::STOP != 0 {
                return Ok(plan_ms);
            }
            let t0 = Instant::now();
            let outcome = planner.on_tick(msg);
            let took = t0.elapsed();
            if outcome.replanned {
                plan_ms.push(took.as_secs_f64() * 1e3);
            }
            let tick = msg.tick;
            channels::send_with(&assign_pub, |slot| {
                let m = slot.write(ipc_types::AssignmentMsg::EMPTY);
                m.plan_tick = tick;
                m.n_uavs = outcome.task_of.len().min(ipc_types::MAX_UAVS) as u32;
                m.compute_ns = if outcome.replanned { took.as_nanos() as u64 } else { 0 };
                for (slot, t) in m.task_of.iter_mut().zip(&outcome.task_of) {
                    *slot = *t;
                }
            })
            .map_err(|e| anyhow::anyhow!("planner publish: {e}"))?;
            let _ = notifier.notify();
            last = Some(tick);
            planned = true;
        }
        if !planned {
            let _ = tick_listener.timed_wait(|_| {}, Duration::from_millis(20));
        }
    }
    Ok(plan_ms)
}

/// Raise this process's soft limit of open files to its hard limit when a big swarm needs it
/// (each agent process inherits it; an agent holds ~5 fds per state board it reads, so ~5·N).
pub fn raise_fd_limit(n_uavs: usize) {
    let want = (8 * n_uavs as u64 + 1024).max(4096);
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit/setrlimit on our own process with a valid pointer.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) == 0 && lim.rlim_cur < want {
            lim.rlim_cur = want.min(lim.rlim_max);
            libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
        }
    }
}
