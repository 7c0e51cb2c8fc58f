//! Who allocates the tasks: CoordField's own field, or a baseline that reuses the agent's
//! field machinery and execution over fewer attractors.
//!
//! Everything that differs between the algorithms is here, so that the stages read
//! straight through: which tasks are seen ([`Allocation::focus`]), which attractors exist
//! (Lloyd's centroid, [`Agent::centroid`]), what is heard from and published to the
//! neighbours ([`Agent::hear`], [`Allocation::publish`]), and whether the workload stage
//! applies.

use citymap::geom::{Vec2, finite, v2};
use citymap::scenario::Algorithm;
use ipc_types::{AgentState, Claim, MAX_CLAIMS, NONE_ID, TaskWire, task_kind};

use super::claims::ClaimTable;
use super::{Agent, Observation};
use crate::cbba::{Cbba, CbbaTask};

/// The tasks a UAV turns into attractors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Focus {
    /// Every live task (CoordField).
    Every,
    /// This one task (`NONE_ID`: none): the one the planner assigned, or the bundle's first.
    Only(u32),
    /// No task: the one attractor is the centroid of the UAV's Voronoi cell (Lloyd).
    Centroid,
}

impl Focus {
    /// Does `task` become attractors?
    pub(super) fn includes(self, task: &TaskWire) -> bool {
        match self {
            Focus::Every => true,
            Focus::Only(id) => task.id == id && id != NONE_ID,
            Focus::Centroid => false,
        }
    }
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
    Lloyd { centroid: Option<(u64, Vec2)> },
}

impl Allocation {
    pub(super) fn new(algorithm: Algorithm, id: u32) -> Self {
        match algorithm {
            Algorithm::Coordfield => Allocation::Field(ClaimTable::new(id)),
            Algorithm::Astar | Algorithm::Aco | Algorithm::Gwo | Algorithm::Woa | Algorithm::Hungarian => {
                Allocation::FollowPlan
            }
            Algorithm::Cbba => Allocation::Cbba { cbba: Cbba::default(), claims: Vec::new() },
            Algorithm::Lloyd => Allocation::Lloyd { centroid: None },
        }
    }

    /// Which tasks become attractors this tick.
    pub(super) fn focus(&self, obs: &Observation<'_>) -> Focus {
        match self {
            Allocation::Field(_) => Focus::Every,
            Allocation::FollowPlan => Focus::Only(obs.assignment.unwrap_or(NONE_ID)),
            Allocation::Cbba { cbba, .. } => Focus::Only(cbba.current().unwrap_or(NONE_ID)),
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
    pub(super) fn publish(&self, state: &mut AgentState, tick: u64, target_is_point: bool) {
        match self {
            Allocation::Field(table) => table.publish(state, tick, target_is_point),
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
    /// over every task (value `urgency · capability`, reach time = geodesic distance / v_max).
    /// Reads the neighbours' claims and the tasks; writes the allocation's memory.
    pub(super) fn hear(&mut self, obs: &Observation<'_>, p: Vec2) {
        match &mut self.allocation {
            Allocation::Field(table) => table.merge(obs.tick, obs.neighbours),
            Allocation::Cbba { cbba, claims } => {
                let view: Vec<CbbaTask> = obs
                    .tasks
                    .iter()
                    .map(|t| {
                        let q = v2(t.pos[0], t.pos[1]);
                        let value = if t.urgency.is_finite() {
                            t.urgency.max(0.0) * self.capability.can_serve(t.kind)
                        } else {
                            0.0
                        };
                        CbbaTask {
                            id: t.id,
                            value,
                            pos: t.pos,
                            reach_s: self.distances.distance(p, q) / self.limits.max_speed,
                        }
                    })
                    .collect();
                let heard: Vec<&[Claim]> =
                    obs.neighbours.iter().map(|k| &k.claims[..(k.n_claims as usize).min(MAX_CLAIMS)]).collect();
                *claims = cbba.step(self.id, obs.tick, self.limits.max_speed, &view, &heard);
            }
            Allocation::FollowPlan | Allocation::Lloyd { .. } => {}
        }
    }

    /// Lloyd: the φ-weighted centroid of this UAV's Voronoi cell among the neighbours it
    /// hears, renewed every `2 · replan_ticks` ticks. The density has one source per task this
    /// type can serve, sharp (σ ≤ 50 m) so that a cell holding a point task pulls its UAV
    /// onto it; a patrol area spreads over half its radius. `None` for the other allocations
    /// and for a cell without free space.
    pub(super) fn centroid(&mut self, obs: &Observation<'_>, p: Vec2) -> Option<Vec2> {
        let Allocation::Lloyd { centroid } = &mut self.allocation else { return None };
        let due = centroid.is_none_or(|(t, _)| obs.tick >= t + 2 * u64::from(self.params.replan_ticks));
        if due {
            let sources: Vec<(Vec2, f64, f64)> = obs
                .tasks
                .iter()
                .filter(|t| self.capability.can_serve(t.kind) > 0.0 && t.urgency.is_finite() && t.urgency > 0.0)
                .map(|t| {
                    let s = if t.kind == task_kind::PATROL { (t.radius * 0.5).max(50.0) } else { 50.0 };
                    (v2(t.pos[0], t.pos[1]), t.urgency * self.capability.can_serve(t.kind), s)
                })
                .filter(|(q, _, _)| finite(*q))
                .collect();
            let others: Vec<Vec2> =
                obs.neighbours.iter().map(|k| v2(k.pos[0], k.pos[1])).filter(|q| finite(*q)).collect();
            let reach = (self.comm_radius * 0.4).clamp(50.0, 200.0);
            *centroid = crate::lloyd::weighted_centroid(&self.city, p, &others, &sources, reach).map(|c| (obs.tick, c));
        }
        centroid.map(|(_, c)| c)
    }
}
