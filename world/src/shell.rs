//! The world process: the IPC shell around the pure simulation core.
//!
//! Lockstep (default): publish tick k, wake the agents, wait for the commands of every live
//! agent up to a deadline, step, repeat. Real-time: tick on the wall clock and use the newest
//! command each agent has sent.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use ipc_types::channels::{self, RunConfig};
use ipc_types::{
    AgentCommand, AgentSlice, AssignmentMsg, FleetMsg, NO_BOARD, ServiceNames, StationMsg, TaskSpecMsg, TickMsg,
    command_flags, state_flags, uav_status,
};
use serde::Serialize;

use crate::metrics::{Summary, quantile};
use crate::sim::{self, Env, Pending, WorldState};
use crate::trace::{Recorder, Trace};
use crate::wire::{self, IpcCounters, SPEC_END, SenderBinding};
use citymap::geom::Vec2;
use citymap::hist::Histogram;
use citymap::scenario::Scenario;

/// Command-line options of the `world` process.
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "world", about = "CoordField world process (started by `coordfield run`)")]
pub struct WorldArgs {
    /// Run id: the namespace of every service and shared-memory file of the run.
    #[arg(long)]
    pub run_id: String,
    /// Resolved scenario file.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Output folder for the result and the trajectories.
    #[arg(long)]
    pub out: PathBuf,
    /// Tick on the wall clock instead of waiting for every agent.
    #[arg(long)]
    pub realtime: bool,
    /// Seconds to wait for the task specs and for every agent's hello.
    #[arg(long, default_value_t = 60.0)]
    pub startup_timeout_s: f64,
}

/// What the world process writes at the end of the episode (`world-result.json`).
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct WorldResult {
    pub summary: Summary,
    /// Wall time per tick (µs), from publishing tick k to having stepped it.
    pub tick_wall_us_p50: f64,
    pub tick_wall_us_p99: f64,
    pub tick_wall_us_mean: f64,
    /// Agents' own decision time per tick (µs, all agents pooled).
    pub decision_us_p50: f64,
    pub decision_us_p99: f64,
    pub decision_us_mean: f64,
    /// Messages rejected at the wire (all reasons; `ipc` has them one by one).
    pub rejected_messages: u64,
    /// Ticks at which the real-time loop overran its period.
    pub missed_deadlines: u64,
    /// UAVs marked lost because iceoryx2 no longer lists their agent's node as alive.
    pub agents_detected_dead: u64,
    pub wall_time_s: f64,
    /// MAVLink vehicle mode: external poses used, rejected (implausible), vehicles lost.
    #[serde(default)]
    pub external_poses_applied: u64,
    #[serde(default)]
    pub external_poses_rejected: u64,
    #[serde(default)]
    pub vehicles_lost: u64,
    /// Rejected messages by reason.
    #[serde(default)]
    pub ipc: IpcCounters,
    /// What happened to UAVs during the episode (lost, holding, rejoined), in order.
    #[serde(default)]
    pub uav_events: Vec<UavEvent>,
    /// Tasks a lost UAV was going for when it was given up.
    #[serde(default)]
    pub abandoned: Vec<AbandonedTask>,
    /// Sim time of every task completion.
    #[serde(default)]
    pub completed_at_s: Vec<f64>,
    /// Lost UAVs brought back by a new agent process.
    #[serde(default)]
    pub agents_rejoined: u64,
    /// Centralized baselines: the tick at which the planner was found gone (`None`: it
    /// planned to the end).
    #[serde(default)]
    pub planner_died_tick: Option<u64>,
    /// Lockstep: publish of tick k → every live agent's command for k received (ns).
    /// Real-time: the same, for ticks at which every command arrived within the period.
    #[serde(default)]
    pub round_trip: Histogram,
    /// Command `sent_ns` → received by the world (ns).
    #[serde(default)]
    pub agent_to_world: Histogram,
    /// Lockstep: the round trip minus the slowest decision of that tick (ns): what the
    /// protocol and the scheduling of N processes cost above the agents' own compute.
    #[serde(default)]
    pub protocol_overhead: Histogram,
    /// Real-time: ticks at whose end some live agent had not sent its command for the tick.
    #[serde(default)]
    pub incomplete_ticks: u64,
    #[serde(default)]
    pub tick_s: f64,
}

/// One change of a UAV's standing, as the world saw it.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct UavEvent {
    pub id: u32,
    /// `dead` (its agent's node is gone: marked lost at once), `stale` (lost by the
    /// hold → hover → lost rule), `holding` (hovering for want of commands), `rejoined`.
    pub kind: String,
    pub tick: u64,
    pub t: f64,
    /// The last tick for which its agent's command was used.
    pub last_answer_tick: Option<u64>,
    /// `rejoined` only: service time (s) the UAV delivered from then to the end.
    #[serde(default)]
    pub service_s_after: f64,
}

/// A task whose UAV was lost while going for it.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct AbandonedTask {
    pub task: u32,
    pub uav: u32,
    pub lost_t: f64,
    /// First time after the loss that a live UAV covered it (or it completed).
    pub recovered_t: Option<f64>,
    /// Completed before the end of the episode.
    pub completed: bool,
}

/// The world's bookkeeping of who speaks for which UAV and what happened to them.
struct Watch {
    n: usize,
    ipc: IpcCounters,
    commands: SenderBinding,
    last_cmd_tick: Vec<Option<u64>>,
    last_answer: Vec<Option<u64>>,
    last_target: Vec<Option<u32>>,
    /// The state board each UAV's agent said (in its accepted hello) it writes.
    board_of: Vec<Option<u16>>,
    /// Revived this tick or since: do not wait the full deadline for it.
    fresh: Vec<bool>,
    /// The last tick each UAV's agent missed (no usable command when the world stepped).
    last_miss: Vec<Option<u64>>,
    events: Vec<UavEvent>,
    abandoned: Vec<AbandonedTask>,
    rejoined_at_service: Vec<(usize, f64)>,
    agent_to_world: Histogram,
    decision_us: Vec<f64>,
    /// Slowest decision (ns) among the commands of the current tick.
    tick_max_decision_ns: u64,
    detected_dead: u64,
    rejoined: u64,
}

impl Watch {
    fn new(n: usize) -> Self {
        Self {
            n,
            ipc: IpcCounters::default(),
            commands: SenderBinding::new(n),
            last_cmd_tick: vec![None; n],
            last_answer: vec![None; n],
            last_target: vec![None; n],
            board_of: vec![None; n],
            fresh: vec![false; n],
            last_miss: vec![None; n],
            events: Vec::new(),
            abandoned: Vec::new(),
            rejoined_at_service: Vec::new(),
            agent_to_world: Histogram::new(),
            decision_us: Vec::new(),
            tick_max_decision_ns: 0,
            detected_dead: 0,
            rejoined: 0,
        }
    }

    /// An agent that missed a tick within the last [`UNRELIABLE_TICKS`] (or just rejoined):
    /// once every punctual agent has answered, the world does not wait for it.
    fn unreliable(&self, id: u32, k: u64) -> bool {
        let i = id as usize;
        self.fresh[i] || self.last_miss[i].is_some_and(|m| m + UNRELIABLE_TICKS > k)
    }

    fn event(&mut self, state: &WorldState, id: u32, kind: &str) {
        self.events.push(UavEvent {
            id,
            kind: kind.to_owned(),
            tick: state.tick,
            t: state.t,
            last_answer_tick: self.last_answer[id as usize],
            service_s_after: 0.0,
        });
    }

    /// UAV `id` was given up: free its id for a successor and note its abandoned task.
    fn on_lost(&mut self, state: &WorldState, id: u32, kind: &str) {
        self.event(state, id, kind);
        self.commands.release(id);
        if let Some(task) = self.last_target[id as usize]
            && state.tasks.get(task as usize).is_some_and(|t| t.status == crate::task::Status::Live)
            && !self.abandoned.iter().any(|a| a.task == task && a.recovered_t.is_none())
        {
            self.abandoned.push(AbandonedTask { task, uav: id, lost_t: state.t, recovered_t: None, completed: false });
        }
    }

    /// Drain the command channel: keep the newest valid command per UAV, count the rest,
    /// and act on hellos (a lost UAV's new agent takes it over).
    fn drain_commands(
        &mut self,
        sub: &channels::Sub<AgentCommand>,
        state: &mut WorldState,
        newest: &mut [Option<(u64, Vec2)>],
        flags: &mut [u32],
        reports: &mut [Option<crate::external::Report>],
        keep: impl Fn(u64) -> bool,
    ) {
        loop {
            let sample = match sub.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(_) => {
                    self.ipc.receive_errors += 1;
                    break;
                }
            };
            let recv_ns = channels::wall_ns();
            let sender = sample.header().publisher_id().value();
            let c: AgentCommand = *sample;
            drop(sample);
            if c.tick == u64::MAX {
                self.hello(state, &c, sender);
                continue;
            }
            let v = match wire::command_velocity(&c, self.n) {
                Ok(v) => v,
                Err(e) => {
                    self.ipc.count_command(&e);
                    continue;
                }
            };
            if let Err(e) = self.commands.check(c.id, sender, c.tick) {
                self.ipc.count_command(&e);
                continue;
            }
            let id = c.id as usize;
            if self.last_cmd_tick[id].is_some_and(|t| t >= c.tick) {
                self.ipc.duplicate_commands += 1;
                continue;
            }
            self.last_cmd_tick[id] = Some(c.tick);
            if keep(c.tick) || newest[id].is_none_or(|(t, _)| c.tick > t) {
                newest[id] = Some((c.tick, v));
                flags[id] = c.flags;
                if c.flags & (command_flags::EXTERNAL_POSE | command_flags::VEHICLE_LOST) != 0 {
                    let (pos, vel) = (Vec2::new(c.ext_pos[0], c.ext_pos[1]), Vec2::new(c.ext_vel[0], c.ext_vel[1]));
                    reports[id] = Some(crate::external::Report { flags: c.flags, pos, vel });
                }
            }
            if c.tick == state.tick {
                self.tick_max_decision_ns = self.tick_max_decision_ns.max(c.decision_ns);
            }
            self.agent_to_world.record(recv_ns.saturating_sub(c.sent_ns));
            if self.decision_us.len() < 2_000_000 {
                self.decision_us.push(c.decision_ns as f64 / 1000.0);
            }
        }
    }

    fn hello(&mut self, state: &mut WorldState, c: &AgentCommand, sender: u128) {
        if c.version != ipc_types::PROTOCOL_VERSION {
            self.ipc.bad_version += 1;
            return;
        }
        let id = c.id;
        let Some(u) = state.uavs.get(id as usize) else {
            self.ipc.unknown_id += 1;
            return;
        };
        let lost = u.status == uav_status::LOST;
        let accepted = if lost {
            self.commands.check(id, sender, state.tick)
        } else {
            // A restarted agent whose predecessor died before the world noticed.
            self.commands.takeover(id, sender, state.tick, 2)
        };
        if accepted.is_ok() {
            self.note_board(c);
        }
        match accepted {
            Err(e) => self.ipc.count_command(&e),
            Ok(()) if lost => {
                sim::revive(state, id);
                self.last_cmd_tick[id as usize] = None;
                self.fresh[id as usize] = true;
                self.rejoined += 1;
                self.rejoined_at_service.push((self.events.len(), state.metrics.service_s[id as usize]));
                self.event(state, id, "rejoined");
            }
            Ok(()) => {
                if self.last_cmd_tick[id as usize].is_some_and(|t| t + 2 < state.tick) {
                    self.last_cmd_tick[id as usize] = None;
                    self.fresh[id as usize] = true;
                }
            }
        }
    }

    /// Remember the state board an accepted hello names (a number beyond
    /// `MAX_BOARDS_PER_UAV` is garbage and counted).
    fn note_board(&mut self, c: &AgentCommand) {
        match u16::try_from(c.board) {
            Ok(b) if b < ipc_types::MAX_BOARDS_PER_UAV => {
                if let Some(slot) = self.board_of.get_mut(c.id as usize) {
                    *slot = Some(b);
                }
            }
            _ => self.ipc.huge += 1,
        }
    }

    /// Read every UAV's state of tick `k` from its board: check it, remember its target task,
    /// and send it up to the ground station ([`sim::send_uplink`]: those the station reaches
    /// arrive with their completion reports after the uplink latency). A board whose agent has
    /// not written tick `k` (dead, late, lost) is skipped.
    fn read_states(&mut self, boards: &Boards, k: u64, state: &mut WorldState, env: &Env) {
        let mut sent: Vec<(u32, Vec<u32>)> = Vec::new();
        for board in boards.readers.iter().flatten().filter_map(|(_, r)| r.as_ref()) {
            let s = board.slot_of(k);
            if s.tick != k {
                continue;
            }
            match ipc_types::check::check_board_state(board.id, &s, self.n) {
                Ok(()) => {
                    self.last_target[s.id as usize] = (s.target_task != ipc_types::NONE_ID).then_some(s.target_task);
                    if s.flags & state_flags::ACTIVE != 0 {
                        let n = (s.n_reports as usize).min(ipc_types::MAX_REPORTS);
                        sent.push((s.id, s.reports[..n].to_vec()));
                    }
                }
                Err(ipc_types::check::WireError::Impostor { .. }) => self.ipc.impostor_states += 1,
                Err(_) => self.ipc.bad_states += 1,
            }
        }
        sent.sort_by_key(|(id, _)| *id);
        sim::send_uplink(state, env, sent.iter().map(|(id, r)| (*id, r.as_slice())));
    }

    /// After a step: note the UAVs the staleness rule put on hold or gave up, and the
    /// abandoned tasks that are covered again.
    fn after_step(&mut self, before: &[u8], state: &WorldState) {
        for (u, &was) in state.uavs.iter().zip(before) {
            if was != uav_status::LOST && u.status == uav_status::LOST {
                self.on_lost(state, u.id, "stale");
            } else if was == uav_status::ALIVE && u.status == uav_status::HOLDING {
                self.event(state, u.id, "holding");
            } else if was != uav_status::FLAT && u.status == uav_status::FLAT {
                self.event(state, u.id, "flat");
            }
        }
        for a in self.abandoned.iter_mut().filter(|a| a.recovered_t.is_none()) {
            if let Some(t) = state.tasks.get(a.task as usize)
                && (t.covered || t.status == crate::task::Status::Completed)
            {
                a.recovered_t = Some(state.t);
            }
        }
    }
}

/// The world's readers of the UAVs' state boards, following the board each agent names.
struct Boards {
    /// Per UAV: the board number last named, and its reader (`None` when it could not be
    /// opened; not retried until the agent names another).
    readers: Vec<Option<(u16, Option<channels::BoardReader>)>>,
}

impl Boards {
    fn new(n: usize) -> Self {
        Self { readers: (0..n).map(|_| None).collect() }
    }

    /// Open the boards named in `board_of` that are not open yet, retrying until `deadline`.
    fn sync(&mut self, rc: &RunConfig, node: &Node<channels::Svc>, board_of: &[Option<u16>], deadline: Instant) {
        for ((slot, want), id) in self.readers.iter_mut().zip(board_of).zip(0u32..) {
            let Some(want) = *want else { continue };
            if slot.as_ref().is_some_and(|(b, _)| *b == want) {
                continue;
            }
            *slot = loop {
                match rc.open_state_board(node, id, want).and_then(|b| channels::BoardReader::new(&b, id)) {
                    Ok(r) => break Some((want, Some(r))),
                    Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(2)),
                    Err(_) => break Some((want, None)),
                }
            };
        }
    }
}

/// Lockstep: how long after publishing a tick the world waits for unreliable agents only.
pub const UNRELIABLE_WAIT: Duration = Duration::from_millis(2);

/// Lockstep: liveness of agents that are only unreliable is checked every this many ticks.
pub const UNRELIABLE_CHECK_EVERY: u64 = 10;

/// How long a missed tick makes an agent unreliable (see `Watch::unreliable`).
pub const UNRELIABLE_TICKS: u64 = 100;

/// Run the world process to the end of its episode: start-up, then per tick publish,
/// collect the commands (lockstep or real time) and step, then finish.
pub fn run(args: &WorldArgs) -> Result<()> {
    let started = Instant::now();
    let text =
        ipc_types::files::read_text_capped(&args.scenario, "scenario", citymap::scenario::MAX_SCENARIO_BYTES as u64)?;
    let scenario = Scenario::parse(&text).with_context(|| format!("scenario {}", args.scenario.display()))?;
    let env = Env::new(scenario);
    let ports = Ports::open(&args.run_id, &env)?;
    let mut ep = Episode::new(&env);
    let startup = Duration::try_from_secs_f64(args.startup_timeout_s)
        .ok()
        .filter(|d| *d <= Duration::from_secs(86_400))
        .with_context(|| format!("--startup-timeout-s must be 0 to 86400 s, got {}", args.startup_timeout_s))?;
    ep.start_up(&ports, Instant::now() + startup)?;
    let mut log = TrajectoryLog::new(&args.out, &env)?;
    let period = Duration::from_secs_f64(env.scenario.tick_s);
    let lockstep_deadline = Duration::from_secs_f64(env.scenario.lockstep.deadline_ms / 1000.0);
    let mut next_tick_at = Instant::now();
    while !sim::finished(&ep.state, &env) {
        let t0 = Instant::now();
        log.record(&ep.state);
        ep.publish(&ports)?;
        if args.realtime {
            next_tick_at += period;
            ep.collect_realtime(&ports, t0, next_tick_at, period);
        } else {
            ep.collect_lockstep(&ports, t0, t0 + lockstep_deadline);
        }
        ep.step(t0);
    }
    ep.stop_agents(&ports)?;
    ep.finish(log, &args.out, started)
}

/// The world's ends of the run's services (fields in the reverse order of opening, so that
/// they close in the reverse order too).
struct Ports {
    /// Centralized baselines only: the planner's plans (the world waits for each tick's),
    /// and the telemetry that reached the ground station, for the planner alone.
    assign_sub: Option<channels::Sub<AssignmentMsg>>,
    station_pub: Option<channels::Pub<StationMsg>>,
    /// Every UAV's status and board, for the supervisor and the hub.
    fleet_pub: channels::Pub<FleetMsg>,
    /// Each agent's own slice (this process is the one writer).
    slice_writer: channels::SliceWriter,
    _slices: channels::Slices,
    spec_sub: channels::Sub<TaskSpecMsg>,
    cmd_listener: Listener<channels::Svc>,
    cmd_sub: channels::Sub<AgentCommand>,
    tick_notifier: Notifier<channels::Svc>,
    tick_pub: channels::Pub<TickMsg>,
    node: Node<channels::Svc>,
    rc: RunConfig,
}

impl Ports {
    /// Open the world's node and ports of run `run_id`.
    fn open(run_id: &str, env: &Env) -> Result<Self> {
        let rc =
            RunConfig::new(run_id, env.scenario.n_uavs())?.with_latency(env.scenario.radio.longest_latency_ticks());
        let node = rc.node(ServiceNames::WORLD_NODE)?;
        let names = rc.names.clone();
        let tick_pub = channels::publisher(&rc.tick(&node)?, &names.tick)?;
        let tick_notifier = channels::notifier(&rc.tick_event(&node)?, &names.tick_event)?;
        let cmd_sub = channels::subscriber(&rc.agent_command(&node)?, &names.agent_command)?;
        let cmd_listener = channels::listener(&rc.command_event(&node)?, &names.command_event)?;
        let spec_sub = channels::subscriber(&rc.task_spec(&node)?, &names.task_spec)?;
        let n = env.scenario.n_uavs();
        let slices = rc.create_slices(&node, n)?;
        let slice_writer = channels::SliceWriter::new(&slices, 0..n as u32)?;
        let fleet_pub = channels::publisher(&rc.fleet(&node)?, &names.fleet)?;
        let (assign_sub, station_pub) = if env.scenario.algorithm.is_centralized() {
            (
                Some(channels::subscriber(&rc.assignment(&node)?, &names.assignment)?),
                Some(channels::publisher(&rc.station(&node)?, &names.station)?),
            )
        } else {
            (None, None)
        };
        Ok(Self {
            assign_sub,
            station_pub,
            fleet_pub,
            slice_writer,
            _slices: slices,
            spec_sub,
            cmd_listener,
            cmd_sub,
            tick_notifier,
            tick_pub,
            node,
            rc,
        })
    }
}

/// How the ticks went, for the result.
#[derive(Debug, Default)]
struct Timing {
    /// Wall time per tick (µs).
    tick_us: Vec<f64>,
    round_trip: Histogram,
    protocol_overhead: Histogram,
    /// Real time: ticks that overran their period by more than half of it.
    missed: u64,
    /// Real time: ticks at whose end some live agent had not answered.
    incomplete: u64,
}

/// The episode as the world process runs it: the simulation and what it knows of the agents.
struct Episode<'e> {
    env: &'e Env,
    state: WorldState,
    watch: Watch,
    /// Each agent creates its own state board and names it in its hello.
    boards: Boards,
    /// The commands the next step uses (`None`: the UAV's agent did not answer in time).
    cmds: Vec<Option<Vec2>>,
    /// The newest valid command per UAV and its tick, and that command's flags.
    newest: Vec<Option<(u64, Vec2)>>,
    flags: Vec<u32>,
    /// MAVLink vehicle mode: the newest pose each agent forwarded from its vehicle.
    reports: Vec<Option<crate::external::Report>>,
    external: crate::external::ExternalPoses,
    /// Centralized baselines: the newest tick the planner has planned, and the tick at which
    /// its node was found gone (no plan is waited for after that).
    planned_tick: Option<u64>,
    planner_died: Option<u64>,
    timing: Timing,
    /// Scratch: UAV statuses before the step, and the UAVs still waited for.
    before: Vec<u8>,
    waiting: Vec<u32>,
    /// Scratch: each UAV's board number (from its hello), for the slices and the station.
    boards_of: Vec<u16>,
    slice: Box<AgentSlice>,
}

impl<'e> Episode<'e> {
    fn new(env: &'e Env) -> Self {
        let n = env.scenario.n_uavs();
        Self {
            env,
            state: sim::init(env),
            watch: Watch::new(n),
            boards: Boards::new(n),
            cmds: vec![None; n],
            newest: vec![None; n],
            flags: vec![0; n],
            reports: vec![None; n],
            external: crate::external::ExternalPoses::default(),
            planned_tick: None,
            planner_died: None,
            timing: Timing { tick_us: Vec::with_capacity(env.scenario.n_ticks() as usize), ..Timing::default() },
            before: Vec::with_capacity(n),
            waiting: Vec::with_capacity(n),
            boards_of: vec![NO_BOARD; n],
            slice: Box::new(AgentSlice::unwritten(0)),
        }
    }

    /// Start-up: the task specs from the coordinator, every agent's hello (and its state
    /// board), and for a centralized baseline the planner's hello, all by `deadline`.
    fn start_up(&mut self, ports: &Ports, deadline: Instant) -> Result<()> {
        let specs = receive_specs(&ports.spec_sub, self.env.city.params.size_m, deadline)?;
        sim::queue_specs(&mut self.state, specs);
        wait_for_hellos(&ports.cmd_sub, &ports.cmd_listener, &mut self.watch, deadline)?;
        self.boards.sync(&ports.rc, &ports.node, &self.watch.board_of, deadline);
        if let Some(sub) = &ports.assign_sub {
            // The planner says hello with plan_tick = u64::MAX until the first tick.
            loop {
                let mut hello = false;
                while let Ok(Some(a)) = sub.receive() {
                    hello |= a.plan_tick == u64::MAX;
                }
                if hello {
                    break;
                }
                if Instant::now() > deadline {
                    bail!("timed out waiting for the planner to connect");
                }
                let _ = ports.cmd_listener.timed_wait(|_| {}, Duration::from_millis(10));
            }
        }
        Ok(())
    }

    /// Publish the current tick (after following the state boards agents named since): each
    /// agent's own slice, the fleet's statuses, for a centralized baseline the telemetry that
    /// reached the ground station, then the tick itself; wake the agents, and clear what the
    /// last tick collected.
    fn publish(&mut self, ports: &Ports) -> Result<()> {
        self.boards.sync(&ports.rc, &ports.node, &self.watch.board_of, Instant::now());
        for (b, known) in self.boards_of.iter_mut().zip(&self.watch.board_of) {
            *b = known.unwrap_or(NO_BOARD);
        }
        // Slices, fleet and station before the tick: whoever holds tick k holds them too.
        for id in 0..self.state.uavs.len() as u32 {
            if sim::fill_slice(&self.state, self.env, id, &self.boards_of, &mut self.slice) {
                ports.slice_writer.write(&self.slice);
            }
        }
        channels::send_with(&ports.fleet_pub, |slot| {
            sim::fill_fleet(&self.state, &self.boards_of, slot.write(FleetMsg::EMPTY));
        })
        .map_err(|e| anyhow::anyhow!("cannot publish the fleet's statuses: {e}"))?;
        if let Some(p) = &ports.station_pub {
            channels::send_with(p, |slot| {
                sim::fill_station(&self.state, &self.boards_of, slot.write(StationMsg::EMPTY));
            })
            .map_err(|e| anyhow::anyhow!("cannot publish the station's telemetry: {e}"))?;
        }
        publish_tick(&ports.tick_pub, &self.state, self.env, false)?;
        let _ = ports.tick_notifier.notify();
        self.cmds.iter_mut().for_each(|c| *c = None);
        self.watch.tick_max_decision_ns = 0;
        Ok(())
    }

    /// Real-time collection: take commands until the tick's period ends (`until`), then use
    /// each UAV's newest command of the last few ticks. Every tenth tick, agents silent for
    /// more than a tick are checked for a dead node.
    fn collect_realtime(&mut self, ports: &Ports, t0: Instant, until: Instant, period: Duration) {
        let k = self.state.tick;
        let mut complete = false;
        loop {
            self.drain(ports, |_| true);
            if !complete && self.all_answered(k) {
                complete = true;
                self.timing.round_trip.record(t0.elapsed().as_nanos() as u64);
            }
            let now = Instant::now();
            if now >= until {
                break;
            }
            nap(&ports.cmd_listener, until - now);
        }
        if Instant::now() > until + period / 2 {
            self.timing.missed += 1;
        }
        if !complete {
            self.timing.incomplete += 1;
        }
        for (c, latest) in self.cmds.iter_mut().zip(&self.newest) {
            // Newest command of the last few ticks; older ones count as missing.
            *c = latest.filter(|(t, _)| t + 5 >= k).map(|(_, v)| v);
        }
        if k.is_multiple_of(10) {
            let silent: Vec<u32> = self
                .state
                .uavs
                .iter()
                .filter(|u| u.in_service() && self.newest[u.id as usize].is_none_or(|(t, _)| t + 1 < k))
                .map(|u| u.id)
                .collect();
            self.mark_dead(dead_agents(&ports.rc, &silent));
        }
    }

    /// Take in the agents' commands (those whose tick `keep` accepts, or newer ones).
    fn drain(&mut self, ports: &Ports, keep: impl Fn(u64) -> bool) {
        let (state, newest, flags, reports) = (&mut self.state, &mut self.newest, &mut self.flags, &mut self.reports);
        self.watch.drain_commands(&ports.cmd_sub, state, newest, flags, reports, keep);
    }

    /// Has every UAV not lost sent its command for tick `k`?
    fn all_answered(&self, k: u64) -> bool {
        self.state.uavs.iter().all(|u| !u.in_service() || self.newest[u.id as usize].is_some_and(|(t, _)| t == k))
    }

    /// Lockstep collection: take the commands of this tick (and, for a centralized baseline,
    /// wait for its plan) until every live agent has answered or `until`. Agents that missed
    /// a tick lately (hung, misbehaving, just restarted) are not worth the full deadline:
    /// once only they are missing, wait briefly, check liveness and step without them.
    fn collect_lockstep(&mut self, ports: &Ports, t0: Instant, until: Instant) {
        let k = self.state.tick;
        let liveness_every = Duration::from_millis(20);
        let mut next_liveness = t0 + liveness_every;
        let mut recorded = false;
        loop {
            self.drain(ports, |t| t == k);
            for (c, latest) in self.cmds.iter_mut().zip(&self.newest) {
                if let Some((t, v)) = latest
                    && *t == k
                {
                    *c = Some(*v);
                }
            }
            let plan_ready = self.plan_ready(ports, k);
            self.waiting.clear();
            self.waiting.extend(
                self.state.uavs.iter().filter(|u| u.in_service() && self.cmds[u.id as usize].is_none()).map(|u| u.id),
            );
            if self.waiting.is_empty() && !recorded {
                recorded = true;
                let rt = t0.elapsed().as_nanos() as u64;
                self.timing.round_trip.record(rt);
                self.timing.protocol_overhead.record(rt.saturating_sub(self.watch.tick_max_decision_ns));
            }
            if self.waiting.is_empty() && plan_ready {
                break;
            }
            let now = Instant::now();
            if now >= until {
                break;
            }
            let only_unreliable = plan_ready && self.waiting.iter().all(|id| self.watch.unreliable(*id, k));
            let give_up = only_unreliable && now >= t0 + UNRELIABLE_WAIT;
            if now >= next_liveness || give_up {
                next_liveness = now + liveness_every;
                if !plan_ready && planner_gone(&ports.rc) {
                    self.planner_died = Some(k);
                    continue;
                }
                // Listing nodes costs milliseconds: for agents that are only unreliable,
                // look every UNRELIABLE_CHECK_EVERY ticks.
                if !give_up || k.is_multiple_of(UNRELIABLE_CHECK_EVERY) {
                    self.mark_dead(dead_agents(&ports.rc, &self.waiting));
                }
                if give_up {
                    break;
                }
                continue;
            }
            if only_unreliable {
                // iceoryx2's timed wait oversleeps short timeouts by milliseconds: poll.
                std::thread::sleep(Duration::from_micros(100));
            } else {
                nap(&ports.cmd_listener, (next_liveness.min(until) - now).min(Duration::from_millis(5)));
            }
        }
    }

    /// Is the plan for tick `k` in (always, for a decentralized algorithm)? Takes in the
    /// planner's new plans.
    fn plan_ready(&mut self, ports: &Ports, k: u64) -> bool {
        if let Some(sub) = &ports.assign_sub {
            while let Ok(Some(a)) = sub.receive() {
                if a.version == ipc_types::PROTOCOL_VERSION && a.plan_tick != u64::MAX {
                    self.planned_tick = self.planned_tick.max(Some(a.plan_tick));
                }
            }
        }
        ports.assign_sub.is_none() || self.planner_died.is_some() || self.planned_tick.is_some_and(|t| t >= k)
    }

    /// UAVs whose agent's node is gone: lost at once.
    fn mark_dead(&mut self, ids: Vec<u32>) {
        for id in ids {
            sim::mark_lost(&mut self.state, id);
            self.watch.detected_dead += 1;
            self.watch.on_lost(&self.state, id, "dead");
        }
    }

    /// Step: read the states of the tick, note who answered, apply the vehicles' external
    /// poses, step the simulation with the collected commands and note who was lost.
    fn step(&mut self, t0: Instant) {
        let k = self.state.tick;
        self.watch.read_states(&self.boards, k, &mut self.state, self.env);
        for (i, c) in self.cmds.iter().enumerate() {
            if c.is_some() {
                self.watch.last_answer[i] = Some(k);
                self.watch.fresh[i] = false;
            } else if self.state.uavs[i].in_service() {
                self.watch.last_miss[i] = Some(k);
            }
            if c.is_some() {
                sim::report_returning(&mut self.state, i as u32, self.flags[i] & command_flags::RETURNING != 0);
            }
        }
        self.before.clear();
        self.before.extend(self.state.uavs.iter().map(|u| u.status));
        self.external.apply(&mut self.state, self.env.city.params.size_m, &mut self.reports);
        sim::step(&mut self.state, self.env, &self.cmds);
        self.watch.after_step(&self.before, &self.state);
        self.timing.tick_us.push(t0.elapsed().as_secs_f64() * 1e6);
    }

    /// Tell the agents to stop (twice: a slow one may miss the first wake-up).
    fn stop_agents(&self, ports: &Ports) -> Result<()> {
        for _ in 0..2 {
            publish_tick(&ports.tick_pub, &self.state, self.env, true)?;
            let _ = ports.tick_notifier.notify();
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(())
    }

    /// Finish: the last trajectory record and the trace, `tasks.csv` and
    /// `world-result.json` in `out`.
    fn finish(mut self, mut log: TrajectoryLog, out: &Path, started: Instant) -> Result<()> {
        log.record(&self.state);
        log.finish()?;
        let tasks = sim::task_csv(&sim::task_table(&self.state));
        ipc_types::files::write_atomic(&out.join("tasks.csv"), "task table", tasks.as_bytes())?;
        let state = &self.state;
        for a in &mut self.watch.abandoned {
            a.completed = state.tasks.get(a.task as usize).is_some_and(|t| t.status == crate::task::Status::Completed);
        }
        for &(event, service_then) in &self.watch.rejoined_at_service {
            let id = self.watch.events[event].id as usize;
            self.watch.events[event].service_s_after = state.metrics.service_s[id] - service_then;
        }
        let result = self.result(started);
        // Last, once everything else of the episode is on disk: a world that failed before
        // leaves no result that looks valid.
        let text = serde_json::to_string_pretty(&result)?;
        ipc_types::files::write_atomic(&out.join("world-result.json"), "world result", text.as_bytes())?;
        Ok(())
    }

    /// What the episode comes to (`world-result.json`).
    fn result(self, started: Instant) -> WorldResult {
        let planner_died = self.planner_died;
        let (state, env, watch, timing) = (&self.state, self.env, self.watch, self.timing);
        let mut completed_at_s: Vec<f64> =
            state.tasks.iter().filter(|t| t.status == crate::task::Status::Completed).map(|t| t.end_t).collect();
        completed_at_s.sort_by(f64::total_cmp);
        WorldResult {
            summary: sim::summary(state, env),
            tick_wall_us_p50: quantile(&timing.tick_us, 0.5),
            tick_wall_us_p99: quantile(&timing.tick_us, 0.99),
            tick_wall_us_mean: crate::metrics::mean(&timing.tick_us),
            decision_us_p50: quantile(&watch.decision_us, 0.5),
            decision_us_p99: quantile(&watch.decision_us, 0.99),
            decision_us_mean: crate::metrics::mean(&watch.decision_us),
            rejected_messages: watch.ipc.total(),
            missed_deadlines: timing.missed,
            agents_detected_dead: watch.detected_dead,
            wall_time_s: started.elapsed().as_secs_f64(),
            external_poses_applied: self.external.applied,
            external_poses_rejected: self.external.rejected,
            vehicles_lost: self.external.vehicles_lost,
            ipc: watch.ipc,
            uav_events: watch.events,
            abandoned: watch.abandoned,
            completed_at_s,
            agents_rejoined: watch.rejoined,
            planner_died_tick: planner_died,
            round_trip: timing.round_trip,
            agent_to_world: watch.agent_to_world,
            protocol_overhead: timing.protocol_overhead,
            incomplete_ticks: timing.incomplete,
            tick_s: env.scenario.tick_s,
        }
    }
}

/// Sleep on `listener` for at most `d`. iceoryx2 turns the timeout into a socket timeout of
/// whole microseconds, and 0 means *forever*: never pass less than 20 µs.
fn nap(listener: &Listener<channels::Svc>, d: Duration) {
    let _ = listener.timed_wait(|_| {}, d.max(Duration::from_micros(20)));
}

fn publish_tick(publisher: &channels::Pub<TickMsg>, state: &WorldState, env: &Env, stop: bool) -> Result<()> {
    channels::send_with(publisher, |slot| {
        let msg = slot.write(TickMsg::EMPTY);
        sim::fill_tick(state, env, stop, msg);
        msg.sent_ns = channels::wall_ns();
    })
    .map_err(|e| anyhow::anyhow!("cannot publish tick: {e}"))?;
    Ok(())
}

/// Receive the batch of specs (closed by the end marker), validating each.
fn receive_specs(sub: &channels::Sub<TaskSpecMsg>, map_size: f64, deadline: Instant) -> Result<Vec<Pending>> {
    let mut specs: Vec<Option<Pending>> = Vec::new();
    let mut total: Option<u32> = None;
    loop {
        while let Some(sample) = sub.receive().map_err(|e| anyhow::anyhow!("task-spec receive: {e:?}"))? {
            let m: TaskSpecMsg = *sample;
            if m.kind == SPEC_END && m.version == ipc_types::PROTOCOL_VERSION {
                total = Some(m.total);
                continue;
            }
            let pending = wire::msg_to_spec(&m, map_size).with_context(|| format!("task spec #{} rejected", m.seq))?;
            let seq = m.seq as usize;
            if seq >= ipc_types::MAX_SPECS {
                bail!("task spec #{seq} exceeds the batch capacity");
            }
            if specs.len() <= seq {
                specs.resize(seq + 1, None);
            }
            specs[seq] = Some(pending);
        }
        if let Some(t) = total {
            let got = specs.iter().take(t as usize).filter(|s| s.is_some()).count();
            if got == t as usize {
                return Ok(specs.into_iter().take(t as usize).flatten().collect());
            }
        }
        if Instant::now() > deadline {
            bail!("timed out waiting for the task specs from the coordinator");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Wait until every agent has said hello (a command with tick `u64::MAX`); the sender of
/// each first hello owns that UAV id from then on.
fn wait_for_hellos(
    sub: &channels::Sub<AgentCommand>,
    listener: &Listener<channels::Svc>,
    watch: &mut Watch,
    deadline: Instant,
) -> Result<()> {
    let n = watch.n;
    loop {
        while let Some(sample) = sub.receive().map_err(|e| anyhow::anyhow!("command receive: {e:?}"))? {
            let sender = sample.header().publisher_id().value();
            let c: AgentCommand = *sample;
            if c.tick != u64::MAX {
                continue;
            }
            if c.version != ipc_types::PROTOCOL_VERSION {
                watch.ipc.bad_version += 1;
            } else if let Err(e) = watch.commands.check(c.id, sender, 0) {
                watch.ipc.count_command(&e);
            } else {
                watch.note_board(&c);
            }
        }
        if (0..n as u32).all(|i| watch.commands.is_bound(i)) {
            return Ok(());
        }
        if Instant::now() > deadline {
            let missing: Vec<u32> = (0..n as u32).filter(|i| !watch.commands.is_bound(*i)).collect();
            bail!("timed out waiting for agents {missing:?} to connect");
        }
        let _ = listener.timed_wait(|_| {}, Duration::from_millis(10));
    }
}

/// Ids among `waiting` whose agent has no live iceoryx2 node: listed as dead, or (once a
/// supervisor swept the dead node away) not listed at all. While any node of the run is in
/// an undecided state, only nodes listed as dead count.
fn dead_agents(rc: &RunConfig, waiting: &[u32]) -> Vec<u32> {
    if waiting.is_empty() {
        return Vec::new();
    }
    let mut alive: Vec<u32> = Vec::new();
    let mut dead: Vec<u32> = Vec::new();
    let mut undecided = false;
    let agent_id = |d: &iceoryx2::node::NodeDetails| {
        d.name().as_str().strip_prefix("cf-agent-").and_then(|s| s.parse::<u32>().ok())
    };
    let listed = Node::<channels::Svc>::list(&rc.config, |node_state| {
        match &node_state {
            NodeState::Alive(view) => match view.details() {
                Some(d) => alive.extend(agent_id(d)),
                None => undecided = true,
            },
            NodeState::Dead(view) => dead.extend(view.details().as_ref().and_then(agent_id)),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => undecided = true,
        }
        CallbackProgression::Continue
    });
    if listed.is_err() {
        return Vec::new();
    }
    let mut out: Vec<u32> =
        waiting.iter().copied().filter(|id| !alive.contains(id) && (dead.contains(id) || !undecided)).collect();
    out.sort_unstable();
    out.dedup();
    out
}

/// Is the centralized planner's node gone (listed dead, or no longer listed)? False while any
/// node of the run is undecided, or the listing fails.
fn planner_gone(rc: &RunConfig) -> bool {
    let (mut alive, mut dead, mut undecided) = (false, false, false);
    let listed = Node::<channels::Svc>::list(&rc.config, |node_state| {
        let is_planner = |d: &iceoryx2::node::NodeDetails| d.name().as_str() == ServiceNames::PLANNER_NODE;
        match &node_state {
            NodeState::Alive(view) => match view.details() {
                Some(d) => alive |= is_planner(d),
                None => undecided = true,
            },
            NodeState::Dead(view) => dead |= view.details().as_ref().is_some_and(is_planner),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => undecided = true,
        }
        CallbackProgression::Continue
    });
    listed.is_ok() && !alive && (dead || !undecided)
}

/// The file name of a run's trace in its output folder.
pub const TRACE_FILE: &str = "trace.cftrace";

/// Write `trace` to `path` (the format of [`crate::trace`]).
pub fn write_trace(path: &Path, trace: &Trace) -> Result<()> {
    let bytes = trace.encode().with_context(|| format!("cannot encode {}", path.display()))?;
    Ok(ipc_types::files::write_atomic(path, "trace", &bytes)?)
}

/// Read the trace at `path`; a defect is an error naming the file and what is wrong.
pub fn read_trace(path: &Path) -> Result<Trace> {
    let bytes = ipc_types::files::read_capped(path, "trace", crate::trace::MAX_TRACE_BYTES)?;
    Trace::decode(&bytes).with_context(|| format!("trace {}", path.display()))
}

/// What a run records as it goes: `trajectories.csv` (every UAV, every tenth tick) and the
/// trace ([`Recorder`], every tick; written as [`TRACE_FILE`] by [`TrajectoryLog::finish`]).
#[derive(Debug)]
pub struct TrajectoryLog {
    traj: csv::Writer<ipc_types::files::AtomicFile>,
    /// The first failed CSV write (a full disk), reported by [`TrajectoryLog::finish`].
    failed: Option<csv::Error>,
    every: u64,
    out: PathBuf,
    recorder: Recorder,
}

impl TrajectoryLog {
    /// Create `out/trajectories.csv` and a recorder for an episode of `env`.
    pub fn new(out: &Path, env: &Env) -> Result<Self> {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let path = out.join("trajectories.csv");
        let f = ipc_types::files::AtomicFile::create(&path, "trajectories")?;
        let mut traj = csv::Writer::from_writer(f);
        traj.write_record(["t", "uav", "kind", "status", "x", "y", "vx", "vy"])?;
        Ok(Self { traj, failed: None, every: 10, out: out.to_path_buf(), recorder: Recorder::new(env) })
    }

    /// Record `state`: into the trace always, into the CSV every tenth tick.
    pub fn record(&mut self, state: &WorldState) {
        self.recorder.record(state);
        if !state.tick.is_multiple_of(self.every) {
            return;
        }
        if self.failed.is_some() {
            return;
        }
        for u in &state.uavs {
            let written = self.traj.write_record([
                format!("{:.1}", state.t),
                u.id.to_string(),
                u.kind.code().to_string(),
                u.status.to_string(),
                format!("{:.2}", u.pos.x),
                format!("{:.2}", u.pos.y),
                format!("{:.2}", u.vel.x),
                format!("{:.2}", u.vel.y),
            ]);
            if let Err(e) = written {
                self.failed = Some(e);
                return;
            }
        }
    }

    /// Write the trace file, put the CSV in place and hand the trace back.
    pub fn finish(mut self) -> Result<Trace> {
        let path = self.out.join("trajectories.csv");
        if let Some(e) = self.failed {
            return Err(e).with_context(|| format!("cannot write {}", path.display()));
        }
        self.traj.flush().with_context(|| format!("cannot write {}", path.display()))?;
        let trace = self.recorder.finish();
        write_trace(&self.out.join(TRACE_FILE), &trace)?;
        let csv = self
            .traj
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(|| format!("cannot write {}", path.display()))?;
        csv.commit()?;
        Ok(trace)
    }
}
