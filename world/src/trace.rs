//! The recorded trace of a run: what the world saw, for figures and the browser replay.
//!
//! Pure like the rest of the crate: [`Recorder`] copies what it needs out of the
//! [`WorldState`] it is shown (the shells call it once per tick), [`Trace::encode`] turns the
//! record into bytes and [`Trace::decode`] reads them back. Writing and reading files is the
//! shells' job (`shell::write_trace`, the coordinator).
//!
//! # File format, version 2
//!
//! ```text
//! magic    8 bytes  "CFTRACE\n"
//! version  u16 LE   FORMAT_VERSION (2; version 1, without the `Withdrawn` event, is read too)
//! records  …        each: len u32 LE · crc32 u32 LE (IEEE, of the payload) · payload (len bytes)
//! ```
//!
//! Every payload is one [`Record`] encoded with postcard 1.x (its wire spec is stable:
//! varint integers, little-endian `f32`/`f64`, length-prefixed sequences and strings, enum
//! variants by index). The first record is the [`Header`], the last the `End` record with the
//! number of tick and scene frames; in between, one `Tick` record per recorded tick (every
//! UAV's pose and velocity, and the task lifecycle events since the previous one) and one
//! `Scene` record every [`Header::scene_every_ticks`] ticks (vehicles, pedestrians, traffic
//! light aspects, the live tasks, the metrics so far), in time order. A reader rejects a
//! file that does not start with the magic bytes, a version it does not read, a record
//! that is cut short, fails its checksum or does not decode, and a file without its `End`
//! record; each error names what is wrong and where.

use serde::{Deserialize, Serialize};

use crate::sim::{Env, WorldState};
use crate::task::Status;
use citymap::city::Axis;
use citymap::scenario::TrafficParams;

use crate::traffic::Signal;

/// The first eight bytes of every trace file.
pub const MAGIC: [u8; 8] = *b"CFTRACE\n";
/// The format version this build writes (and the newest it reads).
pub const FORMAT_VERSION: u16 = 2;
/// The oldest format version this build reads (version 2 only added an event).
pub const OLDEST_FORMAT_VERSION: u16 = 1;
/// Largest trace file read (bytes): 600 s of 200 UAVs take about 40 MB.
pub const MAX_TRACE_BYTES: u64 = 2 << 30;
/// Scene frames (entities, tasks, metrics) once per this many simulated seconds.
pub const SCENE_PERIOD_S: f64 = 1.0;

/// What a trace file cannot be read for.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The first bytes are not [`MAGIC`]: some other file.
    #[error("not a CoordField trace: it does not start with the magic bytes \"CFTRACE\\n\"")]
    NotATrace,
    /// Written by a build with another format version.
    #[error(
        "trace format version {found} is not supported (this build reads versions {OLDEST_FORMAT_VERSION} to {FORMAT_VERSION})"
    )]
    UnsupportedVersion { found: u16 },
    /// The file ends inside the version field, a record's frame or a record's payload.
    #[error("truncated trace: {what} at byte {offset} needs {needed} bytes but only {available} remain")]
    Truncated { what: &'static str, offset: usize, needed: usize, available: usize },
    /// A record's payload does not match its checksum (the bytes were altered).
    #[error("corrupt trace: record {index} at byte {offset} fails its checksum")]
    Checksum { index: usize, offset: usize },
    /// A record's payload passes its checksum but is not a valid record.
    #[error("corrupt trace: record {index} at byte {offset} does not decode: {source}")]
    Decode {
        index: usize,
        offset: usize,
        #[source]
        source: postcard::Error,
    },
    /// The first record is not a header, or a header appears later.
    #[error("corrupt trace: record {index} is {found}, expected {expected}")]
    Misplaced { index: usize, found: &'static str, expected: &'static str },
    /// The records stop before the `End` record: the writer did not finish.
    #[error("truncated trace: no end record after {ticks} tick frames (the file was cut or not finished)")]
    MissingEnd { ticks: usize },
    /// The `End` record's counts differ from the frames read.
    #[error(
        "corrupt trace: the end record announces {expected_ticks} tick and {expected_scenes} scene frames, found {ticks} and {scenes}"
    )]
    CountMismatch { expected_ticks: u64, expected_scenes: u64, ticks: usize, scenes: usize },
    /// Bytes follow the `End` record.
    #[error("corrupt trace: {extra} bytes after the end record")]
    TrailingBytes { extra: usize },
    /// postcard could not encode a record (not expected for these types).
    #[error("cannot encode the trace: {0}")]
    Encode(#[source] postcard::Error),
}

/// The city as drawn: enough to draw it without the generator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CityGeometry {
    /// Map edge (m); the map is `[0, size]²`.
    pub size_m: f32,
    /// Occupancy grid cell (m).
    pub grid_cell_m: f32,
    /// Roads: `(north_south, centreline coordinate, width)`.
    pub roads: Vec<(bool, f32, f32)>,
    /// Buildings `[x0, y0, x1, y1]`.
    pub buildings: Vec<[f32; 4]>,
    /// Parks `[x0, y0, x1, y1]`.
    pub parks: Vec<[f32; 4]>,
    /// Traffic light positions, in the order of the scene frames' `lights`.
    pub lights: Vec<[f32; 2]>,
    /// Named landmarks and parks with their positions.
    pub landmarks: Vec<(String, [f32; 2])>,
}

/// The first record: what run this is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Scenario name.
    pub scenario: String,
    /// Algorithm name (`coordfield`, `hungarian`, …).
    pub algorithm: String,
    pub seed: u64,
    pub tick_s: f64,
    pub duration_s: f64,
    pub comm_radius_m: f64,
    /// Scene frames come every this many ticks.
    pub scene_every_ticks: u32,
    /// Per UAV: its type code (`ipc_types::uav_kind`).
    pub uav_kinds: Vec<u8>,
    /// Per UAV: its sensing radius (m).
    pub uav_sensing_m: Vec<f32>,
    /// The city, drawn.
    pub city: CityGeometry,
    /// The resolved scenario (TOML): regenerates the city, traffic and events exactly.
    pub scenario_toml: String,
}

/// One UAV at one tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct UavSample {
    pub pos: [f32; 2],
    pub vel: [f32; 2],
    /// `ipc_types::uav_status` code.
    pub status: u8,
    /// Serving a task at this tick.
    pub serving: bool,
}

/// A change in a task's life.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum TaskEvent {
    /// The task went live.
    Released {
        id: u32,
        /// `ipc_types::task_kind` code.
        kind: u8,
        /// `ipc_types::target_class` code.
        target: u8,
        pos: [f32; 2],
        radius: f32,
        weight: f32,
        deadline_t: f32,
    },
    /// A UAV covered it for the first time.
    FirstService {
        id: u32,
    },
    Completed {
        id: u32,
    },
    Expired {
        id: u32,
    },
    /// Removed from the broadcast on a completion report while it was not complete.
    Withdrawn {
        id: u32,
    },
}

/// Every UAV at one tick, and the task events since the previous tick frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TickFrame {
    pub tick: u64,
    pub t: f64,
    pub uavs: Vec<UavSample>,
    pub events: Vec<TaskEvent>,
}

/// A live task in a scene frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskSample {
    pub id: u32,
    pub kind: u8,
    pub pos: [f32; 2],
    /// Urgency `w_j(t)`.
    pub urgency: f32,
    /// Influence radius σ_j (m).
    pub sigma: f32,
    /// Service radius (m).
    pub radius: f32,
    /// Share of the service done, 0–1.
    pub progress: f32,
    pub covered: bool,
}

/// The metrics so far (the `run --json` definitions, evaluated at the frame's time).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsSample {
    pub tasks_released: u32,
    pub tasks_completed: u32,
    pub tasks_expired: u32,
    pub tasks_live: u32,
    pub completion_rate: f32,
    pub coverage_efficiency: f32,
    pub jain_index: f32,
    pub utilization: f32,
    pub response_time_mean_s: f32,
    pub uavs_serving: u32,
    pub min_separation_m: f32,
    pub distance_m: f32,
}

/// Traffic light aspect codes in [`SceneFrame::lights`]: `ns * 3 + ew` with green 0,
/// yellow 1, red 2; [`LIGHT_DARK`] for a faulted (dark) light.
pub const LIGHT_DARK: u8 = 9;

/// Entities, live tasks and metrics at one tick (every `scene_every_ticks`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneFrame {
    pub tick: u64,
    pub t: f64,
    pub vehicles: Vec<[f32; 2]>,
    pub pedestrians: Vec<[f32; 2]>,
    /// One aspect code per light of [`CityGeometry::lights`].
    pub lights: Vec<u8>,
    pub tasks: Vec<TaskSample>,
    pub metrics: MetricsSample,
}

/// One record of the file (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Record {
    Header(Box<Header>),
    Tick(TickFrame),
    Scene(SceneFrame),
    End { ticks: u64, scenes: u64 },
}

impl Record {
    fn name(&self) -> &'static str {
        match self {
            Record::Header(_) => "a header",
            Record::Tick(_) => "a tick frame",
            Record::Scene(_) => "a scene frame",
            Record::End { .. } => "the end record",
        }
    }
}

/// A whole run, in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Trace {
    pub header: Header,
    pub ticks: Vec<TickFrame>,
    pub scenes: Vec<SceneFrame>,
}

impl Trace {
    /// The file's bytes (see the module documentation).
    pub fn encode(&self) -> Result<Vec<u8>, TraceError> {
        let mut out = Vec::with_capacity(64 + self.ticks.len() * (24 + 20 * self.header.uav_kinds.len()));
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        let push = |out: &mut Vec<u8>, r: &Record| -> Result<(), TraceError> {
            let payload = postcard::to_stdvec(r).map_err(TraceError::Encode)?;
            out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
            out.extend_from_slice(&crc32(&payload).to_le_bytes());
            out.extend_from_slice(&payload);
            Ok(())
        };
        push(&mut out, &Record::Header(Box::new(self.header.clone())))?;
        // Scene frames follow the tick frame of the same tick.
        let mut scenes = self.scenes.iter().peekable();
        for f in &self.ticks {
            while let Some(s) = scenes.next_if(|s| s.tick < f.tick) {
                push(&mut out, &Record::Scene(s.clone()))?;
            }
            push(&mut out, &Record::Tick(f.clone()))?;
            while let Some(s) = scenes.next_if(|s| s.tick == f.tick) {
                push(&mut out, &Record::Scene(s.clone()))?;
            }
        }
        for s in scenes {
            push(&mut out, &Record::Scene(s.clone()))?;
        }
        push(&mut out, &Record::End { ticks: self.ticks.len() as u64, scenes: self.scenes.len() as u64 })?;
        Ok(out)
    }

    /// Read a trace from its bytes; every defect is an error that names it.
    pub fn decode(bytes: &[u8]) -> Result<Trace, TraceError> {
        if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
            return Err(TraceError::NotATrace);
        }
        let mut at = MAGIC.len();
        let take = |at: usize, n: usize, what: &'static str| -> Result<&[u8], TraceError> {
            bytes.get(at..at + n).ok_or(TraceError::Truncated {
                what,
                offset: at,
                needed: n,
                available: bytes.len().saturating_sub(at),
            })
        };
        let version = u16::from_le_bytes([take(at, 2, "the format version")?[0], bytes[at + 1]]);
        if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&version) {
            return Err(TraceError::UnsupportedVersion { found: version });
        }
        at += 2;
        let mut header: Option<Header> = None;
        let (mut ticks, mut scenes) = (Vec::new(), Vec::new());
        let mut index = 0usize;
        loop {
            if at == bytes.len() {
                return Err(TraceError::MissingEnd { ticks: ticks.len() });
            }
            let frame = take(at, 8, "a record's length and checksum")?;
            let len = u32::from_le_bytes([frame[0], frame[1], frame[2], frame[3]]) as usize;
            let sum = u32::from_le_bytes([frame[4], frame[5], frame[6], frame[7]]);
            let payload = take(at + 8, len, "a record's payload")?;
            if crc32(payload) != sum {
                return Err(TraceError::Checksum { index, offset: at });
            }
            let record: Record =
                postcard::from_bytes(payload).map_err(|source| TraceError::Decode { index, offset: at, source })?;
            at += 8 + len;
            match (record, header.is_some()) {
                (Record::Header(h), false) => header = Some(*h),
                (Record::Tick(f), true) => ticks.push(f),
                (Record::Scene(s), true) => scenes.push(s),
                (Record::End { ticks: et, scenes: es }, true) => {
                    if et != ticks.len() as u64 || es != scenes.len() as u64 {
                        return Err(TraceError::CountMismatch {
                            expected_ticks: et,
                            expected_scenes: es,
                            ticks: ticks.len(),
                            scenes: scenes.len(),
                        });
                    }
                    if at != bytes.len() {
                        return Err(TraceError::TrailingBytes { extra: bytes.len() - at });
                    }
                    let header = header.ok_or(TraceError::MissingEnd { ticks: 0 })?;
                    return Ok(Trace { header, ticks, scenes });
                }
                (r, has_header) => {
                    return Err(TraceError::Misplaced {
                        index,
                        found: r.name(),
                        expected: if has_header { "a frame or the end record" } else { "the header" },
                    });
                }
            }
            index += 1;
        }
    }

    /// The scene frame with the most live tasks (the earliest of equals), if any.
    pub fn busiest_scene(&self) -> Option<&SceneFrame> {
        let mut best: Option<&SceneFrame> = None;
        for s in &self.scenes {
            if best.is_none_or(|b| s.tasks.len() > b.tasks.len()) {
                best = Some(s);
            }
        }
        best
    }

    /// The tick frame at or just before tick `tick`.
    pub fn tick_at(&self, tick: u64) -> Option<&TickFrame> {
        let i = self.ticks.partition_point(|f| f.tick <= tick);
        self.ticks.get(i.checked_sub(1)?)
    }

    /// Every task's release event, in release order.
    pub fn releases(&self) -> impl Iterator<Item = (f64, &TaskEvent)> {
        self.ticks.iter().flat_map(|f| f.events.iter().map(move |e| (f.t, e)))
    }
}

/// What the recorder remembers about a task to notice its changes.
#[derive(Clone, Copy, Debug)]
struct Seen {
    status: Status,
    served: bool,
}

/// Builds a [`Trace`] from the states the shell shows it, once per tick (in memory only).
#[derive(Debug)]
pub struct Recorder {
    trace: Trace,
    traffic: TrafficParams,
    seen: Vec<Seen>,
}

impl Recorder {
    /// A recorder for an episode of `env` (the header is filled now).
    pub fn new(env: &Env) -> Self {
        let sc = &env.scenario;
        let city = &env.city;
        let rect = |r: &citymap::geom::Rect| [r.x0 as f32, r.y0 as f32, r.x1 as f32, r.y1 as f32];
        let types = sc.uav_types();
        let scene_every = (SCENE_PERIOD_S / sc.tick_s).round().max(1.0) as u32;
        let lights: Vec<[f32; 2]> = city.intersections.iter().map(|i| [i.pos.x as f32, i.pos.y as f32]).collect();
        let header = Header {
            scenario: sc.name.clone(),
            algorithm: sc.algorithm.name().to_owned(),
            seed: sc.seed,
            tick_s: sc.tick_s,
            duration_s: sc.duration_s,
            comm_radius_m: sc.radio.comm_radius_m,
            scene_every_ticks: scene_every,
            uav_kinds: types.iter().map(|f| f.kind.code()).collect(),
            uav_sensing_m: types.iter().map(|f| f.sensing_radius as f32).collect(),
            city: CityGeometry {
                size_m: city.params.size_m as f32,
                grid_cell_m: city.params.grid_cell_m as f32,
                roads: city
                    .roads
                    .iter()
                    .map(|r| (r.axis == Axis::NorthSouth, r.coord as f32, r.width as f32))
                    .collect(),
                buildings: city.buildings.iter().map(rect).collect(),
                parks: city.parks.iter().map(rect).collect(),
                lights,
                landmarks: city
                    .places
                    .iter()
                    .filter(|p| matches!(p.kind, citymap::city::PlaceKind::Landmark))
                    .map(|p| (p.name.clone(), [p.pos.x as f32, p.pos.y as f32]))
                    .collect(),
            },
            scenario_toml: sc.to_toml(),
        };
        Self { trace: Trace { header, ticks: Vec::new(), scenes: Vec::new() }, traffic: sc.traffic, seen: Vec::new() }
    }

    /// Record `state` (a tick already recorded is skipped).
    pub fn record(&mut self, state: &WorldState) {
        if self.trace.ticks.last().is_some_and(|f| f.tick >= state.tick) {
            return;
        }
        let f32p = |v: citymap::geom::Vec2| [v.x as f32, v.y as f32];
        let uavs = state
            .uavs
            .iter()
            .enumerate()
            .map(|(i, u)| UavSample {
                pos: f32p(u.pos),
                vel: f32p(u.vel),
                status: u.status,
                serving: state.serving.get(i).copied().unwrap_or(false),
            })
            .collect();
        let mut events = Vec::new();
        for task in &state.tasks {
            let i = task.id as usize;
            let served = task.first_service_t.is_some();
            if i >= self.seen.len() {
                self.seen.resize(i + 1, Seen { status: Status::Live, served: false });
                events.push(TaskEvent::Released {
                    id: task.id,
                    kind: task.kind.code(),
                    target: task.target.code(),
                    pos: f32p(task.pos),
                    radius: task.radius as f32,
                    weight: task.base_weight as f32,
                    deadline_t: task.deadline_t as f32,
                });
            }
            let seen = &mut self.seen[i];
            if served && !seen.served {
                events.push(TaskEvent::FirstService { id: task.id });
            }
            if task.status != seen.status {
                match task.status {
                    Status::Completed => events.push(TaskEvent::Completed { id: task.id }),
                    Status::Expired => events.push(TaskEvent::Expired { id: task.id }),
                    Status::Withdrawn => events.push(TaskEvent::Withdrawn { id: task.id }),
                    Status::Live => {}
                }
            }
            *seen = Seen { status: task.status, served };
        }
        self.trace.ticks.push(TickFrame { tick: state.tick, t: state.t, uavs, events });
        if state.tick.is_multiple_of(u64::from(self.trace.header.scene_every_ticks)) {
            let scene = self.scene(state);
            self.trace.scenes.push(scene);
        }
    }

    fn scene(&self, state: &WorldState) -> SceneFrame {
        let f32p = |v: citymap::geom::Vec2| [v.x as f32, v.y as f32];
        let aspect = |s: Signal| match s {
            Signal::Green => 0u8,
            Signal::Yellow => 1,
            Signal::Red => 2,
        };
        let tr = &state.traffic;
        let lights = self
            .trace
            .header
            .city
            .lights
            .iter()
            .enumerate()
            .map(|(i, _)| match tr.light(i) {
                Some(l) if l.is_faulted(state.t) => LIGHT_DARK,
                Some(l) => {
                    aspect(l.signal(&self.traffic, state.t, Axis::NorthSouth)) * 3
                        + aspect(l.signal(&self.traffic, state.t, Axis::EastWest))
                }
                None => LIGHT_DARK,
            })
            .collect();
        let tasks: Vec<TaskSample> = state
            .tasks
            .iter()
            .filter(|t| t.status == Status::Live)
            .map(|t| TaskSample {
                id: t.id,
                kind: t.kind.code(),
                pos: f32p(t.pos),
                urgency: t.urgency as f32,
                sigma: t.sigma as f32,
                radius: t.radius as f32,
                progress: t.progress() as f32,
                covered: t.covered,
            })
            .collect();
        let s = crate::sim::summary_of(state);
        let m = &state.metrics;
        let metrics = MetricsSample {
            tasks_released: m.tasks_released as u32,
            tasks_completed: m.tasks_completed as u32,
            tasks_expired: m.tasks_expired as u32,
            tasks_live: tasks.len() as u32,
            completion_rate: s.completion_rate as f32,
            coverage_efficiency: s.coverage_efficiency as f32,
            jain_index: s.jain_index as f32,
            utilization: s.utilization as f32,
            response_time_mean_s: s.response_time_mean_s as f32,
            uavs_serving: state.serving.iter().filter(|s| **s).count() as u32,
            min_separation_m: s.min_separation_m as f32,
            distance_m: m.distance_m.iter().sum::<f64>() as f32,
        };
        SceneFrame {
            tick: state.tick,
            t: state.t,
            vehicles: tr.vehicles.iter().map(|v| f32p(v.pos)).collect(),
            pedestrians: tr.pedestrians.iter().map(|p| f32p(p.pos)).collect(),
            lights,
            tasks,
            metrics,
        }
    }

    /// The frames recorded so far.
    pub fn trace(&self) -> &Trace {
        &self.trace
    }

    /// The finished record.
    pub fn finish(self) -> Trace {
        self.trace
    }
}

/// The record checksum: CRC-32 (IEEE 802.3, reflected, as zlib and PNG use it), by
/// `crc32fast`.
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The checksum of format version 1, bit by bit (the definition, not a fast form).
    fn crc32_by_definition(bytes: &[u8]) -> u32 {
        let mut c = !0u32;
        for b in bytes {
            c ^= u32::from(*b);
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }

    #[test]
    fn crc32_is_the_checksum_of_format_version_1_so_old_traces_still_decode() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926, "the CRC-32/ISO-HDLC check value");
        assert_eq!(crc32(b""), 0);
        let mut rng = citymap::rng::Rng::new(5);
        for len in [1, 3, 16, 255, 4096, 100_003] {
            let bytes: Vec<u8> = (0..len).map(|_| rng.below(256) as u8).collect();
            assert_eq!(crc32(&bytes), crc32_by_definition(&bytes), "{len} bytes");
        }
    }
}
