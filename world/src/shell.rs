//! The world process: the IPC shell around the pure simulation core.
//!
//! Lockstep (default): publish tick k, wake the agents, wait for the commands of every live
//! agent up to a deadline, step, repeat. Real-time: tick on the wall clock and use the newest
//! command each agent has sent.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use ipc_types::channels::{self, RunConfig};
use ipc_types::{AgentCommand, ServiceNames, TaskSpecMsg, TickMsg, uav_status};
use serde::Serialize;

use crate::geom::Vec2;
use crate::metrics::{Summary, quantile};
use crate::scenario::Scenario;
use crate::sim::{self, Env, Pending, WorldState};
use crate::trace::{Recorder, Trace};
use crate::wire::{self, SPEC_END};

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
    /// Agents' own decision time per tick (µs, all agents pooled).
    pub decision_us_p50: f64,
    pub decision_us_p99: f64,
    pub decision_us_mean: f64,
    /// Messages rejected at the wire (version, id, tick).
    pub rejected_messages: u64,
    /// Ticks at which the real-time loop overran its period.
    pub missed_deadlines: u64,
    pub agents_detected_dead: u64,
    pub wall_time_s: f64,
    /// MAVLink vehicle mode: external poses used, rejected (implausible), vehicles lost.
    #[serde(default)]
    pub external_poses_applied: u64,
    #[serde(default)]
    pub external_poses_rejected: u64,
    #[serde(default)]
    pub vehicles_lost: u64,
}

/// Run the world process to the end of its episode.
pub fn run(args: &WorldArgs) -> Result<()> {
    let started = Instant::now();
    let text = std::fs::read_to_string(&args.scenario)
        .with_context(|| format!("cannot read scenario {}", args.scenario.display()))?;
    let scenario = Scenario::parse(&text).with_context(|| format!("scenario {}", args.scenario.display()))?;
    let n = scenario.n_uavs();
    let env = Env::new(scenario);
    let mut state = sim::init(&env);
    let rc = RunConfig::new(&args.run_id, n)?;
    let node = rc.node(ServiceNames::WORLD_NODE)?;
    let names = rc.names.clone();
    let tick_pub = channels::publisher(&rc.tick(&node)?, &names.tick)?;
    let tick_notifier = channels::notifier(&rc.tick_event(&node)?, &names.tick_event)?;
    let cmd_sub = channels::subscriber(&rc.agent_command(&node)?, &names.agent_command)?;
    let cmd_listener = channels::listener(&rc.command_event(&node)?, &names.command_event)?;
    let spec_sub = channels::subscriber(&rc.task_spec(&node)?, &names.task_spec)?;
    // Centralized baselines: the world also waits for the planner's plan of each tick.
    let centralized = env.scenario.algorithm.is_centralized();
    let assign_sub =
        if centralized { Some(channels::subscriber(&rc.assignment(&node)?, &names.assignment)?) } else { None };
    let mut planned_tick: Option<u64> = None;

    let deadline = Instant::now() + Duration::from_secs_f64(args.startup_timeout_s);
    let specs = receive_specs(&spec_sub, env.city.params.size_m, deadline)?;
    sim::queue_specs(&mut state, specs);
    wait_for_hellos(&cmd_sub, &cmd_listener, n, deadline)?;
    if let Some(sub) = &assign_sub {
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
            let _ = cmd_listener.timed_wait(|_| {}, Duration::from_millis(10));
        }
    }

    let mut log = TrajectoryLog::new(&args.out, &env)?;
    let mut cmds: Vec<Option<Vec2>> = vec![None; n];
    let mut newest: Vec<Option<(u64, Vec2)>> = vec![None; n];
    // MAVLink vehicle mode: the newest pose each agent forwarded from its vehicle.
    let mut reports: Vec<Option<crate::external::Report>> = vec![None; n];
    let mut external = crate::external::ExternalPoses::default();
    let mut tick_us = Vec::with_capacity(env.scenario.n_ticks() as usize);
    let mut decision_us: Vec<f64> = Vec::new();
    let mut rejected = 0u64;
    let mut missed = 0u64;
    let mut detected_dead = 0u64;
    let period = Duration::from_secs_f64(env.scenario.tick_s);
    let lockstep_deadline = Duration::from_secs_f64(env.scenario.lockstep.deadline_ms / 1000.0);
    let mut next_tick_at = Instant::now();
    while !sim::finished(&state, &env) {
        let t0 = Instant::now();
        log.record(&state);
        publish_tick(&tick_pub, &state, &env, false)?;
        let _ = tick_notifier.notify();
        let k = state.tick;
        cmds.iter_mut().for_each(|c| *c = None);
        if args.realtime {
            next_tick_at += period;
            loop {
                drain_commands(&cmd_sub, n, &mut newest, &mut reports, &mut decision_us, &mut rejected, |_| true);
                let now = Instant::now();
                if now >= next_tick_at {
                    break;
                }
                let _ = cmd_listener.timed_wait(|_| {}, next_tick_at - now);
            }
            if Instant::now() > next_tick_at + period / 2 {
                missed += 1;
            }
            for (c, latest) in cmds.iter_mut().zip(&newest) {
                // Newest command of the last few ticks; older ones count as missing.
                *c = latest.filter(|(t, _)| t + 5 >= k).map(|(_, v)| v);
            }
        } else {
            let until = t0 + lockstep_deadline;
            let mut checked_liveness = false;
            loop {
                drain_commands(&cmd_sub, n, &mut newest, &mut reports, &mut decision_us, &mut rejected, |t| t == k);
                for (c, latest) in cmds.iter_mut().zip(&newest) {
                    if let Some((t, v)) = latest
                        && *t == k
                    {
                        *c = Some(*v);
                    }
                }
                if let Some(sub) = &assign_sub {
                    while let Ok(Some(a)) = sub.receive() {
                        if a.version == ipc_types::PROTOCOL_VERSION && a.plan_tick != u64::MAX {
                            planned_tick = planned_tick.max(Some(a.plan_tick));
                        }
                    }
                }
                let plan_ready = !centralized || planned_tick.is_some_and(|t| t >= k);
                let waiting: Vec<u32> = state
                    .uavs
                    .iter()
                    .filter(|u| u.status != uav_status::LOST && cmds[u.id as usize].is_none())
                    .map(|u| u.id)
                    .collect();
                if waiting.is_empty() && plan_ready {
                    break;
                }
                let now = Instant::now();
                if now >= until {
                    break;
                }
                if !checked_liveness && now - t0 > Duration::from_millis(20) {
                    checked_liveness = true;
                    for id in dead_agents(&rc, &waiting) {
                        sim::mark_lost(&mut state, id);
                        detected_dead += 1;
                    }
                    continue;
                }
                let _ = cmd_listener.timed_wait(|_| {}, (until - now).min(Duration::from_millis(5)));
            }
        }
        external.apply(&mut state, env.city.params.size_m, &mut reports);
        sim::step(&mut state, &env, &cmds);
        tick_us.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    // Tell the agents to stop (twice: a slow one may miss the first wake-up).
    for _ in 0..2 {
        publish_tick(&tick_pub, &state, &env, true)?;
        let _ = tick_notifier.notify();
        std::thread::sleep(Duration::from_millis(20));
    }
    log.record(&state);
    log.finish()?;
    let tasks_path = args.out.join("tasks.csv");
    std::fs::write(&tasks_path, sim::task_csv(&sim::task_table(&state)))
        .with_context(|| format!("cannot write {}", tasks_path.display()))?;
    let result = WorldResult {
        summary: sim::summary(&state, &env),
        tick_wall_us_p50: quantile(&tick_us, 0.5),
        tick_wall_us_p99: quantile(&tick_us, 0.99),
        decision_us_p50: quantile(&decision_us, 0.5),
        decision_us_p99: quantile(&decision_us, 0.99),
        decision_us_mean: crate::metrics::mean(&decision_us),
        rejected_messages: rejected,
        missed_deadlines: missed,
        agents_detected_dead: detected_dead,
        wall_time_s: started.elapsed().as_secs_f64(),
        external_poses_applied: external.applied,
        external_poses_rejected: external.rejected,
        vehicles_lost: external.vehicles_lost,
    };
    let path = args.out.join("world-result.json");
    std::fs::write(&path, serde_json::to_string_pretty(&result)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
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

/// Wait until every agent has said hello (a command with tick `u64::MAX`).
fn wait_for_hellos(
    sub: &channels::Sub<AgentCommand>,
    listener: &iceoryx2::port::listener::Listener<channels::Svc>,
    n: usize,
    deadline: Instant,
) -> Result<()> {
    let mut seen = vec![false; n];
    loop {
        while let Some(sample) = sub.receive().map_err(|e| anyhow::anyhow!("command receive: {e:?}"))? {
            let c: AgentCommand = *sample;
            if c.tick == u64::MAX && (c.id as usize) < n && c.version == ipc_types::PROTOCOL_VERSION {
                seen[c.id as usize] = true;
            }
        }
        if seen.iter().all(|s| *s) {
            return Ok(());
        }
        if Instant::now() > deadline {
            let missing: Vec<usize> = (0..n).filter(|i| !seen[*i]).collect();
            bail!("timed out waiting for agents {missing:?} to connect");
        }
        let _ = listener.timed_wait(|_| {}, Duration::from_millis(10));
    }
}

fn drain_commands(
    sub: &channels::Sub<AgentCommand>,
    n: usize,
    newest: &mut [Option<(u64, Vec2)>],
    reports: &mut [Option<crate::external::Report>],
    decision_us: &mut Vec<f64>,
    rejected: &mut u64,
    keep: impl Fn(u64) -> bool,
) {
    loop {
        let sample = match sub.receive() {
            Ok(Some(s)) => s,
            Ok(None) => break,
            Err(_) => {
                *rejected += 1;
                break;
            }
        };
        let c: AgentCommand = *sample;
        if c.tick == u64::MAX {
            continue; // a late hello
        }
        match wire::command_velocity(&c, n) {
            Ok(v) => {
                if keep(c.tick) || newest[c.id as usize].is_none_or(|(t, _)| c.tick > t) {
                    newest[c.id as usize] = Some((c.tick, v));
                    if c.flags != 0 {
                        let (pos, vel) = (Vec2::new(c.ext_pos[0], c.ext_pos[1]), Vec2::new(c.ext_vel[0], c.ext_vel[1]));
                        reports[c.id as usize] = Some(crate::external::Report { flags: c.flags, pos, vel });
                    }
                }
                if decision_us.len() < 2_000_000 {
                    decision_us.push(c.decision_ns as f64 / 1000.0);
                }
            }
            Err(_) => *rejected += 1,
        }
    }
}

/// Ids among `waiting` whose agent node iceoryx2 lists as dead.
fn dead_agents(rc: &RunConfig, waiting: &[u32]) -> Vec<u32> {
    let mut dead = Vec::new();
    let _ = Node::<channels::Svc>::list(&rc.config, |node_state| {
        if let NodeState::Dead(view) = &node_state
            && let Some(details) = view.details()
        {
            let name = details.name().as_str().to_owned();
            if let Some(id) = name.strip_prefix("cf-agent-").and_then(|s| s.parse::<u32>().ok())
                && waiting.contains(&id)
            {
                dead.push(id);
            }
        }
        CallbackProgression::Continue
    });
    dead.sort_unstable();
    dead.dedup();
    dead
}

/// The file name of a run's trace in its output folder.
pub const TRACE_FILE: &str = "trace.cftrace";

/// Write `trace` to `path` (the format of [`crate::trace`]).
pub fn write_trace(path: &Path, trace: &Trace) -> Result<()> {
    let bytes = trace.encode().with_context(|| format!("cannot encode {}", path.display()))?;
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// Read the trace at `path`; a defect is an error naming the file and what is wrong.
pub fn read_trace(path: &Path) -> Result<Trace> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    Trace::decode(&bytes).with_context(|| format!("trace {}", path.display()))
}

/// What a run records as it goes: `trajectories.csv` (every UAV, every tenth tick) and the
/// trace ([`Recorder`], every tick; written as [`TRACE_FILE`] by [`TrajectoryLog::finish`]).
#[derive(Debug)]
pub struct TrajectoryLog {
    traj: std::io::BufWriter<std::fs::File>,
    every: u64,
    out: PathBuf,
    recorder: Recorder,
}

impl TrajectoryLog {
    /// Create `out/trajectories.csv` and a recorder for an episode of `env`.
    pub fn new(out: &Path, env: &Env) -> Result<Self> {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let path = out.join("trajectories.csv");
        let f = std::fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut traj = std::io::BufWriter::new(f);
        writeln!(traj, "t,uav,kind,status,x,y,vx,vy")?;
        Ok(Self { traj, every: 10, out: out.to_path_buf(), recorder: Recorder::new(env) })
    }

    /// Record `state`: into the trace always, into the CSV every tenth tick.
    pub fn record(&mut self, state: &WorldState) {
        self.recorder.record(state);
        if !state.tick.is_multiple_of(self.every) {
            return;
        }
        for u in &state.uavs {
            let _ = writeln!(
                self.traj,
                "{:.1},{},{},{},{:.2},{:.2},{:.2},{:.2}",
                state.t,
                u.id,
                u.kind.code(),
                u.status,
                u.pos.x,
                u.pos.y,
                u.vel.x,
                u.vel.y
            );
        }
    }

    /// Flush the CSV, write the trace file and hand the trace back.
    pub fn finish(mut self) -> Result<Trace> {
        self.traj.flush()?;
        let trace = self.recorder.finish();
        write_trace(&self.out.join(TRACE_FILE), &trace)?;
        Ok(trace)
    }
}
