//! Who allocates the tasks: CoordField's own field, or a baseline that reuses the agent's
//! field machinery and execution over fewer attractors.
//!
//! Everything that differs between the algorithms is here, so that the stages read
//! straight through: which tasks are seen ([`Allocation::focus`]), which attractors exist
//! (Lloyd's centroid, [`Agent::centroid`]), what is heard from and published to the
//! neighbours ([`Agent::hear`], [`Allocation::publish`]), and whether the workload stage
//! applies.

use citymap::geom::{Vec2, finite, v2};
use citymap::scenario::{Algorithm, LloydParams, Scenario};
use ipc_types::{AgentState, Claim, MAX_CLAIMS, NONE_ID, TaskWire, sector, task_kind};

use super::claims::{ClaimRule, ClaimTable};
use super::{Agent, Assigned, Observation};
use crate::cbba::{Cbba, CbbaTask};

/// The tasks a UAV turns into attractors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Focus {
    /// Every live task (CoordField).
    Every,
    /// This one task (`NONE_ID`: none) and, for a patrol area, the sector of it to sweep
    /// first: the one the planner assigned, or the bundle's first.
    Only(Assigned),
    /// No task: the one attractor is the centroid of the UAV's Voronoi cell (Lloyd).
    Centroid,
}

impl Focus {
    /// Does `task` become attractors?
    pub(super) fn includes(self, task: &TaskWire) -> bool {
        match self {
            Focus::Every => true,
            Focus::Only(a) => task.id == a.task && a.task != NONE_ID,
            Focus::Centroid => false,
        }
    }

    /// The sweep cells of patrol area `task` (its `cells`, those believed open) that become
    /// attractors: the open cells of the assigned sector, or, once the UAV believes that
    /// sector swept (or it has none), every open cell of the area.
    pub(super) fn patrol_cells(self, task: &TaskWire) -> u64 {
        match self {
            Focus::Only(a) if a.sector != sector::NONE => {
                let mine = task.cells & sector::cells(a.sector);
                if mine != 0 { mine } else { task.cells }
            }
            _ => task.cells,
        }
    }
}

/// Ticks one radio link takes in `scenario`: `1 + latency_ticks`.
fn link_ticks(scenario: &Scenario) -> u64 {
    1 + u64::from(scenario.radio.latency_ticks)
}

/// The allocation an agent runs, with its own memory.
#[derive(Debug)]
pub(super) enum Allocation {
    /// CoordField: every task it can serve, held tasks known from the relayed claims.
    Field(ClaimTable),
    /// A centralized baseline (A*, ACO, GWO, WOA, Hungarian): the task the planner assigned,
    /// flown with the same field and execution (grid shortest paths, no claims).
    FollowPlan,
    /// CBBA: the first task of its bundle; the claims published are its winning-bid beliefs.
    Cbba { cbba: Cbba, claims: Vec<Claim> },
    /// Lloyd: the φ-weighted centroid of its Voronoi cell and the tick it was computed at.
    Lloyd { centroid: Option<(u64, Vec2)>, params: LloydParams },
}

impl Allocation {
    /// The allocation of `scenario`'s algorithm for agent `id`, with its parameters.
    pub(super) fn new(scenario: &Scenario, id: u32) -> Self {
        match scenario.algorithm {
            Algorithm::Coordfield => {
                let rule = ClaimRule {
                    link_ticks: link_ticks(scenario),
                    timing: scenario.field.claim_timing,
                    finish_order: scenario.field.claim_finish,
                };
                Allocation::Field(ClaimTable::new(id, rule))
            }
            Algorithm::Astar | Algorithm::Aco | Algorithm::Gwo | Algorithm::Woa | Algorithm::Hungarian => {
                Allocation::FollowPlan
            }
            Algorithm::Cbba => {
                Allocation::Cbba { cbba: Cbba::new(scenario.cbba, link_ticks(scenario)), claims: Vec::new() }
            }
            Algorithm::Lloyd => Allocation::Lloyd { centroid: None, params: scenario.lloyd },
        }
    }

    /// Which tasks become attractors this tick.
    pub(super) fn focus(&self, obs: &Observation<'_>) -> Focus {
        match self {
            Allocation::Field(_) => Focus::Every,
            Allocation::FollowPlan => Focus::Only(obs.assignment.unwrap_or(Assigned::NONE)),
            Allocation::Cbba { cbba, .. } => {
                Focus::Only(cbba.current().map_or(Assigned::NONE, |(task, sector)| Assigned { task, sector }))
            }
            Allocation::Lloyd { .. } => Focus::Centroid,
        }
    }

    /// The relayed claims the workload stage weighs point tasks against (CoordField only:
    /// the baselines' tasks are already exclusive).
    pub(super) fn claim_table(&self) -> Option<&ClaimTable> {
        match self {
            Allocation::Field(table) => Some(table),
            _ => None,
        }
    }

    /// Does the workload stage apply? Not to Lloyd, whose Voronoi cells already divide the
    /// work.
    pub(super) fn shares_workload(&self) -> bool {
        !matches!(self, Allocation::Lloyd { .. })
    }

    /// Write the claims to publish into `state`: CoordField's own and relayed claims, CBBA's
    /// bundle and beliefs, nothing for the others.
    pub(super) fn publish(&mut self, state: &mut AgentState, tick: u64, target_is_point: bool, finish_t: f64) {
        match self {
            Allocation::Field(table) => table.publish(state, tick, target_is_point, finish_t),
            Allocation::Cbba { claims, .. } => {
                let n = claims.len().min(MAX_CLAIMS);
                state.claims[..n].copy_from_slice(&claims[..n]);
                state.n_claims = n as u32;
            }
            Allocation::FollowPlan | Allocation::Lloyd { .. } => {}
        }
    }
}

impl Agent {
    /// Take in what the neighbours published at tick − 1, before the stages: CoordField
    /// merges the claims relayed to it; CBBA runs one round of consensus and bundle building
    /// over the plan items ([`Agent::cbba_items`]). Reads the neighbours' claims and the
    /// tasks; writes the allocation's memory.
    pub(super) fn hear(&mut self, obs: &Observation<'_>, p: Vec2) {
        let view = match &self.allocation {
            Allocation::Cbba { .. } => self.cbba_items(obs, p),
            _ => Vec::new(),
        };
        match &mut self.allocation {
            Allocation::Field(table) => table.merge(obs.tick, obs.neighbours),
            Allocation::Cbba { cbba, claims } => {
                let heard: Vec<&[Claim]> =
                    obs.neighbours.iter().map(|k| &k.claims[..(k.n_claims as usize).min(MAX_CLAIMS)]).collect();
                *claims = cbba.step(self.id, obs.tick, self.limits.max_speed, &view, &heard);
            }
            Allocation::FollowPlan | Allocation::Lloyd { .. } => {}
        }
    }

    /// CBBA's plan items as this agent believes them: a point task is one item (value
    /// `urgency · capability`, reached at its anchor); a patrol area is one item per sector
    /// holding cells it believes open (value `urgency / k · capability` for `k` such
    /// sectors, reached at its open cell nearest the agent). Reach time = geodesic distance
    /// / v_max.
    fn cbba_items(&mut self, obs: &Observation<'_>, p: Vec2) -> Vec<CbbaTask> {
        let mut view = Vec::with_capacity(obs.tasks.len());
        for t in obs.tasks {
            let cap = self.capability.can_serve(t.kind);
            let w = if t.urgency.is_finite() { t.urgency.max(0.0) } else { 0.0 };
            if t.kind == task_kind::PATROL {
                let open: Vec<(u8, u64)> = sector::split(t.cells).collect();
                let share = w / open.len().max(1) as f64;
                for (s, cells) in open {
                    let mut nearest = (f64::INFINITY, t.pos);
                    self.distances.patrol_cells(t, cells, p, |q, d| {
                        if d < nearest.0 {
                            nearest = (d, [q.x, q.y]);
                        }
                    });
                    let reach_s = nearest.0 / self.limits.max_speed;
                    view.push(CbbaTask { sector: s, ..CbbaTask::point(t.id, share * cap, nearest.1, reach_s) });
                }
            } else {
                let reach_s = self.distances.distance(p, v2(t.pos[0], t.pos[1])) / self.limits.max_speed;
                view.push(CbbaTask::point(t.id, w * cap, t.pos, reach_s));
            }
        }
        view
    }

    /// Lloyd: the φ-weighted centroid of this UAV's Voronoi cell among the neighbours it
    /// hears, renewed every `2 · replan_ticks` ticks, over free space within
    /// [`LloydParams::reach_m`] of the radio range. The density has one source per task this
    /// type can serve, sharp (σ = `[lloyd] point_sigma_m`) so that a cell holding a point
    /// task pulls its UAV onto it; a patrol area spreads over half its radius (at least
    /// `point_sigma_m`). `None` for the other allocations and for a cell without free space.
    pub(super) fn centroid(&mut self, obs: &Observation<'_>, p: Vec2) -> Option<Vec2> {
        let Allocation::Lloyd { centroid, params } = &mut self.allocation else { return None };
        let due = centroid.is_none_or(|(t, _)| obs.tick >= t + 2 * u64::from(self.params.replan_ticks));
        if due {
            let sources: Vec<(Vec2, f64, f64)> = obs
                .tasks
                .iter()
                .filter(|t| self.capability.can_serve(t.kind) > 0.0 && t.urgency.is_finite() && t.urgency > 0.0)
                .map(|t| {
                    let s = if t.kind == task_kind::PATROL {
                        (t.radius * 0.5).max(params.point_sigma_m)
                    } else {
                        params.point_sigma_m
                    };
                    (v2(t.pos[0], t.pos[1]), t.urgency * self.capability.can_serve(t.kind), s)
                })
                .filter(|(q, _, _)| finite(*q))
                .collect();
            let others: Vec<Vec2> =
                obs.neighbours.iter().map(|k| v2(k.pos[0], k.pos[1])).filter(|q| finite(*q)).collect();
            let reach = params.reach_m(self.comm_radius);
            *centroid = crate::lloyd::weighted_centroid(&self.city, p, &others, &sources, reach).map(|c| (obs.tick, c));
        }
        centroid.map(|(_, c)| c)
    }
}
