//! One UAV's decision: a pure function of its observation and its own memory.
//!
//! **Architecture invariant:** nothing here does I/O or reads a clock; the same observations
//! give the same commands whether the agent runs in its own process or inside `--mode
//! inproc`. No input tells the agent where to go: it samples its own field.
//!
//! [`Agent::decide`] is the list of the paper's stages, one file each, for UAV i at position
//! `x_i` with velocity `v_i`. Before them, the agent updates its own beliefs of the tasks'
//! service ([`crate::beliefs`]: own sensing and the neighbours' summaries; the broadcast
//! carries no service state) and reads the broadcast through them, and [`energy`] decides
//! from its own charge whether it must go and charge (`c_i(t)`, shared by every algorithm):
//! 1. [`attractors`] (perception mapping): every live task its type can serve becomes one or
//!    more attractors (a patrol area decomposes into its unswept sweep cells).
//! 2. [`workload`]: an attractor that a neighbour already holds (it targets it and is closer,
//!    or it is serving it) loses its pull for this UAV; patrol cells near other patrol UAVs
//!    are discounted by a Gaussian workload field.
//! 3. [`potential`]: `φ_i(x) = Σ_a w'_a exp(−d_a(x)²/2σ²)` with `d_a` the geodesic distance
//!    through free space; its direction is `∇ log φ_i`, its speed comes from the distance to
//!    the dominant attractor (not from |∇φ|, whose tails vanish).
//! 4. [`fluid`]: `dv/dt = k (v_pref − v) − (1/ρ)∇p + ν∇²v` with `p = κ ρ_uav`, density and
//!    viscosity estimated from neighbour states (SPH; each UAV is one parcel).
//! 5. [`vortices`]: `v_new = v + Σ_{k≠i} v_θ,k(x_i)` from the neighbours' published Γ_k,
//!    an offset applied once: it is never fed back into the velocity the next fluid step
//!    starts from.
//! 6. [`separation`]: neighbours closer than `separation_m` push apart directly.
//! 7. [`execution`]: [`crate::execute::safe_setpoint`] turns `v_new` into a setpoint that
//!    never enters a building; the state and claims are published.
//!
//! What differs between CoordField and the baselines that reuse this machinery (CBBA, Lloyd,
//! the centralized planners) is behind one enum, [`allocation::Allocation`]: which tasks are
//! seen, which attractors exist, what is exchanged with the neighbours. The caches that keep
//! the ticks between re-plans cheap (the distance field from the UAV, the free points of
//! patrol cells, the UAV ends of paths) are in [`distances`]; the claims relay of CoordField
//! is in [`claims`].

mod allocation;
mod attractors;
mod claims;
mod distances;
mod energy;
mod execution;
mod fluid;
mod potential;
mod separation;
mod vortices;
mod workload;

use std::sync::Arc;

use citymap::city::City;
use citymap::geom::{Vec2, finite, v2};
use citymap::scenario::{FieldParams, RadioParams, Scenario};
use ipc_types::{
    AgentCommand, AgentState, PROTOCOL_VERSION, Sighting, TaskWire, UavPose, command_flags, sector, state_flags,
    task_kind, uav_status,
};

use crate::beliefs::{Beliefs, Senses};
use crate::execute::Limits;
pub use crate::radio::Assigned;
use allocation::Allocation;
use attractors::Attractor;
use distances::Distances;
use energy::Energy;

/// Everything the agent perceives at one tick.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    pub tick: u64,
    pub sim_time: f64,
    pub dt: f64,
    /// Its own true pose (from the world's sensors).
    pub me: UavPose,
    /// The live tasks, as the operator's broadcast gives them (no service state).
    pub tasks: &'a [TaskWire],
    /// What its own sensors see this tick (tracking targets within its sensing radius).
    pub sightings: &'a [Sighting],
    /// Neighbour states the radio delivered to it (of tick − 1 − the radio latency; the world
    /// chose the senders from their true positions; see [`heard_states`]).
    pub neighbours: &'a [AgentState],
    /// Centralized baselines only: the task (and patrol sector) the planner assigned to this
    /// UAV ([`Assigned::NONE`] for none), from the newest plan of an earlier tick. `None` in
    /// decentralized modes.
    pub assignment: Option<Assigned>,
}

/// What the agent publishes after deciding.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    pub state: AgentState,
    pub command: AgentCommand,
}

/// The states agent `me` takes from those the radio delivered to it at tick `tick`: another
/// UAV's, active, written at tick `tick − 1 − radio.latency_ticks` (what the radio delivers
/// now), with a finite position; one per sender, in id order. Range and loss are the radio's
/// business, decided by the world from the senders' true positions (`world::radio`):
/// an agent never judges who is near from what the others say of themselves. Deterministic.
pub fn heard_states<'a>(
    delivered: impl IntoIterator<Item = &'a AgentState>,
    me: u32,
    tick: u64,
    radio: &RadioParams,
) -> Vec<AgentState> {
    let heard = crate::radio::heard_tick(tick, radio);
    let mut out = delivered
        .into_iter()
        .filter(|s| {
            s.version == PROTOCOL_VERSION
                && s.id != me
                && Some(s.tick) == heard
                && s.flags & state_flags::ACTIVE != 0
                && finite(v2(s.pos[0], s.pos[1]))
        })
        .collect::<Vec<&AgentState>>();
    // Sorted as references: a state is kilobytes, so it is copied once, after the sort.
    out.sort_by_key(|s| s.id);
    out.dedup_by_key(|s| s.id);
    out.into_iter().copied().collect()
}

/// How much harder each open cell of an area pulls as the area nears completion (`[field]
/// finish_areas`): the area's urgency shared over its open sectors, as the planners share it
/// ([`ipc_types::sector`], 2 × 2 blocks of cells): `sectors / open sectors`, at most
/// `1 / cell_weight` (a cell never outweighs a point task of the same urgency). Counting
/// sectors, not cells, is the planners' own share: per cell, the boost ran ahead of theirs
/// and kept patrol UAVs on nearly swept areas while point tasks waited (issue 23, dev seeds).
fn finishing_boost(all: u64, open: u64, cell_weight: f64) -> f64 {
    let sectors = |cells: u64| sector::split(cells).count() as f64;
    let (all, open) = (sectors(all), sectors(open));
    if open <= 0.0 {
        return 1.0;
    }
    (all / open).clamp(1.0, (1.0 / cell_weight.max(1e-6)).max(1.0))
}

/// Is task `t` within `horizon` (m, straight line from `me` to its edge; 0 = everywhere)?
fn near(t: &TaskWire, me: Vec2, horizon: f64) -> bool {
    horizon <= 0.0 || (v2(t.pos[0], t.pos[1]) - me).norm() - t.radius.max(0.0) <= horizon
}

/// What a UAV's type can do: its capability per task kind.
#[derive(Clone, Copy, Debug)]
struct Capability {
    values: [f64; task_kind::COUNT],
    /// `false` in the ablation that lets every UAV serve every task.
    type_matching: bool,
}

impl Capability {
    /// `c_i`, the mean of the capability vector (the vortex stage's weight).
    fn score(&self) -> f64 {
        self.values.iter().sum::<f64>() / task_kind::COUNT as f64
    }

    /// How well this type serves tasks of `kind` (0 = not at all).
    fn can_serve(&self, kind: u8) -> f64 {
        let c = self.values.get(kind as usize).copied().unwrap_or(0.0);
        if self.type_matching { c } else { c.max(1.0) }
    }
}

/// Buffers of one decision, kept between ticks so that a tick allocates nothing new.
#[derive(Debug, Default)]
struct Scratch {
    attractors: Vec<Attractor>,
    logs: Vec<f64>,
    /// The broadcast as this agent believes it ([`Agent::believe`]).
    believed: Vec<TaskWire>,
    /// The broadcast's tasks within `[field] horizon_m` ([`Agent::within_horizon`]).
    near: Vec<TaskWire>,
    /// Where the neighbours are now, for separation ([`Agent::positions_now`]).
    positions: Vec<Vec2>,
}

/// The agent's own memory between ticks (caches and what it published last).
#[derive(Debug)]
pub struct Agent {
    pub id: u32,
    kind: u8,
    capability: Capability,
    sensing: f64,
    limits: Limits,
    params: FieldParams,
    city: Arc<City>,
    comm_radius: f64,
    /// Geodesic distances from this UAV and their caches.
    distances: Distances,
    /// Scratch buffers reused from tick to tick.
    scratch: Scratch,
    last: Option<AgentState>,
    /// CoordField or the baseline this agent runs, with its own memory.
    allocation: Allocation,
    /// Its type's capability when fully charged (its sensors' abilities).
    capability0: [f64; task_kind::COUNT],
    /// What it believes of the tasks' service.
    beliefs: Beliefs,
    /// Its battery logic and the pads.
    energy: Energy,
    /// The vortex offset it added last, and at which tick (removed from the measured velocity
    /// before the next fluid step).
    vortex_offset: (u64, Vec2),
    hover_speed: f64,
    consumed_share: f64,
    /// The radio's latency (ticks): how stale a neighbour's state is.
    latency_ticks: u32,
}

impl Agent {
    /// Agent `id` of `scenario`, over the scenario's `city`.
    pub fn new(id: u32, scenario: &Scenario, city: Arc<City>) -> Option<Self> {
        let types = scenario.uav_types();
        let f = types.get(id as usize)?;
        let pads = citymap::charging::pad_positions(&scenario.charging, &city);
        Some(Self {
            id,
            kind: f.kind.code(),
            capability: Capability { values: f.capability.as_array(), type_matching: scenario.field.type_matching },
            sensing: f.sensing_radius,
            limits: Limits { max_speed: f.max_speed, max_accel: f.max_accel, dt: scenario.tick_s },
            params: scenario.field,
            distances: Distances::new(id, &scenario.field, Arc::clone(&city)),
            city,
            comm_radius: scenario.radio.comm_radius_m,
            scratch: Scratch::default(),
            last: None,
            allocation: Allocation::new(scenario, id),
            capability0: f.capability.as_array(),
            beliefs: Beliefs::new(scenario.tasks.patrol_coverage),
            energy: Energy::new(f, scenario, pads),
            vortex_offset: (u64::MAX, Vec2::zeros()),
            hover_speed: scenario.tasks.hover_speed,
            consumed_share: scenario.tasks.consumed_share,
            latency_ticks: scenario.radio.latency_ticks,
        })
    }

    /// What this agent believes of the tasks' service.
    pub fn beliefs(&self) -> &Beliefs {
        &self.beliefs
    }

    /// The state published last.
    pub fn last_state(&self) -> Option<&AgentState> {
        self.last.as_ref()
    }

    /// Decide tick `obs.tick`: beliefs and energy, then the paper's stages, in order.
    pub fn decide(&mut self, obs: &Observation<'_>) -> Decision {
        let p = v2(obs.me.pos[0], obs.me.pos[1]);
        let v = v2(obs.me.vel[0], obs.me.vel[1]);
        let down = obs.me.status == uav_status::LOST || obs.me.status == uav_status::FLAT;
        if down || !finite(p) || !finite(v) {
            let mut state = self.unwritten_state(obs);
            state.flags = 0;
            self.last = Some(state);
            return Decision { state, command: AgentCommand::new(self.id, obs.tick, [0.0; 2]) };
        }
        self.distances.refresh(obs.tick, p);
        let senses = self.senses(obs, p, v);
        let near = self.within_horizon(obs.tasks, p);
        let tasks = if self.params.horizon_m > 0.0 { &near[..] } else { obs.tasks };
        self.beliefs.update(tasks, obs.neighbours, &senses, obs.sightings);
        let believed = self.believe(&Observation { tasks, ..*obs });
        self.scratch.near = near;
        let obs = &Observation { tasks: &believed, ..*obs };
        let returning = self.energy(&obs.me, p, self.remaining_service(obs), obs.neighbours);
        self.capability.values = self.energy.capability(self.capability0, obs.me.charge);
        let mut state = self.unwritten_state(obs);
        if returning {
            state.flags |= state_flags::RETURNING;
        }
        self.hear(obs, p);
        let mut attractors = self.attractors(obs, p);
        self.workload(obs, p, &mut attractors);
        let preference = self.potential(obs, p, &attractors, &mut state);
        self.scratch.attractors = attractors;
        // The fluid starts from the measured velocity less the vortex offset added last tick.
        let u = if self.vortex_offset.0.checked_add(1) == Some(obs.tick) { v - self.vortex_offset.1 } else { v };
        let v_fluid = self.fluid(obs, p, u, preference.v_pref);
        let (offset, gamma) = self.vortices(obs, p, preference.phi);
        self.vortex_offset = (obs.tick, offset);
        let docked = self.energy.docked(&obs.me, obs.neighbours);
        let v_new = if docked {
            Vec2::zeros()
        } else {
            let positions = self.positions_now(obs);
            let v_new = self.separation(&positions, p, v_fluid + offset);
            self.scratch.positions = positions;
            v_new
        };
        state.gamma = gamma;
        state.phi = preference.phi;
        if docked {
            state.flags |= state_flags::DOCKED;
        }
        let mut decision = self.execute(obs, p, v, v_new, state, preference.target_is_point);
        if returning {
            decision.command.flags |= command_flags::RETURNING;
        }
        self.scratch.believed = believed;
        decision
    }

    /// What its own sensors tell this tick (for the beliefs).
    fn senses(&self, obs: &Observation<'_>, p: Vec2, v: Vec2) -> Senses {
        Senses {
            pos: p,
            vel: v,
            sensing: self.sensing,
            capability: self.capability0,
            hover_speed: self.hover_speed,
            dt: obs.dt,
            t: obs.sim_time,
        }
    }

    /// Where the neighbours are now, for keeping clear of them (the separation stage): with
    /// `dead_reckoning` on and a late radio, each heard position is carried along its velocity
    /// for the ticks the latency added (a state of the tick before is taken as it is), never
    /// past the target it flies at and not at all while it serves or is docked; otherwise the
    /// positions as said. Who serves what is decided from what the neighbours said: an
    /// optimistic guess of where a neighbour is makes two UAVs both defer.
    fn positions_now(&mut self, obs: &Observation<'_>) -> Vec<Vec2> {
        let mut out = std::mem::take(&mut self.scratch.positions);
        out.clear();
        let reckon = self.params.dead_reckoning && self.latency_ticks > 0;
        out.extend(obs.neighbours.iter().map(|s| {
            let p = v2(s.pos[0], s.pos[1]);
            let late = obs.tick.saturating_sub(s.tick).saturating_sub(1) as f64 * obs.dt;
            let v = v2(s.vel[0], s.vel[1]);
            let still = s.flags & (state_flags::SERVING | state_flags::DOCKED) != 0;
            let speed = v.norm();
            if !reckon || still || !finite(v) || speed < 1e-9 || late <= 0.0 {
                return p;
            }
            // A UAV slows to serve, so a straight line beyond its target is where it is not.
            let target = v2(s.target_pos[0], s.target_pos[1]);
            let cap =
                if s.target_task != ipc_types::NONE_ID && finite(target) { (target - p).norm() } else { f64::INFINITY };
            p + v * ((speed * late).min(cap) / speed)
        }));
        out
    }

    /// With `[field] horizon_m`, the broadcast's tasks within it, in the broadcast's order
    /// (empty without a horizon): the only tasks this agent keeps beliefs of, judges, and
    /// relays summaries and reports of, so that its work per tick grows with the tasks near
    /// it, not with the city's. A task that leaves the horizon is forgotten, and learnt anew
    /// from its neighbours' summaries if it comes back within it.
    fn within_horizon(&mut self, tasks: &[TaskWire], me: Vec2) -> Vec<TaskWire> {
        let mut out = std::mem::take(&mut self.scratch.near);
        out.clear();
        let horizon = self.params.horizon_m;
        if horizon > 0.0 {
            out.extend(tasks.iter().filter(|t| near(t, me, horizon)).copied());
        }
        out
    }

    /// The broadcast as this agent believes it now: without the tasks it believes complete
    /// (dropped at once, and reported); a tracking task's anchor where it believes the target
    /// is; the urgency less the share it believes service consumed
    /// (`w · (1 − consumed_share · progress)`); a patrol area's `cells` less the cells it
    /// believes swept. It is given the tasks within `[field] horizon_m`
    /// ([`Agent::within_horizon`]) when there is one. The stages read only this view.
    fn believe(&mut self, obs: &Observation<'_>) -> Vec<TaskWire> {
        let mut out = std::mem::take(&mut self.scratch.believed);
        out.clear();
        for task in obs.tasks.iter().filter(|t| !self.beliefs.is_done(t.id)) {
            let mut t = *task;
            let progress = self.beliefs.progress(task);
            t.urgency = task.urgency * (1.0 - self.consumed_share * progress);
            if task.kind == task_kind::PATROL {
                t.cells = task.cells & !self.beliefs.get(task.id).swept;
                // CoordField's stage only (as `scarcity`): the baselines share an area's urgency
                // over its sectors in their own plan items, and fly their assignments unboosted.
                if self.params.finish_areas && self.allocation.claim_table().is_some() {
                    t.urgency *= finishing_boost(task.cells, t.cells, self.params.patrol_cell_weight);
                }
            } else if task.kind == task_kind::TRACKING {
                let (pos, vel) = self.beliefs.target_at(task, obs.sim_time);
                t.pos = [pos.x, pos.y];
                t.vel = [vel.x, vel.y];
            }
            out.push(t);
        }
        out
    }

    /// The service left (s) on the target it published last tick, as it believes it (0 for
    /// patrol cells and for no target).
    fn remaining_service(&self, obs: &Observation<'_>) -> f64 {
        let Some(last) = self.last else { return 0.0 };
        obs.tasks
            .iter()
            .find(|t| t.id == last.target_task && t.kind != task_kind::PATROL)
            .map_or(0.0, |t| self.beliefs.service_left(t))
    }

    /// This tick's state before any stage has written to it: active, at the UAV's pose,
    /// with no target.
    fn unwritten_state(&self, obs: &Observation<'_>) -> AgentState {
        AgentState {
            tick: obs.tick,
            kind: self.kind,
            flags: state_flags::ACTIVE,
            pos: obs.me.pos,
            vel: obs.me.vel,
            target_pos: obs.me.pos,
            capability: self.capability.values,
            capability_score: self.capability.score(),
            charge: if obs.me.charge.is_finite() { obs.me.charge.clamp(0.0, 1.0) } else { 0.0 },
            ..AgentState::unwritten(self.id)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_area_pulls_by_its_open_sectors_as_the_planners_share_it() {
        let all = u64::MAX; // 64 cells, 16 sectors
        let one_cell_swept_in_each_sector: u64 =
            (0..sector::COUNT as u8).fold(all, |c, s| c & !(sector::cells(s) & sector::cells(s).wrapping_neg()));
        let sut = finishing_boost(all, one_cell_swept_in_each_sector, 0.01);
        assert_eq!(sut, 1.0, "every sector still open: no boost, however many cells are swept");
        let four_sectors_open =
            sector::cells(0) | sector::cells(1) | sector::cells(2) | (sector::cells(3) & 1u64.rotate_left(6));
        let sut = finishing_boost(all, four_sectors_open, 0.01);
        assert_eq!(sut, 4.0, "16 sectors over 4 open ones");
        assert_eq!(finishing_boost(all, four_sectors_open, 0.5), 2.0, "never more than 1 / cell_weight");
        assert_eq!(finishing_boost(all, 0, 0.01), 1.0, "a swept area is no attractor to boost");
    }
}
