//! One UAV's decision: a pure function of its observation and its own memory.
//!
//! **Architecture invariant:** nothing here does I/O or reads a clock; the same observations
//! give the same commands whether the agent runs in its own process or inside `--mode
//! inproc`. No input tells the agent where to go: it samples its own field.
//!
//! The tick, for UAV i at position `x_i` with velocity `v_i`:
//! 1. *Perception mapping*: every live task its type can serve becomes one or more
//!    attractors (a patrol area decomposes into its unswept sweep cells).
//! 2. *Workload*: an attractor that a neighbour already holds (it targets it and is closer, or
//!    it is serving it) loses its pull for this UAV; patrol cells near other patrol UAVs are
//!    discounted by a Gaussian workload field.
//! 3. *Potential*: `φ_i(x) = Σ_a w'_a exp(−d_a(x)²/2σ²)` with `d_a` the geodesic distance
//!    through free space; its direction is `∇ log φ_i`, its speed comes from the distance to
//!    the dominant attractor (not from |∇φ|, whose tails vanish).
//! 4. *Swarm fluid*: `dv/dt = k (v_pref − v) − (1/ρ)∇p + ν∇²v` with `p = κ ρ_uav`, density and
//!    viscosity estimated from neighbour states (SPH; each UAV is one parcel).
//! 5. *Vortices*: `v_new = v + Σ_{k≠i} v_θ,k(x_i)` from the neighbours' published Γ_k.
//! 6. *Execution*: [`crate::execute::safe_setpoint`] turns `v_new` into a setpoint that never
//!    enters a building.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use citymap::city::City;
use citymap::geom::{Vec2, clamp_norm, finite, v2};
use citymap::grid::DistanceField;
use citymap::rng::hash_unit;
use citymap::scenario::{FieldParams, Scenario};
use ipc_types::{
    AgentCommand, AgentState, Claim, MAX_CLAIMS, NONE_ID, PATROL_GRID, PROTOCOL_VERSION, TaskWire, UavPose,
    state_flags, task_kind, uav_status,
};

use crate::execute::{Limits, safe_setpoint};
use crate::field;

/// Everything the agent perceives at one tick.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    pub tick: u64,
    pub sim_time: f64,
    pub dt: f64,
    /// Its own true pose (from the world's sensors).
    pub me: UavPose,
    /// The live tasks.
    pub tasks: &'a [TaskWire],
    /// Neighbour states of tick − 1 it heard (see [`select_neighbours`]).
    pub neighbours: &'a [AgentState],
    /// Centralized baselines only: the task the planner assigned to this UAV (`NONE_ID` for
    /// none), from the newest plan of an earlier tick. `None` in decentralized modes.
    pub assignment: Option<u32>,
}

/// What the agent publishes after deciding.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    pub state: AgentState,
    pub command: AgentCommand,
}

/// The states of tick `tick − 1` that agent `me` hears: others, active, within the
/// communication radius, minus the seeded packet loss. Deterministic.
pub fn select_neighbours<'a>(
    candidates: impl IntoIterator<Item = &'a AgentState>,
    me: &UavPose,
    tick: u64,
    comm_radius: f64,
    packet_loss: f64,
    seed: u64,
) -> Vec<AgentState> {
    let p = v2(me.pos[0], me.pos[1]);
    let mut out: Vec<AgentState> = candidates
        .into_iter()
        .filter(|s| {
            s.version == PROTOCOL_VERSION
                && s.id != me.id
                && s.tick.checked_add(1) == Some(tick)
                && s.flags & state_flags::ACTIVE != 0
                && finite(v2(s.pos[0], s.pos[1]))
                && (v2(s.pos[0], s.pos[1]) - p).norm() <= comm_radius
                && (packet_loss <= 0.0 || hash_unit(&[seed, tick, u64::from(s.id), u64::from(me.id)]) >= packet_loss)
        })
        .copied()
        .collect();
    out.sort_by_key(|s| s.id);
    out.dedup_by_key(|s| s.id);
    out
}

/// One attractor of the field.
#[derive(Clone, Copy, Debug)]
struct Attractor {
    task_id: u32,
    kind: u8,
    pos: Vec2,
    /// Where to head while far: `pos`, or for a moving target the point it will be at.
    aim: Vec2,
    vel: Vec2,
    weight: f64,
    sigma: f64,
    dist: f64,
    /// For SERVING: within this distance of `serve_centre`.
    serve_radius: f64,
    serve_centre: Vec2,
}

/// The agent's own memory between ticks (caches and what it published last).
#[derive(Debug)]
pub struct Agent {
    pub id: u32,
    kind: u8,
    capability: [f64; task_kind::COUNT],
    sensing: f64,
    limits: Limits,
    params: FieldParams,
    city: Arc<City>,
    /// Geodesic distance from (near) this UAV to everywhere, and when it was computed.
    from_me: Option<(u64, Vec2, DistanceField)>,
    /// Free points of patrol cells and their distances, by task.
    cell_points: HashMap<u32, Box<PatrolCells>>,
    /// Scratch buffers reused from tick to tick.
    scratch: Scratch,
    /// The last [`PATH_TAIL`] waypoints of the path from a point back to this UAV's field
    /// goal, by the point's bits, for the field computed at tick `path_tails.0`.
    path_tails: (u64, HashMap<[u64; 2], PathTail>),
    last: Option<AgentState>,
    /// Claims heard (directly or relayed), by task.
    claims: BTreeMap<u32, Claim>,
    /// The current target is a point task (claims are relayed for those only).
    target_is_point: bool,
    algorithm: citymap::scenario::Algorithm,
    /// CBBA baseline: bundle and winning-bid beliefs.
    cbba: crate::cbba::Cbba,
    /// Lloyd baseline: the last centroid and the tick it was computed at.
    lloyd: Option<(u64, Vec2)>,
    comm_radius: f64,
}

/// The sweep cells of one patrol task: their free points (found once) and their geodesic
/// distances, valid for the distance field computed at tick `stamp[c]`.
#[derive(Debug)]
struct PatrolCells {
    point: [Option<Vec2>; ipc_types::PATROL_CELLS],
    dist: [f64; ipc_types::PATROL_CELLS],
    stamp: [u64; ipc_types::PATROL_CELLS],
}

impl Default for PatrolCells {
    fn default() -> Self {
        Self {
            point: [None; ipc_types::PATROL_CELLS],
            dist: [f64::INFINITY; ipc_types::PATROL_CELLS],
            stamp: [u64::MAX; ipc_types::PATROL_CELLS],
        }
    }
}

/// Buffers of one decision, kept between ticks so that a tick allocates nothing new.
#[derive(Debug, Default)]
struct Scratch {
    attractors: Vec<Attractor>,
    logs: Vec<f64>,
}

/// The four indices with the largest `logs` (finite ones only), largest first, ties by
/// lower index: the first four of a full sort, without sorting everything.
fn top_four(logs: &[f64]) -> ([usize; 4], usize) {
    let mut best = [usize::MAX; 4];
    let mut n = 0;
    let better = |i: usize, j: usize| logs[i].total_cmp(&logs[j]).then(j.cmp(&i)).is_gt();
    for (i, l) in logs.iter().enumerate() {
        if !l.is_finite() {
            continue;
        }
        if n < 4 {
            best[n] = i;
            n += 1;
        } else if better(i, best[3]) {
            best[3] = i;
        } else {
            continue;
        }
        // Insertion step: move the new entry up to its place.
        let mut k = n - 1;
        while k > 0 && better(best[k], best[k - 1]) {
            best.swap(k, k - 1);
            k -= 1;
        }
    }
    (best, n)
}

/// The UAV end of a path, and whether it is the whole path.
type PathTail = (Vec<Vec2>, bool);

/// Waypoints kept of each path's UAV end (the direction looks at the last 12).
const PATH_TAIL: usize = 24;

/// Relayed claims older than this many ticks are forgotten.
const CLAIM_MAX_AGE: u64 = 10;

/// Does claim `a` beat claim `b` for the same task? Serving first, then nearer, then lower id.
fn claim_beats(a: &Claim, b: &Claim) -> bool {
    if a.serving != b.serving {
        return a.serving > b.serving;
    }
    if a.dist != b.dist {
        return a.dist < b.dist;
    }
    a.holder < b.holder
}

impl Agent {
    /// Agent `id` of `scenario`, over the scenario's `city`.
    pub fn new(id: u32, scenario: &Scenario, city: Arc<City>) -> Option<Self> {
        let types = scenario.uav_types();
        let f = types.get(id as usize)?;
        Some(Self {
            id,
            kind: f.kind.code(),
            capability: f.capability.as_array(),
            sensing: f.sensing_radius,
            limits: Limits { max_speed: f.max_speed, max_accel: f.max_accel, dt: scenario.tick_s },
            params: scenario.field,
            city,
            from_me: None,
            cell_points: HashMap::new(),
            scratch: Scratch::default(),
            path_tails: (u64::MAX, HashMap::new()),
            last: None,
            claims: BTreeMap::new(),
            target_is_point: false,
            algorithm: scenario.algorithm,
            cbba: crate::cbba::Cbba::default(),
            lloyd: None,
            comm_radius: scenario.comm_radius_m,
        })
    }

    /// The state published last.
    pub fn last_state(&self) -> Option<&AgentState> {
        self.last.as_ref()
    }

    fn capability_score(&self) -> f64 {
        self.capability.iter().sum::<f64>() / task_kind::COUNT as f64
    }

    fn can_serve(&self, kind: u8) -> f64 {
        let c = self.capability.get(kind as usize).copied().unwrap_or(0.0);
        if self.params.type_matching { c } else { c.max(1.0) }
    }

    /// Geodesic (or, in the ablation, Euclidean) distance from `p` to `q`.
    fn distance(&self, p: Vec2, q: Vec2) -> f64 {
        match (&self.from_me, self.params.geodesic) {
            (Some((_, _, f)), true) => {
                let d = f.distance(&self.city.grid, q);
                if d.is_finite() { d } else { f64::INFINITY }
            }
            _ => (q - p).norm(),
        }
    }

    /// Direction of shortest free travel from `p` to `q`.
    fn direction(&mut self, p: Vec2, q: Vec2) -> Option<Vec2> {
        let straight = q - p;
        if straight.norm() < 0.5 {
            return None;
        }
        if !self.params.geodesic || self.city.grid.line_of_sight(p, q) {
            return Some(straight.normalize());
        }
        // In the strip along a wall (free, but in a blocked grid cell): step out first.
        if let Some((ix, iy)) = self.city.grid.cell_of(p)
            && self.city.grid.is_blocked_cell(ix, iy)
            && let Some(out) = self.city.grid.nearest_free(p)
            && (out - p).norm() > 0.1
        {
            return Some((out - p).normalize());
        }
        let (stamp, _, f) = self.from_me.as_ref()?;
        // The field's goal is (near) this UAV: the path from q leads back here. Its UAV end
        // is cached until the field is renewed (the path depends on q and the field only).
        if self.path_tails.0 != *stamp {
            self.path_tails = (*stamp, HashMap::new());
        }
        if self.path_tails.1.len() > 512 {
            self.path_tails.1.clear();
        }
        let key = [q.x.to_bits(), q.y.to_bits()];
        let grid = &self.city.grid;
        let (tail, whole) = self.path_tails.1.entry(key).or_insert_with(|| {
            let path = f.path(grid, q);
            let whole = path.len() <= PATH_TAIL;
            (path[path.len().saturating_sub(PATH_TAIL)..].to_vec(), whole)
        });
        if tail.is_empty() {
            return Some(straight.normalize());
        }
        // From our end of the path, aim at the farthest waypoint we can see.
        let mut aim = None;
        for w in tail.iter().rev().take(12) {
            if (w - p).norm() > 0.5 && grid.line_of_sight(p, *w) {
                aim = Some(*w);
            }
        }
        let away = |w: &&Vec2| (*w - p).norm() > 0.5;
        aim.or_else(|| tail.iter().rev().find(away).copied())
            .or_else(|| if *whole { None } else { f.path(grid, q).iter().rev().find(away).copied() })
            .map(|w| (w - p).normalize())
    }

    fn refresh_distances(&mut self, tick: u64, p: Vec2) {
        if !self.params.geodesic {
            return;
        }
        let stale = match &self.from_me {
            None => true,
            Some((t, at, _)) => {
                // Staggered by id so that the swarm's re-plans do not all land on one tick.
                let every = u64::from(self.params.replan_ticks);
                // A UAV that has not left its spot keeps its distances: they are still exact.
                let moved = (at - p).norm();
                let due = tick >= t + every && (tick + u64::from(self.id)).is_multiple_of(every);
                // Forced after flying 0.2 cells per re-plan tick (4 cells at the default 20).
                (moved > 0.25 * self.city.grid.cell && (due || tick >= t + 2 * every))
                    || moved > 0.2 * every as f64 * self.city.grid.cell
            }
        };
        if stale {
            self.from_me = Some((tick, p, DistanceField::compute(&self.city.grid, p)));
        }
    }

    /// The free point of sweep cell `cell` of `task` and its distance from this UAV (`p`).
    /// Both are cached: the point for good, the distance until the distance field is renewed.
    fn cell_point(&self, cells: &mut PatrolCells, task: &TaskWire, cell: usize, p: Vec2) -> (Vec2, f64) {
        let stamp = match (&self.from_me, self.params.geodesic) {
            (Some((t, _, _)), true) => Some(*t),
            _ => None,
        };
        let q = match cells.point[cell] {
            Some(q) => q,
            None => {
                let (ix, iy) = (cell % PATROL_GRID, cell / PATROL_GRID);
                let c = v2(task.grid_origin[0], task.grid_origin[1])
                    + v2((ix as f64 + 0.5) * task.cell_size, (iy as f64 + 0.5) * task.cell_size);
                // A free cell centre, not the 1 m strip along a wall.
                let q = self.city.grid.nearest_free(c).unwrap_or_else(|| self.city.nearest_free(c));
                cells.point[cell] = Some(q);
                q
            }
        };
        let d = match stamp {
            Some(t) if cells.stamp[cell] == t => cells.dist[cell],
            _ => {
                let d = self.distance(p, q);
                if let Some(t) = stamp {
                    cells.stamp[cell] = t;
                    cells.dist[cell] = d;
                }
                d
            }
        };
        (q, d)
    }

    /// Decide tick `obs.tick`.
    pub fn decide(&mut self, obs: &Observation<'_>) -> Decision {
        let me = obs.me;
        let p = v2(me.pos[0], me.pos[1]);
        let v = v2(me.vel[0], me.vel[1]);
        let fp = self.params;
        let mut state = AgentState {
            tick: obs.tick,
            kind: self.kind,
            flags: state_flags::ACTIVE,
            pos: me.pos,
            vel: me.vel,
            target_pos: me.pos,
            capability: self.capability,
            capability_score: self.capability_score(),
            ..AgentState::unwritten(self.id)
        };
        let mut command = AgentCommand::new(self.id, obs.tick, [0.0; 2]);
        if me.status == uav_status::LOST || !finite(p) || !finite(v) {
            state.flags = 0;
            self.last = Some(state);
            return Decision { state, command };
        }
        self.refresh_distances(obs.tick, p);
        if self.cell_points.len() > 256 {
            self.cell_points.clear();
        }
        self.merge_claims(obs.tick, obs.neighbours);
        self.target_is_point = false;

        // A centralized baseline's agent follows its assignment: the same field machinery and
        // execution, over the one task it was given (grid shortest paths, no claims).
        use citymap::scenario::Algorithm;
        let mut cbba_claims: Option<Vec<Claim>> = None;
        if self.algorithm == Algorithm::Cbba {
            let view: Vec<crate::cbba::CbbaTask> = obs
                .tasks
                .iter()
                .map(|t| {
                    let q = v2(t.pos[0], t.pos[1]);
                    let value = if t.urgency.is_finite() { t.urgency.max(0.0) * self.can_serve(t.kind) } else { 0.0 };
                    crate::cbba::CbbaTask {
                        id: t.id,
                        value,
                        pos: t.pos,
                        reach_s: self.distance(p, q) / self.limits.max_speed,
                    }
                })
                .collect();
            let heard: Vec<&[Claim]> =
                obs.neighbours.iter().map(|k| &k.claims[..(k.n_claims as usize).min(MAX_CLAIMS)]).collect();
            cbba_claims = Some(self.cbba.step(self.id, obs.tick, self.limits.max_speed, &view, &heard));
        }
        let follow = self.algorithm.is_centralized() || self.algorithm == Algorithm::Cbba;
        let assigned: Vec<TaskWire>;
        let tasks_view: &[TaskWire] = if follow {
            let mine = if self.algorithm == Algorithm::Cbba {
                self.cbba.current().unwrap_or(NONE_ID)
            } else {
                obs.assignment.unwrap_or(NONE_ID)
            };
            assigned = obs.tasks.iter().filter(|t| t.id == mine && mine != NONE_ID).copied().collect();
            &assigned
        } else {
            obs.tasks
        };

        // 1. Perception mapping: attractors of the tasks this type can serve.
        let mut attractors = std::mem::take(&mut self.scratch.attractors);
        attractors.clear();
        for task in tasks_view {
            let cap = self.can_serve(task.kind);
            if cap <= 0.0 || !(task.urgency.is_finite() && task.urgency > 0.0) {
                continue;
            }
            let sigma = if task.sigma.is_finite() && task.sigma > 1.0 { task.sigma } else { fp.sigma };
            let centre = v2(task.pos[0], task.pos[1]);
            if !finite(centre) {
                continue;
            }
            if task.kind == task_kind::PATROL {
                let open = task.cells & !task.swept;
                let mut cells = self.cell_points.remove(&task.id).unwrap_or_default();
                for cell in 0..ipc_types::PATROL_CELLS {
                    if open & (1u64 << cell) == 0 {
                        continue;
                    }
                    let (q, dist) = self.cell_point(&mut cells, task, cell, p);
                    attractors.push(Attractor {
                        task_id: task.id,
                        kind: task.kind,
                        pos: q,
                        aim: q,
                        vel: Vec2::zeros(),
                        weight: task.urgency * cap * fp.patrol_cell_weight,
                        sigma,
                        dist,
                        serve_radius: task.radius,
                        serve_centre: centre,
                    });
                }
                self.cell_points.insert(task.id, cells);
            } else {
                let serve_radius =
                    if task.kind == task_kind::TRACKING { self.sensing.min(task.radius.max(1.0)) } else { task.radius };
                attractors.push(Attractor {
                    task_id: task.id,
                    kind: task.kind,
                    pos: centre,
                    aim: centre,
                    vel: v2(task.vel[0], task.vel[1]),
                    weight: task.urgency * cap,
                    sigma,
                    dist: f64::NAN,
                    serve_radius,
                    serve_centre: centre,
                });
            }
        }
        for a in attractors.iter_mut() {
            if a.dist.is_nan() {
                a.dist = self.distance(p, a.pos);
            }
            // A moving target is led: aim where it will be when we could get there (a few
            // seconds ahead at most), if that point is free.
            let speed = a.vel.norm();
            if speed > 0.5 && a.dist.is_finite() {
                let tau = (a.dist / self.limits.max_speed).min(8.0);
                let ahead = a.pos + a.vel * tau;
                if self.city.is_free(ahead) {
                    a.aim = ahead;
                }
            }
        }

        // Lloyd baseline: the only attractor is the φ-weighted centroid of the Voronoi cell.
        if self.algorithm == Algorithm::Lloyd {
            let due = self.lloyd.is_none_or(|(t, _)| obs.tick >= t + 2 * u64::from(fp.replan_ticks));
            if due {
                // One source per task this type can serve, sharp (σ ≤ 50 m) so that a cell
                // holding a point task pulls its UAV onto it; a patrol area spreads over half
                // its radius.
                let sources: Vec<(Vec2, f64, f64)> = tasks_view
                    .iter()
                    .filter(|t| self.can_serve(t.kind) > 0.0 && t.urgency.is_finite() && t.urgency > 0.0)
                    .map(|t| {
                        let s = if t.kind == task_kind::PATROL { (t.radius * 0.5).max(50.0) } else { 50.0 };
                        (v2(t.pos[0], t.pos[1]), t.urgency * self.can_serve(t.kind), s)
                    })
                    .filter(|(q, _, _)| finite(*q))
                    .collect();
                let others: Vec<Vec2> =
                    obs.neighbours.iter().map(|k| v2(k.pos[0], k.pos[1])).filter(|q| finite(*q)).collect();
                let reach = (self.comm_radius * 0.4).clamp(50.0, 200.0);
                self.lloyd =
                    crate::lloyd::weighted_centroid(&self.city, p, &others, &sources, reach).map(|c| (obs.tick, c));
            }
            attractors.clear();
            if let Some((_, c)) = self.lloyd {
                attractors.push(Attractor {
                    task_id: NONE_ID,
                    kind: task_kind::INSPECTION,
                    pos: c,
                    aim: c,
                    vel: Vec2::zeros(),
                    weight: 1.0,
                    sigma: fp.sigma,
                    dist: self.distance(p, c),
                    serve_radius: 0.0,
                    serve_centre: c,
                });
            }
        }

        // 2. Workload: held attractors lose their pull; patrol cells near other patrol UAVs fade.
        if fp.workload && self.algorithm != Algorithm::Lloyd {
            let my_last = self.last.filter(|s| s.tick.checked_add(1) == Some(obs.tick));
            for a in attractors.iter_mut() {
                let mine_before = my_last.is_some_and(|s| {
                    s.target_task == a.task_id && (v2(s.target_pos[0], s.target_pos[1]) - a.pos).norm() < 1.0
                });
                let my_dist = match (mine_before, my_last) {
                    (true, Some(s)) => s.target_dist,
                    _ => a.dist,
                };
                let i_serve = a.kind != task_kind::PATROL && (p - a.serve_centre).norm() <= a.serve_radius;
                if a.kind != task_kind::PATROL && !follow {
                    let mine = Claim {
                        task: a.task_id,
                        holder: self.id,
                        tick: obs.tick,
                        dist: my_dist,
                        serving: u8::from(i_serve),
                        _pad: [0; 7],
                    };
                    if let Some(c) = self.claims.get(&a.task_id)
                        && c.holder != self.id
                        && claim_beats(c, &mine)
                    {
                        a.weight = 0.0;
                        continue;
                    }
                }
                for k in obs.neighbours {
                    if k.capability.get(a.kind as usize).copied().unwrap_or(0.0) <= 0.0 {
                        continue;
                    }
                    let same = k.target_task == a.task_id
                        && a.kind == task_kind::PATROL
                        && (v2(k.target_pos[0], k.target_pos[1]) - a.pos).norm() < 1.0;
                    if same {
                        let k_serves = k.flags & state_flags::SERVING != 0;
                        let k_closer = k.target_dist < my_dist || (k.target_dist == my_dist && k.id < self.id);
                        if (k_serves && !i_serve) || (k_closer && (k_serves == i_serve)) {
                            a.weight = 0.0;
                            break;
                        }
                    }
                    if a.kind == task_kind::PATROL && k.capability[task_kind::PATROL as usize] > 0.0 {
                        let d2 = (v2(k.pos[0], k.pos[1]) - a.pos).norm_squared();
                        let s = self.sensing.max(1.0);
                        let x = d2 / (2.0 * s * s);
                        // Beyond x = 38, exp(−x) < 2⁻⁵⁴ and the factor is exactly 1.
                        if x <= 38.0 {
                            a.weight *= 1.0 - (-x).exp();
                        }
                    }
                }
            }
        }

        // 3. Potential: log-space φ, its dominant attractor and the direction of ∇ log φ.
        let mut logs = std::mem::take(&mut self.scratch.logs);
        logs.clear();
        logs.extend(attractors.iter().map(|a| field::log_term(a.weight, a.dist, a.sigma)));
        let log_phi = field::log_sum_exp(&logs);
        let phi = if log_phi.is_finite() { log_phi.exp() } else { 0.0 };
        let (top, n_top) = top_four(&logs);
        let order = &top[..n_top];
        let dominant = order.first().map(|&i| attractors[i]);

        let v_max = self.limits.max_speed;
        let mut v_pref = Vec2::zeros();
        if let Some(star) = dominant {
            let mut grad = Vec2::zeros();
            for &i in order {
                let a = &attractors[i];
                let pi = (logs[i] - log_phi).exp();
                if pi < 0.01 {
                    continue;
                }
                if let Some(dir) = self.direction(p, a.aim) {
                    grad += dir * (pi * a.dist.max(1.0) / (a.sigma * a.sigma));
                }
            }
            let dir = if grad.norm() > 1e-12 { Some(grad.normalize()) } else { self.direction(p, star.aim) };
            let d = star.dist;
            let capture = fp.slow_radius;
            if d <= capture && self.city.grid.line_of_sight(p, star.pos) {
                // Near the peak the Gaussian's gradient is linear: a proportional capture,
                // with the target's own motion fed forward.
                v_pref = star.vel + (star.pos - p) * (v_max / capture);
            } else if let Some(dir) = dir {
                v_pref = dir * v_max;
            }
            // Never faster than a stop at the attractor allows.
            let rel = (star.pos - p).norm();
            let stop = (2.0 * self.limits.max_accel * rel).sqrt() + star.vel.norm();
            v_pref = clamp_norm(v_pref, v_max.min(stop.max(0.5)));
            state.target_task = star.task_id;
            self.target_is_point = star.kind != task_kind::PATROL;
            state.target_pos = [star.pos.x, star.pos.y];
            state.target_dist = d;
            if (p - star.serve_centre).norm() <= star.serve_radius {
                state.flags |= state_flags::SERVING;
            }
        }

        // Idle (no demand it can serve): drift away from the other idle-or-not UAVs, so that
        // the free part of the swarm spreads over the city and the next task is near someone.
        if dominant.is_none() && fp.pressure {
            let mut away = Vec2::zeros();
            for k in obs.neighbours {
                let xk = v2(k.pos[0], k.pos[1]);
                if finite(xk) {
                    away -= field::spiky_grad(p - xk, fp.idle_spread_m);
                }
            }
            if away.norm() > 1e-9 {
                let dir = away.normalize();
                let s = (away.norm() * fp.idle_spread_m / 3.0).min(1.0) * v_max * 0.4;
                v_pref = dir * s;
            }
        }

        // 4. Swarm fluid terms from the neighbours (SPH, Gaussian kernel).
        let h = fp.density_h;
        let mut rho = 1.0; // self
        let mut grad_rho = Vec2::zeros();
        let mut visc = Vec2::zeros();
        let mut sum_c = self.capability_score();
        for k in obs.neighbours {
            let xk = v2(k.pos[0], k.pos[1]);
            let vk = v2(k.vel[0], k.vel[1]);
            if !finite(xk) || !finite(vk) {
                continue;
            }
            if k.capability_score.is_finite() && k.capability_score > 0.0 {
                sum_c += k.capability_score;
            }
            let delta = p - xk;
            let r = delta.norm();
            if r > 3.0 * h {
                continue;
            }
            let w = field::kernel(r, h);
            rho += w;
            grad_rho += field::spiky_grad(delta, h);
            visc += (vk - v) * w;
        }
        // The task force saturates at the vehicle's acceleration, so that pressure and
        // viscosity are never drowned by it.
        let mut accel = clamp_norm((v_pref - v) * fp.k, self.limits.max_accel);
        if fp.pressure {
            // −(1/ρ)∇p with p = κρ: away from crowded places.
            accel -= grad_rho * (fp.kappa / rho);
        }
        if fp.viscosity {
            accel += visc * (fp.nu / rho);
        }
        let mut v_new = v + accel * obs.dt;

        // 5. Vortices of the neighbours.
        let gamma = field::circulation(fp.gamma_gain, self.capability_score(), phi, sum_c);
        if fp.vortex {
            for k in obs.neighbours {
                let xk = v2(k.pos[0], k.pos[1]);
                if finite(xk) && k.gamma.is_finite() && (p - xk).norm() < 5.0 * fp.r0 {
                    v_new += field::vortex_velocity(p, xk, k.gamma, fp.r0);
                }
            }
        }
        // Hard-core separation: neighbours closer than `separation_m` push apart directly
        // (their last published positions; ties broken by id so that two UAVs at one point
        // still split).
        if fp.separation_m > 0.0 {
            for k in obs.neighbours {
                let xk = v2(k.pos[0], k.pos[1]);
                if !finite(xk) {
                    continue;
                }
                let d = p - xk;
                let r = d.norm();
                if r < fp.separation_m {
                    let dir = if r > 1e-6 {
                        d / r
                    } else {
                        let a = f64::from(self.id.wrapping_mul(2_654_435_761) % 360).to_radians();
                        v2(a.cos(), a.sin())
                    };
                    v_new += dir * ((fp.separation_m - r) * 1.5);
                }
            }
        }
        let v_new = clamp_norm(v_new, v_max);

        // 6. Execution: a setpoint that stays out of buildings.
        let cmd = safe_setpoint(&self.city, &self.limits, p, v, v_new);
        command.vel = [cmd.x, cmd.y];
        state.gamma = gamma;
        state.phi = phi;
        match cbba_claims {
            Some(claims) => {
                let n = claims.len().min(MAX_CLAIMS);
                state.claims[..n].copy_from_slice(&claims[..n]);
                state.n_claims = n as u32;
            }
            None if self.algorithm == Algorithm::Coordfield => self.publish_claims(&mut state, obs.tick),
            None => {}
        }
        self.scratch = Scratch { attractors, logs };
        self.last = Some(state);
        Decision { state, command }
    }

    /// Fold the claims heard from neighbours into the table; forget stale ones.
    fn merge_claims(&mut self, tick: u64, neighbours: &[AgentState]) {
        self.claims.retain(|_, c| c.tick + CLAIM_MAX_AGE >= tick && c.holder != self.id);
        for k in neighbours {
            let n = (k.n_claims as usize).min(MAX_CLAIMS);
            for c in &k.claims[..n] {
                if c.holder == self.id || c.task == NONE_ID || c.tick + CLAIM_MAX_AGE < tick || !c.dist.is_finite() {
                    continue;
                }
                match self.claims.get(&c.task) {
                    None => {
                        self.claims.insert(c.task, *c);
                    }
                    Some(old) => {
                        let replace = if old.holder == c.holder { c.tick > old.tick } else { claim_beats(c, old) };
                        if replace {
                            self.claims.insert(c.task, *c);
                        }
                    }
                }
            }
        }
    }

    /// Own claim first, then the freshest relayed ones.
    fn publish_claims(&self, state: &mut AgentState, tick: u64) {
        let mut n = 0;
        if state.target_task != NONE_ID {
            let serving = u8::from(state.flags & state_flags::SERVING != 0);
            if self.target_is_point {
                state.claims[0] = Claim {
                    task: state.target_task,
                    holder: self.id,
                    tick,
                    dist: state.target_dist,
                    serving,
                    _pad: [0; 7],
                };
                n = 1;
            }
        }
        let mut rest: Vec<&Claim> = self.claims.values().filter(|c| c.task != state.target_task).collect();
        rest.sort_by(|a, b| b.tick.cmp(&a.tick).then(a.task.cmp(&b.task)));
        for c in rest.into_iter().take(MAX_CLAIMS - n) {
            state.claims[n] = *c;
            n += 1;
        }
        state.n_claims = n as u32;
    }
}

#[cfg(test)]
mod tests {
    use super::top_four;

    #[test]
    fn top_four_is_the_head_of_a_full_sort() {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        for len in 0..40 {
            let logs: Vec<f64> = (0..len)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    match state % 7 {
                        0 => f64::NEG_INFINITY,
                        1 => -3.0, // ties
                        _ => -((state % 1000) as f64) / 100.0,
                    }
                })
                .collect();
            let mut order: Vec<usize> = (0..logs.len()).filter(|&i| logs[i].is_finite()).collect();
            order.sort_by(|&a, &b| logs[b].total_cmp(&logs[a]).then(a.cmp(&b)));
            order.truncate(4);
            let (sut, n) = top_four(&logs);
            assert_eq!(&sut[..n], &order[..], "logs {logs:?}");
        }
    }
}
