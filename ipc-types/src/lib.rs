//! The wire layout of every CoordField IPC message, and the iceoryx2 service set-up.
//!
//! **Architecture invariant:** only this crate knows the wire layout. Every payload is
//! `#[repr(C)]`, `Copy`, fixed-capacity and heap-free, derives [`ZeroCopySend`] and carries a
//! stable `#[type_name]`, and starts with [`PROTOCOL_VERSION`] so that a peer built from an
//! older layout is recognised and rejected instead of misread. Every service name is built by
//! [`ServiceNames`] under one per-run namespace, and every service limit is decided by
//! [`ServiceLimits::for_uavs`], so all processes of a run open the same services with the same
//! settings. There is no simulation logic here.

use iceoryx2::prelude::ZeroCopySend;

pub mod channels;
pub mod check;
pub mod files;
pub mod net;

/// Bumped whenever any payload below, or the set of services, changes its layout or meaning.
/// 2: agent states travel on sharded services (`agent-state/<shard>`); 3: [`AgentCommand`]
/// carries an external pose and [`command_flags`]; 4: agent states live on one blackboard
/// per UAV and agent incarnation (`state/<id>/<board>`, keys [`board_key`]) instead of
/// publish-subscribe; [`UavPose::board`] and [`AgentCommand::board`] name the board;
/// 5: the information rule (DESIGN.md §2): [`TaskWire`] carries operator knowledge only (no
/// progress, no swept cells, a service-independent urgency), [`TickMsg::sightings`] carry
/// each UAV's own sensing, [`AgentState`] carries mergeable belief summaries
/// ([`SweepBelief`], [`ServiceBelief`]), [`UavPose`] the battery charge, and the ground
/// station's view goes to the planner alone ([`StationMsg`]); 6: one patrol problem for every
/// allocator: patrol areas are allocated by [`sector`] (2 × 2 blocks of sweep cells), so
/// [`AssignmentMsg::sector_of`] names each UAV's sector and [`Claim::sector`] the sector a
/// CBBA bid is for; 7: the information rule closed on both sides (issue 22): [`TickMsg`] is
/// the operator's broadcast alone, each agent's own pose, sightings and the neighbour states
/// the radio delivers to it come in its own [`AgentSlice`] (blackboard `slices`, key = UAV
/// id), every UAV's status and board go to the supervisor and the hub only ([`FleetMsg`]),
/// [`AgentState`] carries the UAV's charge and its completion reports, and the planner's
/// [`StationMsg`] lists the telemetry that reached the ground station ([`Arrival`]), not the
/// world's truth; 8: a [`Claim`] carries the holder's expected finish time and its relay
/// count (issue 23: claims judged by their age beyond what the links explain); 9: the fixed
/// capacities lifted (issue 24: 1,024 UAVs, 1,024 live tasks, 4,096 task specs), so every
/// message sized by them is larger.
pub const PROTOCOL_VERSION: u32 = 9;

/// The keys of a UAV's state blackboard (`state/<id>/<board>`): a ring of state slots written
/// in turn by tick (`tick mod slots`), the ring's size, and the newest tick written. With a
/// radio latency of L ticks, readers at tick k read the state of tick k − 1 − L while a fast
/// writer may already have written tick k, so a board has L + 2 slots.
///
/// Why a blackboard: every agent needs the newest state of every other agent each tick. On
/// publish-subscribe that is N² deliveries and N² queue scans per tick (at N = 200 they took
/// 80 % of two cores); a blackboard entry is one copy out of shared memory, and writing it
/// costs the same however many readers there are.
pub mod board_key {
    /// `u64`: the newest tick whose state was written ([`crate::NO_TICK`] before the first).
    pub const NEWEST_TICK: u32 = 0;
    /// `u32`: the number of state slots on this board.
    pub const SLOTS: u32 = 1;
    /// Fewest slots a board has (no latency).
    pub const MIN_SLOTS: u32 = 2;
    /// Most slots a board may have.
    pub const MAX_SLOTS: u32 = 128;

    /// The key of state slot `i`.
    pub const fn slot_key(i: u32) -> u32 {
        2 + i
    }

    /// The slot the state of `tick` is written to, on a board of `slots` slots.
    pub const fn slot(tick: u64, slots: u32) -> u32 {
        let n = if slots < MIN_SLOTS { MIN_SLOTS } else { slots };
        (tick % n as u64) as u32
    }

    /// The slots a board needs for a radio latency of `latency_ticks`.
    pub const fn slots_for_latency(latency_ticks: u32) -> u32 {
        let n = latency_ticks.saturating_add(MIN_SLOTS);
        if n > MAX_SLOTS { MAX_SLOTS } else { n }
    }
}

/// "No tick yet" in [`board_key::NEWEST_TICK`] and in the tick of an unwritten state slot.
pub const NO_TICK: u64 = u64::MAX;

/// "No state board known" in [`UavPose::board`].
pub const NO_BOARD: u16 = u16::MAX;

/// Most state boards one UAV's agents may create in a run (one per incarnation: the first
/// start and each restart).
pub const MAX_BOARDS_PER_UAV: u16 = 1024;
/// Most UAVs (and so agent processes) one run can have (issue 24: 1,024; `FleetMsg`,
/// `AssignmentMsg` and `StationMsg` are sized by it).
pub const MAX_UAVS: usize = 1024;
/// Most live tasks the world publishes in one tick (`TickMsg::tasks`; also the default of
/// `[tasks] max_live`).
pub const MAX_TASKS: usize = 1024;
/// Most task specs one run can queue before or during the episode.
pub const MAX_SPECS: usize = 4096;
/// Patrol areas are swept cell by cell on an 8 × 8 grid over the area's bounding square.
pub const PATROL_GRID: usize = 8;
/// `PATROL_GRID²` cells, one bit each in [`TaskWire::cells`] and [`TaskWire::swept`].
pub const PATROL_CELLS: usize = PATROL_GRID * PATROL_GRID;
/// "No id" in any `u32` id field.
pub const NONE_ID: u32 = u32::MAX;

/// The sectors of a patrol area: the 8 × 8 sweep grid cut into 4 × 4 blocks of 2 × 2 cells.
/// Sector `s` is block `(s mod 4, s div 4)`; its cells are the area's cells in that block.
/// The allocators (the planner, CBBA) hand out a patrol area sector by sector, so a sector
/// index on the wire ([`AssignmentMsg::sector_of`], [`Claim::sector`]) means these cells.
pub mod sector {
    use super::PATROL_GRID;

    /// Sweep cells per side of one sector.
    pub const SIDE: usize = 2;
    /// Sectors per side of the grid.
    pub const PER_SIDE: usize = PATROL_GRID / SIDE;
    /// Sectors of one area (some may hold no cell of it).
    pub const COUNT: usize = PER_SIDE * PER_SIDE;
    /// "The whole task": a point task, or a patrol area without a sector.
    pub const NONE: u8 = u8::MAX;

    /// The cell bits (`iy · PATROL_GRID + ix`) of sector `s`; 0 for an index out of range
    /// (and for [`NONE`]).
    pub const fn cells(s: u8) -> u64 {
        let s = s as usize;
        if s >= COUNT {
            return 0;
        }
        let (bx, by) = (s % PER_SIDE, s / PER_SIDE);
        let row = 0b11u64 << (bx * SIDE);
        (row << (by * SIDE * PATROL_GRID)) | (row << ((by * SIDE + 1) * PATROL_GRID))
    }

    /// Is `s` a code the wire may carry (a sector or [`NONE`])?
    pub const fn is_valid(s: u8) -> bool {
        (s as usize) < COUNT || s == NONE
    }

    /// The sectors holding at least one cell of `cells`, in index order, with those cells.
    pub fn split(cells: u64) -> impl Iterator<Item = (u8, u64)> {
        (0..COUNT as u8).map(move |s| (s, cells & self::cells(s))).filter(|(_, c)| *c != 0)
    }
}

/// UAV types (`UavPose::kind`, `AgentState::kind`).
pub mod uav_kind {
    /// Wide-area scanning: patrol and inspection tasks.
    pub const PATROL: u8 = 0;
    /// Precise target following: tracking and inspection tasks.
    pub const TRACKING: u8 = 1;
}

/// Task types (`TaskWire::kind`, `TaskSpecMsg::kind`). Also the index into capability vectors.
pub mod task_kind {
    pub const PATROL: u8 = 0;
    pub const TRACKING: u8 = 1;
    pub const INSPECTION: u8 = 2;
    /// Number of task types.
    pub const COUNT: usize = 3;
}

/// Task target classes (`TaskWire::target`, `TaskSpecMsg::target`).
pub mod target_class {
    pub const AREA: u8 = 0;
    pub const POINT: u8 = 1;
    pub const PEDESTRIAN: u8 = 2;
    pub const CROWD: u8 = 3;
    pub const VEHICLE: u8 = 4;
    pub const TRAFFIC_LIGHT: u8 = 5;
}

/// UAV status as the world sees it (`UavPose::status`).
pub mod uav_status {
    /// Flying under its agent's commands.
    pub const ALIVE: u8 = 0;
    /// Its agent stopped answering: the world holds it in a hover.
    pub const HOLDING: u8 = 1;
    /// Given up: it no longer serves tasks and leaves the swarm's view.
    pub const LOST: u8 = 2;
    /// Its battery ran flat: landed where it was, out of service for good (never revived).
    pub const FLAT: u8 = 3;
}

/// Bits of [`UavPose::flags`]: what the UAV's own telemetry says of its mode.
pub mod pose_flags {
    /// On a charging pad, its battery being swapped.
    pub const AT_PAD: u32 = 1;
    /// Its agent reported it is heading to a pad to charge (from [`super::command_flags::RETURNING`]).
    pub const RETURNING: u32 = 2;
}

/// One UAV's true pose, as the world's sensors give it to that UAV's agent.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::UavPose")]
pub struct UavPose {
    pub id: u32,
    /// [`uav_kind`].
    pub kind: u8,
    /// [`uav_status`].
    pub status: u8,
    /// The state board this UAV's agent writes (`state/<id>/<board>`), as its hello told the
    /// world; [`NO_BOARD`] before any.
    pub board: u16,
    /// [`pose_flags`].
    pub flags: u32,
    pub _pad: u32,
    pub pos: [f64; 2],
    pub vel: [f64; 2],
    /// Battery charge as a share of capacity, `[0, 1]` (1 when the scenario has no battery).
    pub charge: f64,
}

impl UavPose {
    /// An all-zero pose (used to fill unused slots).
    pub const EMPTY: Self = Self {
        id: NONE_ID,
        kind: 0,
        status: uav_status::LOST,
        board: NO_BOARD,
        flags: 0,
        _pad: 0,
        pos: [0.0; 2],
        vel: [0.0; 2],
        charge: 0.0,
    };
}

/// One live task as the operator's ground station broadcasts it every tick: what an operator
/// knows without watching the swarm (DESIGN.md §2, the information rule). No service state:
/// which cells are swept, how far a service has got and who serves what stay in the world.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::TaskWire")]
pub struct TaskWire {
    pub id: u32,
    /// [`task_kind`].
    pub kind: u8,
    /// [`target_class`].
    pub target: u8,
    pub _pad: [u8; 2],
    /// The task's anchor, map metres. For tracking, the target's position as the ground
    /// sensor last reported it (at `reported_at`).
    pub pos: [f64; 2],
    /// The target's velocity at that report (m/s); zero for fixed anchors.
    pub vel: [f64; 2],
    /// Sim time of the report `pos`/`vel` hold (tracking); the release time otherwise.
    pub reported_at: f64,
    /// Service radius (m): for patrol the area's radius.
    pub radius: f64,
    /// Influence radius σ of the task's potential (m); grows with age only.
    pub sigma: f64,
    /// Broadcast urgency `w_j(t)`: base priority aged by the time since release. It does not
    /// depend on service (service consumes urgency only in each agent's own belief).
    pub urgency: f64,
    /// Sim time of release (s).
    pub released_at: f64,
    /// Sim time of the deadline (s).
    pub deadline: f64,
    /// Service the task needs (s): dwell for inspection, time in view for tracking; 0 for patrol.
    pub service_s: f64,
    /// Patrol only: south-west corner of the sweep grid.
    pub grid_origin: [f64; 2],
    /// Patrol only: side of one sweep cell (m).
    pub cell_size: f64,
    /// Patrol only: bit `iy * PATROL_GRID + ix` set when that cell belongs to the area.
    pub cells: u64,
}

impl TaskWire {
    /// An unused slot.
    pub const EMPTY: Self = Self {
        id: NONE_ID,
        kind: 0,
        target: 0,
        _pad: [0; 2],
        pos: [0.0; 2],
        vel: [0.0; 2],
        reported_at: 0.0,
        radius: 0.0,
        sigma: 0.0,
        urgency: 0.0,
        released_at: 0.0,
        deadline: 0.0,
        service_s: 0.0,
        grid_origin: [0.0; 2],
        cell_size: 0.0,
        cells: 0,
    };
}

/// Most sightings of one UAV in one tick (the nearest targets first).
pub const MAX_SIGHTINGS_PER_UAV: usize = 4;

/// "UAV `uav`'s own sensors see the target of tracking task `task` at `pos`": each UAV's own
/// sensing, within its sensing radius. It travels in that UAV's [`AgentSlice`] only.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::Sighting")]
pub struct Sighting {
    pub uav: u32,
    pub task: u32,
    pub pos: [f64; 2],
    pub vel: [f64; 2],
}

impl Sighting {
    /// An unused slot.
    pub const EMPTY: Self = Self { uav: NONE_ID, task: NONE_ID, pos: [0.0; 2], vel: [0.0; 2] };
}

/// Bits of [`TickMsg::flags`].
pub mod tick_flags {
    /// The episode is over: agents exit.
    pub const STOP: u32 = 1;
}

/// The world's tick: time and the operator's task broadcast, the same for every reader.
/// World → agents, supervisor, planner, hub. It carries nothing of any UAV: each agent's own
/// pose and sightings come in its [`AgentSlice`], the fleet's statuses in [`FleetMsg`].
#[repr(C)]
#[derive(Clone, Copy, Debug, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::TickMsg")]
pub struct TickMsg {
    pub version: u32,
    /// [`tick_flags`].
    pub flags: u32,
    pub tick: u64,
    pub sim_time: f64,
    pub dt: f64,
    /// Wall-clock nanoseconds (since the Unix epoch) when the world published this tick.
    pub sent_ns: u64,
    /// The fleet's size (operator knowledge: how many UAVs were launched).
    pub n_uavs: u32,
    pub n_tasks: u32,
    pub tasks: [TaskWire; MAX_TASKS],
}

impl TickMsg {
    /// An empty tick message.
    pub const EMPTY: Self = Self {
        version: PROTOCOL_VERSION,
        flags: 0,
        tick: 0,
        sim_time: 0.0,
        dt: 0.0,
        sent_ns: 0,
        n_uavs: 0,
        n_tasks: 0,
        tasks: [TaskWire::EMPTY; MAX_TASKS],
    };

    /// The valid entries of `tasks`.
    pub fn live_tasks(&self) -> &[TaskWire] {
        &self.tasks[..(self.n_tasks as usize).min(MAX_TASKS)]
    }
}

/// Most neighbour states the radio delivers to one agent in one tick (the nearest senders
/// first; the rest are counted in [`AgentSlice::heard_dropped`]).
pub const MAX_HEARD: usize = 64;

/// "Read the state of tick `tick` that UAV `id` wrote on its board `board`": one delivery of
/// the radio. The world decides it from the sender's and the receiver's *true* positions, so
/// a sender that lies about its position reaches nobody beyond its true range.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::Heard")]
pub struct Heard {
    pub id: u32,
    /// The sender's state board ([`NO_BOARD`] when the world does not know it yet).
    pub board: u16,
    pub _pad: u16,
}

impl Heard {
    /// An unused slot.
    pub const EMPTY: Self = Self { id: NONE_ID, board: NO_BOARD, _pad: 0 };
}

/// What the world tells one agent, and only that agent, each tick: its UAV's own pose,
/// charge and status, its own sightings, and which neighbour states the radio delivers to it.
/// World → agent `me.id` (blackboard `slices`, key = the UAV id). Written before the tick of
/// the same number is published.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::AgentSlice")]
pub struct AgentSlice {
    pub version: u32,
    pub n_sightings: u32,
    /// The tick this slice belongs to ([`NO_TICK`] before the first).
    pub tick: u64,
    /// The UAV's own true pose, as its own sensors give it.
    pub me: UavPose,
    /// Sightings of this UAV that did not fit ([`MAX_SIGHTINGS_PER_UAV`]).
    pub sightings_dropped: u32,
    pub n_heard: u32,
    /// Deliveries beyond [`MAX_HEARD`] (the farthest senders).
    pub heard_dropped: u32,
    pub _pad: u32,
    /// The tick whose states `heard` names (tick − 1 − the radio latency; [`NO_TICK`] before
    /// any).
    pub heard_tick: u64,
    pub sightings: [Sighting; MAX_SIGHTINGS_PER_UAV],
    /// The senders whose states of `heard_tick` reach this UAV, nearest first.
    pub heard: [Heard; MAX_HEARD],
}

impl AgentSlice {
    /// The value of an unwritten slice of UAV `id`.
    pub const fn unwritten(id: u32) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            n_sightings: 0,
            tick: NO_TICK,
            me: UavPose { id, ..UavPose::EMPTY },
            sightings_dropped: 0,
            n_heard: 0,
            heard_dropped: 0,
            _pad: 0,
            heard_tick: NO_TICK,
            sightings: [Sighting::EMPTY; MAX_SIGHTINGS_PER_UAV],
            heard: [Heard::EMPTY; MAX_HEARD],
        }
    }

    /// The valid sightings.
    pub fn sightings(&self) -> &[Sighting] {
        &self.sightings[..(self.n_sightings as usize).min(MAX_SIGHTINGS_PER_UAV)]
    }

    /// The valid deliveries.
    pub fn heard(&self) -> &[Heard] {
        &self.heard[..(self.n_heard as usize).min(MAX_HEARD)]
    }
}

/// One UAV's standing, for the supervisor and the hub.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::FleetEntry")]
pub struct FleetEntry {
    pub id: u32,
    /// [`uav_status`].
    pub status: u8,
    pub _pad: u8,
    /// The state board its agent writes, as its hello told the world ([`NO_BOARD`] before).
    pub board: u16,
}

impl FleetEntry {
    /// An unused slot.
    pub const EMPTY: Self = Self { id: NONE_ID, status: uav_status::LOST, _pad: 0, board: NO_BOARD };
}

/// Every UAV's status and state board at tick `tick`. World → the supervisor (health,
/// restarts) and the hub gateway (which boards to forward) only: **no agent opens this
/// service** (the information rule), and no allocator reads it.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::FleetMsg")]
pub struct FleetMsg {
    pub version: u32,
    pub n_uavs: u32,
    pub tick: u64,
    pub uavs: [FleetEntry; MAX_UAVS],
}

impl FleetMsg {
    /// Nothing known.
    pub const EMPTY: Self = Self { version: PROTOCOL_VERSION, n_uavs: 0, tick: 0, uavs: [FleetEntry::EMPTY; MAX_UAVS] };

    /// The valid entries.
    pub fn entries(&self) -> &[FleetEntry] {
        &self.uavs[..(self.n_uavs as usize).min(MAX_UAVS)]
    }
}

/// Most claims an agent relays in one state message.
pub const MAX_CLAIMS: usize = 32;

/// "UAV `holder` goes for task `task`, `dist` metres away (geodesic), and expects to finish
/// it at sim time `finish_t`, as of tick `tick`": the workload information agents relay to
/// each other, hop by hop, so that a task held by a UAV out of radio range still shows as
/// held. `hops` counts the relays since the holder made it, so that a receiver can tell how
/// much of a claim's age the links explain.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::Claim")]
pub struct Claim {
    pub task: u32,
    pub holder: u32,
    pub tick: u64,
    pub dist: f64,
    /// The sim time (s) the holder expects to be done: its arrival (distance at top speed)
    /// plus the service it believes left.
    pub finish_t: f64,
    /// 1 when the holder is serving the task (within its service radius).
    pub serving: u8,
    /// The [`sector`] of a patrol task the claim is for ([`sector::NONE`]: the whole task).
    pub sector: u8,
    /// Relays since the holder published it (0: heard from the holder itself).
    pub hops: u8,
    pub _pad: [u8; 5],
}

impl Claim {
    /// An unused slot.
    pub const EMPTY: Self = Self {
        task: NONE_ID,
        holder: NONE_ID,
        tick: 0,
        dist: 0.0,
        finish_t: f64::INFINITY,
        serving: 0,
        sector: sector::NONE,
        hops: 0,
        _pad: [0; 5],
    };
}

/// Most patrol-sweep summaries one state relays.
pub const MAX_SWEEPS: usize = 32;

/// "These cells of patrol task `task` are swept, as far as I know": OR-merged by every
/// receiver, so beliefs of a patrol area's sweep converge across the radio graph hop by hop.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::SweepBelief")]
pub struct SweepBelief {
    pub task: u32,
    pub _pad: u32,
    /// Bit `iy * PATROL_GRID + ix` set when that cell is known swept.
    pub swept: u64,
}

impl SweepBelief {
    /// An unused slot.
    pub const EMPTY: Self = Self { task: NONE_ID, _pad: 0, swept: 0 };
}

/// Most service summaries (inspection and tracking) one state relays.
pub const MAX_SERVICE: usize = 32;

/// Bits of [`ServiceBelief::flags`].
pub mod service_flags {
    /// `target_pos`, `target_vel` and `target_t` hold a sighting of the task's target.
    pub const HAS_TARGET: u32 = 1;
}

/// "Task `task` has had `done_s` seconds of service, and its target was at `target_pos` at
/// `target_t`, as far as I know": `done_s` merges by maximum (service only grows), the target
/// by latest time.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::ServiceBelief")]
pub struct ServiceBelief {
    pub task: u32,
    /// [`service_flags`].
    pub flags: u32,
    pub done_s: f64,
    pub target_pos: [f64; 2],
    pub target_vel: [f64; 2],
    /// Sim time of the sighting (s).
    pub target_t: f64,
}

impl ServiceBelief {
    /// An unused slot.
    pub const EMPTY: Self =
        Self { task: NONE_ID, flags: 0, done_s: 0.0, target_pos: [0.0; 2], target_vel: [0.0; 2], target_t: 0.0 };
}

/// Bits of [`AgentState::flags`].
pub mod state_flags {
    /// The agent is running its loop (a state without it is a hello before tick 0).
    pub const ACTIVE: u8 = 1;
    /// The UAV is within the service radius of its target task.
    pub const SERVING: u8 = 2;
    /// The UAV rests on a charging pad, its battery being swapped (the pad is taken).
    pub const DOCKED: u8 = 4;
    /// The UAV is heading to a pad to charge (its capability is zero until it has charged).
    pub const RETURNING: u8 = 8;
}

/// Most completion reports one state relays.
pub const MAX_REPORTS: usize = 32;

/// What each agent tells its neighbours (and the world) about itself after deciding tick
/// `tick`. Agent → agents, world.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::AgentState")]
pub struct AgentState {
    pub version: u32,
    pub id: u32,
    pub tick: u64,
    /// [`uav_kind`].
    pub kind: u8,
    /// [`state_flags`].
    pub flags: u8,
    pub _pad: [u8; 2],
    /// The task the agent's field currently pulls it to most ([`NONE_ID`] when idle).
    pub target_task: u32,
    pub pos: [f64; 2],
    pub vel: [f64; 2],
    /// Where that pull points: the attractor's position (a patrol cell or a task anchor).
    pub target_pos: [f64; 2],
    /// Geodesic distance (m) to `target_pos`, as this agent measured it.
    pub target_dist: f64,
    /// Capability per task type, indexed by [`task_kind`].
    pub capability: [f64; task_kind::COUNT],
    /// Scalar capability score `c_i(t)`.
    pub capability_score: f64,
    /// Circulation `Γ_i` of this UAV's vortex.
    pub gamma: f64,
    /// Local potential `φ(x_i)` the agent sampled.
    pub phi: f64,
    /// Battery charge as a share of capacity, `[0, 1]`, as the UAV's own gauge reads it.
    pub charge: f64,
    /// Wall-clock nanoseconds when published (latency measurement).
    pub sent_ns: u64,
    /// Number of valid entries in `claims`.
    pub n_claims: u32,
    /// Number of valid entries in `sweeps`.
    pub n_sweeps: u32,
    /// Number of valid entries in `service`.
    pub n_service: u32,
    /// Number of valid entries in `reports`.
    pub n_reports: u32,
    /// Claims this agent knows of (its own first), relayed to its neighbours.
    pub claims: [Claim; MAX_CLAIMS],
    /// What this agent believes of the patrol areas' sweep (its own sensing and gossip).
    pub sweeps: [SweepBelief; MAX_SWEEPS],
    /// What this agent believes of the inspections' and tracks' service and targets.
    pub service: [ServiceBelief; MAX_SERVICE],
    /// Completion reports: the tasks this agent believes complete (its own judgement or a
    /// report it heard), relayed hop by hop until a UAV within the ground station's range
    /// sends them to the operator (DESIGN.md §2, *completion is a report*).
    pub reports: [u32; MAX_REPORTS],
}

/// Bits of [`AgentCommand::flags`].
pub mod command_flags {
    /// `ext_pos` / `ext_vel` hold the UAV's pose as an external vehicle reported it (MAVLink
    /// vehicle mode): the world uses it instead of its own kinematics for this UAV.
    pub const EXTERNAL_POSE: u32 = 1;
    /// The external vehicle's telemetry stopped for longer than the agent's timeout: the world
    /// marks this UAV lost.
    pub const VEHICLE_LOST: u32 = 2;
    /// The UAV is heading to a charging pad (its capability is zero until it has charged).
    pub const RETURNING: u32 = 4;
}

/// The velocity an agent wants its UAV to fly during tick `tick`. Agent → world.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::AgentCommand")]
pub struct AgentCommand {
    pub version: u32,
    pub id: u32,
    pub tick: u64,
    /// Desired velocity (m/s), map frame.
    pub vel: [f64; 2],
    /// Time the decision took (ns).
    pub decision_ns: u64,
    /// Wall-clock nanoseconds when published.
    pub sent_ns: u64,
    /// [`command_flags`].
    pub flags: u32,
    /// The state board this agent writes (`state/<id>/<board>`); read by the world from
    /// hellos.
    pub board: u32,
    /// External pose (map frame, m and m/s), valid with [`command_flags::EXTERNAL_POSE`].
    pub ext_pos: [f64; 2],
    pub ext_vel: [f64; 2],
}

impl AgentState {
    /// The value of an unwritten state slot of UAV `id`: no tick, not active, nowhere.
    pub const fn unwritten(id: u32) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            id,
            tick: NO_TICK,
            kind: 0,
            flags: 0,
            _pad: [0; 2],
            target_task: NONE_ID,
            pos: [0.0; 2],
            vel: [0.0; 2],
            target_pos: [0.0; 2],
            target_dist: 0.0,
            capability: [0.0; task_kind::COUNT],
            capability_score: 0.0,
            gamma: 0.0,
            phi: 0.0,
            charge: 0.0,
            sent_ns: 0,
            n_claims: 0,
            n_sweeps: 0,
            n_service: 0,
            n_reports: 0,
            claims: [Claim::EMPTY; MAX_CLAIMS],
            sweeps: [SweepBelief::EMPTY; MAX_SWEEPS],
            service: [ServiceBelief::EMPTY; MAX_SERVICE],
            reports: [NONE_ID; MAX_REPORTS],
        }
    }
}

impl AgentCommand {
    /// A plain command (no external pose, no flags) from agent `id` for `tick`.
    pub const fn new(id: u32, tick: u64, vel: [f64; 2]) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            id,
            tick,
            vel,
            decision_ns: 0,
            sent_ns: 0,
            flags: 0,
            board: 0,
            ext_pos: [0.0; 2],
            ext_vel: [0.0; 2],
        }
    }
}

/// A centralized baseline's plan: the task each UAV is to serve and, for a patrol area, the
/// sector of it. Coordinator → agents and world. Only the centralized baselines use it; in
/// `coordfield` mode nothing is published here. Readers check it with
/// [`check::check_assignment`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::AssignmentMsg")]
pub struct AssignmentMsg {
    pub version: u32,
    /// Number of valid entries in `task_of`.
    pub n_uavs: u32,
    /// The tick whose state the plan was computed from; agents use it from the next tick.
    pub plan_tick: u64,
    /// Wall time the planner spent on this plan (ns; 0 when it only confirmed the last one).
    pub compute_ns: u64,
    /// Task id per UAV ([`NONE_ID`] = no task).
    pub task_of: [u32; MAX_UAVS],
    /// Sector per UAV of its patrol task ([`sector`]; [`sector::NONE`] = the whole task).
    pub sector_of: [u8; MAX_UAVS],
}

impl AssignmentMsg {
    /// No assignment for anyone.
    pub const EMPTY: Self = Self {
        version: PROTOCOL_VERSION,
        n_uavs: 0,
        plan_tick: 0,
        compute_ns: 0,
        task_of: [NONE_ID; MAX_UAVS],
        sector_of: [sector::NONE; MAX_UAVS],
    };
}

/// "The state of tick `tick` that UAV `id` wrote on its board `board` reached the ground
/// station": one delivery of the uplink (within the station's range, after its latency,
/// minus the radio's loss).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::Arrival")]
pub struct Arrival {
    pub id: u32,
    pub board: u16,
    pub _pad: u16,
    /// The tick the state was written (sent).
    pub tick: u64,
}

impl Arrival {
    /// An unused slot.
    pub const EMPTY: Self = Self { id: NONE_ID, board: NO_BOARD, _pad: 0, tick: NO_TICK };
}

/// The telemetry that reached the ground station at tick `tick`: which UAV states arrived
/// (the planner reads them from their boards). World → the centralized baselines' planner
/// only. It names states, never the world's truth: what the planner knows of a UAV or a task
/// is what these states say (DESIGN.md §2). No agent opens this service.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("coordfield::StationMsg")]
pub struct StationMsg {
    pub version: u32,
    pub n_arrivals: u32,
    pub tick: u64,
    pub arrivals: [Arrival; MAX_UAVS],
}

impl StationMsg {
    /// Nothing heard.
    pub const EMPTY: Self =
        Self { version: PROTOCOL_VERSION, n_arrivals: 0, tick: 0, arrivals: [Arrival::EMPTY; MAX_UAVS] };

    /// The valid entries.
    pub fn arrivals(&self) -> &[Arrival] {
        &self.arrivals[..(self.n_arrivals as usize).min(MAX_UAVS)]
    }
}

/// A task to create, from a parsed instruction. Coordinator → world.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("coordfield::TaskSpecMsg")]
pub struct TaskSpecMsg {
    pub version: u32,
    /// Position of this spec in the batch, from 0.
    pub seq: u32,
    /// Size of the batch: the world starts once it holds all of them.
    pub total: u32,
    /// Which instruction (by order) this spec came from.
    pub instruction: u32,
    /// [`task_kind`].
    pub kind: u8,
    /// [`target_class`].
    pub target: u8,
    pub _pad: [u8; 6],
    /// Sim time at which the task is released (s).
    pub release_s: f64,
    pub pos: [f64; 2],
    pub radius: f64,
    /// Base weight in (0, 1].
    pub weight: f64,
    /// Time from release to deadline (s); 0 takes the scenario's default.
    pub deadline_s: f64,
    /// Service needed (s of dwell or tracking); 0 takes the scenario's default.
    pub service_s: f64,
}

/// Every service name of one run, under `cf/<run-id>/`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceNames {
    pub tick: String,
    pub tick_event: String,
    /// Prefix of the per-UAV state blackboards (see [`ServiceNames::state_board_of`]).
    pub state_board: String,
    pub agent_command: String,
    pub command_event: String,
    pub task_spec: String,
    pub assignment: String,
    /// The telemetry that reached the ground station, for the centralized planner only.
    pub station: String,
    /// Each agent's own slice (blackboard, key = UAV id): world → that agent.
    pub slices: String,
    /// Every UAV's status and board: world → supervisor and hub only.
    pub fleet: String,
}

impl ServiceNames {
    /// The names for run `run_id` (any printable text without `/`).
    pub fn for_run(run_id: &str) -> Self {
        let base = format!("cf/{run_id}");
        Self {
            tick: format!("{base}/tick"),
            tick_event: format!("{base}/tick-event"),
            state_board: format!("{base}/state"),
            agent_command: format!("{base}/agent-command"),
            command_event: format!("{base}/command-event"),
            task_spec: format!("{base}/task-spec"),
            assignment: format!("{base}/assignment"),
            station: format!("{base}/station"),
            slices: format!("{base}/slices"),
            fleet: format!("{base}/fleet"),
        }
    }

    /// State blackboard `board` of UAV `id` (created and written by one agent incarnation).
    pub fn state_board_of(&self, id: u32, board: u16) -> String {
        format!("{}/{id}/{board}", self.state_board)
    }

    /// The iceoryx2 node name of agent `id` (used to find it in `Node::list`).
    pub fn agent_node(id: u32) -> String {
        format!("cf-agent-{id}")
    }

    /// The iceoryx2 node name of the world process.
    pub const WORLD_NODE: &'static str = "cf-world";
    /// The iceoryx2 node name of the coordinator.
    pub const COORDINATOR_NODE: &'static str = "cf-coordinator";
    /// The iceoryx2 node name of the centralized baselines' planner.
    pub const PLANNER_NODE: &'static str = "cf-planner";
}

/// The limits every service of a run is created with. Decided here only.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServiceLimits {
    /// Nodes that may open any one service: agents, world, coordinator and two observers.
    pub max_nodes: usize,
    /// Publishers on the agent-command service (one per agent, with spares for restarted
    /// agents whose dead predecessor is not yet swept).
    pub agent_publishers: usize,
    /// Readers of one state blackboard (every other agent, restarted ones, the world,
    /// observers). Each board has exactly one writer: its agent.
    pub board_readers: usize,
    /// Queue length per connection for commands.
    pub command_buffer: usize,
    /// Queue length per connection for ticks (agents read only the newest).
    pub tick_buffer: usize,
    /// Subscribers on the tick service.
    pub tick_subscribers: usize,
    /// Listeners on the tick event / notifiers on the command event.
    pub event_peers: usize,
    /// History (and buffer) of the task-spec service, so a world that connects late still
    /// receives every spec.
    pub spec_history: usize,
    /// State slots per UAV board ([`board_key::slots_for_latency`] of the longest radio
    /// latency: the neighbours' or the uplink's).
    pub state_slots: u32,
}

impl ServiceLimits {
    /// Limits for a run of `n_uavs` agents.
    pub fn for_uavs(n_uavs: usize) -> Self {
        let n = n_uavs.clamp(1, MAX_UAVS);
        let spares = 4 + n / 4;
        Self {
            max_nodes: n + spares + 4,
            agent_publishers: n + spares,
            board_readers: n + spares + 3,
            command_buffer: 4,
            tick_buffer: 2,
            tick_subscribers: n + spares + 3,
            event_peers: n + spares + 3,
            spec_history: MAX_SPECS,
            state_slots: board_key::MIN_SLOTS,
        }
    }

    /// The same limits for a radio latency of `latency_ticks` (the boards' ring of slots):
    /// the longer of the neighbour latency and the uplink latency, since a state is read up
    /// to that many ticks after it was written.
    pub fn with_latency(self, latency_ticks: u32) -> Self {
        Self { state_slots: board_key::slots_for_latency(latency_ticks), ..self }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_service_name_lives_under_the_run_namespace() {
        let sut = ServiceNames::for_run("r42");
        for name in [
            &sut.tick,
            &sut.tick_event,
            &sut.state_board,
            &sut.agent_command,
            &sut.command_event,
            &sut.task_spec,
            &sut.assignment,
            &sut.station,
            &sut.slices,
            &sut.fleet,
        ] {
            assert!(name.starts_with("cf/r42/"), "{name}");
        }
        let other = ServiceNames::for_run("r43");
        assert_ne!(sut.tick, other.tick);
    }

    #[test]
    fn limits_grow_with_the_swarm_and_leave_room_for_restarts() {
        let small = ServiceLimits::for_uavs(20);
        let big = ServiceLimits::for_uavs(200);
        assert!(small.agent_publishers > 20);
        assert!(big.agent_publishers > 200);
        assert!(big.max_nodes > big.agent_publishers);
        assert!(small.board_readers > 20);
    }

    #[test]
    fn the_sectors_tile_the_sweep_grid_in_two_by_two_blocks() {
        let mut all = 0u64;
        for s in 0..sector::COUNT as u8 {
            let sut = sector::cells(s);
            assert_eq!(sut.count_ones(), 4, "sector {s}");
            assert_eq!(all & sut, 0, "sector {s} overlaps another");
            all |= sut;
        }
        assert_eq!(all, u64::MAX);
        // Sector 5 is block (1, 1): cells (2..4, 2..4).
        let five = [(2, 2), (3, 2), (2, 3), (3, 3)].iter().fold(0u64, |m, (x, y)| m | 1 << (y * PATROL_GRID + x));
        assert_eq!(sector::cells(5), five);
        assert_eq!(sector::cells(sector::NONE), 0);
        assert!(sector::is_valid(15) && sector::is_valid(sector::NONE) && !sector::is_valid(16));
        let split: Vec<(u8, u64)> = sector::split(1 | 1 << 9 | 1 << 63).collect();
        assert_eq!(split, vec![(0, 1 | 1 << 9), (15, 1 << 63)]);
    }

    #[test]
    fn the_tick_message_fits_comfortably_in_shared_memory() {
        // 1,024 live tasks (issue 24): under 192 KiB, so a subscriber's few buffered ticks
        // stay cheap even for a thousand agents.
        let size = std::mem::size_of::<TickMsg>();
        assert!(size < 192 * 1024, "TickMsg is {size} bytes");
    }
}
