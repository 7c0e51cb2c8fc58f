//! The `uav-agent` process: the IPC shell around [`crate::decide::Agent`].
//!
//! Loop: sleep on the tick event; take the newest tick (the operator's broadcast) and this
//! UAV's own slice of it (its pose, its sightings, and which neighbour states the radio
//! delivers to it); read those states, and only those, from their state boards; decide;
//! write this UAV's state to its own board, publish the command, then wake the world.
//!
//! **Architecture invariant:** an agent opens its own entry of the `slices` blackboard and no
//! other, never `fleet` or `station`: what it knows of another UAV is what that UAV's state
//! says, when the radio delivered it.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use citymap::city::City;
use citymap::hist::Histogram;
use citymap::scenario::Scenario;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::Node;
use ipc_types::channels::{self, BoardCache, BoardWriter, RunConfig, SliceReader, Svc};
use ipc_types::{
    AgentCommand, AgentSlice, AgentState, Heard, MAX_TASKS, PROTOCOL_VERSION, ServiceNames, TaskWire, TickMsg, UavPose,
    tick_flags,
};

use crate::decide::{Agent, Observation, heard_states};

/// Command-line options of the `uav-agent` process.
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "uav-agent", about = "One CoordField UAV agent (started by `coordfield run`)")]
pub struct AgentArgs {
    /// Run id: the namespace of every service and shared-memory file of the run.
    #[arg(long)]
    pub run_id: String,
    /// This agent's UAV id (0-based).
    #[arg(long)]
    pub id: u32,
    /// Resolved scenario file.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Exit when no tick arrives for this long (the world is gone).
    #[arg(long, default_value_t = 30.0)]
    pub idle_timeout_s: f64,
    #[command(flatten)]
    pub mavlink: crate::mavlink_link::MavlinkArgs,
    /// Folder for the MAVLink setpoint log and counters (`mavlink-<id>.csv`, `.json`).
    #[arg(long)]
    pub mavlink_out: Option<PathBuf>,
    /// Purpose-built misbehaviour for fault tests: `crash-after:N`, `hang-after:N`,
    /// `nan-after:N` or `garbage-after:N` (N = ticks decided normally first).
    #[arg(long, hide = true, value_parser = Fault::parse)]
    pub fault: Option<Fault>,
    /// Write this agent's latency histograms (JSON) to this file when the world says stop.
    #[arg(long, hide = true)]
    pub stats: Option<PathBuf>,
}

/// How a purpose-built misbehaving agent misbehaves, after `after` normal ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fault {
    pub kind: FaultKind,
    pub after: u64,
}

/// The misbehaviours of [`Fault`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// Abort the process (no clean-up: its iceoryx2 node is left dead).
    Crash,
    /// Stop answering but stay alive (the process sleeps forever).
    Hang,
    /// Keep answering with NaN velocities and a NaN position.
    Nan,
    /// Keep sending malformed messages: wrong version, unknown id, another UAV's id, huge
    /// speeds, duplicates, states that claim another UAV's id.
    Garbage,
}

impl Fault {
    /// Parse `crash-after:N` and the like.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (name, n) = text.split_once(':').ok_or_else(|| format!("fault {text:?} must look like crash-after:N"))?;
        let kind = match name {
            "crash-after" => FaultKind::Crash,
            "hang-after" => FaultKind::Hang,
            "nan-after" => FaultKind::Nan,
            "garbage-after" => FaultKind::Garbage,
            _ => return Err(format!("unknown fault {name:?} (crash-after, hang-after, nan-after, garbage-after)")),
        };
        let after = n.parse::<u64>().map_err(|_| format!("fault {text:?}: {n:?} is not a tick count"))?;
        Ok(Self { kind, after })
    }
}

/// Latency histograms an agent keeps (`--stats`).
#[derive(Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct AgentStats {
    pub id: u32,
    /// Tick `sent_ns` → this agent took it (ns).
    pub world_to_agent: Histogram,
    /// Neighbour state written (`sent_ns`) → this agent read it for its decision (ns).
    pub agent_to_agent: Histogram,
    /// Reading every neighbour's board for one decision (ns): the cost of the agent-to-agent
    /// transport itself, which on a blackboard has no hop to time.
    #[serde(default)]
    pub neighbour_read: Histogram,
    /// Neighbour states dropped as malformed or claiming another UAV's id.
    pub rejected_states: u64,
}

/// The state boards of the other UAVs, opened as the radio first delivers them (and at
/// start-up, board 0 of every UAV, which every first incarnation writes).
#[derive(Debug)]
pub struct Neighbours {
    me: u32,
    boards: BoardCache,
    heard: Vec<AgentState>,
}

impl Neighbours {
    /// No board open yet, for agent `me` of a swarm of `n`.
    pub fn new(n: usize, me: u32) -> Self {
        Self { me, boards: BoardCache::new(n), heard: Vec::with_capacity(n.min(ipc_types::MAX_HEARD)) }
    }

    /// At start-up: open board 0 of every other UAV (what every first incarnation creates),
    /// retrying those that do not exist yet until all are open or `stop()` says so (a tick
    /// arrived: the run is under way, and [`Self::read`] opens the boards the radio names).
    pub fn open_first_boards(&mut self, rc: &RunConfig, node: &Node<Svc>, n: usize, mut stop: impl FnMut() -> bool) {
        loop {
            let mut missing = false;
            for id in (0..n as u32).filter(|id| *id != self.me) {
                if !self.boards.is_open(id) && self.boards.reader(rc, node, id, 0).is_none() {
                    missing = true;
                }
            }
            if !missing || stop() {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The states of tick `heard_tick` the radio delivered (`delivered`, from this agent's
    /// slice) that are well-formed and speak for their own board, timing each one's age and
    /// the whole read for `stats`. No other board is read.
    pub fn read(
        &mut self,
        rc: &RunConfig,
        node: &Node<Svc>,
        heard_tick: u64,
        delivered: &[Heard],
        stats: &mut AgentStats,
    ) -> &[AgentState] {
        self.heard.clear();
        if heard_tick == ipc_types::NO_TICK {
            return &self.heard;
        }
        let t0 = Instant::now();
        let now = channels::wall_ns();
        for h in delivered.iter().filter(|h| h.id != self.me) {
            match self.boards.state(rc, node, h.id, h.board, heard_tick) {
                None => {}
                Some(Err(_)) => stats.rejected_states += 1,
                Some(Ok(st)) => {
                    stats.agent_to_agent.record(now.saturating_sub(st.sent_ns));
                    self.heard.push(st);
                }
            }
        }
        stats.neighbour_read.record(t0.elapsed().as_nanos() as u64);
        &self.heard
    }
}

/// Run agent `args.id` until the world says stop or goes quiet: start-up, then per tick
/// take the newest tick, decide and send.
pub fn run(args: &AgentArgs) -> Result<()> {
    let mut shell = Shell::start(args)?;
    loop {
        shell.service_link_and_hello()?;
        match shell.receive_tick()? {
            Received::Stop => return write_stats(args, &shell.stats),
            Received::Nothing => shell.wait_for_tick()?,
            Received::Tick(tick) => {
                if let Some(me) = shell.take_tick(&tick)? {
                    shell.decide_and_send(&tick, me)?;
                }
            }
        }
    }
}

/// The agent's ends of the run's services (fields in the reverse order of opening, so that
/// they close in the reverse order too).
struct Ports {
    /// This UAV's own entry of the slices blackboard.
    slice: SliceReader,
    _slices: channels::Slices,
    /// Centralized baselines only: the planner's assignments.
    assign_sub: Option<channels::Sub<ipc_types::AssignmentMsg>>,
    cmd_notifier: Notifier<Svc>,
    cmd_pub: channels::Pub<AgentCommand>,
    board_writer: BoardWriter,
    /// This agent's own state board (a restarted agent gets a fresh one) and its number.
    _my_board: channels::Board,
    board_no: u16,
    tick_listener: Listener<Svc>,
    tick_sub: channels::Sub<TickMsg>,
    node: Node<Svc>,
    rc: RunConfig,
}

/// The newest tick, copied out of shared memory field by field (only what the agent uses),
/// and this UAV's own slice of it.
#[derive(Clone, Copy, Debug)]
struct FreshTick {
    tick: u64,
    sim_time: f64,
    dt: f64,
    slice: AgentSlice,
}

/// What [`Shell::receive_tick`] found.
#[derive(Debug)]
enum Received {
    /// The world says stop.
    Stop,
    /// No new tick.
    Nothing,
    Tick(FreshTick),
}

/// One agent process: its decision, its ports and what it remembers between ticks.
struct Shell<'a> {
    args: &'a AgentArgs,
    scenario: Scenario,
    n: usize,
    agent: Agent,
    ports: Ports,
    neighbours: Neighbours,
    /// MAVLink execution (`--mavlink`): setpoints out, the vehicle's telemetry in.
    link: Option<crate::mavlink_link::Link>,
    /// Centralized baselines: the ground station's assignments as the radio delivers them.
    downlink: crate::radio::Downlink,
    last_cmd: Option<(u64, [f64; 2])>,
    stats: AgentStats,
    decided: u64,
    tasks: Vec<TaskWire>,
    last_tick: Option<u64>,
    last_heard: Instant,
    last_hello: Instant,
}

/// `--idle-timeout-s` as a duration: 0 to one day (beyond, it is no timeout, and 1e308 s is
/// not even a `Duration`).
fn idle_timeout(args: &AgentArgs) -> Result<Duration> {
    Duration::try_from_secs_f64(args.idle_timeout_s)
        .ok()
        .filter(|d| *d <= Duration::from_secs(86_400))
        .with_context(|| format!("--idle-timeout-s must be 0 to 86400 s, got {}", args.idle_timeout_s))
}

impl<'a> Shell<'a> {
    /// Start-up: the scenario and the agent, the ports, this agent's own state board and
    /// (until the first tick) the other UAVs' first boards, the MAVLink link.
    fn start(args: &'a AgentArgs) -> Result<Self> {
        let text = ipc_types::files::read_text_capped(
            &args.scenario,
            "scenario",
            citymap::scenario::MAX_SCENARIO_BYTES as u64,
        )?;
        let scenario = Scenario::parse(&text).with_context(|| format!("scenario {}", args.scenario.display()))?;
        let n = scenario.n_uavs();
        if args.id as usize >= n {
            bail!("agent id {} is outside the fleet of {n}", args.id);
        }
        let city = Arc::new(City::generate(&scenario.city, scenario.seed));
        let Some(agent) = Agent::new(args.id, &scenario, city) else {
            bail!("agent id {} has no fleet entry", args.id);
        };
        let rc = RunConfig::new(&args.run_id, n)?.with_latency(scenario.radio.longest_latency_ticks());
        let node = rc.node(&ServiceNames::agent_node(args.id))?;
        let names = rc.names.clone();
        let tick_sub = channels::subscriber(&rc.tick(&node)?, &names.tick)?;
        let tick_listener = channels::listener(&rc.tick_event(&node)?, &names.tick_event)?;
        // A board of its own (a restarted agent gets a fresh one), then the others' boards.
        let (board_no, my_board) = rc.create_state_board(&node, args.id)?;
        let board_writer = BoardWriter::new(&my_board, args.id)?;
        let mut neighbours = Neighbours::new(n, args.id);
        let startup_deadline = Instant::now() + idle_timeout(args)?;
        neighbours.open_first_boards(&rc, &node, n, || {
            Instant::now() > startup_deadline || tick_sub.has_samples().unwrap_or(false)
        });
        let slices = open_slices(&rc, &node, startup_deadline)?;
        let slice = SliceReader::new(&slices, args.id)?;
        let cmd_pub = channels::publisher(&rc.agent_command(&node)?, &names.agent_command)?;
        let cmd_notifier = channels::notifier(&rc.command_event(&node)?, &names.command_event)?;
        let assign_sub = if scenario.algorithm.is_centralized() {
            Some(channels::subscriber(&rc.assignment(&node)?, &names.assignment)?)
        } else {
            None
        };
        let link = match args.mavlink.mavlink {
            Some(_) => Some(crate::mavlink_link::Link::open(&args.mavlink, args.id, args.mavlink_out.as_deref())?),
            None => None,
        };
        let ports = Ports {
            slice,
            _slices: slices,
            assign_sub,
            cmd_notifier,
            cmd_pub,
            board_writer,
            _my_board: my_board,
            board_no,
            tick_listener,
            tick_sub,
            node,
            rc,
        };
        Ok(Self {
            args,
            scenario,
            n,
            agent,
            ports,
            neighbours,
            link,
            downlink: crate::radio::Downlink::default(),
            last_cmd: None,
            stats: AgentStats { id: args.id, ..Default::default() },
            decided: 0,
            tasks: Vec::with_capacity(MAX_TASKS),
            last_tick: None,
            last_heard: Instant::now(),
            last_hello: Instant::now() - Duration::from_secs(1),
        })
    }

    /// Ask the world for this UAV (a command with tick `u64::MAX` naming this agent's board).
    fn say_hello(&self) -> Result<()> {
        let hello = AgentCommand {
            board: u32::from(self.ports.board_no),
            ..AgentCommand::new(self.args.id, u64::MAX, [0.0; 2])
        };
        channels::send_copy(&self.ports.cmd_pub, hello).map_err(|e| anyhow::anyhow!("hello: {e}"))?;
        let _ = self.ports.cmd_notifier.notify();
        Ok(())
    }

    /// Keep the MAVLink link going, and until the first tick say hello every 100 ms.
    fn service_link_and_hello(&mut self) -> Result<()> {
        if let Some(l) = self.link.as_mut() {
            l.service(Instant::now(), self.last_cmd);
        }
        if self.last_tick.is_none() && self.last_hello.elapsed() > Duration::from_millis(100) {
            self.say_hello()?;
            self.last_hello = Instant::now();
        }
        Ok(())
    }

    /// Drain the tick channel: the newest tick after the last one taken (its broadcast is
    /// kept), with this UAV's own slice of the same tick, or the world's stop. A tick whose
    /// slice is already newer (this agent fell behind) is skipped for the next one.
    fn receive_tick(&mut self) -> Result<Received> {
        let id = self.args.id;
        let mut fresh = Received::Nothing;
        loop {
            let sample = match self.ports.tick_sub.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => bail!("tick receive: {e:?}"),
            };
            let msg: &TickMsg = &sample;
            if msg.version != PROTOCOL_VERSION {
                continue;
            }
            if msg.flags & tick_flags::STOP != 0 {
                return Ok(Received::Stop);
            }
            if self.last_tick.is_some_and(|t| msg.tick <= t) {
                continue;
            }
            // The world writes every slice of tick k before it publishes tick k.
            let slice = self.ports.slice.get();
            if slice.version != PROTOCOL_VERSION || slice.me.id != id || slice.tick != msg.tick {
                continue;
            }
            self.tasks.clear();
            self.tasks.extend_from_slice(msg.live_tasks());
            self.stats.world_to_agent.record(channels::wall_ns().saturating_sub(msg.sent_ns));
            fresh = Received::Tick(FreshTick { tick: msg.tick, sim_time: msg.sim_time, dt: msg.dt, slice });
        }
        Ok(fresh)
    }

    /// No new tick: give up when the world has been quiet too long, else sleep on the tick
    /// event (shorter when the MAVLink link needs servicing).
    fn wait_for_tick(&self) -> Result<()> {
        let idle = idle_timeout(self.args)?;
        if self.last_heard.elapsed() > idle {
            bail!("no tick from the world for {:.0} s", idle.as_secs_f64());
        }
        let wait = self.link.as_ref().map_or(Duration::from_millis(50), |l| l.wait_bound(Instant::now()));
        let _ = self.ports.tick_listener.timed_wait(|_| {}, wait);
        Ok(())
    }

    /// Take in a new tick: the vehicle's own pose (MAVLink), the boards it names. Returns the
    /// UAV's pose when there is something to decide: not for a lost UAV (which asks to be
    /// taken over again, unless its vehicle is gone), and never again for a crashing or
    /// hanging fault.
    fn take_tick(&mut self, fresh: &FreshTick) -> Result<Option<UavPose>> {
        let mut me = fresh.slice.me;
        if let Some(l) = self.link.as_mut() {
            l.observe(&mut me, Instant::now());
        }
        self.last_heard = Instant::now();
        self.last_tick = Some(fresh.tick);
        if me.status == ipc_types::uav_status::FLAT {
            // Its battery ran flat: it has landed for good; nothing to decide or send.
            return Ok(None);
        }
        if me.status == ipc_types::uav_status::LOST {
            if self.link.as_ref().is_some_and(|l| l.vehicle_reported_lost()) {
                // Its MAVLink vehicle went silent: the loss is final, no rejoin.
                return Ok(None);
            }
            // The world gave this UAV up (this process is a restart, or was stalled): ask to
            // take it over again, and decide nothing until the world agrees.
            self.say_hello()?;
            return Ok(None);
        }
        if let Some(f) = self.args.fault
            && self.decided >= f.after
        {
            match f.kind {
                FaultKind::Crash => std::process::abort(),
                FaultKind::Hang => loop {
                    std::thread::sleep(Duration::from_secs(1));
                },
                FaultKind::Nan | FaultKind::Garbage => {}
            }
        }
        Ok(Some(me))
    }

    /// The task the planner assigned this UAV for `tick` (centralized baselines; `None`
    /// otherwise): every plan received goes into the downlink, which applies the radio (the
    /// station's range and latency, packet loss) and otherwise keeps the last assignment.
    fn assignment(&mut self, tick: u64, me: &UavPose) -> Option<crate::radio::Assigned> {
        let sub = self.ports.assign_sub.as_ref()?;
        let id = self.args.id as usize;
        while let Ok(Some(a)) = sub.receive() {
            // plan_tick = u64::MAX is the planner's hello; a plan that fails the checks (another
            // version, a sector code outside the grid) is dropped.
            if ipc_types::check::check_assignment(&a).is_ok() && a.plan_tick != u64::MAX {
                let mine = if id < a.n_uavs as usize {
                    crate::radio::Assigned { task: a.task_of[id], sector: a.sector_of[id] }
                } else {
                    crate::radio::Assigned::NONE
                };
                self.downlink.offer(a.plan_tick, mine);
            }
        }
        let sc = &self.scenario;
        Some(self.downlink.receive(tick, self.args.id, me.pos, &sc.radio, sc.seed))
    }

    /// Decide the tick from the neighbour states the radio delivered, then send: the state to
    /// this UAV's board first, then the command (or a fault's misbehaviour), then wake the
    /// world.
    fn decide_and_send(&mut self, fresh: &FreshTick, me: UavPose) -> Result<()> {
        let tick = fresh.tick;
        self.decided += 1;
        let t0 = Instant::now();
        let assignment = self.assignment(tick, &me);
        let slice = &fresh.slice;
        let delivered =
            self.neighbours.read(&self.ports.rc, &self.ports.node, slice.heard_tick, slice.heard(), &mut self.stats);
        let neighbours_heard = heard_states(delivered, self.args.id, tick, &self.scenario.radio);
        let obs = Observation {
            tick,
            sim_time: fresh.sim_time,
            dt: fresh.dt,
            me,
            tasks: &self.tasks,
            sightings: slice.sightings(),
            neighbours: &neighbours_heard,
            assignment,
        };
        let mut decision = self.agent.decide(&obs);
        let took = t0.elapsed().as_nanos() as u64;
        if let Some(l) = self.link.as_mut() {
            l.annotate(&mut decision.command, Instant::now());
        }
        self.last_cmd = Some((tick, decision.command.vel));
        decision.command.decision_ns = took;
        match self.args.fault {
            Some(f) if self.decided > f.after => {
                for m in misbehave(f.kind, &decision, self.n, tick) {
                    match m {
                        Outgoing::State(st) => self.send_state(*st),
                        Outgoing::Command(c) => self.send_command(c)?,
                    };
                }
            }
            _ => {
                // State first, then command: once the world holds every command of tick k,
                // every state of tick k is published.
                self.send_state(decision.state);
                self.send_command(decision.command)?;
            }
        }
        // An agent cannot know whether it is the last of the tick (it knows nothing of the
        // others but what the radio brings), so every agent wakes the world.
        let _ = self.ports.cmd_notifier.notify();
        Ok(())
    }

    fn send_state(&self, mut st: AgentState) {
        st.sent_ns = channels::wall_ns();
        self.ports.board_writer.write(&st);
    }

    fn send_command(&self, mut c: AgentCommand) -> Result<()> {
        c.sent_ns = channels::wall_ns();
        channels::send_copy(&self.ports.cmd_pub, c).map_err(|e| anyhow::anyhow!("command: {e}"))?;
        Ok(())
    }
}

/// One message an agent sends after deciding.
#[derive(Debug, Clone)]
enum Outgoing {
    State(Box<AgentState>),
    Command(AgentCommand),
}

/// What a misbehaving agent sends instead of its honest `decision` at `tick`.
fn misbehave(kind: FaultKind, decision: &crate::decide::Decision, n: usize, tick: u64) -> Vec<Outgoing> {
    let (mut st, mut c) = (decision.state, decision.command);
    match kind {
        FaultKind::Crash | FaultKind::Hang => Vec::new(),
        FaultKind::Nan => {
            st.pos = [f64::NAN; 2];
            c.vel = [f64::NAN, f64::INFINITY];
            vec![Outgoing::State(Box::new(st)), Outgoing::Command(c)]
        }
        FaultKind::Garbage => {
            let other = (st.id + 1) % n as u32;
            let mut impostor = st;
            impostor.id = other;
            match tick % 5 {
                0 => c.version = PROTOCOL_VERSION.wrapping_sub(1),
                1 => c.id = n as u32 + 3,
                2 => c.id = other,
                3 => c.vel = [1e300, -1e300],
                _ => return vec![Outgoing::State(Box::new(impostor)), Outgoing::Command(c), Outgoing::Command(c)],
            }
            vec![Outgoing::State(Box::new(impostor)), Outgoing::Command(c)]
        }
    }
}

/// Open the slices blackboard, which the world creates when it starts: retried until
/// `deadline`.
fn open_slices(rc: &RunConfig, node: &Node<Svc>, deadline: Instant) -> Result<channels::Slices> {
    loop {
        match rc.open_slices(node) {
            Ok(s) => return Ok(s),
            Err(channels::ChannelError::NoBoard { .. }) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(channels::ChannelError::NoBoard { .. }) => {
                bail!("no tick from the world: its slices of this run never appeared (is the world running?)")
            }
            Err(e) => return Err(e).context("the world's slices of this run"),
        }
    }
}

/// Write `stats` to `--stats` (when given).
fn write_stats(args: &AgentArgs, stats: &AgentStats) -> Result<()> {
    if let Some(path) = &args.stats {
        let text = serde_json::to_string(stats)?;
        ipc_types::files::write_atomic(path, "agent statistics", text.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_flags_parse_and_bad_ones_name_the_problem() {
        assert_eq!(Fault::parse("crash-after:50"), Ok(Fault { kind: FaultKind::Crash, after: 50 }));
        assert_eq!(Fault::parse("garbage-after:0").map(|f| f.kind), Ok(FaultKind::Garbage));
        assert!(Fault::parse("melt-after:3").expect_err("unknown").contains("melt-after"));
        assert!(Fault::parse("hang-after:x").expect_err("bad count").contains("\"x\""));
        assert!(Fault::parse("nan").is_err());
    }

    fn state(id: u32, tick: u64) -> AgentState {
        let mut s = AgentState::unwritten(id);
        s.tick = tick;
        s.flags = ipc_types::state_flags::ACTIVE;
        s.pos = [10.0 * f64::from(id), 10.0];
        s
    }

    /// Boards and writers for UAVs `1..n` of run `run_id`, as their agents create them.
    fn boards(rc: &RunConfig, node: &Node<Svc>, n: u32) -> Vec<BoardWriter> {
        (1..n)
            .map(|id| {
                let (no, board) = rc.create_state_board(node, id).expect("board");
                assert_eq!(no, 0, "a first incarnation gets board 0");
                BoardWriter::new(&board, id).expect("writer")
            })
            .collect()
    }

    /// Deliveries of board 0 of each UAV in `ids`.
    fn from(ids: &[u32]) -> Vec<Heard> {
        ids.iter().map(|&id| Heard { id, board: 0, _pad: 0 }).collect()
    }

    #[test]
    fn neighbours_read_only_the_delivered_boards_of_the_heard_tick_and_reject_lies_and_bad_numbers() {
        let rc = RunConfig::new(&format!("nb{}", std::process::id()), 5).expect("run config");
        let node = rc.node("cf-agent-1").expect("node");
        let writers = boards(&rc, &node, 5);
        let agent = rc.node("cf-agent-0").expect("agent node");
        let mut sut = Neighbours::new(5, 0);
        sut.open_first_boards(&rc, &agent, 5, || panic!("every board exists"));
        let mut stats = AgentStats::default();

        writers[0].write(&state(1, 6));
        // UAV 2's agent lies about its id; UAV 3's sends NaN; UAV 4 is not delivered.
        writers[1].write(&state(1, 6));
        let mut nan = state(3, 6);
        nan.pos[0] = f64::NAN;
        writers[2].write(&nan);
        writers[3].write(&state(4, 6));
        let heard: Vec<u32> = sut.read(&rc, &agent, 6, &from(&[1, 2, 3]), &mut stats).iter().map(|s| s.id).collect();
        assert_eq!(heard, vec![1], "UAV 4 wrote a good state, but the radio did not deliver it");
        assert_eq!(stats.rejected_states, 2);

        // UAV 1 already wrote tick 7: its tick-6 state is still what tick 7 decides from.
        writers[0].write(&state(1, 7));
        let again: Vec<(u32, u64)> =
            sut.read(&rc, &agent, 6, &from(&[1]), &mut stats).iter().map(|s| (s.id, s.tick)).collect();
        assert_eq!(again, vec![(1, 6)]);
        assert!(sut.read(&rc, &agent, 8, &from(&[1, 4]), &mut stats).is_empty(), "nobody wrote tick 8");
        assert!(sut.read(&rc, &agent, ipc_types::NO_TICK, &from(&[1]), &mut stats).is_empty());
    }

    #[test]
    fn a_restarted_agents_new_board_is_read_once_the_radio_names_it() {
        let rc = RunConfig::new(&format!("nr{}", std::process::id()), 3).expect("run config");
        let node = rc.node("cf-agent-1").expect("node");
        let writers = boards(&rc, &node, 3);
        let mut sut = Neighbours::new(3, 0);
        sut.open_first_boards(&rc, &node, 3, || panic!("every board exists"));
        let mut stats = AgentStats::default();
        writers[0].write(&state(1, 4));
        assert_eq!(sut.read(&rc, &node, 4, &from(&[1]), &mut stats).len(), 1);

        // UAV 1's agent dies; its replacement cannot reuse board 0 and makes board 1.
        drop(writers);
        let (no, board) = rc.create_state_board(&node, 1).expect("new board");
        assert_eq!(no, 1);
        let replacement = BoardWriter::new(&board, 1).expect("writer");
        replacement.write(&state(1, 5));
        assert!(sut.read(&rc, &node, 5, &from(&[1]), &mut stats).is_empty(), "still board 0, the dead one");
        let new_board = [Heard { id: 1, board: 1, _pad: 0 }];
        let heard: Vec<(u32, u64)> =
            sut.read(&rc, &node, 5, &new_board, &mut stats).iter().map(|s| (s.id, s.tick)).collect();
        assert_eq!(heard, vec![(1, 5)]);
    }

    #[test]
    fn a_second_writer_for_a_board_is_refused() {
        let rc = RunConfig::new(&format!("nw{}", std::process::id()), 2).expect("run config");
        let node = rc.node("cf-agent-1").expect("node");
        let (_, board) = rc.create_state_board(&node, 1).expect("board");
        let _first = BoardWriter::new(&board, 1).expect("first writer");
        let sut = BoardWriter::new(&board, 1);
        assert!(matches!(sut, Err(channels::ChannelError::BoardTaken { id: 1 })), "{sut:?}");
        let missing = rc.open_state_board(&node, 1, 7);
        assert!(matches!(missing, Err(channels::ChannelError::NoBoard { .. })), "{missing:?}");
    }
}
