//! The simulation core: a pure, deterministic `step(&mut state, &env, &commands)` built from
//! named stages.
//!
//! **Architecture invariant:** nothing here does I/O, reads a clock or draws randomness from
//! anywhere but the seeded generators in [`WorldState`]. The same seed and the same commands
//! give the same episode, bit for bit.

use ipc_types::{
    AgentSlice, Arrival, FleetEntry, FleetMsg, Heard, MAX_SIGHTINGS_PER_UAV, MAX_TASKS, MAX_UAVS, NO_BOARD, NO_TICK,
    Sighting, StationMsg, TickMsg, UavPose, pose_flags, tick_flags, uav_status,
};

use crate::metrics::{MetricsAccum, ReportBook, Summary};
use crate::radio::Radio;
use crate::task::{Entity, Origin, PatrolGrid, Status, Task, patrol_grid_for};
use crate::traffic::Traffic;
use citymap::city::City;
use citymap::geom::{Vec2, finite, v2};
use citymap::rng::Rng;
use citymap::scenario::{Scenario, Target, TaskSpec, TaskType, UavType};

/// A command speed beyond this many times the UAV's limit is absurd: quarantined, not
/// clamped.
const ABSURD_SPEED_FACTOR: f64 = 10.0;

/// Everything that does not change during an episode.
#[derive(Debug)]
pub struct Env {
    pub scenario: Scenario,
    /// Shared read-only with the in-process agents.
    pub city: std::sync::Arc<City>,
    /// The charging pads ([`citymap::charging::pad_positions`]).
    pub pads: Vec<Vec2>,
}

impl Env {
    /// Build the city of `scenario`.
    pub fn new(scenario: Scenario) -> Self {
        let city = std::sync::Arc::new(City::generate(&scenario.city, scenario.seed));
        let pads = citymap::charging::pad_positions(&scenario.charging, &city);
        Self { scenario, city, pads }
    }
}

/// One UAV as the world simulates it.
#[derive(Clone, Debug, PartialEq)]
pub struct Uav {
    pub id: u32,
    pub kind: UavType,
    pub pos: Vec2,
    pub vel: Vec2,
    pub last_cmd: Vec2,
    /// Consecutive ticks without a command.
    pub missing: u32,
    /// [`uav_status`].
    pub status: u8,
    pub max_speed: f64,
    pub max_accel: f64,
    pub sensing: f64,
    pub capability: [f64; 3],
    /// Battery capacity (J); 0 = no battery model.
    pub battery_j: f64,
    /// Energy left (J).
    pub charge_j: f64,
    pub drain_j_per_m: f64,
    pub hover_w: f64,
    /// Seconds spent on a pad in the current swap (`None` when not swapping).
    pub swap_s: Option<f64>,
    /// Its agent reported it is heading to a pad ([`report_returning`]).
    pub returning: bool,
}

impl Uav {
    /// Alive or holding (not lost, not flat).
    pub fn in_service(&self) -> bool {
        self.status == uav_status::ALIVE || self.status == uav_status::HOLDING
    }

    /// Part of the fleet's time: in service, or down with a flat battery (an allocator that
    /// lets UAVs run flat pays for it in utilization).
    pub fn counts_for_fleet_time(&self) -> bool {
        self.status != uav_status::LOST
    }

    /// Charge as a share of capacity (1 without a battery).
    pub fn charge(&self) -> f64 {
        if self.battery_j > 0.0 { (self.charge_j / self.battery_j).clamp(0.0, 1.0) } else { 1.0 }
    }
}

/// A queued release of a task spec.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pending {
    pub release_s: f64,
    pub instruction: u32,
    pub spec: TaskSpec,
}

/// The whole mutable state of an episode.
#[derive(Clone, Debug)]
pub struct WorldState {
    pub tick: u64,
    pub t: f64,
    pub traffic: Traffic,
    pub uavs: Vec<Uav>,
    /// Every task ever released, in release order (ids are indices).
    pub tasks: Vec<Task>,
    pub pending: Vec<Pending>,
    next_pending: usize,
    rng_traffic: Rng,
    rng_events: Rng,
    rng_bind: Rng,
    pub metrics: MetricsAccum,
    /// Per UAV: serving a task at the last tick.
    pub serving: Vec<bool>,
    /// The radio: neighbour deliveries to come, the uplink in flight, what reached the
    /// ground station at this tick.
    pub radio: Radio,
}

/// Stream labels of the generators (changing one subsystem's draws never shifts another's).
mod stream {
    pub const TRAFFIC: u64 = 1;
    pub const EVENTS: u64 = 2;
    pub const BIND: u64 = 3;
    pub const SPAWN: u64 = 4;
    pub const BATTERY: u64 = 5;
}

/// The initial state of an episode of `env`.
pub fn init(env: &Env) -> WorldState {
    let sc = &env.scenario;
    let mut rng_spawn = Rng::stream(sc.seed, stream::SPAWN);
    let mut rng_traffic = Rng::stream(sc.seed, stream::TRAFFIC);
    let traffic = Traffic::spawn(&env.city, &sc.traffic, &mut rng_traffic);
    let types = sc.uav_types();
    let starts = spawn_points(&env.city, types.len(), &mut rng_spawn);
    let mut rng_battery = Rng::stream(sc.seed, stream::BATTERY);
    let uavs = types
        .iter()
        .zip(starts)
        .enumerate()
        .map(|(i, (f, p))| Uav {
            id: i as u32,
            kind: f.kind,
            pos: p,
            vel: Vec2::zeros(),
            last_cmd: Vec2::zeros(),
            missing: 0,
            status: uav_status::ALIVE,
            max_speed: f.max_speed,
            max_accel: f.max_accel,
            sensing: f.sensing_radius,
            capability: f.capability.as_array(),
            battery_j: f.battery_kj * 1000.0,
            charge_j: f.battery_kj * 1000.0 * rng_battery.range(f.start_charge_min, 1.0),
            drain_j_per_m: f.drain_j_per_m,
            hover_w: f.hover_w,
            swap_s: None,
            returning: false,
        })
        .collect::<Vec<_>>();
    let n = uavs.len();
    WorldState {
        tick: 0,
        t: 0.0,
        traffic,
        uavs,
        tasks: Vec::new(),
        pending: Vec::new(),
        next_pending: 0,
        rng_traffic,
        rng_events: Rng::stream(sc.seed, stream::EVENTS),
        rng_bind: Rng::stream(sc.seed, stream::BIND),
        metrics: MetricsAccum::new(n),
        serving: vec![false; n],
        radio: Radio::default(),
    }
}

/// Start points: intersections picked along a Halton sequence, so any N spreads over the
/// city; types interleave because ids alternate through the fleet order.
fn spawn_points(city: &City, n: usize, rng: &mut Rng) -> Vec<Vec2> {
    let size = city.params.size_m;
    let mut used = vec![false; city.intersections.len()];
    let offset = rng.below(16);
    (0..n)
        .map(|i| {
            let h = i + 1 + offset;
            let target = v2(halton(h, 2) * size, halton(h, 3) * size);
            let best = city
                .intersections
                .iter()
                .enumerate()
                .filter(|(k, _)| !used[*k])
                .min_by(|a, b| (a.1.pos - target).norm().total_cmp(&(b.1.pos - target).norm()))
                .map(|(k, x)| (k, x.pos));
            match best {
                Some((k, p)) => {
                    used[k] = true;
                    p
                }
                None => city.nearest_free(target),
            }
        })
        .collect()
}

fn halton(mut i: usize, base: usize) -> f64 {
    let mut f = 1.0;
    let mut r = 0.0;
    while i > 0 {
        f /= base as f64;
        r += f * (i % base) as f64;
        i /= base;
    }
    r
}

/// Queue task specs for release at their times (all of them, before or during the episode).
pub fn queue_specs(state: &mut WorldState, specs: impl IntoIterator<Item = Pending>) {
    state.pending.extend(specs);
    let done = state.next_pending;
    state.pending[done..].sort_by(|a, b| a.release_s.total_cmp(&b.release_s).then(a.instruction.cmp(&b.instruction)));
}

/// The scenario's own timed instructions as queued releases.
pub fn scenario_specs(sc: &Scenario) -> Vec<Pending> {
    sc.releases().into_iter().map(|(release_s, instruction, spec)| Pending { release_s, instruction, spec }).collect()
}

/// Mark a UAV lost (its agent is known dead).
pub fn mark_lost(state: &mut WorldState, id: u32) {
    if let Some(u) = state.uavs.get_mut(id as usize)
        && u.status != uav_status::LOST
        && u.status != uav_status::FLAT
    {
        u.status = uav_status::LOST;
        u.vel = Vec2::zeros();
        state.metrics.uavs_lost += 1;
    }
}

/// Bring a lost UAV back into service (a new agent process took it over): it resumes from
/// where it was given up, at rest, with no command history. Returns false if it was not lost.
pub fn revive(state: &mut WorldState, id: u32) -> bool {
    match state.uavs.get_mut(id as usize) {
        Some(u) if u.status == uav_status::LOST => {
            u.status = uav_status::ALIVE;
            u.vel = Vec2::zeros();
            u.last_cmd = Vec2::zeros();
            u.missing = 0;
            true
        }
        _ => false,
    }
}

/// UAV `id`'s agent reports (in its command's telemetry) whether it is heading to charge.
pub fn report_returning(state: &mut WorldState, id: u32, returning: bool) {
    if let Some(u) = state.uavs.get_mut(id as usize) {
        u.returning = returning;
    }
}

/// The agents' states of the current tick, sent to the ground station: each UAV `id` that
/// wrote one, with the completion reports it carries. Those whose sender the station reaches
/// (its true position now, the uplink's loss) arrive `1 + uplink_latency_ticks` ticks later
/// ([`crate::radio`]). The shells call this once per tick, before [`step`], with the states
/// the agents wrote for it.
pub fn send_uplink<'a>(state: &mut WorldState, env: &Env, sent: impl IntoIterator<Item = (u32, &'a [u32])>) {
    let (radio, seed, tick) = (&env.scenario.radio, env.scenario.seed, state.tick);
    for (id, reports) in sent {
        if let Some(u) = state.uavs.get(id as usize).filter(|u| u.in_service()) {
            state.radio.send_up(radio, seed, tick, id, u.pos, reports);
        }
    }
}

/// Advance the episode by one tick. `commands[i]` is UAV i's desired velocity for this tick,
/// `None` when its agent sent nothing.
pub fn step(state: &mut WorldState, env: &Env, commands: &[Option<Vec2>]) {
    let dt = env.scenario.tick_s;
    stage_radio(state, env);
    let desired = stage_commands(state, env, commands);
    stage_kinematics(state, env, &desired, dt);
    stage_battery(state, env, dt);
    state.traffic.step(&env.city, &env.scenario.traffic, dt, &mut state.rng_traffic);
    stage_release(state, env);
    stage_events(state, env, dt);
    stage_follow_entities(state, env, dt);
    stage_service(state, env, dt);
    stage_accounting(state, dt);
    state.tick += 1;
    state.t = state.tick as f64 * dt;
    stage_uplink(state);
}

/// Stage 0: the radio decides, from the true positions the agents decided this tick from, who
/// hears whose state of this tick (and when).
fn stage_radio(state: &mut WorldState, env: &Env) {
    let pos: Vec<Vec2> = state.uavs.iter().map(|u| u.pos).collect();
    let on: Vec<bool> = state.uavs.iter().map(Uav::in_service).collect();
    state.radio.deliver(&env.scenario.radio, env.scenario.seed, state.tick, &pos, &on);
}

/// Last stage, as the next tick begins: the uplink's states due now arrive at the ground
/// station, and the operator removes every task they report complete from the broadcast
/// (a task that was not complete is withdrawn, not completed); a completed task whose report
/// never came leaves the broadcast at its deadline.
fn stage_uplink(state: &mut WorldState) {
    let t = state.t;
    for id in state.radio.arrive(state.tick) {
        let Some(task) = state.tasks.get_mut(id as usize).filter(|t| t.in_broadcast()) else { continue };
        if task.status == Status::Live {
            task.status = Status::Withdrawn;
            task.end_t = t;
        }
        task.removed_t = Some(t);
        task.reported = true;
    }
    for task in state.tasks.iter_mut().filter(|k| k.status == Status::Completed && k.removed_t.is_none()) {
        if t >= task.deadline_t - 1e-9 {
            task.removed_t = Some(t);
        }
    }
}

/// Stage 1: validate commands (quarantine NaN and absurd values), apply the staleness policy.
fn stage_commands(state: &mut WorldState, env: &Env, commands: &[Option<Vec2>]) -> Vec<Vec2> {
    let ls = env.scenario.lockstep;
    let m = &mut state.metrics;
    let mut lost = Vec::new();
    let out = state
        .uavs
        .iter_mut()
        .map(|u| {
            if u.status == uav_status::LOST || u.status == uav_status::FLAT {
                return Vec2::zeros();
            }
            let mut cmd = commands.get(u.id as usize).copied().flatten();
            if let Some(c) = cmd
                && (!finite(c) || c.norm() > ABSURD_SPEED_FACTOR * u.max_speed)
            {
                m.quarantined_commands += 1;
                cmd = None;
            }
            match cmd {
                Some(c) => {
                    u.missing = 0;
                    u.status = uav_status::ALIVE;
                    let c = if c.norm() > u.max_speed * (1.0 + 1e-9) {
                        m.clamped_commands += 1;
                        c * (u.max_speed / c.norm())
                    } else {
                        c
                    };
                    u.last_cmd = c;
                    c
                }
                None => {
                    u.missing += 1;
                    m.missing_commands += 1;
                    if u.missing > ls.lost_after_ticks {
                        lost.push(u.id);
                        Vec2::zeros()
                    } else if u.missing > ls.hold_ticks {
                        u.status = uav_status::HOLDING;
                        Vec2::zeros()
                    } else {
                        u.last_cmd
                    }
                }
            }
        })
        .collect();
    for id in lost {
        mark_lost(state, id);
    }
    out
}

/// Stage 2: acceleration and speed limits; motion into a building stops at its edge.
fn stage_kinematics(state: &mut WorldState, env: &Env, desired: &[Vec2], dt: f64) {
    let city = &env.city;
    for (u, want) in state.uavs.iter_mut().zip(desired) {
        if u.status == uav_status::LOST || u.status == uav_status::FLAT {
            continue;
        }
        let dv = citymap::geom::clamp_norm(want - u.vel, u.max_accel * dt);
        let mut v = citymap::geom::clamp_norm(u.vel + dv, u.max_speed);
        let mut next = u.pos + v * dt;
        if !city.segment_free(u.pos, next) {
            state.metrics.building_incursions += 1;
            // Slide along the wall where one axis is still free, else stop at the edge.
            let nx = v2(next.x, u.pos.y);
            let ny = v2(u.pos.x, next.y);
            if city.segment_free(u.pos, nx) {
                next = nx;
                v.y = 0.0;
            } else if city.segment_free(u.pos, ny) {
                next = ny;
                v.x = 0.0;
            } else {
                next = city.clip_segment(u.pos, next);
                v = Vec2::zeros();
            }
        }
        if !finite(next) || !finite(v) {
            state.metrics.nonfinite_values += 1;
            next = u.pos;
            v = Vec2::zeros();
        }
        let moved = (next - u.pos).norm();
        state.metrics.distance_m[u.id as usize] += moved;
        if u.battery_j > 0.0 {
            u.charge_j -= u.drain_j_per_m * moved + u.hover_w * dt;
        }
        u.pos = next;
        u.vel = v;
    }
}

/// Stage 2b: batteries. A UAV that reported it is heading to charge and rests on a pad has
/// its battery swapped after `swap_s` (and draws nothing meanwhile); one whose charge is gone
/// lands where it is, flat, for good.
fn stage_battery(state: &mut WorldState, env: &Env, dt: f64) {
    let c = &env.scenario.charging;
    let hover = env.scenario.tasks.hover_speed;
    for u in state.uavs.iter_mut().filter(|u| u.battery_j > 0.0 && u.in_service()) {
        let on_pad = u.vel.norm() <= hover && env.pads.iter().any(|p| (p - u.pos).norm() <= c.pad_radius_m);
        if on_pad && u.returning {
            // Landed on the pad: the tick's hover draw is given back, the swap runs.
            u.charge_j += u.hover_w * dt;
            let s = u.swap_s.unwrap_or(0.0) + dt;
            if s >= c.swap_s - 1e-9 {
                u.charge_j = u.battery_j;
                u.swap_s = None;
                state.metrics.battery_swaps += 1;
            } else {
                u.swap_s = Some(s);
            }
        } else {
            u.swap_s = None;
        }
        if u.charge_j <= 0.0 {
            u.charge_j = 0.0;
            u.status = uav_status::FLAT;
            u.vel = Vec2::zeros();
            state.metrics.uavs_ran_flat += 1;
        }
    }
}

/// Stage 3: release the queued specs that are due.
fn stage_release(state: &mut WorldState, env: &Env) {
    while state.next_pending < state.pending.len() && state.pending[state.next_pending].release_s <= state.t + 1e-9 {
        let p = state.pending[state.next_pending];
        state.next_pending += 1;
        release_spec(state, env, &p.spec, Origin::Instruction(p.instruction));
    }
}

/// Tasks in the operator's broadcast (live, or complete and not yet reported).
fn broadcast_count(state: &WorldState) -> usize {
    state.tasks.iter().filter(|t| t.in_broadcast()).count()
}

/// Create a live task from a spec, binding it to a matching entity of the world near its
/// anchor.
pub fn release_spec(state: &mut WorldState, env: &Env, spec: &TaskSpec, origin: Origin) {
    let sc = &env.scenario;
    let params = &sc.tasks;
    if broadcast_count(state) >= params.max_live.min(MAX_TASKS) {
        return;
    }
    let t = state.t;
    // The free point the task is served from (the user's point may lie inside a building).
    let [ax, ay] = spec.service_point();
    let anchor = v2(ax, ay);
    let deadline = spec.deadline_s.unwrap_or(params.deadline_s);
    let (entity, pos) = bind_entity(state, env, spec, anchor, t + deadline);
    let min_sensing = |cap: usize| {
        sc.fleet
            .iter()
            .filter(|f| f.capability.as_array()[cap] > 0.0)
            .map(|f| f.sensing_radius)
            .fold(f64::INFINITY, f64::min)
    };
    let (radius, service_needed, patrol) = match spec.kind {
        TaskType::Patrol => {
            let reach = min_sensing(0).min(1e6);
            (spec.radius, 0.0, Some(patrol_grid_for(&env.city, anchor, spec.radius, reach)))
        }
        TaskType::Inspection => (params.inspection_radius, spec.service_s.unwrap_or(params.inspection_dwell_s), None),
        TaskType::Tracking => {
            let r = min_sensing(1);
            (if r.is_finite() { r } else { 30.0 }, spec.service_s.unwrap_or(params.tracking_time_s), None)
        }
    };
    let id = state.tasks.len() as u32;
    state.tasks.push(Task {
        id,
        kind: spec.kind,
        target: spec.target,
        origin,
        entity,
        pos,
        vel: Vec2::zeros(),
        radius,
        sigma: sc.field.sigma,
        base_weight: spec.weight,
        urgency: spec.weight,
        release_t: t,
        deadline_t: t + deadline,
        service_needed,
        service_done: 0.0,
        patrol,
        status: Status::Live,
        end_t: 0.0,
        first_service_t: None,
        unserved_s: 0.0,
        covered: false,
        covered_s: 0.0,
        report_pos: pos,
        report_vel: Vec2::zeros(),
        report_t: t,
        removed_t: None,
        reported: false,
    });
    state.metrics.tasks_released += 1;
    state.metrics.demand_s += service_demand_s(sc, spec.kind, service_needed, patrol.as_ref());
}

/// The least UAV time task `kind` asks for (DESIGN.md §5, the utilization ceiling): its dwell
/// or tracking time; for a patrol area, the cells it needs swept
/// (`ceil(patrol_coverage · cells)`) crossed at the fastest capable UAV's top speed.
fn service_demand_s(sc: &Scenario, kind: TaskType, service_needed: f64, patrol: Option<&PatrolGrid>) -> f64 {
    match (kind, patrol) {
        (TaskType::Patrol, Some(g)) => {
            let cap = TaskType::Patrol.code() as usize;
            let v =
                sc.fleet.iter().filter(|f| f.capability.as_array()[cap] > 0.0).map(|f| f.max_speed).fold(0.0, f64::max);
            let needed = (sc.tasks.patrol_coverage * f64::from(g.cells.count_ones())).ceil();
            if v > 0.0 { needed * g.cell / v } else { 0.0 }
        }
        (TaskType::Patrol, None) => 0.0,
        _ => service_needed,
    }
}

/// Pick the entity a spec's target names within its extent (seeded choice), or the nearest.
fn bind_entity(state: &mut WorldState, env: &Env, spec: &TaskSpec, anchor: Vec2, until: f64) -> (Entity, Vec2) {
    let city = &env.city;
    let extent = spec.radius.max(20.0);
    let taken = |state: &WorldState, e: Entity| state.tasks.iter().any(|t| t.in_broadcast() && t.entity == e);
    match spec.target {
        Target::Vehicle => {
            let ids: Vec<u32> = state
                .traffic
                .vehicles
                .iter()
                .filter(|v| (v.pos - anchor).norm() <= extent && !taken(state, Entity::Vehicle(v.id)))
                .map(|v| v.id)
                .collect();
            let id = pick(&mut state.rng_bind, &ids).or_else(|| nearest_vehicle(state, anchor));
            if let Some(id) = id {
                if spec.kind == TaskType::Inspection
                    && let Some(v) = state.traffic.vehicles.iter_mut().find(|v| v.id == id)
                {
                    v.stalled_until = v.stalled_until.max(until);
                }
                if let Some(v) = state.traffic.vehicle(id) {
                    return (Entity::Vehicle(id), v.pos);
                }
            }
            (Entity::Fixed, city.nearest_free(anchor))
        }
        Target::Pedestrian => {
            let ids: Vec<u32> = state
                .traffic
                .pedestrians
                .iter()
                .filter(|p| (p.pos - anchor).norm() <= extent && !taken(state, Entity::Pedestrian(p.id)))
                .map(|p| p.id)
                .collect();
            let id = pick(&mut state.rng_bind, &ids).or_else(|| nearest_pedestrian(state, anchor));
            if let Some(id) = id {
                if spec.kind == TaskType::Inspection
                    && let Some(p) = state.traffic.pedestrians.iter_mut().find(|p| p.id == id)
                {
                    p.hold_until = p.hold_until.max(until);
                }
                if let Some(p) = state.traffic.pedestrian(id) {
                    return (Entity::Pedestrian(id), p.pos);
                }
            }
            (Entity::Fixed, city.nearest_free(anchor))
        }
        Target::TrafficLight => {
            let idx: Vec<usize> = (0..state.traffic.lights.len())
                .filter(|&i| (state.traffic.lights[i].pos - anchor).norm() <= extent && !taken(state, Entity::Light(i)))
                .collect();
            let chosen = pick(&mut state.rng_bind, &idx).or_else(|| {
                (0..state.traffic.lights.len()).min_by(|&a, &b| {
                    (state.traffic.lights[a].pos - anchor)
                        .norm()
                        .total_cmp(&(state.traffic.lights[b].pos - anchor).norm())
                })
            });
            match chosen {
                Some(i) => (Entity::Light(i), state.traffic.lights[i].pos),
                None => (Entity::Fixed, city.nearest_free(anchor)),
            }
        }
        Target::Crowd => {
            // A crowd gathers at a street corner within the extent; its people stand still.
            let idx: Vec<usize> = (0..city.intersections.len())
                .filter(|&i| (city.intersections[i].pos - anchor).norm() <= extent)
                .collect();
            let pos = match pick(&mut state.rng_bind, &idx) {
                Some(i) => city.intersections[i].pos,
                None => city.nearest_free(anchor),
            };
            gather_crowd(state, pos, until);
            (Entity::Fixed, pos)
        }
        Target::Point | Target::Area => (Entity::Fixed, city.nearest_free(anchor)),
    }
}

fn gather_crowd(state: &mut WorldState, pos: Vec2, until: f64) {
    for p in state.traffic.pedestrians.iter_mut() {
        if (p.pos - pos).norm() < 40.0 {
            p.hold_until = p.hold_until.max(until);
        }
    }
}

fn pick<T: Copy>(rng: &mut Rng, xs: &[T]) -> Option<T> {
    if xs.is_empty() { None } else { Some(xs[rng.below(xs.len())]) }
}

fn nearest_vehicle(state: &WorldState, p: Vec2) -> Option<u32> {
    state.traffic.vehicles.iter().min_by(|a, b| (a.pos - p).norm().total_cmp(&(b.pos - p).norm())).map(|v| v.id)
}

fn nearest_pedestrian(state: &WorldState, p: Vec2) -> Option<u32> {
    state.traffic.pedestrians.iter().min_by(|a, b| (a.pos - p).norm().total_cmp(&(b.pos - p).norm())).map(|v| v.id)
}

/// Stage 4: emergent events (crowds, incidents, signal faults, suspicious vehicles).
fn stage_events(state: &mut WorldState, env: &Env, dt: f64) {
    let ev = env.scenario.events;
    if state.t >= ev.until_s {
        return;
    }
    let size = env.city.params.size_m;
    let kinds = [
        (ev.crowd_per_min, Origin::Crowd),
        (ev.incident_per_min, Origin::Incident),
        (ev.signal_fault_per_min, Origin::SignalFault),
        (ev.suspect_per_min, Origin::Suspect),
    ];
    for (rate, origin) in kinds {
        if !state.rng_events.chance(rate / 60.0 * dt) {
            continue;
        }
        let x = state.rng_events.range(0.0, size);
        let y = state.rng_events.range(0.0, size);
        let (kind, target) = match origin {
            Origin::Crowd => (TaskType::Inspection, Target::Crowd),
            Origin::Incident => (TaskType::Inspection, Target::Vehicle),
            Origin::SignalFault => (TaskType::Inspection, Target::TrafficLight),
            _ => (TaskType::Tracking, Target::Vehicle),
        };
        let spec = TaskSpec {
            kind,
            target,
            x,
            y,
            radius: 150.0,
            weight: ev.weight,
            deadline_s: None,
            service_s: None,
            service: None,
        };
        let before = state.tasks.len();
        release_spec(state, env, &spec, origin);
        if origin == Origin::SignalFault
            && state.tasks.len() > before
            && let Some(Entity::Light(i)) = state.tasks.last().map(|t| t.entity)
        {
            let until = state.tasks[before].deadline_t;
            state.traffic.lights[i].fault_until = state.traffic.lights[i].fault_until.max(until);
        }
    }
}

/// Stage 5: tasks bound to moving entities follow them (while the operator broadcasts them:
/// its ground sensor keeps reporting a completed task's target until the report arrives).
fn stage_follow_entities(state: &mut WorldState, env: &Env, dt: f64) {
    for i in 0..state.tasks.len() {
        if !state.tasks[i].in_broadcast() {
            continue;
        }
        let now = match state.tasks[i].entity {
            Entity::Vehicle(id) => state.traffic.vehicle(id).map(|v| v.pos),
            Entity::Pedestrian(id) => state.traffic.pedestrian(id).map(|p| p.pos),
            Entity::Light(_) | Entity::Fixed => None,
        };
        if let Some(p) = now {
            if finite(p) {
                let task = &mut state.tasks[i];
                task.vel = (p - task.pos) / dt;
                task.pos = p;
                // The ground sensor reports the target every `target_report_s`.
                let t_after = state.t + dt;
                if t_after >= task.report_t + env.scenario.tasks.target_report_s - 1e-9 {
                    task.report_pos = task.pos;
                    task.report_vel = task.vel;
                    task.report_t = t_after;
                }
            } else {
                state.metrics.nonfinite_values += 1;
            }
        }
    }
}

/// Stage 6: service, urgency, completion and expiry.
/// The cell of the grids that find the UAVs near a task or near each other (m).
pub const SERVICE_CELL_M: f64 = 100.0;

fn stage_service(state: &mut WorldState, env: &Env, dt: f64) {
    let params = env.scenario.tasks;
    let (sigma0, diffusion) = (env.scenario.field.sigma, env.scenario.field.sigma_diffusion);
    let t_after = state.t + dt;
    for s in state.serving.iter_mut() {
        *s = false;
    }
    let WorldState { tasks, uavs, serving, metrics, .. } = state;
    // The utilization ceiling: time in which some live task the UAV is able to serve exists
    // (counted before service can end a task this tick).
    let mut live_kinds = [false; ipc_types::task_kind::COUNT];
    for t in tasks.iter().filter(|t| t.status == Status::Live) {
        if let Some(k) = live_kinds.get_mut(t.kind.code() as usize) {
            *k = true;
        }
    }
    for u in uavs.iter().filter(|u| u.status == uav_status::ALIVE && u.counts_for_fleet_time()) {
        if live_kinds.iter().zip(&u.capability).any(|(live, c)| *live && *c > 0.0) {
            metrics.work_s[u.id as usize] += dt;
        }
    }
    // Only UAVs near a task can serve it: each task asks the grid for those (in id order, as
    // the full scan went), within its reach plus the widest sensing radius.
    let pos: Vec<Vec2> = uavs.iter().map(|u| u.pos).collect();
    let grid = crate::spatial::PointGrid::new(&pos, SERVICE_CELL_M, |i| uavs[i].status == uav_status::ALIVE);
    let sensing = uavs.iter().map(|u| u.sensing).filter(|s| s.is_finite()).fold(0.0, f64::max);
    let mut near = Vec::new();
    for task in tasks.iter_mut().filter(|t| t.status == Status::Live) {
        let cap = task.kind.code() as usize;
        let (centre, reach) = match (task.kind, task.patrol.as_ref()) {
            (TaskType::Patrol, Some(g)) => {
                let half = g.cell * ipc_types::PATROL_GRID as f64 / 2.0;
                (g.origin + v2(half, half), half * std::f64::consts::SQRT_2)
            }
            (TaskType::Inspection, _) => (task.pos, task.radius),
            _ => (task.pos, 0.0),
        };
        grid.near(centre, reach + sensing + 1.0, &mut near);
        // DESIGN.md §5: a UAV covers (serves) a task only while it makes progress on it.
        let mut covered = false;
        for u in near.iter().map(|&i| &uavs[i]).filter(|u| u.status == uav_status::ALIVE && u.capability[cap] > 0.0) {
            let serves = match (task.kind, task.patrol.as_mut()) {
                (TaskType::Patrol, Some(g)) => {
                    let before = g.swept;
                    let moving = u.vel.norm() > params.hover_speed;
                    let near = moving && near_unswept(g, u.pos, u.sensing);
                    sweep(g, u.pos, u.sensing);
                    near || g.swept != before
                }
                (TaskType::Patrol, None) => false,
                (TaskType::Inspection, _) => {
                    (u.pos - task.pos).norm() <= task.radius && u.vel.norm() <= params.hover_speed
                }
                (TaskType::Tracking, _) => (u.pos - task.pos).norm() <= u.sensing,
            };
            if serves {
                covered = true;
                serving[u.id as usize] = true;
            }
        }
        match task.kind {
            TaskType::Patrol => {}
            TaskType::Inspection | TaskType::Tracking => {
                if covered {
                    task.service_done += dt;
                }
            }
        }
        if covered && task.first_service_t.is_none() {
            task.first_service_t = Some(t_after);
            metrics.response_times.push(t_after - task.release_t);
        }
        if covered {
            task.covered_s += dt;
        } else {
            task.unserved_s += dt;
        }
        task.covered = covered;
        task.urgency = task.compute_urgency(&params);
        task.sigma = (sigma0 * sigma0 + 2.0 * diffusion * task.unserved_s).sqrt();
        // CE's weights are the broadcast urgency: the same whatever the allocator does.
        let w = task.broadcast_urgency(&params, t_after);
        metrics.ce_den += w;
        if covered {
            metrics.ce_num += w;
        }
        if task.is_done(&params) {
            task.status = Status::Completed;
            task.end_t = t_after;
            metrics.tasks_completed += 1;
        } else if t_after >= task.deadline_t - 1e-9 {
            task.status = Status::Expired;
            task.end_t = t_after;
            task.removed_t = Some(t_after);
            metrics.tasks_expired += 1;
        }
    }
    // Entities released by ended tasks go back to normal life.
    let _ = env;
}

/// Is some cell of the area that is not yet swept within `reach` of `p` (its nearest point,
/// not its centre)? A patrol UAV makes progress (DESIGN.md §5) in the tick it sweeps a cell
/// and while it flies (faster than hover speed) within `reach` of an unswept cell, about to
/// sweep it; a UAV parked inside the area, or near a cell whose centre it never reaches,
/// does not.
fn near_unswept(g: &crate::task::PatrolGrid, p: Vec2, reach: f64) -> bool {
    let n = ipc_types::PATROL_GRID;
    let open = g.cells & !g.swept;
    (0..n * n).filter(|b| open & (1u64 << b) != 0).any(|b| {
        let c = crate::task::PatrolGrid::centre_of(g.origin, g.cell, b % n, b / n);
        let dx = ((p.x - c.x).abs() - g.cell / 2.0).max(0.0);
        let dy = ((p.y - c.y).abs() - g.cell / 2.0).max(0.0);
        dx * dx + dy * dy <= reach * reach
    })
}

/// Mark the patrol cells within `reach` of `p` as swept.
fn sweep(g: &mut crate::task::PatrolGrid, p: Vec2, reach: f64) {
    let n = ipc_types::PATROL_GRID;
    let lo_x = ((p.x - reach - g.origin.x) / g.cell).floor().max(0.0) as usize;
    let lo_y = ((p.y - reach - g.origin.y) / g.cell).floor().max(0.0) as usize;
    let hi_x = (((p.x + reach - g.origin.x) / g.cell).floor().max(-1.0) as i64).min(n as i64 - 1);
    let hi_y = (((p.y + reach - g.origin.y) / g.cell).floor().max(-1.0) as i64).min(n as i64 - 1);
    if hi_x < 0 || hi_y < 0 {
        return;
    }
    for iy in lo_y..=hi_y as usize {
        for ix in lo_x..=hi_x as usize {
            let bit = 1u64 << (iy * n + ix);
            if g.cells & bit != 0 && (crate::task::PatrolGrid::centre_of(g.origin, g.cell, ix, iy) - p).norm() <= reach
            {
                g.swept |= bit;
            }
        }
    }
}

/// Stage 7: per-UAV and swarm-wide accounting.
fn stage_accounting(state: &mut WorldState, dt: f64) {
    let m = &mut state.metrics;
    m.ticks += 1;
    for u in &state.uavs {
        if u.counts_for_fleet_time() {
            m.alive_s[u.id as usize] += dt;
            if state.serving[u.id as usize] {
                m.service_s[u.id as usize] += dt;
            }
        }
    }
    let alive: Vec<Vec2> = state.uavs.iter().filter(|u| u.in_service()).map(|u| u.pos).collect();
    let mut best = m.min_separation_m;
    // No pair farther apart than `best` can lower it: each UAV looks only at the later ones
    // within `best` (all of them while `best` is infinite), in the full scan's order.
    let grid = crate::spatial::PointGrid::new(&alive, SERVICE_CELL_M, |_| true);
    let mut near = Vec::new();
    for i in 0..alive.len() {
        grid.near(alive[i], best, &mut near);
        for &j in near.iter().filter(|&&j| j > i) {
            let d = (alive[i] - alive[j]).norm_squared();
            if d < best * best {
                best = d.sqrt();
            }
        }
    }
    m.min_separation_m = best;
}

/// Fill the tick message for the current state (tick `state.tick`, before it is stepped):
/// the operator's broadcast of the tasks it believes live, and nothing of any UAV (the
/// information rule: each agent's own pose comes in its [`AgentSlice`]).
pub fn fill_tick(state: &WorldState, env: &Env, stop: bool, msg: &mut TickMsg) {
    msg.version = ipc_types::PROTOCOL_VERSION;
    msg.flags = if stop { tick_flags::STOP } else { 0 };
    msg.tick = state.tick;
    msg.sim_time = state.t;
    msg.dt = env.scenario.tick_s;
    msg.n_uavs = state.uavs.len().min(MAX_UAVS) as u32;
    let params = env.scenario.tasks;
    let (sigma0, diffusion) = (env.scenario.field.sigma, env.scenario.field.sigma_diffusion);
    let mut k = 0;
    for task in state.tasks.iter().filter(|t| t.in_broadcast()) {
        if k >= MAX_TASKS {
            break;
        }
        msg.tasks[k] = task.to_wire(&params, sigma0, diffusion, state.t);
        k += 1;
    }
    msg.n_tasks = k as u32;
}

/// UAV `u`'s own true pose, charge, status and pad flags, as its own sensors give it.
fn pose_of(u: &Uav, env: &Env) -> UavPose {
    let hover = env.scenario.tasks.hover_speed;
    let pad_r = env.scenario.charging.pad_radius_m;
    let at_pad = u.vel.norm() <= hover && env.pads.iter().any(|p| (p - u.pos).norm() <= pad_r);
    let flags = if at_pad { pose_flags::AT_PAD } else { 0 } | if u.returning { pose_flags::RETURNING } else { 0 };
    UavPose {
        id: u.id,
        kind: u.kind.code(),
        status: u.status,
        board: NO_BOARD,
        flags,
        _pad: 0,
        pos: [u.pos.x, u.pos.y],
        vel: [u.vel.x, u.vel.y],
        charge: u.charge(),
    }
}

/// Fill UAV `id`'s own slice for the current tick: its own pose, charge and status, its own
/// sightings, and the neighbour states the radio delivers to it now (with their senders'
/// boards from `boards`, by UAV id; [`NO_BOARD`] where it has none). Nothing of another UAV
/// goes in but the ids the radio chose. `false` when the UAV does not exist.
pub fn fill_slice(state: &WorldState, env: &Env, id: u32, boards: &[u16], slice: &mut AgentSlice) -> bool {
    let Some(u) = state.uavs.get(id as usize) else { return false };
    *slice = AgentSlice::unwritten(id);
    slice.tick = state.tick;
    slice.me = pose_of(u, env);
    let (n, dropped) = sightings_of(state, u, &mut slice.sightings);
    slice.n_sightings = n as u32;
    slice.sightings_dropped = dropped;
    if let Some(d) = state.radio.heard_at(state.tick) {
        slice.heard_tick = d.sent;
        let senders = d.to(id as usize);
        for (slot, &j) in slice.heard.iter_mut().zip(senders) {
            *slot = Heard { id: j, board: boards.get(j as usize).copied().unwrap_or(NO_BOARD), _pad: 0 };
        }
        slice.n_heard = senders.len().min(ipc_types::MAX_HEARD) as u32;
        slice.heard_dropped = d.dropped_at(id as usize);
    } else {
        slice.heard_tick = NO_TICK;
    }
    true
}

/// UAV `u`'s own sightings: the broadcast tracking tasks whose target lies within its sensing
/// radius, nearest first, at most [`MAX_SIGHTINGS_PER_UAV`] (written into `out`); returns how
/// many, and how many more did not fit. A UAV out of service sees nothing.
fn sightings_of(state: &WorldState, u: &Uav, out: &mut [Sighting; MAX_SIGHTINGS_PER_UAV]) -> (usize, u32) {
    if !u.in_service() {
        return (0, 0);
    }
    let mut mine: Vec<(f64, Sighting)> = state
        .tasks
        .iter()
        .filter(|t| t.in_broadcast() && t.kind == TaskType::Tracking)
        .filter_map(|task| {
            let d = (task.pos - u.pos).norm();
            (d <= u.sensing).then(|| {
                (d, Sighting { uav: u.id, task: task.id, pos: [task.pos.x, task.pos.y], vel: [task.vel.x, task.vel.y] })
            })
        })
        .collect();
    mine.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.task.cmp(&b.1.task)));
    for (slot, (_, s)) in out.iter_mut().zip(&mine) {
        *slot = *s;
    }
    let n = mine.len().min(MAX_SIGHTINGS_PER_UAV);
    (n, (mine.len() - n) as u32)
}

/// Every UAV's status and board (`boards` by UAV id), for the supervisor and the hub only.
pub fn fill_fleet(state: &WorldState, boards: &[u16], msg: &mut FleetMsg) {
    msg.version = ipc_types::PROTOCOL_VERSION;
    msg.tick = state.tick;
    let n = state.uavs.len().min(MAX_UAVS);
    msg.n_uavs = n as u32;
    for (slot, u) in msg.uavs.iter_mut().zip(&state.uavs) {
        let board = boards.get(u.id as usize).copied().unwrap_or(NO_BOARD);
        *slot = FleetEntry { id: u.id, status: u.status, _pad: 0, board };
    }
}

/// The telemetry that reached the ground station at the current tick: which UAVs' states of
/// which ticks (the centralized planner reads them from the boards in `boards`). What the
/// world knows of the UAVs and the tasks does not go in.
pub fn fill_station(state: &WorldState, boards: &[u16], msg: &mut StationMsg) {
    msg.version = ipc_types::PROTOCOL_VERSION;
    msg.tick = state.tick;
    let mut k = 0;
    for a in &state.radio.arrived {
        if k >= MAX_UAVS {
            break;
        }
        let board = boards.get(a.id as usize).copied().unwrap_or(NO_BOARD);
        msg.arrivals[k] = Arrival { id: a.id, board, _pad: 0, tick: a.sent };
        k += 1;
    }
    msg.n_arrivals = k as u32;
}

/// True once the episode has run its duration.
pub fn finished(state: &WorldState, env: &Env) -> bool {
    state.tick >= env.scenario.n_ticks()
}

/// The episode's summary so far.
pub fn summary(state: &WorldState, env: &Env) -> Summary {
    let _ = env;
    summary_of(state)
}

/// The summary of `state` so far (what [`summary`] reports; needs no environment).
pub fn summary_of(state: &WorldState) -> Summary {
    let never: Vec<f64> = state
        .tasks
        .iter()
        .filter(|t| t.first_service_t.is_none())
        .map(|t| (if t.status == Status::Live { state.t } else { t.end_t }) - t.release_t)
        .collect();
    let live = state.tasks.iter().filter(|t| t.status == Status::Live).count() as u64;
    let reports = ReportBook::of(state.tasks.iter().map(|t| (t.status, t.end_t, t.removed_t, t.reported)), state.t);
    let mut unfinished = [0u64; 3];
    for t in state.tasks.iter().filter(|t| t.status != Status::Completed) {
        unfinished[match t.kind {
            TaskType::Patrol => 0,
            TaskType::Inspection => 1,
            TaskType::Tracking => 2,
        }] += 1;
    }
    state.metrics.summary(state.t, &never, live, unfinished, reports)
}

/// A compact fingerprint of the state (for determinism checks).
pub fn fingerprint(state: &WorldState) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut mix = |x: u64| {
        h ^= x;
        h = h.wrapping_mul(0x0100_0000_01b3);
    };
    mix(state.tick);
    for u in &state.uavs {
        mix(u.pos.x.to_bits());
        mix(u.pos.y.to_bits());
        mix(u.vel.x.to_bits());
        mix(u.vel.y.to_bits());
    }
    for t in &state.tasks {
        mix(t.pos.x.to_bits());
        mix(t.service_done.to_bits());
        mix(t.status as u64);
    }
    for v in &state.traffic.vehicles {
        mix(v.pos.x.to_bits());
        mix(v.pos.y.to_bits());
    }
    h
}

/// One row of `tasks.csv`: a task's life in numbers.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TaskRow {
    pub id: u32,
    pub kind: &'static str,
    pub target: &'static str,
    pub origin: String,
    pub status: Status,
    pub release_s: f64,
    pub end_s: f64,
    pub first_service_s: Option<f64>,
    pub covered_s: f64,
    pub progress: f64,
    pub x: f64,
    pub y: f64,
}

/// Every task of the episode as a table row.
pub fn task_table(state: &WorldState) -> Vec<TaskRow> {
    state
        .tasks
        .iter()
        .map(|t| TaskRow {
            id: t.id,
            kind: t.kind.name(),
            target: t.target.name(),
            origin: match t.origin {
                Origin::Instruction(i) => format!("instruction {i}"),
                o => format!("{o:?}").to_lowercase(),
            },
            status: t.status,
            release_s: t.release_t,
            end_s: if t.status == Status::Live { state.t } else { t.end_t },
            first_service_s: t.first_service_t,
            covered_s: t.covered_s,
            progress: t.progress(),
            x: t.pos.x,
            y: t.pos.y,
        })
        .collect()
}

/// `tasks.csv` text for `rows`.
pub fn task_csv(rows: &[TaskRow]) -> String {
    const HEADER: [&str; 12] = [
        "id",
        "kind",
        "target",
        "origin",
        "status",
        "release_s",
        "end_s",
        "first_service_s",
        "covered_s",
        "progress",
        "x",
        "y",
    ];
    crate::table::csv_text(
        &HEADER,
        rows.iter().map(|r| {
            [
                r.id.to_string(),
                r.kind.to_owned(),
                r.target.to_owned(),
                r.origin.clone(),
                format!("{:?}", r.status),
                format!("{:.1}", r.release_s),
                format!("{:.1}", r.end_s),
                r.first_service_s.map(|v| format!("{v:.1}")).unwrap_or_default(),
                format!("{:.1}", r.covered_s),
                format!("{:.3}", r.progress),
                format!("{:.1}", r.x),
                format!("{:.1}", r.y),
            ]
        }),
    )
}
