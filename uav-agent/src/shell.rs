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
use ipc_types::{AgentCommand, AgentState, MAX_TASKS, PROTOCOL_VERSION, ServiceNames, TaskWire, TickMsg, tick_flags};
use world::city::City;
use world::scenario::Scenario;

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
}

/// Per-neighbour memory of the last two states heard (a fast neighbour may already have
/// published tick k while this agent still decides tick k from states of k − 1).
#[derive(Debug, Default, Clone)]
pub struct NeighbourTable {
    slots: Vec<[Option<AgentState>; 2]>,
}

impl NeighbourTable {
    /// A table for `n` UAVs.
    pub fn new(n: usize) -> Self {
        Self { slots: vec![[None, None]; n] }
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
    let state_factory = rc.agent_state(&node)?;
    let state_pub = channels::publisher(&state_factory, &names.agent_state)?;
    let state_sub = channels::subscriber(&state_factory, &names.agent_state)?;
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
    let mut table = NeighbourTable::new(n);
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
                return Ok(());
            }
            if last_tick.is_some_and(|t| msg.tick <= t) {
                continue;
            }
            let me = msg.uavs.get(args.id as usize).copied();
            let Some(me) = me.filter(|m| m.id == args.id) else { continue };
            tasks.clear();
            tasks.extend_from_slice(&msg.tasks[..(msg.n_tasks as usize).min(MAX_TASKS)]);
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
        loop {
            match state_sub.receive() {
                Ok(Some(s)) => table.insert(*s),
                Ok(None) => break,
                Err(_) => break,
            }
        }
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
        decision.state.sent_ns = channels::wall_ns();
        channels::send_copy(&state_pub, decision.state).map_err(|e| anyhow::anyhow!("state: {e}"))?;
        if let Some(l) = link.as_mut() {
            l.annotate(&mut decision.command, Instant::now());
        }
        last_cmd = Some((tick, decision.command.vel));
        decision.command.decision_ns = took;
        decision.command.sent_ns = channels::wall_ns();
        channels::send_copy(&cmd_pub, decision.command).map_err(|e| anyhow::anyhow!("command: {e}"))?;
        let _ = cmd_notifier.notify();
    }
}
