//! Opening a run's iceoryx2 services, with the limits of [`ServiceLimits`], in one place.
//!
//! Every process of a run calls [`RunConfig::new`] with the same run id: the iceoryx2 file
//! prefix (and so every shared-memory file) and every service name then belong to that run
//! alone, so two runs on one machine never see each other's files or messages.

use core::fmt::Debug;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::reader::EntryHandle;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::writer::{EntryHandleMut, WriterCreateError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};
use iceoryx2::service::port_factory::{
    blackboard as board_factory, event as event_factory, publish_subscribe as ps_factory,
};

use crate::{
    AgentCommand, AgentSlice, AgentState, AssignmentMsg, FleetMsg, NO_TICK, ServiceLimits, ServiceNames, StationMsg,
    TaskSpecMsg, TickMsg, board_key,
};

/// The iceoryx2 service flavour every process uses (inter-process, single-threaded ports).
pub type Svc = ipc::Service;
/// A publisher of `T` in a run.
pub type Pub<T> = Publisher<Svc, T, ()>;
/// A subscriber of `T` in a run.
pub type Sub<T> = Subscriber<Svc, T, ()>;

/// Where iceoryx2 keeps a run's bookkeeping files (node and service records, port tags):
/// on tmpfs, beside the shared memory itself. iceoryx2's default, `/tmp/iceoryx2`, is on disk
/// on many machines (ext4 here), and every port creates a file there: opening the 199 state
/// boards of a 200-UAV swarm took each agent 260 ms on ext4 and 66 ms on tmpfs.
pub const IOX2_ROOT: &str = "/dev/shm/coordfield-iox2/";

/// Longest run id accepted: the file prefix must stay short (Unix socket path limit).
pub const MAX_RUN_ID_LEN: usize = 24;

/// What failed while setting up a run's IPC.
#[derive(Debug, thiserror::Error)]
pub enum ChannelError {
    /// The run id is empty, too long or has characters other than `[A-Za-z0-9-]` (no `_`:
    /// it ends the run id in the file prefix `cf_<run-id>_`, so that a sweep can read a file's
    /// run back from its name).
    #[error("run id {0:?} must be 1 to 24 characters of [A-Za-z0-9-]")]
    BadRunId(String),
    /// The iceoryx2 node could not be created.
    #[error("cannot create iceoryx2 node {name}: {reason}")]
    Node { name: String, reason: String },
    /// A service could not be opened or created (for example a peer built from another
    /// protocol version, whose payload type does not match).
    #[error("cannot open service {name}: {reason}")]
    Service { name: String, reason: String },
    /// A publisher, subscriber, notifier, listener, blackboard reader or writer could not be
    /// created.
    #[error("cannot create a {port} on {name}: {reason}")]
    Port { port: &'static str, name: String, reason: String },
    /// A UAV's state blackboard does not exist, or not completely, yet: its agent creates it
    /// when it starts (`reason` says which).
    #[error("the state board {name} is not ready: {reason} (has its agent started?)")]
    NoBoard { name: String, reason: &'static str },
    /// Every board number of a UAV is taken ([`crate::MAX_BOARDS_PER_UAV`] incarnations).
    #[error("UAV {id} has used up its {} state boards", crate::MAX_BOARDS_PER_UAV)]
    NoFreeBoard { id: u32 },
    /// A gateway's mirror board already exists (another gateway, or a local agent, made it).
    #[error("state board {board} of UAV {id} already exists")]
    BoardExists { id: u32, board: u16 },
    /// A UAV's state blackboard already has its one writer: the agent that created it.
    #[error("the state board of UAV {id} already has a writer (the agent that created it)")]
    BoardTaken { id: u32 },
}

/// The iceoryx2 configuration and names of one run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    pub run_id: String,
    pub config: Config,
    pub names: ServiceNames,
    pub limits: ServiceLimits,
}

impl RunConfig {
    /// The same configuration for a radio latency of `latency_ticks` (every process of a run
    /// that creates state boards must use the scenario's latency).
    pub fn with_latency(mut self, latency_ticks: u32) -> Self {
        self.limits = self.limits.with_latency(latency_ticks);
        self
    }

    /// The configuration of run `run_id` for a swarm of `n_uavs`.
    pub fn new(run_id: &str, n_uavs: usize) -> Result<Self, ChannelError> {
        let ok = !run_id.is_empty()
            && run_id.len() <= MAX_RUN_ID_LEN
            && run_id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-');
        if !ok {
            return Err(ChannelError::BadRunId(run_id.to_owned()));
        }
        let mut config = Config::default();
        let prefix = Self::file_prefix(run_id);
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|_| ChannelError::BadRunId(run_id.to_owned()))?;
        // Dead nodes are swept by the supervisor (it knows when an agent died). iceoryx2's own
        // sweeps on node creation, node destruction and service opening list every node of
        // the run or of the service, reading and parsing each node's record: with N agents
        // opening N state boards that is O(N³) file reads, and at N = 200 agents could not
        // even start within a minute.
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        config.global.service.cleanup_dead_nodes_on_open = false;
        if std::path::Path::new("/dev/shm").is_dir()
            && let Ok(root) = Path::new(IOX2_ROOT.as_bytes())
        {
            config.global.set_root_path(&root);
        }
        Ok(Self {
            run_id: run_id.to_owned(),
            config,
            names: ServiceNames::for_run(run_id),
            limits: ServiceLimits::for_uavs(n_uavs),
        })
    }

    /// The prefix of every file this run creates under `/dev/shm` (and [`IOX2_ROOT`] in it).
    pub fn file_prefix(run_id: &str) -> String {
        format!("cf_{run_id}_")
    }

    /// A node of this run named `name`. Signal handling stays with the process.
    pub fn node(&self, name: &str) -> Result<Node<Svc>, ChannelError> {
        let err = |e: &dyn Debug| ChannelError::Node { name: name.to_owned(), reason: format!("{e:?}") };
        let node_name = NodeName::new(name).map_err(|e| err(&e))?;
        NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| err(&e))
    }

    fn pubsub<T: Debug + ZeroCopySend>(
        &self,
        node: &Node<Svc>,
        name: &str,
        publishers: usize,
        subscribers: usize,
        buffer: usize,
        history: usize,
    ) -> Result<ps_factory::PortFactory<Svc, T, ()>, ChannelError> {
        let err = |e: &dyn Debug| ChannelError::Service { name: name.to_owned(), reason: format!("{e:?}") };
        let service_name = ServiceName::new(name).map_err(|e| err(&e))?;
        node.service_builder(&service_name)
            .publish_subscribe::<T>()
            .max_publishers(publishers)
            .max_subscribers(subscribers)
            .max_nodes(self.limits.max_nodes)
            .subscriber_max_buffer_size(buffer)
            .subscriber_max_borrowed_samples(1)
            .history_size(history)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| err(&e))
    }

    fn event(&self, node: &Node<Svc>, name: &str) -> Result<event_factory::PortFactory<Svc>, ChannelError> {
        let err = |e: &dyn Debug| ChannelError::Service { name: name.to_owned(), reason: format!("{e:?}") };
        let service_name = ServiceName::new(name).map_err(|e| err(&e))?;
        node.service_builder(&service_name)
            .event()
            .max_listeners(self.limits.event_peers)
            .max_notifiers(self.limits.event_peers)
            .max_nodes(self.limits.max_nodes)
            .open_or_create()
            .map_err(|e| err(&e))
    }

    /// The tick service (world → agents).
    pub fn tick(&self, node: &Node<Svc>) -> Result<ps_factory::PortFactory<Svc, TickMsg, ()>, ChannelError> {
        let l = &self.limits;
        self.pubsub(node, &self.names.tick, 2, l.tick_subscribers, l.tick_buffer, 0)
    }

    /// Create a fresh state blackboard for UAV `id`: the first of `state/<id>/0`,
    /// `state/<id>/1`, ... that does not exist yet (a restarted agent never reuses its dead
    /// predecessor's board, whose entries stay locked to the dead writer). Returns the
    /// board's number and the board.
    pub fn create_state_board(&self, node: &Node<Svc>, id: u32) -> Result<(u16, Board), ChannelError> {
        for board in 0..crate::MAX_BOARDS_PER_UAV {
            match self.try_create_board(node, id, board)? {
                Some(b) => return Ok((board, b)),
                None => continue,
            }
        }
        Err(ChannelError::NoFreeBoard { id })
    }

    /// Create state blackboard `board` of UAV `id` itself: a gateway's mirror of a board
    /// whose agent runs on another host ([`ChannelError::BoardExists`] when it exists).
    pub fn create_state_board_numbered(&self, node: &Node<Svc>, id: u32, board: u16) -> Result<Board, ChannelError> {
        if board >= crate::MAX_BOARDS_PER_UAV {
            return Err(ChannelError::NoFreeBoard { id });
        }
        self.try_create_board(node, id, board)?.ok_or(ChannelError::BoardExists { id, board })
    }

    /// Create board `board` of UAV `id`; `None` when it exists (or is being created).
    fn try_create_board(&self, node: &Node<Svc>, id: u32, board: u16) -> Result<Option<Board>, ChannelError> {
        let name = self.names.state_board_of(id, board);
        let err = |e: &dyn Debug| ChannelError::Service { name: name.clone(), reason: format!("{e:?}") };
        let service_name = ServiceName::new(&name).map_err(|e| err(&e))?;
        let slots = self.limits.state_slots.clamp(board_key::MIN_SLOTS, board_key::MAX_SLOTS);
        let mut creator = node
            .service_builder(&service_name)
            .blackboard_creator::<u32>()
            .max_readers(self.limits.board_readers)
            .max_nodes(self.limits.max_nodes)
            .add::<u64>(board_key::NEWEST_TICK, NO_TICK)
            .add::<u32>(board_key::SLOTS, slots);
        for i in 0..slots {
            creator = creator.add::<AgentState>(board_key::slot_key(i), AgentState::unwritten(id));
        }
        match creator.create() {
            Ok(b) => Ok(Some(b)),
            Err(BlackboardCreateError::AlreadyExists | BlackboardCreateError::IsBeingCreatedByAnotherInstance) => {
                Ok(None)
            }
            Err(e) => Err(err(&e)),
        }
    }

    /// Open state blackboard `board` of UAV `id` ([`ChannelError::NoBoard`] while its agent
    /// has not created it yet).
    pub fn open_state_board(&self, node: &Node<Svc>, id: u32, board: u16) -> Result<Board, ChannelError> {
        self.open_blackboard(node, self.names.state_board_of(id, board))
    }

    /// Open blackboard `name` (keys `u32`) with this run's limits; [`ChannelError::NoBoard`]
    /// while its creator has not made it, or is still making it.
    fn open_blackboard(&self, node: &Node<Svc>, name: String) -> Result<Board, ChannelError> {
        let err = |e: &dyn Debug| ChannelError::Service { name: name.clone(), reason: format!("{e:?}") };
        let service_name = ServiceName::new(&name).map_err(|e| err(&e))?;
        match node
            .service_builder(&service_name)
            .blackboard_opener::<u32>()
            .max_readers(self.limits.board_readers)
            .max_nodes(self.limits.max_nodes)
            .open()
        {
            Ok(board) => Ok(board),
            Err(BlackboardOpenError::DoesNotExist) => Err(ChannelError::NoBoard { name, reason: "it does not exist" }),
            // Seen while the creator is still writing the board's records.
            Err(BlackboardOpenError::ServiceInCorruptedState | BlackboardOpenError::HangsInCreation) => {
                Err(ChannelError::NoBoard { name, reason: "it is being created or was left half-made" })
            }
            Err(e) => Err(err(&e)),
        }
    }

    /// The agent-command service (each agent → world).
    pub fn agent_command(
        &self,
        node: &Node<Svc>,
    ) -> Result<ps_factory::PortFactory<Svc, AgentCommand, ()>, ChannelError> {
        let l = &self.limits;
        self.pubsub(node, &self.names.agent_command, l.agent_publishers, 4, l.command_buffer, 0)
    }

    /// The task-spec service (coordinator → world), with history for a late world.
    pub fn task_spec(&self, node: &Node<Svc>) -> Result<ps_factory::PortFactory<Svc, TaskSpecMsg, ()>, ChannelError> {
        let l = &self.limits;
        self.pubsub(node, &self.names.task_spec, 2, 4, l.spec_history, l.spec_history)
    }

    /// The assignment service (coordinator's planner → agents, world), centralized baselines.
    pub fn assignment(
        &self,
        node: &Node<Svc>,
    ) -> Result<ps_factory::PortFactory<Svc, AssignmentMsg, ()>, ChannelError> {
        let l = &self.limits;
        self.pubsub(node, &self.names.assignment, 2, l.tick_subscribers, l.tick_buffer + 2, 0)
    }

    /// The telemetry that reached the ground station (world → the centralized planner only).
    pub fn station(&self, node: &Node<Svc>) -> Result<ps_factory::PortFactory<Svc, StationMsg, ()>, ChannelError> {
        let l = &self.limits;
        self.pubsub(node, &self.names.station, 2, 4, l.tick_buffer + 2, 0)
    }

    /// Every UAV's status and board (world → supervisor and hub only; no agent opens it).
    pub fn fleet(&self, node: &Node<Svc>) -> Result<ps_factory::PortFactory<Svc, FleetMsg, ()>, ChannelError> {
        let l = &self.limits;
        self.pubsub(node, &self.names.fleet, 2, 4, l.tick_buffer, 0)
    }

    /// Create the agents' slices blackboard (key = UAV id, one entry per UAV of the run):
    /// the world does, or on an agents host its gateway ([`ChannelError::Service`] when it
    /// exists already).
    pub fn create_slices(&self, node: &Node<Svc>, n_uavs: usize) -> Result<Slices, ChannelError> {
        let name = &self.names.slices;
        let err = |e: &dyn Debug| ChannelError::Service { name: name.clone(), reason: format!("{e:?}") };
        let service_name = ServiceName::new(name).map_err(|e| err(&e))?;
        let mut creator = node
            .service_builder(&service_name)
            .blackboard_creator::<u32>()
            .max_readers(self.limits.board_readers)
            .max_nodes(self.limits.max_nodes);
        for id in 0..n_uavs as u32 {
            creator = creator.add::<AgentSlice>(id, AgentSlice::unwritten(id));
        }
        creator.create().map_err(|e| err(&e))
    }

    /// Open the agents' slices blackboard ([`ChannelError::NoBoard`] while the world has not
    /// created it yet).
    pub fn open_slices(&self, node: &Node<Svc>) -> Result<Slices, ChannelError> {
        self.open_blackboard(node, self.names.slices.clone())
    }

    /// The event that wakes agents when a tick is published.
    pub fn tick_event(&self, node: &Node<Svc>) -> Result<event_factory::PortFactory<Svc>, ChannelError> {
        self.event(node, &self.names.tick_event)
    }

    /// The event that wakes the world when a command is published.
    pub fn command_event(&self, node: &Node<Svc>) -> Result<event_factory::PortFactory<Svc>, ChannelError> {
        self.event(node, &self.names.command_event)
    }
}

/// A UAV's state blackboard (see [`crate::board_key`]).
pub type Board = board_factory::PortFactory<Svc, u32>;

/// The agents' slices blackboard (key = UAV id, value [`AgentSlice`]).
pub type Slices = board_factory::PortFactory<Svc, u32>;

/// The one writer of the slices blackboard (the world, or an agents host's gateway): one
/// entry per UAV.
pub struct SliceWriter {
    /// The ids written, sorted, and their entries in the same order.
    ids: Vec<u32>,
    entries: Vec<EntryHandleMut<Svc, u32, AgentSlice>>,
}

impl SliceWriter {
    /// Become the writer of the entries `ids` of `slices`.
    pub fn new(slices: &Slices, ids: impl IntoIterator<Item = u32>) -> Result<Self, ChannelError> {
        let port = |e: &dyn Debug| ChannelError::Port {
            port: "blackboard writer",
            name: "slices".to_owned(),
            reason: format!("{e:?}"),
        };
        let writer = slices.writer_builder().create().map_err(|e| port(&e))?;
        let mut ids: Vec<u32> = ids.into_iter().collect();
        ids.sort_unstable();
        ids.dedup();
        let entries =
            ids.iter().map(|id| writer.entry::<AgentSlice>(id).map_err(|e| port(&e))).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { ids, entries })
    }

    /// Write `slice` into the entry of `slice.me.id` (one this writer holds; for another id
    /// nothing is written and `false` returned).
    pub fn write(&self, slice: &AgentSlice) -> bool {
        match self.ids.binary_search(&slice.me.id) {
            Ok(i) => {
                self.entries[i].update_with_copy(*slice);
                true
            }
            Err(_) => false,
        }
    }
}

/// A reader of one agent's own entry of the slices blackboard: an agent opens its own key
/// and no other.
pub struct SliceReader {
    /// The UAV whose slice this is.
    pub id: u32,
    entry: EntryHandle<Svc, u32, AgentSlice>,
}

impl SliceReader {
    /// Read the entry of UAV `id`.
    pub fn new(slices: &Slices, id: u32) -> Result<Self, ChannelError> {
        let port = |e: &dyn Debug| ChannelError::Port {
            port: "blackboard reader",
            name: format!("slice {id}"),
            reason: format!("{e:?}"),
        };
        let reader = slices.reader_builder().create().map_err(|e| port(&e))?;
        let entry = reader.entry::<AgentSlice>(&id).map_err(|e| port(&e))?;
        Ok(Self { id, entry })
    }

    /// The newest slice written (check its `tick`).
    pub fn get(&self) -> AgentSlice {
        *self.entry.get()
    }
}

impl Debug for SliceWriter {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SliceWriter").field("entries", &self.entries.len()).finish()
    }
}

impl Debug for SliceReader {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SliceReader").field("id", &self.id).finish_non_exhaustive()
    }
}

/// The one writer of a UAV's state blackboard: its agent.
pub struct BoardWriter {
    slots: Vec<EntryHandleMut<Svc, u32, AgentState>>,
    newest: EntryHandleMut<Svc, u32, u64>,
}

impl BoardWriter {
    /// Become the writer of `board`, the board of UAV `id` ([`ChannelError::BoardTaken`]
    /// when it has one).
    pub fn new(board: &Board, id: u32) -> Result<Self, ChannelError> {
        let name = || format!("state board {id}");
        let port =
            |e: &dyn Debug| ChannelError::Port { port: "blackboard writer", name: name(), reason: format!("{e:?}") };
        let writer = match board.writer_builder().create() {
            Ok(w) => w,
            Err(WriterCreateError::ExceedsMaxSupportedWriters) => return Err(ChannelError::BoardTaken { id }),
            Err(e) => return Err(port(&e)),
        };
        let n = board_slots(board).map_err(|e| port(&e))?;
        let slots = (0..n)
            .map(|i| writer.entry::<AgentState>(&board_key::slot_key(i)).map_err(|e| port(&e)))
            .collect::<Result<Vec<_>, _>>()?;
        let newest = writer.entry::<u64>(&board_key::NEWEST_TICK).map_err(|e| port(&e))?;
        Ok(Self { slots, newest })
    }

    /// Write `state` into the slot of its tick, then mark its tick the newest.
    pub fn write(&self, state: &AgentState) {
        self.slots[board_key::slot(state.tick, self.slots.len() as u32) as usize].update_with_copy(*state);
        self.newest.update_with_copy(state.tick);
    }
}

/// A reader of one UAV's state blackboard.
pub struct BoardReader {
    /// The UAV whose board this is.
    pub id: u32,
    slots: Vec<EntryHandle<Svc, u32, AgentState>>,
    newest: EntryHandle<Svc, u32, u64>,
}

/// The number of state slots `board` was created with (its [`board_key::SLOTS`] entry,
/// within [`board_key::MIN_SLOTS`]..=[`board_key::MAX_SLOTS`]).
fn board_slots(board: &Board) -> Result<u32, String> {
    let reader = board.reader_builder().create().map_err(|e| format!("{e:?}"))?;
    slots_of(&reader)
}

/// The [`board_key::SLOTS`] entry read through `reader`.
fn slots_of(reader: &iceoryx2::port::reader::Reader<Svc, u32>) -> Result<u32, String> {
    let n = *reader.entry::<u32>(&board_key::SLOTS).map_err(|e| format!("{e:?}"))?.get();
    if (board_key::MIN_SLOTS..=board_key::MAX_SLOTS).contains(&n) {
        Ok(n)
    } else {
        Err(format!("the board says it has {n} slots"))
    }
}

impl BoardReader {
    /// Read `board`, the board of UAV `id`.
    pub fn new(board: &Board, id: u32) -> Result<Self, ChannelError> {
        let port = |e: &dyn Debug| ChannelError::Port {
            port: "blackboard reader",
            name: format!("state board {id}"),
            reason: format!("{e:?}"),
        };
        let reader = board.reader_builder().create().map_err(|e| port(&e))?;
        let n = slots_of(&reader).map_err(|e| port(&e))?;
        let slots = (0..n)
            .map(|i| reader.entry::<AgentState>(&board_key::slot_key(i)).map_err(|e| port(&e)))
            .collect::<Result<Vec<_>, _>>()?;
        let newest = reader.entry::<u64>(&board_key::NEWEST_TICK).map_err(|e| port(&e))?;
        Ok(Self { id, slots, newest })
    }

    /// The newest tick whose state was written ([`NO_TICK`] before the first).
    pub fn newest_tick(&self) -> u64 {
        *self.newest.get()
    }

    /// The state in the slot of `tick`: the state of `tick` if it was written, else an older
    /// one (check its `tick`). Whatever the writer put there: validate before use.
    pub fn slot_of(&self, tick: u64) -> AgentState {
        *self.slots[board_key::slot(tick, self.slots.len() as u32) as usize].get()
    }
}

/// Readers of the state boards of a run's UAVs, opened on demand and kept: one board per UAV,
/// the one last asked for (a restarted agent's new board replaces its predecessor's).
pub struct BoardCache {
    readers: Vec<Option<(u16, BoardReader)>>,
}

impl BoardCache {
    /// No board open, for a run of `n_uavs`.
    pub fn new(n_uavs: usize) -> Self {
        Self { readers: (0..n_uavs).map(|_| None).collect() }
    }

    /// Is a board of UAV `id` open?
    pub fn is_open(&self, id: u32) -> bool {
        self.readers.get(id as usize).is_some_and(Option::is_some)
    }

    /// The reader of board `board` of UAV `id`: the open one, or one opened now (one try; a
    /// board that cannot be opened yet is tried again at the next call). `None` for an id
    /// outside the run or [`crate::NO_BOARD`].
    pub fn reader(&mut self, rc: &RunConfig, node: &Node<Svc>, id: u32, board: u16) -> Option<&BoardReader> {
        if board == crate::NO_BOARD {
            return None;
        }
        let slot = self.readers.get_mut(id as usize)?;
        if slot.as_ref().is_none_or(|(b, _)| *b != board) {
            let r = rc.open_state_board(node, id, board).and_then(|b| BoardReader::new(&b, id)).ok()?;
            *slot = Some((board, r));
        }
        slot.as_ref().map(|(_, r)| r)
    }

    /// UAV `id`'s state of `tick` from board `board`, if it was written there and passes
    /// [`crate::check::check_board_state`] (`Err` for one that does not: the writer lied).
    pub fn state(
        &mut self,
        rc: &RunConfig,
        node: &Node<Svc>,
        id: u32,
        board: u16,
        tick: u64,
    ) -> Option<Result<AgentState, crate::check::WireError>> {
        let n = self.readers.len();
        let st = self.reader(rc, node, id, board)?.slot_of(tick);
        if st.tick != tick {
            return None;
        }
        Some(crate::check::check_board_state(id, &st, n).map(|()| st))
    }
}

impl Debug for BoardCache {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("BoardCache").field("open", &self.readers.iter().flatten().count()).finish()
    }
}

impl Debug for BoardWriter {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("BoardWriter").finish_non_exhaustive()
    }
}

impl Debug for BoardReader {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("BoardReader").field("id", &self.id).finish_non_exhaustive()
    }
}

/// Create a publisher on `factory`, naming the service in the error.
pub fn publisher<T: Debug + ZeroCopySend>(
    factory: &ps_factory::PortFactory<Svc, T, ()>,
    name: &str,
) -> Result<Pub<T>, ChannelError> {
    factory.publisher_builder().max_loaned_samples(2).create().map_err(|e| ChannelError::Port {
        port: "publisher",
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

/// Create a subscriber on `factory`, naming the service in the error.
pub fn subscriber<T: Debug + ZeroCopySend>(
    factory: &ps_factory::PortFactory<Svc, T, ()>,
    name: &str,
) -> Result<Sub<T>, ChannelError> {
    factory.subscriber_builder().create().map_err(|e| ChannelError::Port {
        port: "subscriber",
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

/// Create a notifier on `factory`.
pub fn notifier(factory: &event_factory::PortFactory<Svc>, name: &str) -> Result<Notifier<Svc>, ChannelError> {
    factory.notifier_builder().create().map_err(|e| ChannelError::Port {
        port: "notifier",
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

/// Create a listener on `factory`.
pub fn listener(factory: &event_factory::PortFactory<Svc>, name: &str) -> Result<Listener<Svc>, ChannelError> {
    factory.listener_builder().create().map_err(|e| ChannelError::Port {
        port: "listener",
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

/// What failed while publishing one message ([`send_with`], [`send_copy`]). The iceoryx2
/// error is kept for matching and named in the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SendError {
    /// No sample could be loaned from the publisher's shared memory: every sample it may
    /// hold at once is loaned out, or its data segment is full.
    #[error("cannot loan a sample: {0:?}")]
    Loan(iceoryx2::port::LoanError),
    /// The sample was written but could not be delivered to every subscriber (a connection
    /// broke or was corrupted, or could not be established).
    #[error("cannot deliver the sample: {0:?}")]
    Deliver(iceoryx2::port::SendError),
}

impl From<iceoryx2::port::SendError> for SendError {
    fn from(e: iceoryx2::port::SendError) -> Self {
        match e {
            iceoryx2::port::SendError::LoanError(l) => SendError::Loan(l),
            other => SendError::Deliver(other),
        }
    }
}

/// Publish `value` by writing it straight into shared memory (no stack copy of big
/// payloads). Returns how many subscribers it reached.
pub fn send_with<T: Debug + ZeroCopySend>(
    publisher: &Pub<T>,
    fill: impl FnOnce(&mut core::mem::MaybeUninit<T>),
) -> Result<usize, SendError> {
    let mut sample = publisher.loan_uninit().map_err(SendError::Loan)?;
    fill(sample.payload_mut());
    // SAFETY: every `fill` passed in this crate's users writes the whole value (they start
    // with `MaybeUninit::write` of a complete value).
    let sample = unsafe { sample.assume_init() };
    Ok(sample.send()?)
}

/// Publish a small `Copy` value.
pub fn send_copy<T: Debug + ZeroCopySend + Copy>(publisher: &Pub<T>, value: T) -> Result<usize, SendError> {
    Ok(publisher.send_copy(value)?)
}

/// Wall-clock nanoseconds since the Unix epoch, comparable across the processes of a run
/// (latency stamps only; the simulation never reads a clock).
pub fn wall_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_loan_failure_reported_by_a_send_is_a_loan_error() {
        let sut = SendError::from(iceoryx2::port::SendError::LoanError(iceoryx2::port::LoanError::ExceedsMaxLoans));
        assert_eq!(sut, SendError::Loan(iceoryx2::port::LoanError::ExceedsMaxLoans));
        assert_eq!(sut.to_string(), "cannot loan a sample: ExceedsMaxLoans");
    }

    #[test]
    fn a_delivery_failure_names_the_iceoryx2_error() {
        let sut = SendError::from(iceoryx2::port::SendError::UnableToDeliver);
        assert_eq!(sut, SendError::Deliver(iceoryx2::port::SendError::UnableToDeliver));
        assert_eq!(sut.to_string(), "cannot deliver the sample: UnableToDeliver");
    }
}
