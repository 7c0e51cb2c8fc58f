//! A host: the gateway on a machine that runs some of a run's agents (`coordfield agents
//! --connect`).
//!
//! Two threads. *Down*: take each downlink frame; write its states to mirror boards (UAVs
//! of other hosts only), its slices (this host's own UAVs only) to the host's slices
//! blackboard, publish its plans and this host's UAVs' statuses (`fleet`, for the host's
//! supervisor), then publish the tick and wake the agents. *Up*: wake on the agents' command
//! event; for each command of tick k read the agent's own state of k from its board and put
//! both, state first, in one uplink frame; a hello goes as it is. Every
//! [`HEARTBEAT_EVERY`] the frame also carries which of the host's agents have a live node.
//!
//! The host's iceoryx2 services live under a namespace of its own (`local_run_id`), so a
//! host on the same machine as the hub (or as another host) never shares memory with it.

use std::ops::RangeInclusive;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use iceoryx2::prelude::{CallbackProgression, Node, NodeState};
use ipc_types::channels::{self, RunConfig, Svc};
use ipc_types::net::{self, FrameHeader, FrameWriter, Heartbeat, frame_kind, tag};
use ipc_types::{AgentSlice, AssignmentMsg, FleetEntry, FleetMsg, PROTOCOL_VERSION, TickMsg, uav_status};

use crate::boards::{Mirrors, Readers};
use crate::hub::{join_all, spawn_thread};
use crate::net::{Keys, Role, Session};
use crate::{GatewayError, Stats, StatsSnapshot};

/// How often a host tells the hub which of its agents are alive.
pub const HEARTBEAT_EVERY: Duration = Duration::from_millis(100);

/// After a tick, how long the up thread polls for its agents' commands (an agent wakes its
/// command event only when it believes itself the last of the tick, and on a host it never
/// sees the other hosts' states of the tick, so the event cannot be relied on here).
pub const POLL_FOR: Duration = Duration::from_millis(200);

/// How often the up thread polls while commands are due.
pub const POLL_EVERY: Duration = Duration::from_micros(50);

/// What the down thread tells the up thread of the newest tick: its number and how many of
/// this host's UAVs are in service in it (their commands are due).
#[derive(Debug, Default)]
struct Due {
    tick: AtomicU64,
    in_service: AtomicU64,
    /// `Instant` of the tick's arrival, as ns since the gateway started.
    at_ns: AtomicU64,
}

/// What a host needs to know.
#[derive(Debug, Clone)]
pub struct HostConfig {
    /// The world's run id (the run's Zenoh keys).
    pub run_id: String,
    /// This host's own iceoryx2 namespace (a run id of its own).
    pub local_run_id: String,
    pub n_uavs: usize,
    pub latency_ticks: u32,
    pub centralized: bool,
    /// The UAVs whose agents run here.
    pub uavs: RangeInclusive<u32>,
}

/// Connect to the hub at `endpoint` and ask it for the set-up of `uavs` until it answers or
/// `wait` passes: the hub's document, or why it refused.
pub fn connect(
    endpoint: &str,
    run_id: &str,
    uavs: &RangeInclusive<u32>,
    wait: Duration,
) -> Result<(Arc<Session>, Vec<u8>), GatewayError> {
    let session = Arc::new(Session::open(Role::Host, endpoint)?);
    let keys = Keys::for_run(run_id);
    let asked = format!("{}-{}", uavs.start(), uavs.end());
    let until = Instant::now() + wait;
    loop {
        match session.ask(&keys.setup, asked.as_bytes(), Duration::from_millis(500)) {
            Some(Ok(setup)) => return Ok((session, setup)),
            Some(Err(why)) => return Err(GatewayError::Refused(why)),
            None if Instant::now() < until => std::thread::sleep(Duration::from_millis(100)),
            None => {
                return Err(GatewayError::NoHub {
                    run: run_id.to_owned(),
                    endpoint: endpoint.to_owned(),
                    secs: wait.as_secs(),
                });
            }
        }
    }
}

/// The running host gateway; [`Host::stop`] ends it.
#[derive(Debug)]
pub struct Host {
    stop: Arc<AtomicBool>,
    threads: Vec<crate::hub::Thread>,
    stats: Arc<Stats>,
    /// Milliseconds since `started` at which the last downlink frame came.
    last_down_ms: Arc<AtomicU64>,
    started: Instant,
    _session: Arc<Session>,
}

impl Host {
    /// Start forwarding between `session` (from [`connect`]) and this host's agents.
    pub fn start(cfg: HostConfig, session: Arc<Session>) -> Result<Self, GatewayError> {
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Stats::default());
        let started = Instant::now();
        let last_down_ms = Arc::new(AtomicU64::new(0));
        let due = Arc::new(Due { tick: AtomicU64::new(u64::MAX), ..Due::default() });
        let mut threads = Vec::new();
        let (c, s, st, f, l, d) = (
            cfg.clone(),
            Arc::clone(&session),
            Arc::clone(&stats),
            Arc::clone(&stop),
            Arc::clone(&last_down_ms),
            Arc::clone(&due),
        );
        let clock = Clock { started, last_down_ms: l, due: d };
        threads.push(spawn_thread("host-down", move |ready| down(&c, &s, &st, &f, &clock, ready))?);
        let (c, s, st, f) = (cfg, Arc::clone(&session), Arc::clone(&stats), Arc::clone(&stop));
        let clock = Clock { started, last_down_ms: Arc::clone(&last_down_ms), due };
        match spawn_thread("host-up", move |ready| up(&c, &s, &st, &f, &clock, ready)) {
            Ok(t) => threads.push(t),
            Err(e) => {
                stop.store(true, Ordering::SeqCst);
                let _ = join_all(threads);
                return Err(e);
            }
        }
        Ok(Self { stop, threads, stats, last_down_ms, started, _session: session })
    }

    /// How long since the hub last sent a frame (since the start, before the first).
    pub fn silent_for(&self) -> Duration {
        let last = Duration::from_millis(self.last_down_ms.load(Ordering::Relaxed));
        self.started.elapsed().saturating_sub(last)
    }

    /// Has a thread ended (it failed)?
    pub fn failed(&self) -> bool {
        self.threads.iter().any(|(_, t)| t.is_finished())
    }

    /// The counters so far.
    pub fn stats(&self) -> StatsSnapshot {
        self.stats.snapshot()
    }

    /// Stop both threads; the final counters.
    pub fn stop(mut self) -> Result<StatsSnapshot, GatewayError> {
        self.stop.store(true, Ordering::SeqCst);
        join_all(std::mem::take(&mut self.threads))?;
        Ok(self.stats.snapshot())
    }
}

impl Drop for Host {
    /// A gateway dropped without [`Host::stop`] (an error or Ctrl-C unwinding the run) still
    /// stops its threads, so that their iceoryx2 nodes close before the run's files go.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = join_all(std::mem::take(&mut self.threads));
    }
}

/// What the two threads share of time: when the hub last spoke, and the newest tick.
#[derive(Debug)]
struct Clock {
    started: Instant,
    last_down_ms: Arc<AtomicU64>,
    due: Arc<Due>,
}

impl Clock {
    fn since_start_ns(&self) -> u64 {
        self.started.elapsed().as_nanos() as u64
    }
}

/// The down thread: every downlink frame, published to this host's agents.
fn down(
    cfg: &HostConfig,
    session: &Session,
    stats: &Stats,
    stop: &AtomicBool,
    clock: &Clock,
    ready: mpsc::Sender<Result<(), GatewayError>>,
) -> Result<(), GatewayError> {
    let rc = RunConfig::new(&cfg.local_run_id, cfg.n_uavs)?.with_latency(cfg.latency_ticks);
    let node = rc.node(crate::DOWN_NODE)?;
    let tick_pub = channels::publisher(&rc.tick(&node)?, &rc.names.tick)?;
    let notifier = channels::notifier(&rc.tick_event(&node)?, &rc.names.tick_event)?;
    let assign_pub = match cfg.centralized {
        true => Some(channels::publisher(&rc.assignment(&node)?, &rc.names.assignment)?),
        false => None,
    };
    let fleet_pub = channels::publisher(&rc.fleet(&node)?, &rc.names.fleet)?;
    let slices = rc.create_slices(&node, cfg.n_uavs)?;
    let slice_writer = channels::SliceWriter::new(&slices, cfg.uavs.clone().filter(|id| (*id as usize) < cfg.n_uavs))?;
    let sub = session.subscriber(&Keys::for_run(&cfg.run_id).down)?;
    // Board 0 of every other UAV, which its first incarnation writes: an agent opens these
    // before it says hello, and the hub sends no tick before every agent said hello.
    let mut mirrors = Mirrors::default();
    for id in (0..cfg.n_uavs as u32).filter(|id| !cfg.uavs.contains(id)) {
        mirrors.ensure(&rc, &node, id, 0)?;
    }
    let _ = ready.send(Ok(()));
    let mut tick = Box::new(TickMsg::EMPTY);
    let mut plans: Vec<AssignmentMsg> = Vec::new();
    let mut fleet = Box::new(FleetMsg::EMPTY);
    while !stop.load(Ordering::SeqCst) {
        let Some(frame) = sub.recv_timeout(Duration::from_millis(20)) else { continue };

        clock.last_down_ms.store(clock.started.elapsed().as_millis() as u64, Ordering::Relaxed);
        Stats::add(&stats.frames_in, 1);
        Stats::add(&stats.bytes_in, frame.bytes.len() as u64);
        let ok = match net::parse(&frame.bytes) {
            Ok((h, records)) if h.kind == frame_kind::DOWN => {
                let mut down = Down { cfg, rc: &rc, node: &node, mirrors: &mut mirrors, slices: &slice_writer, stats };
                down.apply(&records, &mut tick, &mut plans, &mut fleet)
            }
            _ => false,
        };
        if !ok {
            Stats::add(&stats.rejected, 1);
            continue;
        }
        if let Some(p) = &assign_pub {
            for a in plans.drain(..) {
                let _ = channels::send_copy(p, a);
            }
        }
        let in_service = fleet
            .entries()
            .iter()
            .filter(|u| cfg.uavs.contains(&u.id) && matches!(u.status, uav_status::ALIVE | uav_status::HOLDING))
            .count();
        let f: &FleetMsg = &fleet;
        channels::send_with(&fleet_pub, |slot| {
            slot.write(*f);
        })?;
        let t: &TickMsg = &tick;
        channels::send_with(&tick_pub, |slot| {
            slot.write(*t);
        })?;
        clock.due.in_service.store(in_service as u64, Ordering::Relaxed);
        clock.due.at_ns.store(clock.since_start_ns(), Ordering::Relaxed);
        clock.due.tick.store(t.tick, Ordering::Release);
        let _ = notifier.notify();
        Stats::add(&stats.ticks, 1);
    }
    Ok(())
}

/// What the down thread writes a downlink frame into.
struct Down<'a> {
    cfg: &'a HostConfig,
    rc: &'a RunConfig,
    node: &'a Node<Svc>,
    mirrors: &'a mut Mirrors,
    slices: &'a channels::SliceWriter,
    stats: &'a Stats,
}

impl Down<'_> {
    /// Take in one downlink frame: states to mirrors (other hosts' UAVs only), this host's
    /// UAVs' slices to the slices blackboard (and their statuses into `fleet`), plans kept
    /// for publishing, the tick decoded into `tick`. False when the frame has no valid tick.
    fn apply(
        &mut self,
        records: &[net::Record<'_>],
        tick: &mut TickMsg,
        plans: &mut Vec<AssignmentMsg>,
        fleet: &mut FleetMsg,
    ) -> bool {
        let Some(t) = records.iter().find(|r| r.tag == tag::TICK) else { return false };
        if t.tick_into(tick).is_err() || tick.version != PROTOCOL_VERSION {
            return false;
        }
        let (cfg, stats) = (self.cfg, self.stats);
        let mine = |id: u32| cfg.uavs.contains(&id);
        *fleet = FleetMsg { tick: tick.tick, n_uavs: 0, ..FleetMsg::EMPTY };
        for r in records {
            let ok = match r.tag {
                tag::TICK => true,
                tag::STATE => match r.state() {
                    Ok((board, s)) if (s.id as usize) < cfg.n_uavs => {
                        mine(s.id) || self.mirrors.write(self.rc, self.node, board, &s).is_ok()
                    }
                    _ => false,
                },
                tag::SLICE => match r.slice() {
                    Ok(sl) if mine(sl.me.id) && sl.version == PROTOCOL_VERSION && sl.tick == tick.tick => {
                        self.note_status(fleet, &sl);
                        self.slices.write(&sl)
                    }
                    _ => false,
                },
                tag::ASSIGNMENT => match r.assignment() {
                    Ok(a) => {
                        plans.push(a);
                        true
                    }
                    Err(_) => false,
                },
                _ => false,
            };
            if !ok {
                Stats::add(&stats.rejected, 1);
            }
        }
        true
    }

    /// This host's UAV of `slice`, in the host's fleet view.
    fn note_status(&self, fleet: &mut FleetMsg, slice: &AgentSlice) {
        let k = fleet.n_uavs as usize;
        if k < fleet.uavs.len() {
            fleet.uavs[k] = FleetEntry { id: slice.me.id, status: slice.me.status, ..FleetEntry::EMPTY };
            fleet.n_uavs += 1;
        }
    }
}

/// The up thread: this host's agents' states and commands, and its heartbeat.
fn up(
    cfg: &HostConfig,
    session: &Session,
    stats: &Stats,
    stop: &AtomicBool,
    clock: &Clock,
    ready: mpsc::Sender<Result<(), GatewayError>>,
) -> Result<(), GatewayError> {
    let rc = RunConfig::new(&cfg.local_run_id, cfg.n_uavs)?.with_latency(cfg.latency_ticks);
    let node = rc.node(crate::UP_NODE)?;
    let cmd_sub = channels::subscriber(&rc.agent_command(&node)?, &rc.names.agent_command)?;
    // Woken by each tick this host's down thread publishes (then it polls for the
    // commands, see POLL_FOR), and by agents that wake the command event.
    let tick_listener = channels::listener(&rc.tick_event(&node)?, &rc.names.tick_event)?;
    let listener = channels::listener(&rc.command_event(&node)?, &rc.names.command_event)?;
    let host = crate::host_id(&cfg.uavs);
    let publisher = session.publisher(&Keys::for_run(&cfg.run_id).up(host))?;
    let _ = ready.send(Ok(()));
    let mut readers = Readers::new(cfg.n_uavs);
    let mut w = FrameWriter::default();
    let mut seq = 0u64;
    let mut next_heartbeat = Instant::now();
    // The tick whose commands are being collected, and how many came.
    let (mut current, mut answered) = (u64::MAX, 0u64);
    while !stop.load(Ordering::SeqCst) {
        let tick = clock.due.tick.load(Ordering::Acquire);
        if tick != current {
            (current, answered) = (tick, 0);
        }
        let polling = tick != u64::MAX
            && answered < clock.due.in_service.load(Ordering::Relaxed)
            && clock.since_start_ns().saturating_sub(clock.due.at_ns.load(Ordering::Relaxed))
                < POLL_FOR.as_nanos() as u64;
        if polling {
            std::thread::sleep(POLL_EVERY);
        } else {
            let wait = next_heartbeat
                .saturating_duration_since(Instant::now())
                .clamp(Duration::from_micros(20), Duration::from_millis(5));
            let _ = tick_listener.timed_wait(|_| {}, wait);
            let _ = listener.try_wait(|_| {});
        }
        w.begin(FrameHeader { kind: frame_kind::UP, host, seq });
        while let Ok(Some(sample)) = cmd_sub.receive() {
            let c = *sample;
            drop(sample);
            if c.tick == current {
                answered += 1;
            }

            if !cfg.uavs.contains(&c.id) || (c.id as usize) >= cfg.n_uavs {
                Stats::add(&stats.rejected, 1);
                continue;
            }
            if c.tick == u64::MAX {
                if let Ok(board) = u16::try_from(c.board) {
                    follow_until(&mut readers, &rc, &node, c.id, board, Duration::from_millis(50));
                }
            } else if let Some((board, s)) = readers.state_of(c.id, c.tick) {
                w.state(board, &s);
            }
            w.command(&c);
        }
        if Instant::now() >= next_heartbeat {
            next_heartbeat = Instant::now() + HEARTBEAT_EVERY;
            w.heartbeat(&live_agents(&rc, &cfg.uavs));
        }
        if w.records() > 0 {
            publisher.put(w.bytes())?;
            seq += 1;
            Stats::add(&stats.frames_out, 1);
            Stats::add(&stats.bytes_out, w.bytes().len() as u64);
        }
    }
    Ok(())
}

/// Follow board `board` of agent `id`, retrying for up to `wait` (it made the board before
/// its hello, but opening races the creation's last writes).
fn follow_until(readers: &mut Readers, rc: &RunConfig, node: &Node<Svc>, id: u32, board: u16, wait: Duration) {
    let until = Instant::now() + wait;
    loop {
        readers.follow(rc, node, id, board);
        if readers.is_open(id, board) || Instant::now() >= until {
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// This host's heartbeat: which agents of `uavs` have a live iceoryx2 node now.
fn live_agents(rc: &RunConfig, uavs: &RangeInclusive<u32>) -> Heartbeat {
    let mut hb = Heartbeat::new(*uavs.start(), *uavs.end());
    let _ = Node::<Svc>::list(&rc.config, |state| {
        if let NodeState::Alive(view) = &state
            && let Some(d) = iceoryx2::node::NodeView::details(view)
            && let Some(id) = d.name().as_str().strip_prefix("cf-agent-").and_then(|s| s.parse::<u32>().ok())
            && uavs.contains(&id)
        {
            hb.set_live(id);
        }
        CallbackProgression::Continue
    });
    hb
}
