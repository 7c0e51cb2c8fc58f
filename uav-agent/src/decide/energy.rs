//! Stage 0, energy: the dynamic capability `c_i(t)` and going to charge (DESIGN.md §3).
//!
//! Shared by every algorithm (it is part of the execution layer, not of the allocation):
//! a UAV whose charge will not carry it to its target, through the target's remaining
//! service, and on to the nearest pad, with the scenario's reserve kept, heads for the pad
//! nearest to it instead; it reports so in its command (telemetry) and publishes capability 0
//! until its battery has been swapped. On the pad it comes to rest, and the world swaps the
//! battery after `swap_s`.

use std::sync::{Arc, Mutex, OnceLock, Weak};

use citymap::charging::{can_afford, capability_now};
use citymap::city::City;
use citymap::geom::{Vec2, v2};
use citymap::grid::DistanceField;
use citymap::scenario::{FleetEntry, Scenario};
use ipc_types::{AgentState, NONE_ID, UavPose, state_flags};

use super::Agent;

/// Share of the maximum speed used to turn a trip's length into its time aloft.
const CRUISE_SHARE: f64 = 0.7;

/// A UAV counts as charged again at this share of its capacity.
const CHARGED: f64 = 0.99;

/// Time a UAV ahead in a pad's queue takes besides its swap: landing and leaving (s).
const APPROACH_S: f64 = 5.0;

/// One UAV's battery logic and its view of the pads.
#[derive(Debug)]
pub(super) struct Energy {
    fleet: FleetEntry,
    pads: Vec<Vec2>,
    /// Distance fields from each pad (computed on first need, shared by the agents of one
    /// process: see [`shared_pad_fields`]).
    pad_fields: Option<Arc<[OnceLock<DistanceField>]>>,
    /// `[field] horizon_m` (0 = every pad counts): pads farther than this in a straight line
    /// from the UAV (for the trip to a pad) or from its target (for the trip onward) are not
    /// considered while any pad is nearer, so that a large city's many pads cost nothing far
    /// away.
    horizon_m: f64,
    reserve: f64,
    pad_radius: f64,
    swap_s: f64,
    hover_speed: f64,
    /// Heading to (or waiting on) pad `Some(i)`.
    returning: Option<usize>,
}

impl Energy {
    pub(super) fn new(fleet: &FleetEntry, scenario: &Scenario, pads: Vec<Vec2>) -> Self {
        Self {
            fleet: fleet.clone(),
            pads,
            pad_fields: None,
            horizon_m: scenario.field.horizon_m,
            reserve: scenario.charging.reserve,
            pad_radius: scenario.charging.pad_radius_m,
            swap_s: scenario.charging.swap_s,
            hover_speed: scenario.tasks.hover_speed,
            returning: None,
        }
    }

    /// The pad this UAV is heading to, if it is returning.
    pub(super) fn pad(&self) -> Option<Vec2> {
        self.returning.and_then(|i| self.pads.get(i).copied())
    }

    /// Resting on its pad while the battery is swapped: command zero (and no separation:
    /// nobody else is on the pad, see [`Energy::taken`]).
    pub(super) fn docked(&self, me: &UavPose, neighbours: &[AgentState]) -> bool {
        let (p, v) = (v2(me.pos[0], me.pos[1]), v2(me.vel[0], me.vel[1]));
        self.pad().is_some_and(|pad| {
            let d = (p - pad).norm();
            d <= self.pad_radius && v.norm() <= self.hover_speed && !self.taken(pad, neighbours, me.id, d)
        })
    }

    /// Is `pad` taken for UAV `me` at distance `mine` from it? By a neighbour docked on it
    /// (its `DOCKED` flag), or by one resting on it nearer to it that is not docked yet (ties
    /// to the lower id), so that of two arriving together exactly one docks; the other waits
    /// its turn nearby, kept apart by the separation stage.
    fn taken(&self, pad: Vec2, neighbours: &[AgentState], me: u32, mine: f64) -> bool {
        neighbours.iter().any(|k| {
            let (q, w) = (v2(k.pos[0], k.pos[1]), v2(k.vel[0], k.vel[1]));
            let d = (q - pad).norm();
            let docked = k.flags & state_flags::DOCKED != 0;
            let first = w.norm() <= self.hover_speed && (d < mine || (d == mine && k.id < me));
            d <= self.pad_radius && (docked || first)
        })
    }

    /// How many of the neighbours are docked on `pad` or heading to it (returning UAVs
    /// publish capability 0 and the pad as their target point).
    fn queue_at(&self, pad: Vec2, neighbours: &[AgentState]) -> usize {
        let near = |q: [f64; 2]| (v2(q[0], q[1]) - pad).norm() <= self.pad_radius;
        neighbours
            .iter()
            .filter(|k| {
                (k.flags & state_flags::DOCKED != 0 && near(k.pos)) || (k.capability_score == 0.0 && near(k.target_pos))
            })
            .count()
    }

    /// `c_i(t)` of a type with static capability `c0`.
    pub(super) fn capability(&self, c0: [f64; 3], charge: f64) -> [f64; 3] {
        if self.fleet.has_battery() { capability_now(c0, charge, self.returning.is_some()) } else { c0 }
    }

    /// Which pads count from `from`: those within the horizon, or every pad when none is
    /// (or without a horizon).
    fn counts_from(&self, from: Vec2) -> impl Fn(Vec2) -> bool + use<> {
        let h = self.horizon_m;
        let all = h <= 0.0 || !self.pads.iter().any(|q| (*q - from).norm() <= h);
        move |q: Vec2| all || (q - from).norm() <= h
    }

    /// The geodesic distance from pad `j` to `q` (its field computed on first need).
    fn from_pad(&mut self, city: &Arc<City>, j: usize, q: Vec2) -> f64 {
        let pads = &self.pads;
        let fields = self.pad_fields.get_or_insert_with(|| shared_pad_fields(city, pads.len()));
        match (fields.get(j), pads.get(j)) {
            (Some(cell), Some(pad)) => {
                cell.get_or_init(|| DistanceField::compute(&city.grid, *pad)).distance(&city.grid, q)
            }
            _ => f64::INFINITY,
        }
    }
}

/// The pads' distance fields of one city, each computed once per process on first need: they
/// are the same for every agent of a run, and a large city with many pads has large ones (196
/// pads over a 7 km city at 10 m cells are 0.8 GB), so the agents of one process share one
/// copy. A pure function's memo: each field is exactly what an agent would compute; kept only
/// while an agent holds it.
type PadFieldsMemo = Vec<(Weak<City>, usize, Weak<[OnceLock<DistanceField>]>)>;
static PAD_FIELDS: Mutex<PadFieldsMemo> = Mutex::new(Vec::new());

fn shared_pad_fields(city: &Arc<City>, pads: usize) -> Arc<[OnceLock<DistanceField>]> {
    let fresh = || -> Arc<[OnceLock<DistanceField>]> { (0..pads).map(|_| OnceLock::new()).collect() };
    let Ok(mut memo) = PAD_FIELDS.lock() else { return fresh() };
    memo.retain(|(c, _, f)| c.strong_count() > 0 && f.strong_count() > 0);
    let city_weak = Arc::downgrade(city);
    if let Some(fields) =
        memo.iter().find(|(c, n, _)| c.ptr_eq(&city_weak) && *n == pads).and_then(|(_, _, f)| f.upgrade())
    {
        return fields;
    }
    let fields = fresh();
    memo.push((city_weak, pads, Arc::downgrade(&fields)));
    fields
}

impl Agent {
    /// **0. Energy.** Decide whether this UAV must go and charge, from its own charge (its
    /// pose), the target it published last tick and that target's remaining service
    /// `hover_s`, with geodesic distances (its own field to the target, the pads' fields
    /// from the target on); latch until the battery is swapped. The pad is chosen once, by
    /// travel time plus the queue it can see (each UAV docked on or heading to it counts a
    /// swap and an approach). Returns whether it is returning. Reads the pose, the distances
    /// and the neighbours; writes the energy memory.
    pub(super) fn energy(&mut self, me: &UavPose, p: Vec2, hover_s: f64, neighbours: &[AgentState]) -> bool {
        if !self.energy.fleet.has_battery() {
            return false;
        }
        if self.energy.returning.is_some() {
            if me.charge >= CHARGED {
                self.energy.returning = None;
            }
            return self.energy.returning.is_some();
        }
        let last = self.last.filter(|s| s.target_task != NONE_ID && s.flags != 0);
        let near_me = self.energy.counts_from(p);
        let to_pads: Vec<f64> = self
            .energy
            .pads
            .iter()
            .map(|q| if near_me(*q) { self.distances.distance(p, *q) } else { f64::INFINITY })
            .collect();
        let trip = match last {
            Some(AgentState { target_pos, .. }) => {
                let t = v2(target_pos[0], target_pos[1]);
                let mut onward = f64::INFINITY;
                let near_target = self.energy.counts_from(t);
                for j in 0..self.energy.pads.len() {
                    if near_target(self.energy.pads[j]) {
                        onward = onward.min(self.energy.from_pad(&self.city, j, t));
                    }
                }
                self.distances.distance(p, t) + onward
            }
            None => to_pads.iter().copied().fold(f64::INFINITY, f64::min),
        };
        let speed = self.limits.max_speed * CRUISE_SHARE;
        let hover = if last.is_some() { hover_s } else { 0.0 };
        let e = &self.energy;
        if !can_afford(&e.fleet, me.charge, trip, speed, hover, e.reserve) {
            let cost =
                |j: usize| to_pads[j] / speed + e.queue_at(e.pads[j], neighbours) as f64 * (e.swap_s + APPROACH_S);
            let best =
                (0..to_pads.len()).filter(|&j| to_pads[j].is_finite()).min_by(|&a, &b| cost(a).total_cmp(&cost(b)));
            // No reachable pad: keep flying what it can (it will run flat; the metric counts it).
            self.energy.returning = best;
        }
        self.energy.returning.is_some()
    }
}
