//! The layout of the frames that carry a run's messages between hosts (the `gateway` crate
//! sends them over Zenoh; this module knows their bytes).
//!
//! A frame is a header and a list of records:
//!
//! ```text
//! frame  := magic "CFNF" | version u32 (PROTOCOL_VERSION) | kind u32 | host u32 | seq u64 | record*
//! record := tag u8 | len u32 | bytes[len]            (little-endian lengths)
//! ```
//!
//! A record's bytes are the payload's own `#[repr(C)]` bytes, so both ends must be built from
//! the same layout: the version in the header (and in every payload) rejects any other. The
//! big payloads travel compact: a [`TickMsg`], an [`AgentSlice`] or an [`AgentState`] is sent
//! as its fixed head and the used part of each of its tables only (the rest of a table is
//! never read), and is rebuilt on an empty value. Every payload is `bytemuck::Pod` (no padding, every bit
//! pattern valid), so turning bytes back into a payload is a checked copy, never a cast.
//!
//! **Order is the protocol.** A host sends each agent's state of tick k in the same frame as,
//! and before, its command of k; the hub sends the states of tick k − 1 and the host's own
//! agents' slices of tick k in the same frame as, and before, tick k. So whoever holds a command or a tick also holds the states it depends
//! on, across hosts exactly as within one (ARCHITECTURE.md, "the tick and the channels").

use core::mem::{offset_of, size_of};

use bytemuck::Pod;

use crate::{
    AgentCommand, AgentSlice, AgentState, AssignmentMsg, Claim, Heard, MAX_CLAIMS, MAX_HEARD, MAX_REPORTS, MAX_SERVICE,
    MAX_SIGHTINGS_PER_UAV, MAX_SWEEPS, MAX_TASKS, MAX_UAVS, PROTOCOL_VERSION, ServiceBelief, Sighting, SweepBelief,
    TaskWire, TickMsg,
};

/// The first four bytes of every frame.
pub const MAGIC: [u8; 4] = *b"CFNF";

/// Bytes of a frame header.
pub const HEADER_LEN: usize = 24;

/// Largest frame accepted (a full 256-UAV downlink is about 1 MB).
pub const MAX_FRAME_BYTES: usize = 8 << 20;

/// What a frame is for ([`FrameHeader::kind`]).
pub mod frame_kind {
    /// Hub → every host: assignments, the states of the last tick, the tick.
    pub const DOWN: u32 = 1;
    /// Host → hub: its agents' hellos, states and commands, its heartbeat.
    pub const UP: u32 = 2;
}

/// The kinds of record ([`Record::tag`]).
pub mod tag {
    /// A [`crate::TickMsg`], compact.
    pub const TICK: u8 = 1;
    /// An [`crate::AgentState`], compact.
    pub const STATE: u8 = 2;
    /// An [`crate::AgentCommand`] (a hello when its tick is `u64::MAX`).
    pub const COMMAND: u8 = 3;
    /// An [`crate::AssignmentMsg`].
    pub const ASSIGNMENT: u8 = 4;
    /// A host's heartbeat: a [`super::Heartbeat`].
    pub const HEARTBEAT: u8 = 5;
    /// An [`crate::AgentSlice`], compact: one of the host's own agents' slices.
    pub const SLICE: u8 = 6;
}

/// A host's heartbeat: which of its UAVs have a live agent process now.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Heartbeat {
    /// The UAVs the host runs: `first..=last`.
    pub first: u32,
    pub last: u32,
    /// Bit `id` set: UAV `id`'s agent has a live iceoryx2 node on the host.
    pub live: [u8; MAX_UAVS / 8],
}

impl Heartbeat {
    /// A heartbeat of host `first..=last` with no live agent.
    pub const fn new(first: u32, last: u32) -> Self {
        Self { first, last, live: [0; MAX_UAVS / 8] }
    }

    /// Mark UAV `id` live.
    pub fn set_live(&mut self, id: u32) {
        if let Some(b) = self.live.get_mut(id as usize / 8) {
            *b |= 1 << (id % 8);
        }
    }

    /// Is UAV `id`'s agent live?
    pub fn is_live(&self, id: u32) -> bool {
        self.live.get(id as usize / 8).is_some_and(|b| b & (1 << (id % 8)) != 0)
    }
}

/// What is wrong with a frame or one of its records.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Fewer bytes than a header, or a record cut short.
    #[error("the frame is cut short ({0} bytes)")]
    Short(usize),
    /// The frame does not start with [`MAGIC`]: not a CoordField frame.
    #[error("not a CoordField frame")]
    Magic,
    /// The frame was built from another protocol version.
    #[error("protocol version {0}, this build speaks {PROTOCOL_VERSION}")]
    Version(u32),
    /// More than [`MAX_FRAME_BYTES`].
    #[error("the frame has {0} bytes, more than {MAX_FRAME_BYTES}")]
    TooBig(usize),
    /// A record's length does not fit its kind (`tag`).
    #[error("a record of tag {tag} has {len} bytes")]
    BadRecord { tag: u8, len: usize },
    /// A table's count is beyond its capacity.
    #[error("a record of tag {tag} counts {count} entries, more than {max}")]
    Count { tag: u8, count: usize, max: usize },
}

/// The header of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameHeader {
    /// [`frame_kind`].
    pub kind: u32,
    /// The sending host: 0 for the hub, else the first UAV id the host runs plus 1.
    pub host: u32,
    /// The sender's frame counter (starts at 0, one per frame).
    pub seq: u64,
}

/// Builds one frame in a reusable buffer.
#[derive(Debug, Default)]
pub struct FrameWriter {
    buf: Vec<u8>,
    records: usize,
}

impl FrameWriter {
    /// Start a new frame (the buffer is kept).
    pub fn begin(&mut self, header: FrameHeader) {
        self.buf.clear();
        self.records = 0;
        self.buf.extend_from_slice(&MAGIC);
        self.buf.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
        self.buf.extend_from_slice(&header.kind.to_le_bytes());
        self.buf.extend_from_slice(&header.host.to_le_bytes());
        self.buf.extend_from_slice(&header.seq.to_le_bytes());
    }

    /// Records written since [`Self::begin`].
    pub fn records(&self) -> usize {
        self.records
    }

    /// The frame so far.
    pub fn bytes(&self) -> &[u8] {
        &self.buf
    }

    fn record(&mut self, tag: u8, parts: &[&[u8]]) {
        let len: usize = parts.iter().map(|p| p.len()).sum();
        self.buf.push(tag);
        self.buf.extend_from_slice(&(len as u32).to_le_bytes());
        for p in parts {
            self.buf.extend_from_slice(p);
        }
        self.records += 1;
    }

    /// A tick: its head and its used tasks.
    pub fn tick(&mut self, m: &TickMsg) {
        let head = &bytemuck::bytes_of(m)[..offset_of!(TickMsg, tasks)];
        let t = (m.n_tasks as usize).min(MAX_TASKS);
        self.record(tag::TICK, &[head, bytemuck::cast_slice(&m.tasks[..t])]);
    }

    /// One agent's slice: its head and its used sightings and deliveries.
    pub fn slice(&mut self, m: &AgentSlice) {
        let head = &bytemuck::bytes_of(m)[..offset_of!(AgentSlice, sightings)];
        let (s, h) = ((m.n_sightings as usize).min(MAX_SIGHTINGS_PER_UAV), (m.n_heard as usize).min(MAX_HEARD));
        self.record(tag::SLICE, &[head, bytemuck::cast_slice(&m.sightings[..s]), bytemuck::cast_slice(&m.heard[..h])]);
    }

    /// An agent state read from (or for) state board `board` of its UAV: the board number,
    /// the state's head and its used claims, sweeps, service beliefs and reports.
    pub fn state(&mut self, board: u16, s: &AgentState) {
        let head = &bytemuck::bytes_of(s)[..offset_of!(AgentState, claims)];
        let (c, w, v, r) = state_counts(s);
        self.record(
            tag::STATE,
            &[
                &u32::from(board).to_le_bytes(),
                head,
                bytemuck::cast_slice(&s.claims[..c]),
                bytemuck::cast_slice(&s.sweeps[..w]),
                bytemuck::cast_slice(&s.service[..v]),
                bytemuck::cast_slice(&s.reports[..r]),
            ],
        );
    }

    /// A command or hello.
    pub fn command(&mut self, c: &AgentCommand) {
        self.record(tag::COMMAND, &[bytemuck::bytes_of(c)]);
    }

    /// A plan.
    pub fn assignment(&mut self, a: &AssignmentMsg) {
        self.record(tag::ASSIGNMENT, &[bytemuck::bytes_of(a)]);
    }

    /// A heartbeat.
    pub fn heartbeat(&mut self, h: &Heartbeat) {
        self.record(tag::HEARTBEAT, &[bytemuck::bytes_of(h)]);
    }
}

/// The counts of a state's tables, capped at their capacities.
fn state_counts(s: &AgentState) -> (usize, usize, usize, usize) {
    (
        (s.n_claims as usize).min(MAX_CLAIMS),
        (s.n_sweeps as usize).min(MAX_SWEEPS),
        (s.n_service as usize).min(MAX_SERVICE),
        (s.n_reports as usize).min(MAX_REPORTS),
    )
}

/// One record of a frame.
#[derive(Debug, Clone, Copy)]
pub struct Record<'a> {
    /// [`tag`].
    pub tag: u8,
    pub bytes: &'a [u8],
}

/// Check a frame's header and split it into its records.
pub fn parse(frame: &[u8]) -> Result<(FrameHeader, Vec<Record<'_>>), FrameError> {
    if frame.len() > MAX_FRAME_BYTES {
        return Err(FrameError::TooBig(frame.len()));
    }
    if frame.len() < HEADER_LEN {
        return Err(FrameError::Short(frame.len()));
    }
    if frame[..4] != MAGIC {
        return Err(FrameError::Magic);
    }
    let u32_at = |i: usize| u32::from_le_bytes([frame[i], frame[i + 1], frame[i + 2], frame[i + 3]]);
    let version = u32_at(4);
    if version != PROTOCOL_VERSION {
        return Err(FrameError::Version(version));
    }
    let mut seq = [0u8; 8];
    seq.copy_from_slice(&frame[16..24]);
    let header = FrameHeader { kind: u32_at(8), host: u32_at(12), seq: u64::from_le_bytes(seq) };
    let mut records = Vec::new();
    let mut at = HEADER_LEN;
    while at < frame.len() {
        if frame.len() - at < 5 {
            return Err(FrameError::Short(frame.len()));
        }
        let tag = frame[at];
        let len = u32_at(at + 1) as usize;
        at += 5;
        if frame.len() - at < len {
            return Err(FrameError::Short(frame.len()));
        }
        records.push(Record { tag, bytes: &frame[at..at + len] });
        at += len;
    }
    Ok((header, records))
}

/// A fixed-size payload from a record's bytes.
fn whole<T: Pod>(r: &Record<'_>) -> Result<T, FrameError> {
    if r.bytes.len() != size_of::<T>() {
        return Err(FrameError::BadRecord { tag: r.tag, len: r.bytes.len() });
    }
    Ok(bytemuck::pod_read_unaligned(r.bytes))
}

/// Copy `count` entries of `T` from `bytes` at `*at` into `dst`, advancing `*at`.
fn table<T: Pod>(r: &Record<'_>, at: &mut usize, dst: &mut [T], count: usize) -> Result<(), FrameError> {
    let n = count * size_of::<T>();
    let src = r.bytes.get(*at..*at + n).ok_or(FrameError::BadRecord { tag: r.tag, len: r.bytes.len() })?;
    bytemuck::cast_slice_mut::<T, u8>(&mut dst[..count]).copy_from_slice(src);
    *at += n;
    Ok(())
}

fn check_count(tag: u8, count: u32, max: usize) -> Result<usize, FrameError> {
    let count = count as usize;
    if count > max { Err(FrameError::Count { tag, count, max }) } else { Ok(count) }
}

impl Record<'_> {
    /// A [`tag::TICK`] record, written into `out` (whose unused table entries are left empty).
    pub fn tick_into(&self, out: &mut TickMsg) -> Result<(), FrameError> {
        let head_len = offset_of!(TickMsg, tasks);
        let head = self.bytes.get(..head_len).ok_or(FrameError::BadRecord { tag: self.tag, len: self.bytes.len() })?;
        *out = TickMsg::EMPTY;
        bytemuck::bytes_of_mut(out)[..head_len].copy_from_slice(head);
        if out.n_uavs as usize > MAX_UAVS {
            return Err(FrameError::Count { tag: self.tag, count: out.n_uavs as usize, max: MAX_UAVS });
        }
        let t = check_count(self.tag, out.n_tasks, MAX_TASKS)?;
        if self.bytes.len() != head_len + t * size_of::<TaskWire>() {
            return Err(FrameError::BadRecord { tag: self.tag, len: self.bytes.len() });
        }
        let mut at = head_len;
        table(self, &mut at, &mut out.tasks, t)
    }

    /// A [`tag::SLICE`] record.
    pub fn slice(&self) -> Result<AgentSlice, FrameError> {
        let head_len = offset_of!(AgentSlice, sightings);
        let head = self.bytes.get(..head_len).ok_or(FrameError::BadRecord { tag: self.tag, len: self.bytes.len() })?;
        let mut out = AgentSlice::unwritten(0);
        bytemuck::bytes_of_mut(&mut out)[..head_len].copy_from_slice(head);
        let s = check_count(self.tag, out.n_sightings, MAX_SIGHTINGS_PER_UAV)?;
        let h = check_count(self.tag, out.n_heard, MAX_HEARD)?;
        if self.bytes.len() != head_len + s * size_of::<Sighting>() + h * size_of::<Heard>() {
            return Err(FrameError::BadRecord { tag: self.tag, len: self.bytes.len() });
        }
        let mut at = head_len;
        table(self, &mut at, &mut out.sightings, s)?;
        table(self, &mut at, &mut out.heard, h)?;
        Ok(out)
    }

    /// A [`tag::STATE`] record: the board number and the state.
    pub fn state(&self) -> Result<(u16, AgentState), FrameError> {
        let bad = FrameError::BadRecord { tag: self.tag, len: self.bytes.len() };
        let board = self.bytes.get(..4).ok_or_else(|| bad.clone())?;
        let board = u16::try_from(u32::from_le_bytes([board[0], board[1], board[2], board[3]]))
            .ok()
            .filter(|b| *b < crate::MAX_BOARDS_PER_UAV)
            .ok_or_else(|| bad.clone())?;
        let body = Record { tag: self.tag, bytes: &self.bytes[4..] };
        Ok((board, body.state_body()?))
    }

    fn state_body(&self) -> Result<AgentState, FrameError> {
        let head_len = offset_of!(AgentState, claims);
        let head = self.bytes.get(..head_len).ok_or(FrameError::BadRecord { tag: self.tag, len: self.bytes.len() })?;
        let mut out = AgentState::unwritten(0);
        bytemuck::bytes_of_mut(&mut out)[..head_len].copy_from_slice(head);
        let c = check_count(self.tag, out.n_claims, MAX_CLAIMS)?;
        let w = check_count(self.tag, out.n_sweeps, MAX_SWEEPS)?;
        let v = check_count(self.tag, out.n_service, MAX_SERVICE)?;
        let r = check_count(self.tag, out.n_reports, MAX_REPORTS)?;
        let want = head_len
            + c * size_of::<Claim>()
            + w * size_of::<SweepBelief>()
            + v * size_of::<ServiceBelief>()
            + r * size_of::<u32>();
        if self.bytes.len() != want {
            return Err(FrameError::BadRecord { tag: self.tag, len: self.bytes.len() });
        }
        let mut at = head_len;
        table(self, &mut at, &mut out.claims, c)?;
        table(self, &mut at, &mut out.sweeps, w)?;
        table(self, &mut at, &mut out.service, v)?;
        table(self, &mut at, &mut out.reports, r)?;
        Ok(out)
    }

    /// A [`tag::COMMAND`] record.
    pub fn command(&self) -> Result<AgentCommand, FrameError> {
        whole(self)
    }

    /// A [`tag::ASSIGNMENT`] record.
    pub fn assignment(&self) -> Result<AssignmentMsg, FrameError> {
        whole(self)
    }

    /// A [`tag::HEARTBEAT`] record.
    pub fn heartbeat(&self) -> Result<Heartbeat, FrameError> {
        whole(self)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    fn sample_state(id: u32) -> AgentState {
        let mut s = AgentState::unwritten(id);
        s.tick = 41;
        s.pos = [12.5, -3.0];
        s.n_claims = 2;
        s.claims[1].task = 7;
        s.claims[1].dist = 99.5;
        s.n_service = 1;
        s.service[0].done_s = 3.25;
        s.n_reports = 2;
        s.reports[..2].copy_from_slice(&[4, 9]);
        s.charge = 0.75;
        s
    }

    #[test]
    fn a_state_command_and_tick_come_back_equal_through_a_frame() {
        let mut sut = FrameWriter::default();
        sut.begin(FrameHeader { kind: frame_kind::UP, host: 3, seq: 9 });
        let state = sample_state(5);
        let mut cmd = AgentCommand::new(5, 41, [1.5, -2.0]);
        cmd.board = 2;
        let mut tick = TickMsg::EMPTY;
        tick.tick = 42;
        tick.n_uavs = 3;
        tick.n_tasks = 1;
        tick.tasks[0].radius = 30.0;
        let mut slice = AgentSlice::unwritten(2);
        slice.tick = 42;
        slice.me.pos = [1.0, 2.0];
        slice.n_sightings = 1;
        slice.sightings[0].task = 3;
        slice.n_heard = 2;
        slice.heard[1] = Heard { id: 1, board: 4, _pad: 0 };
        sut.state(3, &state);
        sut.command(&cmd);
        sut.slice(&slice);
        sut.tick(&tick);
        let (header, records) = parse(sut.bytes()).expect("a frame");
        assert_eq!(header, FrameHeader { kind: frame_kind::UP, host: 3, seq: 9 });
        assert_eq!(records.len(), 4);
        assert_eq!(records[0].state().expect("state"), (3, state));
        assert_eq!(records[1].command().expect("command"), cmd);
        assert_eq!(records[2].slice().expect("slice"), slice);
        let mut back = TickMsg::EMPTY;
        records[3].tick_into(&mut back).expect("tick");
        assert_eq!(bytemuck::bytes_of(&back), bytemuck::bytes_of(&tick));
    }

    #[test]
    fn a_compact_tick_is_smaller_than_the_payload() {
        let mut sut = FrameWriter::default();
        sut.begin(FrameHeader { kind: frame_kind::DOWN, host: 0, seq: 0 });
        let mut tick = TickMsg::EMPTY;
        tick.n_uavs = 20;
        tick.n_tasks = 10;
        sut.tick(&tick);
        assert!(sut.bytes().len() < size_of::<TickMsg>() / 4, "{} bytes", sut.bytes().len());
        sut.begin(FrameHeader { kind: frame_kind::DOWN, host: 0, seq: 0 });
        sut.slice(&AgentSlice { n_heard: 5, ..AgentSlice::unwritten(1) });
        assert!(sut.bytes().len() < size_of::<AgentSlice>() / 2, "{} bytes", sut.bytes().len());
    }

    #[test]
    fn bad_frames_are_rejected_with_the_reason() {
        assert_eq!(parse(b"CFN").unwrap_err(), FrameError::Short(3));
        assert_eq!(parse(&[0u8; 30]).unwrap_err(), FrameError::Magic);
        let mut sut = FrameWriter::default();
        sut.begin(FrameHeader { kind: frame_kind::UP, host: 1, seq: 0 });
        let mut other = sut.bytes().to_vec();
        other[4] = 99;
        assert_eq!(parse(&other).unwrap_err(), FrameError::Version(u32::from_le_bytes([99, 0, 0, 0])));
        sut.command(&AgentCommand::new(1, u64::MAX, [0.0; 2]));
        let mut cut = sut.bytes().to_vec();
        cut.pop();
        assert!(matches!(parse(&cut).unwrap_err(), FrameError::Short(_)));
        let mut wrong = FrameWriter::default();
        wrong.begin(FrameHeader { kind: frame_kind::UP, host: 1, seq: 0 });
        wrong.heartbeat(&Heartbeat::new(0, 3));
        let (_, records) = parse(wrong.bytes()).expect("frame");
        assert!(matches!(records[0].command().unwrap_err(), FrameError::BadRecord { tag: tag::HEARTBEAT, .. }));
    }

    #[test]
    fn a_state_that_counts_more_than_its_tables_hold_is_rejected() {
        let mut sut = FrameWriter::default();
        sut.begin(FrameHeader { kind: frame_kind::UP, host: 1, seq: 0 });
        sut.state(0, &sample_state(1));
        let mut bytes = sut.bytes().to_vec();
        let n_claims_at = HEADER_LEN + 5 + 4 + offset_of!(AgentState, n_claims);
        bytes[n_claims_at..n_claims_at + 4].copy_from_slice(&1000u32.to_le_bytes());
        let (_, records) = parse(&bytes).expect("frame");
        assert_eq!(
            records[0].state().unwrap_err(),
            FrameError::Count { tag: tag::STATE, count: 1000, max: MAX_CLAIMS }
        );
    }

    #[test]
    fn no_garbage_frame_panics_the_reader() {
        // A seeded linear congruential stream: frames that start right and then go wrong.
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (x >> 33) as u8
        };
        let mut w = FrameWriter::default();
        w.begin(FrameHeader { kind: frame_kind::DOWN, host: 0, seq: 1 });
        w.state(1, &sample_state(2));
        w.slice(&AgentSlice { n_heard: 3, n_sightings: 1, ..AgentSlice::unwritten(2) });
        w.tick(&TickMsg { n_tasks: 2, ..TickMsg::EMPTY });
        let good = w.bytes().to_vec();
        let mut tick = TickMsg::EMPTY;
        for round in 0..2_000 {
            let mut bytes = good.clone();
            let flips = 1 + round % 8;
            for _ in 0..flips {
                let at = (usize::from(next()) << 8 | usize::from(next())) % bytes.len();
                bytes[at] = next();
            }
            bytes.truncate(bytes.len() - usize::from(next()) % 16);
            if let Ok((_, records)) = parse(&bytes) {
                for r in records {
                    let _ = (r.state(), r.command(), r.assignment(), r.heartbeat(), r.tick_into(&mut tick), r.slice());
                }
            }
        }
    }

    #[test]
    fn a_heartbeat_says_which_agents_are_live() {
        let mut sut = Heartbeat::new(4, 9);
        sut.set_live(5);
        let beyond = crate::MAX_UAVS as u32 + 44;
        sut.set_live(beyond);
        assert!(sut.is_live(5));
        assert!(!sut.is_live(4));
        assert!(!sut.is_live(beyond));
    }
}
