//! One episode, in one process (`inproc`) or as a world process plus one process per UAV
//! (`process`). Both run the very same world and agent code.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use citymap::geom::{Vec2, v2};
use citymap::scenario::Scenario;
use ipc_types::{AgentState, MAX_TASKS, TickMsg};
use uav_agent::decide::{Agent, Observation, select_neighbours};
use world::metrics::{Summary, quantile};
use world::shell::WorldResult;
use world::sim::{self, Env, Pending};

use crate::supervisor::{RestartPolicy, SupervisionReport};

mod planner_loop;
mod supervised;

pub use supervised::{run_process, run_supervised};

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
/// trace to `out` when given (and returns the trace in the outcome). Ctrl-C ends it at the
/// next tick with [`crate::interrupt::Interrupted`].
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
    let mut planner = allocator_of(scenario)?.map(|a| crate::planner::Planner::new(scenario, Arc::clone(&env.city), a));
    let mut current_plan: Vec<u32> = vec![ipc_types::NONE_ID; n];
    let mut plan_ms: Vec<f64> = Vec::new();
    while !sim::finished(&state, &env) {
        crate::interrupt::check()?;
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

/// The allocator of `scenario`'s algorithm when it is centralized (`None` for the
/// decentralized ones).
fn allocator_of(scenario: &Scenario) -> Result<Option<Box<dyn crate::planner::Allocator>>> {
    if !scenario.algorithm.is_centralized() {
        return Ok(None);
    }
    crate::planner::allocator_for(scenario.algorithm)
        .map(Some)
        .with_context(|| format!("algorithm {} is not built yet", scenario.algorithm.name()))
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

impl SupervisionPlan {
    /// Is a fault injected into agent `id` on purpose (a `--agent-fault`, a chaos action)?
    pub fn injects_a_fault_into(&self, id: u32) -> bool {
        self.faults.iter().any(|(i, _)| *i == id) || self.chaos.iter().any(|a| a.id == id)
    }
}

impl Default for SupervisionPlan {
    fn default() -> Self {
        Self { policy: RestartPolicy::Never, faults: Vec::new(), chaos: Vec::new(), agent_stats: false }
    }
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
