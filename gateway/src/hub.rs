//! The hub: the gateway on the world's host (`coordfield run --listen`).
//!
//! Two threads. *Down*: wake on each tick the world publishes; put one downlink frame with
//! any new plans, the state of the tick before of every UAV whose board it can read (local
//! agents' boards and the remote ones' mirrors; which boards, the world's `fleet` view
//! says), the remote UAVs' own slices of the tick, then the tick. *Up*: take the hosts'
//! uplink frames; an agent's hello makes (or renews) its proxy and its mirror board, its
//! state goes to the mirror, its command out through the proxy; a heartbeat that no longer
//! lists an agent, or a host silent for longer than the host timeout, drops proxies.

use std::collections::BTreeMap;
use std::ops::RangeInclusive;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::Node;
use ipc_types::channels::{self, RunConfig, Svc};
use ipc_types::net::{self, FrameHeader, FrameWriter, frame_kind, tag};
use ipc_types::{AgentCommand, FleetMsg, NO_BOARD, PROTOCOL_VERSION, ServiceNames, TickMsg};

use crate::boards::{Mirrors, Readers};
use crate::net::{Answering, Keys, Role, Session};
use crate::{GatewayError, Stats, StatsSnapshot};

/// What the hub needs to know.
#[derive(Debug, Clone)]
pub struct HubConfig {
    /// The run id: the world's iceoryx2 namespace, and the run's Zenoh keys.
    pub run_id: String,
    pub n_uavs: usize,
    pub latency_ticks: u32,
    /// A centralized baseline: plans are forwarded too.
    pub centralized: bool,
    /// The UAVs whose agents run on other hosts.
    pub remote: RangeInclusive<u32>,
    /// Where to listen (`tcp/0.0.0.0:7447`).
    pub listen: String,
    /// What a host gets when it asks for the run's set-up (the coordinator's document).
    pub setup: Vec<u8>,
    /// A host silent for this long is given up (its UAVs' proxies dropped).
    pub host_timeout: Duration,
}

/// The running hub; [`Hub::stop`] ends it.
#[derive(Debug)]
pub struct Hub {
    stop: Arc<AtomicBool>,
    threads: Vec<Thread>,
    stats: Arc<Stats>,
    _answering: Answering,
    _session: Arc<Session>,
}

/// A gateway thread and its name.
pub(crate) type Thread = (&'static str, JoinHandle<Result<(), GatewayError>>);

/// Spawn `f` as thread `name`; it reports on `ready` once its ports are open.
pub(crate) fn spawn_thread(
    name: &'static str,
    f: impl FnOnce(mpsc::Sender<Result<(), GatewayError>>) -> Result<(), GatewayError> + Send + 'static,
) -> Result<Thread, GatewayError> {
    let (tx, rx) = mpsc::channel();
    let handle = std::thread::Builder::new()
        .name(format!("gateway-{name}"))
        .spawn(move || {
            let ready = tx.clone();
            let r = f(tx);
            if let Err(e) = &r {
                let _ = ready.send(Err(GatewayError::Thread(name)));
                let _ = e;
            }
            r
        })
        .map_err(|_| GatewayError::Thread(name))?;
    match rx.recv() {
        Ok(Ok(())) => Ok((name, handle)),
        Ok(Err(_)) | Err(_) => match handle.join() {
            Ok(Err(e)) => Err(e),
            _ => Err(GatewayError::Thread(name)),
        },
    }
}

/// Join the threads; the first error wins.
pub(crate) fn join_all(threads: Vec<Thread>) -> Result<(), GatewayError> {
    let mut first = Ok(());
    for (name, t) in threads {
        let r = t.join().unwrap_or(Err(GatewayError::Thread(name)));
        if first.is_ok() {
            first = r;
        }
    }
    first
}

impl Hub {
    /// Listen, answer set-up requests, and start forwarding.
    pub fn start(cfg: HubConfig) -> Result<Self, GatewayError> {
        let session = Arc::new(Session::open(Role::Hub, &cfg.listen)?);
        let keys = Keys::for_run(&cfg.run_id);
        let claims: Arc<Mutex<BTreeMap<u32, u32>>> = Arc::default();
        let (setup, remote) = (cfg.setup.clone(), cfg.remote.clone());
        let answering = session.answer(&keys.setup, move |asked| {
            let text = String::from_utf8_lossy(asked);
            let range = crate::parse_range(&text)?;
            claim(&claims, &remote, &range)?;
            Ok(setup.clone())
        })?;
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Stats::default());
        let mut threads = Vec::new();
        let (c, s, st, f) = (cfg.clone(), Arc::clone(&session), Arc::clone(&stats), Arc::clone(&stop));
        threads.push(spawn_thread("hub-down", move |ready| down(&c, &s, &st, &f, ready))?);
        let (c, s, st, f) = (cfg, Arc::clone(&session), Arc::clone(&stats), Arc::clone(&stop));
        match spawn_thread("hub-up", move |ready| up(&c, &s, &st, &f, ready)) {
            Ok(t) => threads.push(t),
            Err(e) => {
                stop.store(true, Ordering::SeqCst);
                let _ = join_all(threads);
                return Err(e);
            }
        }
        Ok(Self { stop, threads, stats, _answering: answering, _session: session })
    }

    /// The counters so far.
    pub fn stats(&self) -> StatsSnapshot {
        self.stats.snapshot()
    }

    /// Stop both threads (their proxies and mirrors go with them); the final counters.
    pub fn stop(mut self) -> Result<StatsSnapshot, GatewayError> {
        self.stop.store(true, Ordering::SeqCst);
        join_all(std::mem::take(&mut self.threads))?;
        Ok(self.stats.snapshot())
    }
}

impl Drop for Hub {
    /// A gateway dropped without [`Hub::stop`] (an error or Ctrl-C unwinding the run) still
    /// stops its threads, so that their iceoryx2 nodes close before the run's files go.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = join_all(std::mem::take(&mut self.threads));
    }
}

/// Record that the host of `range` runs it: within the remote UAVs, and not overlapping
/// another host's range (the same range again is the same host reconnecting).
fn claim(
    claims: &Mutex<BTreeMap<u32, u32>>,
    remote: &RangeInclusive<u32>,
    range: &RangeInclusive<u32>,
) -> Result<(), String> {
    if range.start() < remote.start() || range.end() > remote.end() {
        return Err(format!(
            "UAVs {}-{} are not all remote: this run waits for UAVs {}-{} from other hosts",
            range.start(),
            range.end(),
            remote.start(),
            remote.end()
        ));
    }
    let mut claims = claims.lock().map_err(|_| "the hub's host table is poisoned".to_owned())?;
    for (&first, &last) in claims.iter() {
        let overlaps = first <= *range.end() && *range.start() <= last;
        if overlaps && (first, last) != (*range.start(), *range.end()) {
            return Err(format!("UAVs {first}-{last} are already run by another host"));
        }
    }
    claims.insert(*range.start(), *range.end());
    Ok(())
}

/// The down thread: one frame per tick the world publishes.
fn down(
    cfg: &HubConfig,
    session: &Session,
    stats: &Stats,
    stop: &AtomicBool,
    ready: mpsc::Sender<Result<(), GatewayError>>,
) -> Result<(), GatewayError> {
    let rc = RunConfig::new(&cfg.run_id, cfg.n_uavs)?.with_latency(cfg.latency_ticks);
    let node = rc.node(crate::DOWN_NODE)?;
    let tick_sub = channels::subscriber(&rc.tick(&node)?, &rc.names.tick)?;
    let fleet_sub = channels::subscriber(&rc.fleet(&node)?, &rc.names.fleet)?;
    let listener = channels::listener(&rc.tick_event(&node)?, &rc.names.tick_event)?;
    // The remote UAVs' slices: the world creates the blackboard before its first tick (and
    // after the hub starts), so it is opened with the first tick.
    let mut slices: Option<(channels::Slices, Vec<channels::SliceReader>)> = None;
    let assign_sub = match cfg.centralized {
        true => Some(channels::subscriber(&rc.assignment(&node)?, &rc.names.assignment)?),
        false => None,
    };
    let publisher = session.publisher(&Keys::for_run(&cfg.run_id).down)?;
    let _ = ready.send(Ok(()));
    let mut readers = Readers::new(cfg.n_uavs);
    let mut w = FrameWriter::default();
    let mut seq = 0u64;
    let mut fleet = Box::new(FleetMsg::EMPTY);
    while !stop.load(Ordering::SeqCst) {
        let _ = listener.timed_wait(|_| {}, Duration::from_millis(10));
        while let Ok(Some(sample)) = tick_sub.receive() {
            let m: &TickMsg = &sample;
            if m.version != PROTOCOL_VERSION {
                Stats::add(&stats.rejected, 1);
                continue;
            }
            // The world publishes the fleet's view of a tick before the tick.
            while let Ok(Some(f)) = fleet_sub.receive() {
                if f.version == PROTOCOL_VERSION && f.tick <= m.tick {
                    *fleet = *f;
                }
            }
            w.begin(FrameHeader { kind: frame_kind::DOWN, host: 0, seq });
            if let Some(sub) = &assign_sub {
                while let Ok(Some(a)) = sub.receive() {
                    w.assignment(&a);
                }
            }
            for u in fleet.entries().iter().filter(|u| (u.id as usize) < cfg.n_uavs) {
                readers.follow(&rc, &node, u.id, u.board);
                if let Some(prev) = m.tick.checked_sub(1)
                    && let Some((board, s)) = readers.state_of(u.id, prev)
                {
                    w.state(board, &s);
                }
            }
            if slices.is_none() {
                slices = Some(open_slices(&rc, &node, cfg)?);
            }
            for r in slices.iter().flat_map(|(_, readers)| readers) {
                let sl = r.get();
                if sl.tick == m.tick {
                    w.slice(&sl);
                }
            }
            w.tick(m);
            publisher.put(w.bytes())?;
            seq += 1;
            Stats::add(&stats.frames_out, 1);
            Stats::add(&stats.bytes_out, w.bytes().len() as u64);
            Stats::add(&stats.ticks, 1);
        }
    }
    Ok(())
}

/// Open the world's slices blackboard, and a reader of each remote UAV's entry (the world
/// created it before publishing its first tick).
fn open_slices(
    rc: &RunConfig,
    node: &Node<Svc>,
    cfg: &HubConfig,
) -> Result<(channels::Slices, Vec<channels::SliceReader>), GatewayError> {
    let slices = rc.open_slices(node)?;
    let readers = cfg
        .remote
        .clone()
        .filter(|id| (*id as usize) < cfg.n_uavs)
        .map(|id| channels::SliceReader::new(&slices, id))
        .collect::<Result<Vec<_>, _>>()?;
    Ok((slices, readers))
}

/// A remote agent as the world's host sees it: a node named like the agent, its command
/// publisher and the command event's notifier. Dropping it is the agent's death.
struct Proxy {
    board: u16,
    publisher: channels::Pub<AgentCommand>,
    notifier: Notifier<Svc>,
    _node: Node<Svc>,
}

impl Proxy {
    fn new(rc: &RunConfig, id: u32, board: u16) -> Result<Self, GatewayError> {
        let node = rc.node(&ServiceNames::agent_node(id))?;
        let publisher = channels::publisher(&rc.agent_command(&node)?, &rc.names.agent_command)?;
        let notifier = channels::notifier(&rc.command_event(&node)?, &rc.names.command_event)?;
        Ok(Self { board, publisher, notifier, _node: node })
    }

    fn send(&self, c: &AgentCommand) {
        let _ = channels::send_copy(&self.publisher, *c);
        let _ = self.notifier.notify();
    }
}

/// One host as the hub knows it.
#[derive(Debug)]
struct HostSeen {
    uavs: Option<RangeInclusive<u32>>,
    last_heard: Instant,
    given_up: bool,
}

/// The up thread's state.
struct Up<'a> {
    cfg: &'a HubConfig,
    rc: RunConfig,
    node: Node<Svc>,
    stats: &'a Stats,
    mirrors: Mirrors,
    proxies: Vec<Option<Proxy>>,
    hosts: BTreeMap<u32, HostSeen>,
}

/// The up thread: every uplink frame, then the hosts' timeouts.
fn up(
    cfg: &HubConfig,
    session: &Session,
    stats: &Stats,
    stop: &AtomicBool,
    ready: mpsc::Sender<Result<(), GatewayError>>,
) -> Result<(), GatewayError> {
    let rc = RunConfig::new(&cfg.run_id, cfg.n_uavs)?.with_latency(cfg.latency_ticks);
    let node = rc.node(crate::UP_NODE)?;
    let sub = session.subscriber(&Keys::for_run(&cfg.run_id).up_all)?;
    // Board 0 of every remote UAV, which its first incarnation writes (local agents open
    // these at start).
    let mut mirrors = Mirrors::default();
    for id in cfg.remote.clone().filter(|id| (*id as usize) < cfg.n_uavs) {
        mirrors.ensure(&rc, &node, id, 0)?;
    }
    let _ = ready.send(Ok(()));
    let mut sut =
        Up { cfg, rc, node, stats, mirrors, proxies: (0..cfg.n_uavs).map(|_| None).collect(), hosts: BTreeMap::new() };
    while !stop.load(Ordering::SeqCst) {
        if let Some(frame) = sub.recv_timeout(Duration::from_millis(20)) {
            Stats::add(&stats.frames_in, 1);
            Stats::add(&stats.bytes_in, frame.bytes.len() as u64);
            if sut.frame(&frame.bytes).is_err() {
                Stats::add(&stats.rejected, 1);
            }
        }
        sut.time_out_hosts();
    }
    Ok(())
}

impl Up<'_> {
    fn is_remote(&self, id: u32) -> bool {
        self.cfg.remote.contains(&id) && (id as usize) < self.cfg.n_uavs
    }

    /// Act on one uplink frame, record by record, in order.
    fn frame(&mut self, bytes: &[u8]) -> Result<(), net::FrameError> {
        let (header, records) = net::parse(bytes)?;
        if header.kind != frame_kind::UP {
            return Err(net::FrameError::Magic);
        }
        let host = self.hosts.entry(header.host).or_insert(HostSeen {
            uavs: None,
            last_heard: Instant::now(),
            given_up: false,
        });
        host.last_heard = Instant::now();
        if host.given_up {
            host.given_up = false;
            Stats::add(&self.stats.hosts_rejoined, 1);
        }
        let uavs = host.uavs.clone();
        let owns = |id: u32| uavs.as_ref().is_none_or(|r| r.contains(&id));
        for r in records {
            let ok = match r.tag {
                tag::HEARTBEAT => r.heartbeat().map(|hb| self.heartbeat(header.host, &hb)).is_ok(),
                tag::STATE => match r.state() {
                    Ok((board, s)) if self.is_remote(s.id) && owns(s.id) => {
                        self.mirrors.write(&self.rc, &self.node, board, &s).is_ok()
                    }
                    _ => false,
                },
                tag::COMMAND => match r.command() {
                    Ok(c) if self.is_remote(c.id) && owns(c.id) => self.command(&c),
                    _ => false,
                },
                _ => false,
            };
            if !ok {
                Stats::add(&self.stats.rejected, 1);
            }
        }
        Ok(())
    }

    /// A host's heartbeat: its range, and the proxies of its agents that are gone dropped.
    fn heartbeat(&mut self, host: u32, hb: &net::Heartbeat) {
        let range = hb.first..=hb.last;
        if !(self.is_remote(hb.first) && self.is_remote(hb.last) && hb.first <= hb.last) {
            Stats::add(&self.stats.rejected, 1);
            return;
        }
        if let Some(h) = self.hosts.get_mut(&host) {
            h.uavs = Some(range.clone());
        }
        for id in range {
            if !hb.is_live(id) && self.proxies[id as usize].take().is_some() {
                Stats::add(&self.stats.proxies_dropped, 1);
            }
        }
    }

    /// A command or a hello of a remote agent.
    fn command(&mut self, c: &AgentCommand) -> bool {
        let id = c.id as usize;
        if c.tick == u64::MAX {
            let Ok(board) = u16::try_from(c.board) else { return false };
            if board == NO_BOARD || board >= ipc_types::MAX_BOARDS_PER_UAV {
                return false;
            }
            if self.mirrors.ensure(&self.rc, &self.node, c.id, board).is_err() {
                return false;
            }
            // A new incarnation (another board) is a new process to the world.
            if self.proxies[id].as_ref().is_some_and(|p| p.board != board) {
                self.proxies[id] = None;
                Stats::add(&self.stats.proxies_dropped, 1);
            }
            if self.proxies[id].is_none() {
                match Proxy::new(&self.rc, c.id, board) {
                    Ok(p) => {
                        self.proxies[id] = Some(p);
                        Stats::add(&self.stats.proxies_created, 1);
                    }
                    Err(_) => return false,
                }
            }
        }
        match &self.proxies[id] {
            Some(p) => p.send(c),
            None => Stats::add(&self.stats.unproxied_commands, 1),
        }
        true
    }

    /// Give up the hosts silent for longer than the timeout: drop their agents' proxies.
    fn time_out_hosts(&mut self) {
        let timeout = self.cfg.host_timeout;
        for h in self.hosts.values_mut() {
            if h.given_up || h.last_heard.elapsed() < timeout {
                continue;
            }
            h.given_up = true;
            Stats::add(&self.stats.hosts_lost, 1);
            if let Some(range) = &h.uavs {
                for id in range.clone() {
                    if self.proxies.get_mut(id as usize).and_then(Option::take).is_some() {
                        Stats::add(&self.stats.proxies_dropped, 1);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn a_host_may_claim_only_remote_uavs_that_no_other_host_runs() {
        let sut = Mutex::new(BTreeMap::new());
        let remote = 10..=19;
        assert!(claim(&sut, &remote, &(10..=14)).is_ok());
        assert!(claim(&sut, &remote, &(10..=14)).is_ok(), "the same host reconnecting");
        assert!(claim(&sut, &remote, &(15..=19)).is_ok());
        assert!(claim(&sut, &remote, &(12..=16)).unwrap_err().contains("already run by another host"));
        assert!(claim(&sut, &remote, &(5..=9)).unwrap_err().contains("not all remote"));
    }
}
