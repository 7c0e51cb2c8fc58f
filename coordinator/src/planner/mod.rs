//! The centralized baselines' planning agent: from the world's tick (the task broadcast, UAV
//! poses and charges) and the ground station's view of the tasks' service ([`StationMsg`]) it
//! builds one assignment problem and hands it to an [`Allocator`]. A centralized system may
//! see what its ground station integrates from telemetry (DESIGN.md §2); its assignments still
//! obey the radio (the agents apply them only within the station's range, after its latency).
//!
//! **The plan items** are the same for every allocator, centralized or not (CBBA bids on the
//! same items): a point task (inspection, tracking) is one item; a patrol area is one item per
//! [`sector`] (a 2 × 2 block of its sweep cells) that still has open (unswept, as the station
//! knows) cells. Every item takes one UAV, so a patrol area takes as many UAVs as it has open
//! sectors. An area's broadcast urgency `w` is shared equally by its open sectors (`w / k`
//! each, `k` of them), so the area's total value stays `w` however far it has been swept.
//!
//! **The shared cost** (`docs/guide/allocators.md`): UAV `u` on item `j` costs
//! `w_j (S_uj − H)` with the seconds `S_uj = F_uj / c_u + R_j − keep·[j = current(u)]`:
//! `F` the flight time (geodesic distance to a point task's anchor, or to the nearest open
//! cell of a sector, at the UAV's top speed; for a sector plus the flight between its open
//! cells), `R` the remaining service (an inspection's or a track's seconds left, by the
//! telemetry's believed progress; 0 for a sector, swept on sight), `c` the UAV's capability now (its
//! type's, scaled by its charge), `keep` = `[planner] keep_s` for the UAV's current item
//! (hysteresis), `H` = `horizon_s` (an item left unserved costs `w H`). `w` is the broadcast
//! urgency, which service does not consume: a task in progress is never devalued. Infinite
//! ([`INFEASIBLE`]) when the UAV's type cannot serve the item or cannot reach it.
//!
//! **Architecture invariant:** planning is pure (problem in, assignment out, seeded
//! randomness only); the shell that runs it in its own thread lives in `episode.rs`.

pub mod aco;
pub mod greedy;
pub mod gwo;
pub mod hungarian;
pub mod telemetry;
pub mod woa;

use std::collections::HashMap;
use std::sync::Arc;

use citymap::city::City;
use citymap::geom::{Vec2, v2};
use citymap::grid::DistanceField;
use citymap::scenario::{Algorithm, PlannerParams, Scenario};
use ipc_types::{NONE_ID, PATROL_CELLS, PATROL_GRID, TaskWire, TickMsg, sector, task_kind};

use self::telemetry::Telemetry;

/// Cost of an impossible pairing.
pub const INFEASIBLE: f64 = 1e12;

/// A UAV's distance field is computed again once it has moved this far (m).
const FIELD_STALE_M: f64 = 20.0;

/// One UAV as the planner sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanUav {
    pub id: u32,
    pub pos: Vec2,
    pub speed: f64,
    pub capability: [f64; 3],
    pub alive: bool,
}

/// One plan item as the planner sees it: a point task, or one sector of a patrol area.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanTask {
    /// The task's id.
    pub id: u32,
    /// The patrol sector ([`sector::NONE`] for a point task).
    pub sector: u8,
    pub kind: u8,
    /// The item's share of the broadcast urgency (a patrol area's `w / k` per open sector).
    pub urgency: f64,
    /// How many UAVs it may take (1 for every item the planner builds).
    pub capacity: usize,
    /// Service still needed (s): an inspection's dwell or a track's time left; 0 for a sector.
    pub service_s: f64,
    /// A sector: metres of flight between its open cells after reaching the first.
    pub sweep_m: f64,
}

impl PlanTask {
    /// A point task's item (tests and tools): one UAV, no service left.
    pub fn point(id: u32, kind: u8, urgency: f64) -> Self {
        Self { id, sector: sector::NONE, kind, urgency, capacity: 1, service_s: 0.0, sweep_m: 0.0 }
    }

    /// The (task, sector) pair that names this item from one plan to the next.
    pub fn key(&self) -> (u32, u8) {
        (self.id, self.sector)
    }
}

/// An assignment problem: UAVs × plan items with travel times.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    pub uavs: Vec<PlanUav>,
    pub tasks: Vec<PlanTask>,
    /// `travel_s[u][t]`: seconds for UAV `u` to reach item `t` through free space.
    pub travel_s: Vec<Vec<f64>>,
    pub horizon_s: f64,
    /// Hysteresis: seconds taken off the cost of each UAV's current item.
    pub keep_s: f64,
    /// Each UAV's item in the previous plan, if that item is still in the problem (the
    /// keep-bonus goes to it; the metaheuristics start from it). Empty: no previous plan.
    pub current: Vec<Option<usize>>,
}

impl Problem {
    /// The seconds term `S_ut` of the shared cost ([`INFEASIBLE`] when UAV `u` cannot serve
    /// item `t`): flight (travel, and a sector's sweep) over capability, plus the remaining
    /// service, less the keep-bonus.
    pub fn seconds(&self, u: usize, t: usize) -> f64 {
        let uav = &self.uavs[u];
        let task = &self.tasks[t];
        let cap = uav.capability.get(task.kind as usize).copied().unwrap_or(0.0);
        let travel = self.travel_s[u][t];
        if !uav.alive || cap <= 0.0 || !travel.is_finite() {
            return INFEASIBLE;
        }
        let keep = if self.current.get(u).copied().flatten() == Some(t) { self.keep_s } else { 0.0 };
        (travel + task.sweep_m / uav.speed.max(0.1)) / cap + task.service_s - keep
    }

    /// Cost of UAV `u` serving item `t`: `w_t (S_ut − H)` ([`INFEASIBLE`] when it cannot).
    pub fn cost(&self, u: usize, t: usize) -> f64 {
        let s = self.seconds(u, t);
        if s >= INFEASIBLE {
            return INFEASIBLE;
        }
        self.tasks[t].urgency * (s - self.horizon_s)
    }

    /// Total cost of an assignment (`plan[u]` = task index or `None`); capacity overflow
    /// and infeasible pairs are penalised, so every allocator is judged alike.
    pub fn objective(&self, plan: &[Option<usize>]) -> f64 {
        let mut load = vec![0usize; self.tasks.len()];
        let mut total = 0.0;
        for (u, t) in plan.iter().enumerate() {
            if let Some(t) = *t {
                if t >= self.tasks.len() {
                    total += INFEASIBLE;
                    continue;
                }
                load[t] += 1;
                total += self.cost(u, t);
            }
        }
        for (t, l) in load.iter().enumerate() {
            if *l > self.tasks[t].capacity {
                total += INFEASIBLE * (*l - self.tasks[t].capacity) as f64;
            }
        }
        total
    }

    /// Make a plan feasible: drop infeasible pairs and capacity overflow (keeping the
    /// cheapest UAVs on each task).
    pub fn repair(&self, plan: &mut [Option<usize>]) {
        for (u, t) in plan.iter_mut().enumerate() {
            if let Some(ti) = *t
                && (ti >= self.tasks.len() || self.cost(u, ti) >= INFEASIBLE)
            {
                *t = None;
            }
        }
        for t in 0..self.tasks.len() {
            let mut on: Vec<usize> = (0..plan.len()).filter(|&u| plan[u] == Some(t)).collect();
            if on.len() > self.tasks[t].capacity {
                on.sort_by(|&a, &b| self.cost(a, t).total_cmp(&self.cost(b, t)).then(a.cmp(&b)));
                for &u in &on[self.tasks[t].capacity..] {
                    plan[u] = None;
                }
            }
        }
    }

    /// The previous plan ([`Problem::current`]) repaired to feasibility: the warm start of
    /// the metaheuristics.
    pub fn warm_start(&self) -> Vec<Option<usize>> {
        let mut plan = self.current.clone();
        plan.resize(self.uavs.len(), None);
        self.repair(&mut plan);
        plan
    }
}

/// A way to solve a [`Problem`].
pub trait Allocator: Send {
    /// The algorithm's name.
    fn name(&self) -> &'static str;
    /// A plan: for each UAV, the index of its task in `problem.tasks`, or `None`.
    fn assign(&mut self, problem: &Problem) -> Vec<Option<usize>>;
}

/// The allocator of a centralized algorithm with the search parameters of `params` (`None`
/// for decentralized ones). The metaheuristics use fixed seeds (`aco::DEFAULT_SEED`, ...);
/// each run mixes the seed with a fingerprint of its problem, so a plan depends only on the
/// problem.
pub fn allocator_for(algorithm: Algorithm, params: &PlannerParams) -> Option<Box<dyn Allocator>> {
    match algorithm {
        Algorithm::Hungarian => Some(Box::new(hungarian::Hungarian)),
        Algorithm::Astar => Some(Box::new(greedy::NearestFirst)),
        Algorithm::Aco => Some(Box::new(aco::Aco::with_params(aco::DEFAULT_SEED, params))),
        Algorithm::Gwo => Some(Box::new(gwo::Gwo::with_params(gwo::DEFAULT_SEED, params))),
        Algorithm::Woa => Some(Box::new(woa::Woa::with_params(woa::DEFAULT_SEED, params))),
        _ => None,
    }
}

/// The planning agent: re-plans when the set of plan items changes or every `replan_s`.
pub struct Planner {
    allocator: Box<dyn Allocator>,
    params: PlannerParams,
    city: Arc<City>,
    speeds: Vec<f64>,
    capabilities: Vec<[f64; 3]>,
    /// Geodesic distances from each UAV, and where it was when they were computed.
    fields: Vec<Option<(Vec2, DistanceField)>>,
    /// The free point of each sweep cell, by patrol task (found once per task).
    cell_points: HashMap<u32, [Option<Vec2>; PATROL_CELLS]>,
    last_items: Vec<(u32, u8)>,
    last_plan_t: f64,
    /// Each UAV's (task, sector) in the last plan.
    current: Vec<(u32, u8)>,
}

impl std::fmt::Debug for Planner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Planner").field("allocator", &self.allocator.name()).field("current", &self.current).finish()
    }
}

/// What the planner decided at one tick.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanOutcome {
    /// Task id per UAV (`NONE_ID` for none).
    pub task_of: Vec<u32>,
    /// Sector per UAV of its patrol task ([`sector::NONE`]: the whole task, or none).
    pub sector_of: Vec<u8>,
    /// Whether it re-planned at this tick (else it confirmed the last plan).
    pub replanned: bool,
}

impl Planner {
    /// The planner of `scenario` with `allocator`.
    pub fn new(scenario: &Scenario, city: Arc<City>, allocator: Box<dyn Allocator>) -> Self {
        let types = scenario.uav_types();
        Self {
            allocator,
            params: scenario.planner,
            city,
            speeds: types.iter().map(|f| f.max_speed).collect(),
            capabilities: types.iter().map(|f| f.capability.as_array()).collect(),
            fields: vec![None; types.len()],
            cell_points: HashMap::new(),
            last_items: Vec::new(),
            last_plan_t: f64::NEG_INFINITY,
            current: vec![(NONE_ID, sector::NONE); types.len()],
        }
    }

    /// The UAVs as the telemetry knows them at tick `msg`: each as its last heard state says
    /// (position, capability from its charge and returning flag); one not heard within the
    /// horizon is not alive to the planner.
    fn uavs(&self, msg: &TickMsg, telemetry: &Telemetry) -> Vec<PlanUav> {
        let n = (msg.n_uavs as usize).min(self.speeds.len());
        (0..n)
            .map(|i| {
                let heard = telemetry.fresh(i, msg.tick);
                PlanUav {
                    id: i as u32,
                    pos: heard.map_or(Vec2::zeros(), |h| h.pos),
                    speed: self.speeds[i],
                    capability: heard.map_or([0.0; 3], |h| {
                        citymap::charging::capability_now(self.capabilities[i], h.charge, h.returning)
                    }),
                    alive: heard.is_some(),
                }
            })
            .collect()
    }

    /// The plan items of tick `msg` as the telemetry believes them (a task it believes
    /// complete is no item; one it heard nothing of counts as unserved), each with the points
    /// a UAV may reach it at: a point task's anchor, a sector's open cells.
    fn items(&mut self, msg: &TickMsg, telemetry: &Telemetry) -> Vec<(PlanTask, Vec<Vec2>)> {
        let tasks = msg.live_tasks();
        let beliefs = telemetry.beliefs();
        self.cell_points.retain(|id, _| tasks.iter().any(|t| t.id == *id));
        let mut out = Vec::new();
        for t in tasks.iter().filter(|t| !beliefs.is_done(t.id)) {
            let w = if t.urgency.is_finite() { t.urgency.max(1e-6) } else { 1e-6 };
            if t.kind == task_kind::PATROL {
                let open: Vec<(u8, u64)> = sector::split(t.cells & !beliefs.get(t.id).swept).collect();
                let share = w / open.len().max(1) as f64;
                for (s, cells) in open {
                    let points: Vec<Vec2> =
                        (0..PATROL_CELLS).filter(|c| cells & (1u64 << c) != 0).map(|c| self.cell_point(t, c)).collect();
                    let sweep_m = (cells.count_ones() as f64 - 1.0) * t.cell_size.max(0.0);
                    let item = PlanTask { sector: s, urgency: share, sweep_m, ..PlanTask::point(t.id, t.kind, 0.0) };
                    out.push((item, points));
                }
            } else {
                let left = if t.service_s.is_finite() { t.service_s.max(0.0) } else { 0.0 };
                let progress = beliefs.progress(t);
                let item = PlanTask { service_s: left * (1.0 - progress), ..PlanTask::point(t.id, t.kind, w) };
                out.push((item, vec![v2(t.pos[0], t.pos[1])]));
            }
        }
        out
    }

    /// The free point of sweep cell `cell` of patrol task `task` (cached per task).
    fn cell_point(&mut self, task: &TaskWire, cell: usize) -> Vec2 {
        let points = self.cell_points.entry(task.id).or_insert([None; PATROL_CELLS]);
        if let Some(q) = points[cell] {
            return q;
        }
        let (ix, iy) = (cell % PATROL_GRID, cell / PATROL_GRID);
        let c = v2(task.grid_origin[0], task.grid_origin[1])
            + v2((ix as f64 + 0.5) * task.cell_size, (iy as f64 + 0.5) * task.cell_size);
        let q = self.city.grid.nearest_free(c).unwrap_or_else(|| self.city.nearest_free(c));
        points[cell] = Some(q);
        q
    }

    /// The geodesic distance field from UAV `u` at `pos`, computed again once it has moved
    /// [`FIELD_STALE_M`].
    fn field_of(&mut self, u: usize, pos: Vec2) -> &DistanceField {
        if self.fields[u].as_ref().is_some_and(|(at, _)| (at - pos).norm() > FIELD_STALE_M) {
            self.fields[u] = None;
        }
        let grid = &self.city.grid;
        &self.fields[u].get_or_insert_with(|| (pos, DistanceField::compute(grid, pos))).1
    }

    /// The assignment problem of one tick, from the broadcast and the ground station's
    /// telemetry.
    pub fn problem(&mut self, msg: &TickMsg, telemetry: &Telemetry) -> Problem {
        let items = self.items(msg, telemetry);
        self.problem_of(msg, telemetry, items)
    }

    fn problem_of(&mut self, msg: &TickMsg, telemetry: &Telemetry, items: Vec<(PlanTask, Vec<Vec2>)>) -> Problem {
        let uavs = self.uavs(msg, telemetry);
        let mut travel_s = vec![vec![f64::INFINITY; items.len()]; uavs.len()];
        let city = Arc::clone(&self.city);
        for (u, uav) in uavs.iter().enumerate() {
            if !uav.alive {
                continue;
            }
            let field = self.field_of(u, uav.pos);
            for (t, (_, points)) in items.iter().enumerate() {
                let d = points.iter().map(|q| field.distance(&city.grid, *q)).fold(f64::INFINITY, f64::min);
                travel_s[u][t] = d / uav.speed.max(0.1);
            }
        }
        let tasks: Vec<PlanTask> = items.into_iter().map(|(t, _)| t).collect();
        let current = (0..uavs.len())
            .map(|u| self.current.get(u).and_then(|key| tasks.iter().position(|t| t.key() == *key)))
            .collect();
        Problem { uavs, tasks, travel_s, horizon_s: self.params.horizon_s, keep_s: self.params.keep_s, current }
    }

    /// Plan for tick `msg` if due (the set of plan items changed or `replan_s` elapsed), from
    /// the ground station's `telemetry`.
    pub fn on_tick(&mut self, msg: &TickMsg, telemetry: &Telemetry) -> PlanOutcome {
        let items = self.items(msg, telemetry);
        let keys: Vec<(u32, u8)> = items.iter().map(|(t, _)| t.key()).collect();
        let due = keys != self.last_items || msg.sim_time >= self.last_plan_t + self.params.replan_s - 1e-9;
        if due {
            let problem = self.problem_of(msg, telemetry, items);
            let mut plan = self.allocator.assign(&problem);
            plan.resize(problem.uavs.len(), None);
            problem.repair(&mut plan);
            self.current = plan.iter().map(|t| t.map_or((NONE_ID, sector::NONE), |t| problem.tasks[t].key())).collect();
            self.current.resize(self.speeds.len(), (NONE_ID, sector::NONE));
            self.last_items = keys;
            self.last_plan_t = msg.sim_time;
        }
        PlanOutcome {
            task_of: self.current.iter().map(|(t, _)| *t).collect(),
            sector_of: self.current.iter().map(|(_, s)| *s).collect(),
            replanned: due,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A random problem of `n` UAVs and `m` unit-capacity tasks (seeded).
    pub fn random_problem(seed: u64, n: usize, m: usize) -> Problem {
        let mut rng = citymap::rng::Rng::new(seed);
        let uavs = (0..n)
            .map(|i| PlanUav { id: i as u32, pos: v2(0.0, 0.0), speed: 10.0, capability: [1.0, 1.0, 1.0], alive: true })
            .collect();
        let tasks = (0..m).map(|j| PlanTask::point(j as u32, 2, rng.range(0.25, 1.0))).collect();
        let travel_s = (0..n).map(|_| (0..m).map(|_| rng.range(1.0, 100.0)).collect()).collect();
        Problem { uavs, tasks, travel_s, horizon_s: 300.0, keep_s: 0.0, current: Vec::new() }
    }

    /// Every pair feasible, no task over its capacity, one entry per UAV.
    pub fn assert_feasible(problem: &Problem, plan: &[Option<usize>]) {
        assert_eq!(plan.len(), problem.uavs.len());
        let mut load = vec![0usize; problem.tasks.len()];
        for (u, t) in plan.iter().enumerate() {
            if let Some(t) = *t {
                assert!(problem.cost(u, t) < INFEASIBLE, "infeasible pair {u} → {t}");
                load[t] += 1;
            }
        }
        for (t, l) in load.iter().enumerate() {
            assert!(*l <= problem.tasks[t].capacity, "task {t} over capacity");
        }
    }

    /// A problem with an incapable UAV (2), a dead one (7), a shared task (1) and an
    /// unreachable pair (4 → 0); `sut`'s plan must be feasible and leave 2 and 7 idle.
    /// Returns the problem for further checks.
    pub fn assert_feasible_with_incapable_uavs_and_shared_tasks(sut: &mut dyn Allocator) -> Problem {
        let mut problem = random_problem(5, 10, 4);
        problem.uavs[2].capability = [0.0; 3];
        problem.uavs[7].alive = false;
        problem.tasks[1].capacity = 3;
        problem.travel_s[4][0] = f64::INFINITY;
        let plan = sut.assign(&problem);
        assert_feasible(&problem, &plan);
        assert_eq!(plan[2], None);
        assert_eq!(plan[7], None);
        problem
    }

    /// `make(42)` gives the same plan for the same problem, before and after another
    /// problem, and a fresh allocator from the same seed agrees.
    pub fn assert_same_seed_same_plan<A: Allocator>(make: impl Fn(u64) -> A) {
        let problem = random_problem(9, 15, 10);
        let mut sut = make(42);
        let first = sut.assign(&problem);
        let _ = sut.assign(&random_problem(10, 15, 10));
        assert_eq!(sut.assign(&problem), first);
        assert_eq!(make(42).assign(&problem), first);
    }

    /// A warm-started search (`make(true)`) never returns a plan costlier than the previous
    /// plan on the same problem, with or without the keep-bonus; and a cold one
    /// (`make(false)`) does somewhere, so it is the warm start that holds the line. The
    /// previous plan is the per-epoch optimum (Hungarian), which the greedy seed rarely is.
    pub fn assert_never_worse_than_the_previous_plan<S: Fn(&Problem) -> gwo::Search>(make: impl Fn(bool) -> S) {
        let mut cold_worse = 0;
        for seed in 0..6 {
            let mut problem = random_problem(seed, 20, 40);
            problem.current = hungarian::Hungarian.assign(&problem);
            for keep in [0.0, 15.0] {
                problem.keep_s = keep;
                let previous = problem.objective(&problem.warm_start());
                let warm = make(true)(&problem);
                assert_feasible(&problem, &warm.plan);
                assert_eq!(warm.best, problem.objective(&warm.plan));
                assert!(warm.best <= previous + 1e-9, "seed {seed}, keep {keep}: {} > {previous}", warm.best);
                if make(false)(&problem).best > previous + 1e-9 {
                    cold_worse += 1;
                }
            }
        }
        assert!(cold_worse >= 1, "the cold search matched the previous plan everywhere: the check shows nothing");
    }

    /// Empty fleets and empty task sets give plans of the fleet's length.
    pub fn assert_empty_problems_give_plans_of_the_right_length(sut: &mut dyn Allocator) {
        assert_eq!(sut.assign(&random_problem(1, 0, 5)), Vec::<Option<usize>>::new());
        assert_eq!(sut.assign(&random_problem(1, 4, 0)), vec![None; 4]);
        assert_eq!(sut.assign(&random_problem(1, 0, 0)), Vec::<Option<usize>>::new());
    }

    /// A state UAV `id` sent from `pos` at tick `tick`, with a full battery.
    pub(crate) fn heard_state(id: u32, tick: u64, pos: Vec2) -> ipc_types::AgentState {
        ipc_types::AgentState {
            tick,
            flags: ipc_types::state_flags::ACTIVE,
            pos: [pos.x, pos.y],
            charge: 1.0,
            ..ipc_types::AgentState::unwritten(id)
        }
    }

    /// The built-in scenario's city, a tick at `t` with `tasks` live, and telemetry that heard
    /// UAV `i` at `at[i]` at that tick, with the sweeps and services `extra` gives it (the
    /// UAVs not listed were never heard). An area is complete only once every cell is swept,
    /// so that a test may leave just a few open.
    fn world_at_with(
        t: f64,
        tasks: &[TaskWire],
        at: &[Vec2],
        extra: impl Fn(&mut ipc_types::AgentState),
    ) -> (Scenario, Arc<City>, Box<TickMsg>, Telemetry) {
        let mut sc = Scenario::builtin();
        sc.tasks.patrol_coverage = 1.0;
        let city = Arc::new(City::generate(&sc.city, sc.seed));
        let mut msg = Box::new(TickMsg::EMPTY);
        msg.sim_time = t;
        msg.tick = (t / sc.tick_s).round() as u64;
        msg.n_uavs = sc.n_uavs() as u32;
        msg.n_tasks = tasks.len() as u32;
        msg.tasks[..tasks.len()].copy_from_slice(tasks);
        let mut telemetry = Telemetry::new(&sc);
        let states: Vec<ipc_types::AgentState> = at
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let mut s = heard_state(i as u32, msg.tick, city.nearest_free(*p));
                extra(&mut s);
                s
            })
            .collect();
        telemetry.hear(msg.live_tasks(), &states);
        (sc, city, msg, telemetry)
    }

    fn world_at(t: f64, tasks: &[TaskWire], at: &[Vec2]) -> (Scenario, Arc<City>, Box<TickMsg>, Telemetry) {
        world_at_with(t, tasks, at, |_| {})
    }

    /// A patrol area over the north-west quadrant, urgency `w`.
    fn patrol_area(id: u32, w: f64) -> TaskWire {
        let g = world::task::PatrolGrid::new(v2(250.0, 750.0), 250.0);
        TaskWire {
            id,
            kind: task_kind::PATROL,
            pos: [250.0, 750.0],
            radius: 250.0,
            urgency: w,
            grid_origin: [g.origin.x, g.origin.y],
            cell_size: g.cell,
            cells: g.cells,
            ..TaskWire::EMPTY
        }
    }

    /// Ten patrol UAVs around the north-west quadrant (the ten tracking UAVs are lost).
    fn patrol_uavs_near_the_north_west() -> Vec<Vec2> {
        (0..10).map(|i| v2(100.0 + 35.0 * i as f64, 600.0 + 25.0 * (i % 4) as f64)).collect()
    }

    #[test]
    fn a_patrol_area_with_many_open_cells_takes_more_than_three_free_uavs_one_per_sector() {
        let area = patrol_area(7, 0.5);
        let (sc, city, msg, heard) = world_at(10.0, &[area], &patrol_uavs_near_the_north_west());
        for algorithm in [Algorithm::Hungarian, Algorithm::Astar, Algorithm::Aco, Algorithm::Gwo, Algorithm::Woa] {
            let alloc = allocator_for(algorithm, &sc.planner).expect("centralized");
            let mut sut = Planner::new(&sc, Arc::clone(&city), alloc);
            let out = sut.on_tick(&msg, &heard);
            let on: Vec<u8> = (0..10).filter(|&u| out.task_of[u] == 7).map(|u| out.sector_of[u]).collect();
            assert!(on.len() > 3, "{}: {} UAVs on the area", algorithm.name(), on.len());
            let mut distinct = on.clone();
            distinct.sort_unstable();
            distinct.dedup();
            assert_eq!(distinct.len(), on.len(), "{}: one UAV per sector, got {on:?}", algorithm.name());
            assert!(on.iter().all(|s| sector::cells(*s) & area.cells != 0));
        }
    }

    #[test]
    fn the_swept_cells_the_telemetry_reports_close_sectors_and_the_open_ones_share_the_areas_urgency() {
        let area = patrol_area(7, 0.6);
        // Everything swept but one cell of sector 5 and the cells of sector 10 (below the
        // coverage that completes the area).
        let first5 = 1u64 << (sector::cells(5) & area.cells).trailing_zeros();
        let open = first5 | (sector::cells(10) & area.cells);
        assert_eq!(open.count_ones(), 5);
        let (sc, city, msg, heard) = world_at_with(10.0, &[area], &patrol_uavs_near_the_north_west(), |s| {
            s.sweeps[0] = ipc_types::SweepBelief { task: 7, _pad: 0, swept: area.cells & !open };
            s.n_sweeps = 1;
        });
        let mut sut = Planner::new(&sc, city, allocator_for(Algorithm::Hungarian, &sc.planner).expect("hungarian"));
        let problem = sut.problem(&msg, &heard);
        let keys: Vec<(u32, u8)> = problem.tasks.iter().map(PlanTask::key).collect();
        assert_eq!(keys, vec![(7, 5), (7, 10)]);
        for item in &problem.tasks {
            assert!((item.urgency - 0.3).abs() < 1e-12, "the broadcast 0.6 over two sectors: {}", item.urgency);
        }
        assert_eq!(problem.tasks[0].sweep_m, 0.0, "one open cell: no flight inside the sector");
        assert!((problem.tasks[1].sweep_m - 3.0 * area.cell_size).abs() < 1e-9);
        // The travel goes to the nearest open cell, not to the area's centre.
        let u = 0;
        let field = DistanceField::compute(&sut.city.grid, problem.uavs[u].pos);
        let cell = first5.trailing_zeros() as usize;
        let q = sut.cell_point(&area, cell);
        let expect = field.distance(&sut.city.grid, q) / problem.uavs[u].speed;
        assert!((problem.travel_s[u][0] - expect).abs() < 1e-9, "{} vs {expect}", problem.travel_s[u][0]);
    }

    #[test]
    fn a_task_in_progress_keeps_its_broadcast_urgency_and_only_its_remaining_service_counts() {
        let inspect = TaskWire {
            id: 3,
            kind: task_kind::INSPECTION,
            pos: [500.0, 500.0],
            radius: 30.0,
            urgency: 0.8,
            service_s: 40.0,
            ..TaskWire::EMPTY
        };
        // The telemetry says 30 of its 40 s are done.
        let (sc, city, msg, heard) = world_at_with(10.0, &[inspect], &patrol_uavs_near_the_north_west(), |s| {
            s.service[0] = ipc_types::ServiceBelief { task: 3, done_s: 30.0, ..ipc_types::ServiceBelief::EMPTY };
            s.n_service = 1;
        });
        let mut sut =
            Planner::new(&sc, Arc::clone(&city), allocator_for(Algorithm::Hungarian, &sc.planner).expect("hungarian"));
        let problem = sut.problem(&msg, &heard);
        assert_eq!(problem.tasks.len(), 1);
        assert_eq!(problem.tasks[0].urgency, 0.8);
        assert!((problem.tasks[0].service_s - 10.0).abs() < 1e-9);
        let (_, _, _, unserved) = world_at(10.0, &[inspect], &patrol_uavs_near_the_north_west());
        let fresh = sut.problem(&msg, &unserved);
        assert!(problem.cost(0, 0) < fresh.cost(0, 0), "a task 75 % done is cheaper to finish");
    }

    #[test]
    fn the_previous_plan_is_each_uavs_current_item_in_the_next_problem() {
        let area = patrol_area(7, 0.5);
        let (sc, city, mut msg, heard) = world_at(10.0, &[area], &patrol_uavs_near_the_north_west());
        let mut sut = Planner::new(&sc, city, allocator_for(Algorithm::Hungarian, &sc.planner).expect("hungarian"));
        let first = sut.on_tick(&msg, &heard);
        assert!(first.replanned);
        msg.sim_time += 1.0;
        msg.tick += 10;
        assert!(!sut.on_tick(&msg, &heard).replanned, "same items, before replan_s");
        let problem = sut.problem(&msg, &heard);
        assert_eq!(problem.keep_s, 15.0);
        for u in 0..10 {
            let key = problem.current[u].map(|t| problem.tasks[t].key());
            assert_eq!(key, Some((first.task_of[u], first.sector_of[u])), "UAV {u}");
        }
        assert!(problem.current[10..].iter().all(Option::is_none));
    }

    #[test]
    fn the_planner_assigns_only_uavs_its_telemetry_heard_within_the_horizon() {
        let area = patrol_area(7, 0.5);
        let (sc, city, mut msg, heard) = world_at(10.0, &[area], &patrol_uavs_near_the_north_west());
        let mut sut = Planner::new(&sc, city, allocator_for(Algorithm::Hungarian, &sc.planner).expect("hungarian"));
        let out = sut.on_tick(&msg, &heard);
        assert!(out.task_of[..10].iter().any(|t| *t == 7), "the heard UAVs take the area");
        assert!(out.task_of[10..].iter().all(|t| *t == NONE_ID), "UAVs never heard get nothing");
        // Silence for longer than the horizon: nobody is assignable.
        msg.tick += (sc.planner.telemetry_horizon_s / sc.tick_s) as u64 + 1;
        msg.sim_time += sc.planner.telemetry_horizon_s + 1.0;
        let out = sut.on_tick(&msg, &heard);
        assert!(out.task_of.iter().all(|t| *t == NONE_ID), "{:?}", out.task_of);
    }

    #[test]
    fn a_task_the_telemetry_believes_complete_is_no_plan_item() {
        let inspect = TaskWire { id: 3, kind: task_kind::INSPECTION, urgency: 0.8, service_s: 40.0, ..TaskWire::EMPTY };
        let (sc, city, msg, heard) = world_at_with(10.0, &[inspect], &patrol_uavs_near_the_north_west(), |s| {
            s.reports[0] = 3;
            s.n_reports = 1;
        });
        let mut sut = Planner::new(&sc, city, allocator_for(Algorithm::Hungarian, &sc.planner).expect("hungarian"));
        assert!(sut.problem(&msg, &heard).tasks.is_empty());
    }

    #[test]
    fn an_incapable_uav_cannot_take_a_task() {
        let mut sut = random_problem(1, 2, 2);
        sut.uavs[0].capability = [0.0; 3];
        assert_eq!(sut.cost(0, 1), INFEASIBLE);
        let mut plan = vec![Some(1), Some(1)];
        sut.repair(&mut plan);
        assert_eq!(plan, vec![None, Some(1)]);
    }

    #[test]
    fn repair_keeps_the_cheapest_uav_on_an_overfull_task() {
        let sut = random_problem(2, 3, 1);
        let mut plan = vec![Some(0), Some(0), Some(0)];
        sut.repair(&mut plan);
        let kept: Vec<usize> = (0..3).filter(|&u| plan[u] == Some(0)).collect();
        assert_eq!(kept.len(), 1);
        let best = (0..3).min_by(|&a, &b| sut.cost(a, 0).total_cmp(&sut.cost(b, 0))).unwrap_or(0);
        assert_eq!(kept[0], best);
    }
}
