//! One episode, in one process (`inproc`) or as a world process plus one process per UAV
//! (`process`). Both run the very same world and agent code.

use std::collections::VecDeque;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use citymap::geom::{Vec2, v2};
use citymap::scenario::Scenario;
use ipc_types::{AgentSlice, AgentState, MAX_REPORTS, TickMsg, state_flags};
use uav_agent::decide::{Agent, Observation, heard_states};
use uav_agent::radio::Downlink;
use world::metrics::{Summary, quantile};
use world::shell::WorldResult;
use world::sim::{self, Env, Pending, WorldState};

use crate::supervisor::{RestartPolicy, SupervisionReport};

mod planner_loop;
mod remote;
mod supervised;

pub use remote::{HostEnd, HostOutcome, HostRun, Setup, join, run_host};
pub use supervised::{run_process, run_supervised};

/// What one episode produced.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub summary: Summary,
    pub wall_time_s: f64,
    pub tick_wall_us_p50: f64,
    pub tick_wall_us_p99: f64,
    pub tick_wall_us_mean: f64,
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
    let mut ep = Inproc::new(&env, specs)?;
    let mut log = match out {
        Some(dir) => Some(world::shell::TrajectoryLog::new(dir, &env)?),
        None => None,
    };
    while !sim::finished(&ep.state, &env) {
        crate::interrupt::check()?;
        let t0 = Instant::now();
        if let Some(l) = log.as_mut() {
            l.record(&ep.state);
        }
        ep.decide();
        ep.plan();
        ep.step();
        ep.tick_us.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    let trace = match log {
        Some(mut l) => {
            l.record(&ep.state);
            Some(Box::new(l.finish()?))
        }
        None => None,
    };
    if let Some(dir) = out {
        crate::commands::write_file(&dir.join("tasks.csv"), sim::task_csv(&sim::task_table(&ep.state)))?;
    }
    Ok(ep.outcome(started, trace))
}

/// An in-process episode: the world, every agent and, for a centralized baseline, the
/// planner in one loop, in the order the processes keep in lockstep (agents decide tick k
/// from their own slices and the states the radio delivers, their states go up to the ground
/// station, the planner plans from tick k and its telemetry, the world steps).
struct Inproc<'e> {
    env: &'e Env,
    state: WorldState,
    agents: Vec<Agent>,
    msg: Box<TickMsg>,
    slice: Box<AgentSlice>,
    /// The agents' states (indexed by UAV id) of the last ticks, oldest first: what the
    /// neighbour radio and the uplink deliver late.
    history: VecDeque<(u64, Vec<AgentState>)>,
    cmds: Vec<Option<Vec2>>,
    /// Centralized baselines: the planner (until it dies), its ground station's telemetry,
    /// and each UAV's receiver of its assignments.
    planner: Option<crate::planner::Planner>,
    telemetry: crate::planner::telemetry::Telemetry,
    downlinks: Vec<Downlink>,
    tick_us: Vec<f64>,
    decision_us: Vec<f64>,
    plan_ms: Vec<f64>,
}

impl<'e> Inproc<'e> {
    fn new(env: &'e Env, specs: Vec<Pending>) -> Result<Self> {
        let scenario = &env.scenario;
        let mut state = sim::init(env);
        sim::queue_specs(&mut state, specs);
        let n = state.uavs.len();
        let agents = (0..n as u32)
            .map(|i| Agent::new(i, scenario, Arc::clone(&env.city)).context("fleet entry"))
            .collect::<Result<_>>()?;
        let planner = allocator_of(scenario)?.map(|a| crate::planner::Planner::new(scenario, Arc::clone(&env.city), a));
        Ok(Self {
            env,
            state,
            agents,
            msg: Box::new(TickMsg::EMPTY),
            slice: Box::new(AgentSlice::unwritten(0)),
            history: VecDeque::new(),
            cmds: vec![None; n],
            planner,
            telemetry: crate::planner::telemetry::Telemetry::new(scenario),
            downlinks: vec![Downlink::default(); n],
            tick_us: Vec::new(),
            decision_us: Vec::new(),
            plan_ms: Vec::new(),
        })
    }

    /// Every agent decides the current tick from its own slice (its pose and sightings, and
    /// which neighbour states of tick k − 1 − latency the radio delivers to it) and, for a
    /// centralized baseline, the assignment its downlink holds; then their states go up to
    /// the ground station.
    fn decide(&mut self) {
        let sc = &self.env.scenario;
        sim::fill_tick(&self.state, self.env, false, &mut self.msg);
        let msg = &*self.msg;
        let tasks = msg.live_tasks();
        let mut next = Vec::with_capacity(self.agents.len());
        let centralized = self.planner_ran();
        for (i, agent) in self.agents.iter_mut().enumerate() {
            sim::fill_slice(&self.state, self.env, i as u32, &[], &mut self.slice);
            let slice = &*self.slice;
            let me = slice.me;
            let sent = states_of(&self.history, slice.heard_tick);
            let delivered = slice.heard().iter().filter_map(|h| sent.get(h.id as usize));
            let neighbours = heard_states(delivered, me.id, msg.tick, &sc.radio);
            let assignment =
                centralized.then(|| self.downlinks[i].receive(msg.tick, me.id, me.pos, &sc.radio, sc.seed));
            let obs = Observation {
                tick: msg.tick,
                sim_time: msg.sim_time,
                dt: msg.dt,
                me,
                tasks,
                sightings: slice.sightings(),
                neighbours: &neighbours,
                assignment,
            };
            let d0 = Instant::now();
            let decision = agent.decide(&obs);
            self.decision_us.push(d0.elapsed().as_secs_f64() * 1e6);
            next.push(decision.state);
            self.cmds[i] = Some(v2(decision.command.vel[0], decision.command.vel[1]));
            let returning = decision.command.flags & ipc_types::command_flags::RETURNING != 0;
            sim::report_returning(&mut self.state, i as u32, returning);
        }
        let up = next.iter().filter(|s| s.flags & state_flags::ACTIVE != 0);
        sim::send_uplink(
            &mut self.state,
            self.env,
            up.map(|s| (s.id, &s.reports[..(s.n_reports as usize).min(MAX_REPORTS)])),
        );
        self.history.push_back((msg.tick, next));
        // Neighbours read tick k − 1 − latency before this push; the planner reads the uplink's
        // tick k − 1 − uplink latency after it.
        let keep = (sc.radio.latency_ticks as usize + 1).max(sc.radio.uplink_latency_ticks as usize + 2);
        while self.history.len() > keep {
            self.history.pop_front();
        }
    }

    /// Does this episode have a centralized planner (alive or dead)?
    fn planner_ran(&self) -> bool {
        self.env.scenario.algorithm.is_centralized()
    }

    /// The planner plans from this tick and the ground station's view of it; the plan is used
    /// from the next tick on, as the radio delivers it. It dies at `[planner] kill_at_s`.
    fn plan(&mut self) {
        let kill = self.env.scenario.planner.kill_at_s.is_some_and(|s| self.msg.sim_time >= s - 1e-9);
        if kill {
            self.planner = None;
        }
        let Some(p) = self.planner.as_mut() else { return };
        // The states that reached the ground station at this tick, read from what was sent.
        let arrived: Vec<AgentState> = self
            .state
            .radio
            .arrived
            .iter()
            .filter_map(|a| states_of(&self.history, a.sent).get(a.id as usize).copied())
            .filter(|s| s.flags & state_flags::ACTIVE != 0)
            .collect();
        self.telemetry.hear(self.msg.live_tasks(), &arrived);
        let p0 = Instant::now();
        let outcome = p.on_tick(&self.msg, &self.telemetry);
        if outcome.replanned {
            self.plan_ms.push(p0.elapsed().as_secs_f64() * 1e3);
        }
        for ((d, task), sector) in self.downlinks.iter_mut().zip(&outcome.task_of).zip(&outcome.sector_of) {
            d.offer(self.msg.tick, uav_agent::radio::Assigned { task: *task, sector: *sector });
        }
    }

    fn step(&mut self) {
        sim::step(&mut self.state, self.env, &self.cmds);
    }

    fn outcome(self, started: Instant, trace: Option<Box<world::trace::Trace>>) -> Outcome {
        Outcome {
            summary: sim::summary(&self.state, self.env),
            wall_time_s: started.elapsed().as_secs_f64(),
            tick_wall_us_p50: quantile(&self.tick_us, 0.5),
            tick_wall_us_p99: quantile(&self.tick_us, 0.99),
            tick_wall_us_mean: world::metrics::mean(&self.tick_us),
            decision_us_p50: quantile(&self.decision_us, 0.5),
            decision_us_p99: quantile(&self.decision_us, 0.99),
            decision_us_mean: world::metrics::mean(&self.decision_us),
            shm_leftovers: 0,
            orphan_processes: 0,
            run_id: None,
            plan_ms: self.plan_ms,
            trace,
            supervision: SupervisionReport::default(),
            world: None,
            chaos_fired: Vec::new(),
        }
    }
}

/// The agents' states of tick `tick` (indexed by UAV id) in `history`, or none.
fn states_of(history: &VecDeque<(u64, Vec<AgentState>)>, tick: u64) -> &[AgentState] {
    history.iter().find(|(t, _)| *t == tick).map_or(&[], |(_, states)| states.as_slice())
}

/// The allocator of `scenario`'s algorithm when it is centralized (`None` for the
/// decentralized ones).
fn allocator_of(scenario: &Scenario) -> Result<Option<Box<dyn crate::planner::Allocator>>> {
    if !scenario.algorithm.is_centralized() {
        return Ok(None);
    }
    crate::planner::allocator_for(scenario.algorithm, &scenario.planner)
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
    /// The run id to use (`run --run-id`); a fresh one when `None`.
    pub run_id: Option<String>,
    /// Agents on other hosts (`run --listen --remote-uavs`): not started here, reached
    /// through the hub gateway.
    pub remote: Option<RemoteAgents>,
}

/// The agents of a run that other hosts run (`coordfield agents --connect` there).
#[derive(Debug, Clone)]
pub struct RemoteAgents {
    /// Where the hub listens (`tcp/0.0.0.0:7447`).
    pub listen: String,
    /// The UAVs whose agents run elsewhere.
    pub uavs: std::ops::RangeInclusive<u32>,
    /// A host silent this long is given up: its UAVs are lost like dead agents.
    pub host_timeout: Duration,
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

#[cfg(test)]
mod tests {
    use super::*;
    use citymap::scenario::Algorithm;

    #[test]
    fn the_planner_never_knows_a_uav_outside_the_stations_range_nor_where_it_was_when_out_of_range() {
        let mut sc = Scenario::builtin();
        sc.algorithm = Algorithm::Hungarian;
        sc.duration_s = 90.0;
        sc.radio.station = [0.0, 0.0];
        sc.radio.station_range_m = 450.0;
        let env = Env::new(sc.clone());
        let mut sut = Inproc::new(&env, sim::scenario_specs(&sc)).expect("episode");
        // Where every UAV truly was at each tick, and whether the station reached it there.
        let mut truth: Vec<Vec<(Vec2, bool)>> = Vec::new();
        let (mut heard, mut unheard) = (0usize, 0usize);
        while !sim::finished(&sut.state, &env) {
            truth.push(sut.state.uavs.iter().map(|u| (u.pos, sc.radio.station_reaches([u.pos.x, u.pos.y]))).collect());
            sut.decide();
            sut.plan();
            sut.step();
            for i in 0..sut.state.uavs.len() {
                match sut.telemetry.last_heard(i) {
                    Some(h) => {
                        let (pos, reached) = truth[h.tick as usize][i];
                        assert!(reached, "UAV {i} was out of the station's range at tick {} yet heard", h.tick);
                        assert_eq!(h.pos, pos, "UAV {i}: the telemetry is the state it sent from where it was");
                        heard += 1;
                    }
                    None => {
                        let ever = truth.iter().rev().skip(6).any(|t| t[i].1);
                        assert!(!ever, "UAV {i} was in range more than the uplink latency ago, yet unheard");
                        unheard += 1;
                    }
                }
            }
        }
        assert!(heard > 0 && unheard > 0, "the test needs UAVs on both sides of the range: {heard} / {unheard}");
    }
}
