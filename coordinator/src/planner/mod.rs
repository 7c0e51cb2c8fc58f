//! The centralized baselines' planning agent: from the world's tick (the task broadcast, UAV
//! poses and charges) and the ground station's view of the tasks' service ([`StationMsg`]) it
//! builds one assignment problem and hands it to an [`Allocator`]. A centralized system may
//! see what its ground station integrates from telemetry (DESIGN.md §2); its assignments still
//! obey the radio (the agents apply them only within the station's range, after its latency).
//!
//! The problem is the same for every centralized allocator: UAV `u` serving task `t` costs
//! `w_t (T_ut − H)` (priority-weighted waiting: the task waits the travel time `T_ut`, a task
//! left unserved costs `w_t H`), infinite when the UAV's type cannot serve the task. Travel
//! times come from geodesic distances (one Dijkstra field per task on the building grid),
//! the same distances the agents then fly. A patrol area may take several UAVs (its
//! capacity); every other task takes one.
//!
//! **Architecture invariant:** planning is pure (problem in, assignment out, seeded
//! randomness only); the shell that runs it in its own thread lives in `episode.rs`.

pub mod aco;
pub mod greedy;
pub mod gwo;
pub mod hungarian;
pub mod woa;

use std::collections::HashMap;
use std::sync::Arc;

use citymap::city::City;
use citymap::geom::{Vec2, v2};
use citymap::grid::DistanceField;
use citymap::scenario::{Algorithm, PlannerParams, Scenario};
use ipc_types::{NONE_ID, StationMsg, TaskService, TaskWire, TickMsg, pose_flags, task_kind, uav_status};

/// Cost of an impossible pairing.
pub const INFEASIBLE: f64 = 1e12;

/// One UAV as the planner sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanUav {
    pub id: u32,
    pub pos: Vec2,
    pub speed: f64,
    pub capability: [f64; 3],
    pub alive: bool,
}

/// One live task as the planner sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanTask {
    pub id: u32,
    pub kind: u8,
    pub urgency: f64,
    /// How many UAVs it may take.
    pub capacity: usize,
}

/// An assignment problem: UAVs × tasks with travel times.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    pub uavs: Vec<PlanUav>,
    pub tasks: Vec<PlanTask>,
    /// `travel_s[u][t]`: seconds for UAV `u` to reach task `t` through free space.
    pub travel_s: Vec<Vec<f64>>,
    pub horizon_s: f64,
}

impl Problem {
    /// Cost of UAV `u` serving task `t` ([`INFEASIBLE`] when it cannot).
    pub fn cost(&self, u: usize, t: usize) -> f64 {
        let uav = &self.uavs[u];
        let task = &self.tasks[t];
        let cap = uav.capability.get(task.kind as usize).copied().unwrap_or(0.0);
        let travel = self.travel_s[u][t];
        if !uav.alive || cap <= 0.0 || !travel.is_finite() {
            return INFEASIBLE;
        }
        task.urgency * (travel / cap - self.horizon_s)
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
}

/// A way to solve a [`Problem`].
pub trait Allocator: Send {
    /// The algorithm's name.
    fn name(&self) -> &'static str;
    /// A plan: for each UAV, the index of its task in `problem.tasks`, or `None`.
    fn assign(&mut self, problem: &Problem) -> Vec<Option<usize>>;
}

/// The allocator of a centralized algorithm (`None` for decentralized ones and for
/// algorithms not built yet). The metaheuristics use fixed seeds (`aco::DEFAULT_SEED`,
/// ...); each run mixes the seed with a fingerprint of its problem, so a plan depends only
/// on the problem.
pub fn allocator_for(algorithm: Algorithm) -> Option<Box<dyn Allocator>> {
    match algorithm {
        Algorithm::Hungarian => Some(Box::new(hungarian::Hungarian)),
        Algorithm::Astar => Some(Box::new(greedy::NearestFirst)),
        Algorithm::Aco => Some(Box::new(aco::Aco::new(aco::DEFAULT_SEED))),
        Algorithm::Gwo => Some(Box::new(gwo::Gwo::new(gwo::DEFAULT_SEED))),
        Algorithm::Woa => Some(Box::new(woa::Woa::new(woa::DEFAULT_SEED))),
        _ => None,
    }
}

/// The planning agent: re-plans when the live task set changes or every `replan_s`.
pub struct Planner {
    allocator: Box<dyn Allocator>,
    params: PlannerParams,
    city: Arc<City>,
    speeds: Vec<f64>,
    capabilities: Vec<[f64; 3]>,
    fields: HashMap<u32, (Vec2, DistanceField)>,
    last_tasks: Vec<u32>,
    last_plan_t: f64,
    current: Vec<u32>,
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
            fields: HashMap::new(),
            last_tasks: Vec::new(),
            last_plan_t: f64::NEG_INFINITY,
            current: vec![NONE_ID; types.len()],
        }
    }

    fn field(&mut self, task: &TaskWire) -> &DistanceField {
        let anchor = v2(task.pos[0], task.pos[1]);
        let stale = self.fields.get(&task.id).is_none_or(|(a, _)| (a - anchor).norm() > 20.0);
        if stale {
            let f = DistanceField::compute(&self.city.grid, anchor);
            self.fields.insert(task.id, (anchor, f));
        }
        &self.fields[&task.id].1
    }

    /// The assignment problem of one tick, with the ground station's view `station` of the
    /// tasks' service (matched by task id; a task it does not list counts as unserved).
    pub fn problem(&mut self, msg: &TickMsg, station: &StationMsg) -> Problem {
        let n = (msg.n_uavs as usize).min(self.speeds.len());
        let tasks: Vec<TaskWire> = msg.tasks[..(msg.n_tasks as usize).min(ipc_types::MAX_TASKS)].to_vec();
        let known = &station.tasks[..(station.n_tasks as usize).min(ipc_types::MAX_TASKS)];
        let service_of = |t: &TaskWire| -> TaskService {
            known.iter().find(|s| s.id == t.id).copied().unwrap_or(TaskService {
                id: t.id,
                urgency: t.urgency,
                ..TaskService::EMPTY
            })
        };
        let live: Vec<u32> = tasks.iter().map(|t| t.id).collect();
        self.fields.retain(|id, _| live.contains(id));
        let uavs: Vec<PlanUav> = (0..n)
            .map(|i| {
                let p = msg.uavs[i];
                PlanUav {
                    id: p.id,
                    pos: v2(p.pos[0], p.pos[1]),
                    speed: self.speeds[i],
                    capability: citymap::charging::capability_now(
                        self.capabilities[i],
                        p.charge,
                        p.flags & pose_flags::RETURNING != 0,
                    ),
                    alive: p.status == uav_status::ALIVE && p.id as usize == i,
                }
            })
            .collect();
        let mut travel_s = vec![vec![f64::INFINITY; tasks.len()]; uavs.len()];
        let city = Arc::clone(&self.city);
        for (t, task) in tasks.iter().enumerate() {
            let field = self.field(task);
            for (u, uav) in uavs.iter().enumerate() {
                let d = field.distance(&city.grid, uav.pos);
                travel_s[u][t] = d / uav.speed.max(0.1);
            }
        }
        let params = self.params;
        let plan_tasks = tasks
            .iter()
            .map(|t| (t, service_of(t)))
            .map(|(t, seen)| PlanTask {
                id: t.id,
                kind: t.kind,
                urgency: seen.urgency.max(1e-6),
                capacity: if t.kind == task_kind::PATROL {
                    let open = (t.cells & !seen.swept).count_ones();
                    (open.div_ceil(params.patrol_cells_per_uav) as usize).clamp(1, params.patrol_max_uavs as usize)
                } else {
                    1
                },
            })
            .collect();
        Problem { uavs, tasks: plan_tasks, travel_s, horizon_s: params.horizon_s }
    }

    /// Plan for tick `msg` if due (task set changed or `replan_s` elapsed).
    pub fn on_tick(&mut self, msg: &TickMsg, station: &StationMsg) -> PlanOutcome {
        let live: Vec<u32> =
            msg.tasks[..(msg.n_tasks as usize).min(ipc_types::MAX_TASKS)].iter().map(|t| t.id).collect();
        let due = live != self.last_tasks || msg.sim_time >= self.last_plan_t + self.params.replan_s - 1e-9;
        if !due {
            return PlanOutcome { task_of: self.current.clone(), replanned: false };
        }
        let problem = self.problem(msg, station);
        let mut plan = self.allocator.assign(&problem);
        plan.resize(problem.uavs.len(), None);
        problem.repair(&mut plan);
        self.current = plan.iter().map(|t| t.map_or(NONE_ID, |t| problem.tasks[t].id)).collect();
        self.current.resize(self.speeds.len(), NONE_ID);
        self.last_tasks = live;
        self.last_plan_t = msg.sim_time;
        PlanOutcome { task_of: self.current.clone(), replanned: true }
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
        let tasks =
            (0..m).map(|j| PlanTask { id: j as u32, kind: 2, urgency: rng.range(0.25, 1.0), capacity: 1 }).collect();
        let travel_s = (0..n).map(|_| (0..m).map(|_| rng.range(1.0, 100.0)).collect()).collect();
        Problem { uavs, tasks, travel_s, horizon_s: 300.0 }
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

    /// Empty fleets and empty task sets give plans of the fleet's length.
    pub fn assert_empty_problems_give_plans_of_the_right_length(sut: &mut dyn Allocator) {
        assert_eq!(sut.assign(&random_problem(1, 0, 5)), Vec::<Option<usize>>::new());
        assert_eq!(sut.assign(&random_problem(1, 4, 0)), vec![None; 4]);
        assert_eq!(sut.assign(&random_problem(1, 0, 0)), Vec::<Option<usize>>::new());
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
