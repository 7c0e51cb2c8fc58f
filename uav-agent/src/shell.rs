//! The `uav-agent` process: the IPC shell around [`crate::decide::Agent`].
//!
//! Loop: sleep on the tick event; take the newest tick; read the neighbours' states of the
//! previous tick from the agent-state channel; decide; publish state, then command, then wake
//! the world.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use ipc_types::channels::{self, RunConfig};
use ipc_types::{
    AgentCommand, AgentState, MAX_TASKS, MAX_UAVS, PROTOCOL_VERSION, ServiceNames, TaskWire, TickMsg, tick_flags,
    uav_status,
};
use world::city::City;
use world::hist::Histogram;
use world::scenario::Scenario;
use world::shell::STATE_SILENCE_TICKS;
use world::wire::{SenderBinding, check_state};

use crate::decide::{Agent, Observation, select_neighbours};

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
    /// Neighbour state `sent_ns` → this agent read it (ns).
    pub agent_to_agent: Histogram,
    /// Neighbour states dropped as malformed or from a sender not owning the id.
    pub rejected_states: u64,
}

/// Per-neighbour memory of the last two states heard (a fast neighbour may already have
/// published tick k while this agent still decides tick k from states of k − 1).
#[derive(Debug, Default, Clone)]
pub struct NeighbourTable {
    slots: Vec<[Option<AgentState>; 2]>,
    senders: SenderBinding,
}

impl NeighbourTable {
    /// A table for `n` UAVs.
    pub fn new(n: usize) -> Self {
        Self { slots: vec![[None, None]; n], senders: SenderBinding::new(n) }
    }

    /// Remember a state from publisher `sender` if it is well-formed and `sender` speaks for
    /// its id (the first sender heard for an id owns it until silent for
    /// [`STATE_SILENCE_TICKS`]). Returns false when it was rejected.
    pub fn insert_from(&mut self, s: AgentState, sender: u128) -> bool {
        if check_state(&s, self.slots.len()).is_err()
            || self.senders.takeover(s.id, sender, s.tick, STATE_SILENCE_TICKS).is_err()
        {
            return false;
        }
        self.insert(s);
        true
    }

    /// Remember a state (ignoring ids outside the run and older duplicates).
    pub fn insert(&mut self, s: AgentState) {
        let Some(slot) = self.slots.get_mut(s.id as usize) else { return };
        if slot[0].is_some_and(|o| o.tick == s.tick) || slot[1].is_some_and(|o| o.tick == s.tick) {
            return;
        }
        // Keep the two newest by tick.
        match (slot[0], slot[1]) {
            (None, _) => slot[0] = Some(s),
            (Some(_), None) => slot[1] = Some(s),
            (Some(a), Some(b)) => {
                let older = if a.tick <= b.tick { 0 } else { 1 };
                if s.tick > slot[older].map_or(0, |o| o.tick) {
                    slot[older] = Some(s);
                }
            }
        }
    }

    /// True when a state of UAV `id` for `tick` is remembered.
    pub fn has(&self, id: u32, tick: u64) -> bool {
        self.slots.get(id as usize).is_some_and(|s| s.iter().flatten().any(|st| st.tick == tick))
    }

    /// Every remembered state.
    pub fn iter(&self) -> impl Iterator<Item = &AgentState> {
        self.slots.iter().flat_map(|s| s.iter().flatten())
    }
}

/// Run agent `args.id` until the world says stop or goes quiet.
pub fn run(args: &AgentArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.scenario)
        .with_context(|| format!("cannot read scenario {}", args.scenario.display()))?;
    let scenario = Scenario::parse(&text).with_context(|| format!("scenario {}", args.scenario.display()))?;
    let n = scenario.n_uavs();
    if args.id as usize >= n {
        bail!("agent id {} is outside the fleet of {n}", args.id);
    }
    let city = Arc::new(City::generate(&scenario.city, scenario.seed));
    let Some(mut agent) = Agent::new(args.id, &scenario, city) else {
        bail!("agent id {} has no fleet entry", args.id);
    };
    let rc = RunConfig::new(&args.run_id, n)?;
    let node = rc.node(&ServiceNames::agent_node(args.id))?;
    let names = rc.names.clone();
    let tick_sub = channels::subscriber(&rc.tick(&node)?, &names.tick)?;
    let tick_listener = channels::listener(&rc.tick_event(&node)?, &names.tick_event)?;
    let shard = ipc_types::state_shard_of(args.id);
    let state_pub = channels::publisher(&rc.agent_state(&node, shard)?, &names.agent_state_shard(shard))?;
    let state_subs = rc.agent_state_subscribers(&node, n)?;
    let cmd_pub = channels::publisher(&rc.agent_command(&node)?, &names.agent_command)?;
    let cmd_notifier = channels::notifier(&rc.command_event(&node)?, &names.command_event)?;
    // Centralized baselines: the planner's assignments.
    let assign_sub = if scenario.algorithm.is_centralized() {
        Some(channels::subscriber(&rc.assignment(&node)?, &names.assignment)?)
    } else {
        None
    };
    let mut plans: Vec<ipc_types::AssignmentMsg> = Vec::new();

    let hello = AgentCommand::new(args.id, u64::MAX, [0.0; 2]);
    // MAVLink execution (`--mavlink`): setpoints out, the vehicle's telemetry in.
    let mut link = match args.mavlink.mavlink {
        Some(_) => Some(crate::mavlink_link::Link::open(&args.mavlink, args.id, args.mavlink_out.as_deref())?),
        None => None,
    };
    let mut last_cmd: Option<(u64, [f64; 2])> = None;
    let mut stats = AgentStats { id: args.id, ..Default::default() };
    let mut decided = 0u64;
    let mut table = NeighbourTable::new(n);
    // The other UAVs flying at the current tick (their agents are expected to answer it).
    let mut flying: Vec<u32> = Vec::with_capacity(n);
    let mut tasks: Vec<TaskWire> = Vec::with_capacity(MAX_TASKS);
    let mut last_tick: Option<u64> = None;
    let mut last_heard = Instant::now();
    let mut last_hello = Instant::now() - Duration::from_secs(1);
    let idle = Duration::from_secs_f64(args.idle_timeout_s);
    loop {
        if let Some(l) = link.as_mut() {
            l.service(Instant::now(), last_cmd);
        }
        if last_tick.is_none() && last_hello.elapsed() > Duration::from_millis(100) {
            channels::send_copy(&cmd_pub, hello).map_err(|e| anyhow::anyhow!("hello: {e}"))?;
            let _ = cmd_notifier.notify();
            last_hello = Instant::now();
        }
        // Newest tick, copied out of shared memory field by field (only what we use).
        let mut fresh: Option<(u64, f64, f64, u32, ipc_types::UavPose)> = None;
        loop {
            let sample = match tick_sub.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => bail!("tick receive: {e:?}"),
            };
            let msg: &TickMsg = &sample;
            if msg.version != PROTOCOL_VERSION {
                continue;
            }
            if msg.flags & tick_flags::STOP != 0 {
                return write_stats(args, &stats);
            }
            if last_tick.is_some_and(|t| msg.tick <= t) {
                continue;
            }
            let me = msg.uavs.get(args.id as usize).copied();
            let Some(me) = me.filter(|m| m.id == args.id) else { continue };
            tasks.clear();
            tasks.extend_from_slice(&msg.tasks[..(msg.n_tasks as usize).min(MAX_TASKS)]);
            stats.world_to_agent.record(channels::wall_ns().saturating_sub(msg.sent_ns));
            flying.clear();
            flying.extend(
                msg.uavs[..n.min(MAX_UAVS)]
                    .iter()
                    .filter(|u| u.status == uav_status::ALIVE && u.id != args.id)
                    .map(|u| u.id),
            );
            fresh = Some((msg.tick, msg.sim_time, msg.dt, msg.n_uavs, me));
        }
        let Some((tick, sim_time, dt, _n_uavs, mut me)) = fresh else {
            if last_heard.elapsed() > idle {
                bail!("no tick from the world for {:.0} s", idle.as_secs_f64());
            }
            let wait = link.as_ref().map_or(Duration::from_millis(50), |l| l.wait_bound(Instant::now()));
            let _ = tick_listener.timed_wait(|_| {}, wait);
            continue;
        };
        if let Some(l) = link.as_mut() {
            l.observe(&mut me, Instant::now());
        }
        last_heard = Instant::now();
        last_tick = Some(tick);
        drain_states(&state_subs, &mut table, &mut stats, args.id);
        if me.status == ipc_types::uav_status::LOST {
            if link.as_ref().is_some_and(|l| l.vehicle_reported_lost()) {
                // Its MAVLink vehicle went silent: the loss is final, no rejoin.
                continue;
            }
            // The world gave this UAV up (this process is a restart, or was stalled): ask to
            // take it over again, and decide nothing until the world agrees.
            channels::send_copy(&cmd_pub, hello).map_err(|e| anyhow::anyhow!("hello: {e}"))?;
            let _ = cmd_notifier.notify();
            continue;
        }
        if let Some(f) = args.fault
            && decided >= f.after
        {
            match f.kind {
                FaultKind::Crash => std::process::abort(),
                FaultKind::Hang => loop {
                    std::thread::sleep(Duration::from_secs(1));
                },
                FaultKind::Nan | FaultKind::Garbage => {}
            }
        }
        decided += 1;
        let t0 = Instant::now();
        let neighbours =
            select_neighbours(table.iter(), &me, tick, scenario.comm_radius_m, scenario.packet_loss, scenario.seed);
        let assignment = match &assign_sub {
            Some(sub) => {
                while let Ok(Some(a)) = sub.receive() {
                    if a.version == PROTOCOL_VERSION {
                        plans.push(*a);
                    }
                }
                // The newest plan made from an earlier tick (the one the world waited for).
                plans.retain(|p| p.plan_tick + 2 >= tick || p.plan_tick < tick);
                let best = plans.iter().filter(|p| p.plan_tick < tick).max_by_key(|p| p.plan_tick).copied();
                plans.retain(|p| best.is_none_or(|b| p.plan_tick >= b.plan_tick));
                Some(best.map_or(ipc_types::NONE_ID, |p| {
                    p.task_of.get(args.id as usize).copied().unwrap_or(ipc_types::NONE_ID)
                }))
            }
            None => None,
        };
        let obs = Observation { tick, sim_time, dt, me, tasks: &tasks, neighbours: &neighbours, assignment };
        let mut decision = agent.decide(&obs);
        let took = t0.elapsed().as_nanos() as u64;
        if let Some(l) = link.as_mut() {
            l.annotate(&mut decision.command, Instant::now());
        }
        last_cmd = Some((tick, decision.command.vel));
        decision.command.decision_ns = took;
        let send_state = |mut st: AgentState| {
            st.sent_ns = channels::wall_ns();
            channels::send_copy(&state_pub, st).map_err(|e| anyhow::anyhow!("state: {e}"))
        };
        let send_command = |mut c: AgentCommand| {
            c.sent_ns = channels::wall_ns();
            channels::send_copy(&cmd_pub, c).map_err(|e| anyhow::anyhow!("command: {e}"))
        };
        let honest = match args.fault {
            Some(f) if decided > f.after => {
                for m in misbehave(f.kind, &decision, n, tick) {
                    match m {
                        Outgoing::State(st) => send_state(*st)?,
                        Outgoing::Command(c) => send_command(c)?,
                    };
                }
                false
            }
            _ => {
                // State first, then command: once the world holds every command of tick k,
                // every state of tick k is published.
                send_state(decision.state)?;
                send_command(decision.command)?;
                true
            }
        };
        // Wake the world only when this agent is (as far as it can see) the last of the tick:
        // every other flying UAV's state for this tick is already out. States go out before
        // commands, so the last agent to look always sees them all; a spurious extra wake-up
        // is harmless, and the world also wakes on its own every few ms.
        drain_states(&state_subs, &mut table, &mut stats, args.id);
        if !honest || flying.iter().all(|&j| table.has(j, tick)) {
            let _ = cmd_notifier.notify();
        }
    }
}

/// Take every waiting neighbour state into `table` (timing the hop for `stats`).
fn drain_states(subs: &[channels::Sub<AgentState>], table: &mut NeighbourTable, stats: &mut AgentStats, me: u32) {
    for sub in subs {
        drain_one(sub, table, stats, me);
    }
}

fn drain_one(sub: &channels::Sub<AgentState>, table: &mut NeighbourTable, stats: &mut AgentStats, me: u32) {
    while let Ok(Some(s)) = sub.receive() {
        let now = channels::wall_ns();
        let sender = s.header().publisher_id().value();
        let st: AgentState = *s;
        if !table.insert_from(st, sender) {
            stats.rejected_states += 1;
        } else if st.id != me {
            stats.agent_to_agent.record(now.saturating_sub(st.sent_ns));
        }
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

/// Write `stats` to `--stats` (when given).
fn write_stats(args: &AgentArgs, stats: &AgentStats) -> Result<()> {
    if let Some(path) = &args.stats {
        let text = serde_json::to_string(stats)?;
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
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

    #[test]
    fn a_state_from_a_second_sender_for_a_live_id_is_rejected() {
        let mut sut = NeighbourTable::new(4);
        let mut s = AgentState {
            version: PROTOCOL_VERSION,
            id: 2,
            tick: 5,
            kind: 0,
            flags: ipc_types::state_flags::ACTIVE,
            _pad: [0; 2],
            target_task: ipc_types::NONE_ID,
            pos: [10.0, 10.0],
            vel: [0.0; 2],
            target_pos: [0.0; 2],
            target_dist: 0.0,
            capability: [1.0; 3],
            capability_score: 1.0,
            gamma: 0.0,
            phi: 0.0,
            sent_ns: 0,
            n_claims: 0,
            _pad2: 0,
            claims: [ipc_types::Claim::EMPTY; ipc_types::MAX_CLAIMS],
        };
        assert!(sut.insert_from(s, 1));
        s.tick = 6;
        assert!(!sut.insert_from(s, 2), "an impostor");
        s.pos = [f64::NAN, 0.0];
        assert!(!sut.insert_from(s, 1), "NaN position");
        assert_eq!(sut.iter().count(), 1);
    }
}
