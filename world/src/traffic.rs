//! Ground traffic: one signal per intersection, vehicles on lanes and pedestrians on
//! sidewalks, all obeying the signals.
//!
//! Conventions (right-hand traffic):
//! * A north–south avenue at `x` has a northbound lane at `x + w/4` and a southbound lane
//!   at `x − w/4` (±5 m for the default 20 m road); an east–west street at `y` has an
//!   eastbound lane at `y − w/4` and a westbound lane at `y + w/4`.
//! * A vehicle approaching an intersection stops at the *stop line*, `w/2 + 1` m before the
//!   crossing centreline (just outside the junction box and behind the crosswalk).
//! * Sidewalks run 1.5 m inside each road edge (`w/2 − 1.5` from the centreline). At each
//!   intersection the four sidewalk corners are joined by four crosswalks.
//! * **Pedestrian signals follow parallel traffic**: a crosswalk across the north–south
//!   avenue is walked east–west and is governed by the `EastWest` signal; a crosswalk across
//!   the east–west street is governed by the `NorthSouth` signal. Pedestrians step onto a
//!   crosswalk only while that signal is `Green` and always finish a crossing once started.
//! * A faulted (dark) light reports `Red` on both axes: vehicles treat it as an all-way stop
//!   (come to rest at the stop line for 2 s, then proceed); pedestrians wait at the kerb.
//!
//! Each [`Traffic::step`] evaluates signals at the *end* time of the (sub)step.

use citymap::city::{Axis, City};
use citymap::geom::{Vec2, v2};
use citymap::rng::Rng;
use citymap::scenario::TrafficParams;

/// Minimum centre-to-centre distance between consecutive vehicles in one lane (m).
pub const MIN_GAP_M: f64 = 6.0;
/// Centre-to-centre distance vehicles aim for when queueing (m).
const QUEUE_GAP: f64 = 7.0;
/// Acceleration (m/s²).
const ACCEL: f64 = 2.5;
/// Comfortable braking, also used for the "able to stop on yellow" decision (m/s²).
const BRAKE: f64 = 3.0;
/// Hardest braking the speed controller uses (m/s²).
const BRAKE_MAX: f64 = 8.0;
/// Speed through a turn (m/s).
const TURN_SPEED: f64 = 5.0;
/// Distance of the stop line before the junction box (m).
const STOP_MARGIN: f64 = 1.0;
/// Rest time at a dark light before proceeding (s).
pub const ALL_WAY_STOP_S: f64 = 2.0;
/// Longest internal substep (s).
const MAX_SUBSTEP: f64 = 0.2;
/// Longest distance a vehicle may move in one substep (m).
const MAX_MOVE: f64 = 8.0;
/// Sidewalk inset from the road edge (m).
const SIDEWALK_INSET: f64 = 1.5;

/// A signal aspect.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Signal {
    /// Go.
    Green,
    /// Stop if able.
    Yellow,
    /// Stop.
    Red,
}

/// The signal at one intersection.
#[derive(Clone, Debug, PartialEq)]
pub struct TrafficLight {
    /// Intersection id in [`City::intersections`].
    pub intersection: usize,
    /// Position of the intersection.
    pub pos: Vec2,
    /// Seeded phase offset (s), in `[0, cycle)`.
    pub offset_s: f64,
    /// While `t < fault_until` the light is dark (all-way stop).
    pub fault_until: f64,
}

impl TrafficLight {
    /// The aspect shown to traffic moving along `axis` at time `t`.
    ///
    /// Local time `(t + offset) mod cycle`: north–south is green, yellow, then red for the
    /// rest of the cycle; east–west runs the same sequence half a cycle later, so each
    /// yellow is followed by an all-red clearance. A faulted light (or a non-finite `t`)
    /// shows `Red` on both axes.
    pub fn signal(&self, p: &TrafficParams, t: f64, axis: Axis) -> Signal {
        if self.is_faulted(t) {
            return Signal::Red;
        }
        let p = p.sanitized();
        let half = p.green_s + p.yellow_s + p.all_red_s;
        let local = (t + self.offset_s).rem_euclid(2.0 * half);
        if !local.is_finite() {
            return Signal::Red;
        }
        let phase = match axis {
            Axis::NorthSouth => local,
            Axis::EastWest => (local - half).rem_euclid(2.0 * half),
        };
        if phase < p.green_s {
            Signal::Green
        } else if phase < p.green_s + p.yellow_s {
            Signal::Yellow
        } else {
            Signal::Red
        }
    }

    /// True while the light is dark (`t < fault_until`).
    pub fn is_faulted(&self, t: f64) -> bool {
        t < self.fault_until
    }
}

/// What a vehicle does at its next intersection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Turn {
    Straight,
    Left,
    Right,
}

/// A road vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct Vehicle {
    /// Index in [`Traffic::vehicles`].
    pub id: u32,
    /// Position (lane centre).
    pub pos: Vec2,
    /// Unit heading (one of ±x, ±y).
    pub heading: Vec2,
    /// Current speed (m/s).
    pub speed: f64,
    /// While `t < stalled_until` the vehicle stands still and blocks its lane.
    pub stalled_until: f64,
    axis: Axis,
    /// Index of the road among the roads of `axis` (0 = westmost / southmost).
    road: usize,
    /// +1 north/east, −1 south/west.
    dir: i8,
    /// Coordinate along the road (y for avenues, x for streets).
    s: f64,
    /// Index (among the crossing roads) of the next intersection ahead.
    next: usize,
    turn: Turn,
    vmax: f64,
    /// Time the vehicle came to rest at a dark light's stop line.
    wait_since: Option<f64>,
    /// Allowed through the dark light at `next`.
    cleared: bool,
}

impl Vehicle {
    /// Axis of the road the vehicle drives on.
    pub fn axis(&self) -> Axis {
        self.axis
    }

    /// True while the vehicle is stalled.
    pub fn is_stalled(&self, t: f64) -> bool {
        t < self.stalled_until
    }
}

/// A pedestrian walking the sidewalk network.
#[derive(Clone, Debug, PartialEq)]
pub struct Pedestrian {
    /// Index in [`Traffic::pedestrians`].
    pub id: u32,
    /// Position (on a sidewalk or crosswalk line).
    pub pos: Vec2,
    /// Walking speed (m/s).
    pub speed: f64,
    /// While `t < hold_until` the pedestrian stands still (part of a crowd).
    pub hold_until: f64,
    /// Corner walked from / to (packed corner ids).
    from: u32,
    to: u32,
    /// Distance walked along the current edge and its length.
    along: f64,
    len: f64,
    /// Signal axis governing the current edge if it is a crosswalk.
    cross: Option<Axis>,
    /// Intersection of the `from` corner.
    isect: u32,
    /// Waiting at the kerb for the crosswalk signal.
    waiting: bool,
}

impl Pedestrian {
    /// `Some((intersection, signal axis))` while on a crosswalk (not while waiting at
    /// the kerb before it).
    pub fn crossing(&self) -> Option<(usize, Axis)> {
        match (self.cross, self.waiting) {
            (Some(a), false) => Some((self.isect as usize, a)),
            _ => None,
        }
    }

    /// True while waiting at the kerb for a green crosswalk signal.
    pub fn is_waiting(&self) -> bool {
        self.waiting
    }
}

/// The whole ground-traffic state.
#[derive(Clone, Debug, PartialEq)]
pub struct Traffic {
    /// Simulation time (s).
    pub t: f64,
    /// One light per intersection, index = intersection id.
    pub lights: Vec<TrafficLight>,
    /// Vehicles, index = id.
    pub vehicles: Vec<Vehicle>,
    /// Pedestrians, index = id.
    pub pedestrians: Vec<Pedestrian>,
}

/// Road geometry extracted from a [`City`].
#[derive(Clone, Debug, PartialEq)]
struct Layout {
    n: usize,
    xs: Vec<f64>,
    ys: Vec<f64>,
    w: f64,
    lane: f64,
    sw: f64,
}

/// Where a turn leads.
#[derive(Clone, Debug, PartialEq)]
struct TurnTarget {
    axis: Axis,
    road: usize,
    dir: i8,
    next: usize,
    /// Coordinate along the current road where the vehicle switches lanes.
    s_turn: f64,
    /// Coordinate along the new road right after the switch.
    s_new: f64,
}

fn other(axis: Axis) -> Axis {
    match axis {
        Axis::NorthSouth => Axis::EastWest,
        Axis::EastWest => Axis::NorthSouth,
    }
}

impl Layout {
    fn from_city(city: &City) -> Option<Layout> {
        let xs: Vec<f64> = city.roads.iter().filter(|r| r.axis == Axis::NorthSouth).map(|r| r.coord).collect();
        let ys: Vec<f64> = city.roads.iter().filter(|r| r.axis == Axis::EastWest).map(|r| r.coord).collect();
        let n = xs.len();
        if n < 2 || ys.len() != n || city.intersections.len() != n * n {
            return None;
        }
        let w = city.roads[0].width;
        if !w.is_finite() || w <= 0.0 || xs.iter().chain(&ys).any(|c| !c.is_finite()) {
            return None;
        }
        let sw = (w / 2.0 - SIDEWALK_INSET.min(0.075 * w)).max(0.0);
        Some(Layout { n, xs, ys, w, lane: w / 4.0, sw })
    }

    /// Coordinates of the roads crossing a road of `axis`.
    fn cross(&self, axis: Axis) -> &[f64] {
        match axis {
            Axis::NorthSouth => &self.ys,
            Axis::EastWest => &self.xs,
        }
    }

    /// Lateral coordinate of a lane (x for avenues, y for streets).
    fn lane_lat(&self, axis: Axis, road: usize, dir: i8) -> f64 {
        let d = dir as f64;
        match axis {
            Axis::NorthSouth => self.xs[road] + d * self.lane,
            Axis::EastWest => self.ys[road] - d * self.lane,
        }
    }

    fn lane_key(&self, axis: Axis, road: usize, dir: i8) -> usize {
        let a = match axis {
            Axis::NorthSouth => 0,
            Axis::EastWest => 1,
        };
        (a * self.n + road) * 2 + (dir > 0) as usize
    }

    fn stop_s(&self, axis: Axis, m: usize, dir: i8) -> f64 {
        self.cross(axis)[m] - dir as f64 * (self.w / 2.0 + STOP_MARGIN)
    }

    fn isect(&self, axis: Axis, road: usize, m: usize) -> usize {
        match axis {
            Axis::NorthSouth => m * self.n + road,
            Axis::EastWest => road * self.n + m,
        }
    }

    fn point(&self, axis: Axis, road: usize, dir: i8, s: f64) -> Vec2 {
        let lat = self.lane_lat(axis, road, dir);
        match axis {
            Axis::NorthSouth => v2(lat, s),
            Axis::EastWest => v2(s, lat),
        }
    }

    fn heading(axis: Axis, dir: i8) -> Vec2 {
        let d = dir as f64;
        match axis {
            Axis::NorthSouth => v2(0.0, d),
            Axis::EastWest => v2(d, 0.0),
        }
    }

    fn turn_target(&self, axis: Axis, road: usize, dir: i8, m: usize, turn: Turn) -> Option<TurnTarget> {
        let new_dir = match (axis, turn) {
            (_, Turn::Straight) => return None,
            (Axis::NorthSouth, Turn::Right) | (Axis::EastWest, Turn::Left) => dir,
            (Axis::NorthSouth, Turn::Left) | (Axis::EastWest, Turn::Right) => -dir,
        };
        let next = road as i64 + new_dir as i64;
        if next < 0 || next >= self.n as i64 {
            return None;
        }
        let new_axis = other(axis);
        Some(TurnTarget {
            axis: new_axis,
            road: m,
            dir: new_dir,
            next: next as usize,
            s_turn: self.lane_lat(new_axis, m, new_dir),
            s_new: self.lane_lat(axis, road, dir),
        })
    }

    fn choose_turn(&self, axis: Axis, road: usize, dir: i8, m: usize, rng: &mut Rng) -> Turn {
        let ahead = m as i64 + dir as i64;
        let straight = ahead >= 0 && ahead < self.n as i64;
        let right = self.turn_target(axis, road, dir, m, Turn::Right).is_some();
        let left = self.turn_target(axis, road, dir, m, Turn::Left).is_some();
        let ws = [(Turn::Straight, straight, 0.5), (Turn::Right, right, 0.25), (Turn::Left, left, 0.25)];
        let total: f64 = ws.iter().filter(|w| w.1).map(|w| w.2).sum();
        let mut u = rng.unit() * total;
        for (turn, ok, w) in ws {
            if ok {
                if u < w {
                    return turn;
                }
                u -= w;
            }
        }
        ws.iter().find(|w| w.1).map(|w| w.0).unwrap_or(Turn::Straight)
    }

    // ---- pedestrian network: corners packed as ((j*n + i) << 2) | (qx << 1) | qy ----

    fn corner(&self, i: usize, j: usize, qx: u32, qy: u32) -> u32 {
        (((j * self.n + i) as u32) << 2) | (qx << 1) | qy
    }

    fn corner_pos(&self, c: u32) -> Vec2 {
        let k = (c >> 2) as usize;
        let (i, j) = (k % self.n, k / self.n);
        let sx = if c & 2 != 0 { 1.0 } else { -1.0 };
        let sy = if c & 1 != 0 { 1.0 } else { -1.0 };
        v2(self.xs[i] + sx * self.sw, self.ys[j] + sy * self.sw)
    }

    /// Edges from corner `c`: (target corner, crosswalk signal axis). Returns the count.
    fn ped_edges(&self, c: u32, out: &mut [(u32, Option<Axis>); 4]) -> usize {
        let k = (c >> 2) as usize;
        let (i, j) = (k % self.n, k / self.n);
        let (qx, qy) = ((c >> 1) & 1, c & 1);
        let mut len = 0;
        let mut push = |e: (u32, Option<Axis>)| {
            out[len] = e;
            len += 1;
        };
        if qy == 1 && j + 1 < self.n {
            push((self.corner(i, j + 1, qx, 0), None));
        }
        if qy == 0 && j >= 1 {
            push((self.corner(i, j - 1, qx, 1), None));
        }
        if qx == 1 && i + 1 < self.n {
            push((self.corner(i + 1, j, 0, qy), None));
        }
        if qx == 0 && i >= 1 {
            push((self.corner(i - 1, j, 1, qy), None));
        }
        push((self.corner(i, j, 1 - qx, qy), Some(Axis::EastWest)));
        push((self.corner(i, j, qx, 1 - qy), Some(Axis::NorthSouth)));
        len
    }
}

impl Traffic {
    /// Spawns lights (seeded offsets), vehicles (random lanes, outside junction boxes, at
    /// rest, at least the minimum gap apart) and pedestrians (random sidewalk positions).
    /// A city without a usable road grid gives lights only.
    pub fn spawn(city: &City, params: &TrafficParams, rng: &mut Rng) -> Traffic {
        let p = params.sanitized();
        let cycle = p.cycle_s();
        let lights: Vec<TrafficLight> = city
            .intersections
            .iter()
            .map(|it| TrafficLight {
                intersection: it.id,
                pos: it.pos,
                offset_s: rng.range(0.0, cycle),
                fault_until: 0.0,
            })
            .collect();
        let mut traffic = Traffic { t: 0.0, lights, vehicles: Vec::new(), pedestrians: Vec::new() };
        let Some(lay) = Layout::from_city(city) else {
            return traffic;
        };
        let n = lay.n;
        let margin = lay.w / 2.0 + 2.0;
        let mut lanes: Vec<Vec<f64>> = vec![Vec::new(); 4 * n];
        'vehicles: for _ in 0..p.vehicles {
            for _try in 0..50 {
                let axis = if rng.chance(0.5) { Axis::NorthSouth } else { Axis::EastWest };
                let road = rng.below(n);
                let dir: i8 = if rng.chance(0.5) { 1 } else { -1 };
                let cross = lay.cross(axis);
                let s = rng.range(cross[0] + margin, cross[n - 1] - margin);
                if cross.iter().any(|c| (s - c).abs() < margin) {
                    continue;
                }
                let key = lay.lane_key(axis, road, dir);
                if lanes[key].iter().any(|o| (o - s).abs() < MIN_GAP_M + 1.0) {
                    continue;
                }
                let next = if dir > 0 { cross.iter().position(|&c| c > s) } else { cross.iter().rposition(|&c| c < s) };
                let Some(next) = next else { continue };
                lanes[key].push(s);
                let turn = lay.choose_turn(axis, road, dir, next, rng);
                let id = traffic.vehicles.len() as u32;
                traffic.vehicles.push(Vehicle {
                    id,
                    pos: lay.point(axis, road, dir, s),
                    heading: Layout::heading(axis, dir),
                    speed: 0.0,
                    stalled_until: 0.0,
                    axis,
                    road,
                    dir,
                    s,
                    next,
                    turn,
                    vmax: p.vehicle_speed * rng.range(0.85, 1.0),
                    wait_since: None,
                    cleared: false,
                });
                continue 'vehicles;
            }
            break; // lanes are saturated
        }
        let mut edges = [(0u32, None); 4];
        for id in 0..p.pedestrians {
            let mut chosen = None;
            for _try in 0..20 {
                let c = rng.below(4 * n * n) as u32;
                let k = lay.ped_edges(c, &mut edges);
                let walks: Vec<u32> = edges[..k].iter().filter(|e| e.1.is_none()).map(|e| e.0).collect();
                if !walks.is_empty() {
                    chosen = Some((c, walks[rng.below(walks.len())]));
                    break;
                }
            }
            let (from, to) = chosen.unwrap_or((lay.corner(0, 0, 1, 1), lay.corner(0, 1, 1, 0)));
            let len = (lay.corner_pos(to) - lay.corner_pos(from)).norm();
            let along = rng.range(0.0, len);
            let mut ped = Pedestrian {
                id: id as u32,
                pos: Vec2::zeros(),
                speed: p.pedestrian_speed * rng.range(0.8, 1.2),
                hold_until: 0.0,
                from,
                to,
                along,
                len,
                cross: None,
                isect: from >> 2,
                waiting: false,
            };
            ped.pos = ped_pos(&lay, &ped);
            traffic.pedestrians.push(ped);
        }
        traffic
    }

    /// Advances the simulation by `dt` seconds (internally in substeps of at most 0.2 s).
    /// Non-finite or non-positive `dt` does nothing.
    pub fn step(&mut self, city: &City, params: &TrafficParams, dt: f64, rng: &mut Rng) {
        if !dt.is_finite() || dt <= 0.0 {
            return;
        }
        let p = params.sanitized();
        let subs = ((dt / MAX_SUBSTEP).ceil() as usize).clamp(1, 100_000);
        let h = dt / subs as f64;
        let lay = Layout::from_city(city);
        let t0 = self.t;
        for k in 0..subs {
            let t_new = t0 + dt * ((k + 1) as f64 / subs as f64);
            if let Some(lay) = &lay
                && self.lights.len() == lay.n * lay.n
            {
                self.step_vehicles(lay, &p, t_new, h, rng);
                self.step_pedestrians(lay, &p, t_new, h, rng);
            }
            self.t = t_new;
        }
    }

    fn step_vehicles(&mut self, lay: &Layout, p: &TrafficParams, t_new: f64, h: f64, rng: &mut Rng) {
        let nv = self.vehicles.len();
        let vs = &mut self.vehicles;
        let key = |v: &Vehicle| lay.lane_key(v.axis, v.road, v.dir);
        let mut order: Vec<u32> = (0..nv as u32).collect();
        order.sort_by(|&a, &b| {
            let (va, vb) = (&vs[a as usize], &vs[b as usize]);
            key(va).cmp(&key(vb)).then((vb.dir as f64 * vb.s).total_cmp(&(va.dir as f64 * va.s))).then(a.cmp(&b))
        });
        // Phase 1: longitudinal motion, front to back in each lane.
        let mut lane_range = vec![(0u32, 0u32); 4 * lay.n];
        let mut prev_key = usize::MAX;
        let mut leader: Option<f64> = None;
        for (pos, &i) in order.iter().enumerate() {
            let k = key(&vs[i as usize]);
            if k != prev_key {
                prev_key = k;
                leader = None;
                lane_range[k].0 = pos as u32;
            }
            lane_range[k].1 = pos as u32 + 1;
            advance_vehicle(&mut vs[i as usize], leader, lay, &self.lights, p, t_new, h, rng);
            leader = Some(vs[i as usize].s);
        }
        // Phase 2: turns, only into free space in the target lane.
        let mut merged: Vec<(usize, f64)> = Vec::new();
        for i in 0..nv {
            let v = &vs[i];
            if v.is_stalled(t_new) {
                continue;
            }
            let Some(tt) = lay.turn_target(v.axis, v.road, v.dir, v.next, v.turn) else {
                continue;
            };
            if (tt.s_turn - v.s).abs() > 1e-6 {
                continue;
            }
            let tk = lay.lane_key(tt.axis, tt.road, tt.dir);
            let (a, b) = lane_range[tk];
            let blocked = order[a as usize..b as usize].iter().any(|&j| {
                let o = &vs[j as usize];
                j as usize != i && key(o) == tk && (o.s - tt.s_new).abs() < MIN_GAP_M
            }) || merged.iter().any(|&(mk, s)| mk == tk && (s - tt.s_new).abs() < MIN_GAP_M);
            if blocked {
                vs[i].speed = 0.0;
                continue;
            }
            let turn = lay.choose_turn(tt.axis, tt.road, tt.dir, tt.next, rng);
            let v = &mut vs[i];
            v.axis = tt.axis;
            v.road = tt.road;
            v.dir = tt.dir;
            v.s = tt.s_new;
            v.next = tt.next;
            v.turn = turn;
            v.speed = v.speed.min(TURN_SPEED);
            v.wait_since = None;
            v.cleared = false;
            merged.push((tk, tt.s_new));
        }
        for v in vs.iter_mut() {
            v.pos = lay.point(v.axis, v.road, v.dir, v.s);
            v.heading = Layout::heading(v.axis, v.dir);
        }
    }

    fn step_pedestrians(&mut self, lay: &Layout, p: &TrafficParams, t_new: f64, h: f64, rng: &mut Rng) {
        let mut edges = [(0u32, None); 4];
        for ped in &mut self.pedestrians {
            if t_new < ped.hold_until {
                continue;
            }
            let mut budget = ped.speed * h;
            for _ in 0..8 {
                if ped.waiting {
                    let axis = ped.cross.unwrap_or(Axis::NorthSouth);
                    let green =
                        self.lights.get(ped.isect as usize).is_some_and(|l| l.signal(p, t_new, axis) == Signal::Green);
                    if !green {
                        break;
                    }
                    ped.waiting = false;
                }
                let rem = ped.len - ped.along;
                if budget < rem {
                    ped.along += budget;
                    break;
                }
                budget -= rem.max(0.0);
                // Arrived at a corner: pick a new edge, avoiding an immediate U-turn.
                let k = lay.ped_edges(ped.to, &mut edges);
                let back = edges[..k].iter().filter(|e| e.0 == ped.from).count();
                let options = if back < k { k - back } else { k };
                let mut pick = rng.below(options);
                let mut chosen = edges[0];
                for e in &edges[..k] {
                    if options < k && e.0 == ped.from {
                        continue;
                    }
                    if pick == 0 {
                        chosen = *e;
                        break;
                    }
                    pick -= 1;
                }
                ped.from = ped.to;
                ped.to = chosen.0;
                ped.along = 0.0;
                ped.len = (lay.corner_pos(ped.to) - lay.corner_pos(ped.from)).norm();
                ped.cross = chosen.1;
                ped.isect = ped.from >> 2;
                ped.waiting = chosen.1.is_some();
            }
            ped.pos = ped_pos(lay, ped);
        }
    }

    /// The vehicle with this id (O(1)).
    pub fn vehicle(&self, id: u32) -> Option<&Vehicle> {
        self.vehicles.get(id as usize).filter(|v| v.id == id)
    }

    /// The pedestrian with this id (O(1)).
    pub fn pedestrian(&self, id: u32) -> Option<&Pedestrian> {
        self.pedestrians.get(id as usize).filter(|p| p.id == id)
    }

    /// The light at an intersection id.
    pub fn light(&self, intersection: usize) -> Option<&TrafficLight> {
        self.lights.get(intersection)
    }

    /// Mutable access to the light at an intersection id (e.g. to set `fault_until`).
    pub fn light_mut(&mut self, intersection: usize) -> Option<&mut TrafficLight> {
        self.lights.get_mut(intersection)
    }
}

fn ped_pos(lay: &Layout, ped: &Pedestrian) -> Vec2 {
    let a = lay.corner_pos(ped.from);
    let b = lay.corner_pos(ped.to);
    let f = if ped.len > 1e-9 { (ped.along / ped.len).clamp(0.0, 1.0) } else { 0.0 };
    a + (b - a) * f
}

/// Phase-1 update of one vehicle given the (already updated) position of its leader.
#[allow(clippy::too_many_arguments)]
fn advance_vehicle(
    v: &mut Vehicle,
    leader: Option<f64>,
    lay: &Layout,
    lights: &[TrafficLight],
    p: &TrafficParams,
    t_new: f64,
    h: f64,
    rng: &mut Rng,
) {
    if v.is_stalled(t_new) {
        v.speed = 0.0;
        return;
    }
    let d = v.dir as f64;
    let m = v.next;
    let mut hard = MAX_MOVE;
    let mut soft = f64::INFINITY;
    if let Some(ls) = leader {
        let gap = d * (ls - v.s);
        hard = hard.min((gap - MIN_GAP_M).max(0.0));
        soft = soft.min(gap - QUEUE_GAP);
    }
    let s_stop = lay.stop_s(v.axis, m, v.dir);
    let to_stop = d * (s_stop - v.s);
    let light = &lights[lay.isect(v.axis, v.road, m)];
    let faulted = light.is_faulted(t_new);
    let mut stopping_for_fault = false;
    if to_stop >= -1e-9 {
        let must = if faulted {
            !v.cleared
        } else {
            match light.signal(p, t_new, v.axis) {
                Signal::Green => false,
                Signal::Red => true,
                Signal::Yellow => to_stop >= v.speed * v.speed / (2.0 * BRAKE) - 1e-9,
            }
        };
        if must {
            hard = hard.min(to_stop.max(0.0));
            soft = soft.min(to_stop);
            stopping_for_fault = faulted;
        }
    }
    let mut v_cap = v.vmax;
    if let Some(tt) = lay.turn_target(v.axis, v.road, v.dir, m, v.turn) {
        let to_turn = d * (tt.s_turn - v.s);
        hard = hard.min(to_turn.max(0.0));
        v_cap = v_cap.min((TURN_SPEED.min(v.vmax).powi(2) + 2.0 * BRAKE * to_turn.max(0.0)).sqrt());
    }
    if soft.is_finite() {
        v_cap = v_cap.min((2.0 * BRAKE * soft.max(0.0)).sqrt());
    }
    let v0 = v.speed;
    let v1 = if v_cap > v0 { (v0 + ACCEL * h).min(v_cap) } else { (v0 - BRAKE_MAX * h).max(v_cap) };
    let want = 0.5 * (v0 + v1) * h;
    let mv = want.min(hard).max(0.0);
    v.s += d * mv;
    v.speed = if mv < want - 1e-12 { v1.min(mv / h) } else { v1 };
    if stopping_for_fault {
        if d * (s_stop - v.s) < 0.5 && v.speed < 0.1 {
            match v.wait_since {
                None => v.wait_since = Some(t_new),
                Some(t0) if t_new - t0 >= ALL_WAY_STOP_S - 1e-9 => v.cleared = true,
                _ => {}
            }
        } else {
            v.wait_since = None;
        }
    }
    // Passed the centre of the intersection going straight: aim for the next one.
    if v.turn == Turn::Straight && d * (v.s - lay.cross(v.axis)[m]) > 0.0 {
        let ahead = m as i64 + v.dir as i64;
        if ahead >= 0 && (ahead as usize) < lay.n {
            v.next = ahead as usize;
            v.turn = lay.choose_turn(v.axis, v.road, v.dir, v.next, rng);
            v.wait_since = None;
            v.cleared = false;
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;
    use citymap::city::CityParams;

    fn city() -> City {
        City::generate(&CityParams::default(), 42)
    }

    fn spawn(city: &City, params: &TrafficParams, seed: u64) -> (Traffic, Rng) {
        let mut rng = Rng::new(seed);
        let t = Traffic::spawn(city, params, &mut rng);
        (t, rng)
    }

    /// Stop-line status of a vehicle: (lane key, next intersection, upstream-or-at line).
    fn line_state(lay: &Layout, v: &Vehicle) -> (usize, usize, bool) {
        let s_stop = lay.stop_s(v.axis, v.next, v.dir);
        (lay.lane_key(v.axis, v.road, v.dir), v.next, v.dir as f64 * (s_stop - v.s) >= -1e-9)
    }

    fn check_lane_gaps(lay: &Layout, sut: &Traffic) {
        let mut by_lane: Vec<Vec<f64>> = vec![Vec::new(); 4 * lay.n];
        for v in &sut.vehicles {
            by_lane[lay.lane_key(v.axis, v.road, v.dir)].push(v.s);
        }
        for lane in &mut by_lane {
            lane.sort_by(f64::total_cmp);
            for w in lane.windows(2) {
                assert!(w[1] - w[0] >= MIN_GAP_M - 1e-9, "gap {} at t={}", w[1] - w[0], sut.t);
            }
        }
    }

    #[test]
    fn signals_cycle_green_yellow_red_and_never_give_both_axes_green() {
        let p = TrafficParams::default();
        let sut = TrafficLight { intersection: 0, pos: v2(50.0, 50.0), offset_s: 7.0, fault_until: 0.0 };
        let mut seen = [0usize; 3];
        let mut t = 0.0;
        while t < 120.0 {
            let ns = sut.signal(&p, t, Axis::NorthSouth);
            let ew = sut.signal(&p, t, Axis::EastWest);
            assert!(ns == Signal::Red || ew == Signal::Red, "t={t}");
            seen[ns as usize] += 1;
            t += 0.05;
        }
        assert!(seen.iter().all(|&c| c > 0));
        // 25 s green, 3 s yellow, 2 s all-red per axis, offset 7 s.
        assert_eq!(sut.signal(&p, 0.0, Axis::NorthSouth), Signal::Green);
        assert_eq!(sut.signal(&p, 19.0, Axis::NorthSouth), Signal::Yellow);
        assert_eq!(sut.signal(&p, 22.0, Axis::NorthSouth), Signal::Red);
        assert_eq!(sut.signal(&p, 22.0, Axis::EastWest), Signal::Red);
        assert_eq!(sut.signal(&p, 24.0, Axis::EastWest), Signal::Green);
        let dark = TrafficLight { fault_until: 100.0, ..sut };
        assert!(dark.is_faulted(50.0) && !dark.is_faulted(100.0));
        assert_eq!(dark.signal(&p, 0.0, Axis::NorthSouth), Signal::Red);
        assert_eq!(dark.signal(&p, 0.0, Axis::EastWest), Signal::Red);
    }

    #[test]
    fn spawn_places_the_requested_entities_on_lanes_and_sidewalks() {
        let city = city();
        let (sut, _) = spawn(&city, &TrafficParams::default(), 1);
        assert_eq!(sut.lights.len(), 100);
        assert_eq!(sut.vehicles.len(), 120);
        assert_eq!(sut.pedestrians.len(), 400);
        for (i, v) in sut.vehicles.iter().enumerate() {
            assert_eq!(sut.vehicle(i as u32).unwrap().id, v.id);
            assert!(city.is_free(v.pos));
        }
        for p in &sut.pedestrians {
            assert!(city.is_free(p.pos));
            assert_eq!(sut.pedestrian(p.id).unwrap(), p);
        }
        assert!(sut.vehicle(120).is_none());
        let lay = Layout::from_city(&city).unwrap();
        check_lane_gaps(&lay, &sut);
    }

    #[test]
    fn the_same_seed_gives_identical_states_and_different_seeds_differ() {
        let city = city();
        let p = TrafficParams::default();
        let run = |seed| {
            let (mut sut, mut rng) = spawn(&city, &p, seed);
            for _ in 0..3000 {
                sut.step(&city, &p, 0.1, &mut rng);
            }
            sut
        };
        let a = run(1);
        let b = run(1);
        let c = run(2);
        assert_eq!(a, b);
        assert_ne!(a.vehicles, c.vehicles);
        assert_ne!(a.pedestrians, c.pedestrians);
        assert!((a.t - 300.0).abs() < 1e-6);
    }

    #[test]
    fn no_entity_is_ever_inside_a_building_or_off_the_map() {
        let city = City::generate(&CityParams::default(), 5);
        let p = TrafficParams { vehicles: 300, pedestrians: 600, ..TrafficParams::default() };
        let (mut sut, mut rng) = spawn(&city, &p, 3);
        for step in 0..6000 {
            sut.step(&city, &p, 0.1, &mut rng);
            if step % 5 == 0 {
                for v in &sut.vehicles {
                    assert!(city.is_free(v.pos), "vehicle {} at {:?}", v.id, v.pos);
                }
                for q in &sut.pedestrians {
                    assert!(city.is_free(q.pos), "pedestrian {} at {:?}", q.id, q.pos);
                }
            }
        }
    }

    #[test]
    fn vehicles_stop_at_red_lights() {
        let city = city();
        let lay = Layout::from_city(&city).unwrap();
        let p = TrafficParams { vehicles: 300, ..TrafficParams::default() };
        let (mut sut, mut rng) = spawn(&city, &p, 9);
        let mut crossings = 0;
        let mut waited_at_red = 0;
        for _ in 0..4000 {
            let before: Vec<_> = sut.vehicles.iter().map(|v| line_state(&lay, v)).collect();
            sut.step(&city, &p, 0.1, &mut rng);
            for (v, b) in sut.vehicles.iter().zip(&before) {
                let (lane, next, upstream) = *b;
                if !upstream {
                    continue;
                }
                let now = line_state(&lay, v);
                let crossed = now.0 != lane || now.1 != next || !now.2;
                let axis = if lane / 2 < lay.n { Axis::NorthSouth } else { Axis::EastWest };
                let road = (lane / 2) % lay.n;
                let sig = sut.lights[lay.isect(axis, road, next)].signal(&p, sut.t, axis);
                if crossed {
                    crossings += 1;
                    assert_ne!(sig, Signal::Red, "vehicle {} ran a red at t={}", v.id, sut.t);
                } else if sig == Signal::Red && v.speed == 0.0 {
                    waited_at_red += 1;
                }
            }
        }
        assert!(crossings > 500, "{crossings}");
        assert!(waited_at_red > 1000, "{waited_at_red}");
    }

    #[test]
    fn vehicles_accelerate_smoothly() {
        let city = city();
        let p = TrafficParams::default();
        let (mut sut, mut rng) = spawn(&city, &p, 4);
        for _ in 0..2000 {
            let before: Vec<f64> = sut.vehicles.iter().map(|v| v.speed).collect();
            sut.step(&city, &p, 0.1, &mut rng);
            for (v, b) in sut.vehicles.iter().zip(before) {
                assert!(v.speed - b <= ACCEL * 0.1 + 1e-9);
                assert!(v.speed <= p.vehicle_speed + 1e-9);
            }
        }
        assert!(sut.vehicles.iter().any(|v| v.speed > 5.0));
    }

    #[test]
    fn in_lane_gaps_never_drop_below_the_minimum() {
        let city = city();
        let lay = Layout::from_city(&city).unwrap();
        let p = TrafficParams { vehicles: 600, pedestrians: 0, ..TrafficParams::default() };
        let (mut sut, mut rng) = spawn(&city, &p, 12);
        assert_eq!(sut.vehicles.len(), 600);
        for _ in 0..3000 {
            sut.step(&city, &p, 0.1, &mut rng);
            check_lane_gaps(&lay, &sut);
        }
        // Queues do form: some vehicles stand close behind another.
        let mut by_lane: Vec<Vec<f64>> = vec![Vec::new(); 4 * lay.n];
        for v in &sut.vehicles {
            by_lane[lay.lane_key(v.axis, v.road, v.dir)].push(v.s);
        }
        let close = by_lane
            .iter_mut()
            .map(|l| {
                l.sort_by(f64::total_cmp);
                l.windows(2).filter(|w| w[1] - w[0] < QUEUE_GAP + 0.5).count()
            })
            .sum::<usize>();
        assert!(close > 10, "{close}");
    }

    #[test]
    fn a_stalled_vehicle_stands_still_and_the_ones_behind_queue() {
        let city = city();
        let lay = Layout::from_city(&city).unwrap();
        let p = TrafficParams { vehicles: 400, pedestrians: 0, ..TrafficParams::default() };
        let (mut sut, mut rng) = spawn(&city, &p, 21);
        // Stall a vehicle in the middle of a block on its lane.
        let id = sut
            .vehicles
            .iter()
            .position(|v| {
                let c = lay.cross(v.axis)[v.next];
                let dd = v.dir as f64 * (c - v.s);
                dd > 60.0 && dd < 80.0
            })
            .unwrap();
        sut.vehicles[id].stalled_until = 200.0;
        let pos = sut.vehicles[id].pos;
        let lane = lay.lane_key(sut.vehicles[id].axis, sut.vehicles[id].road, sut.vehicles[id].dir);
        for _ in 0..1800 {
            sut.step(&city, &p, 0.1, &mut rng);
            assert_eq!(sut.vehicles[id].pos, pos);
            assert_eq!(sut.vehicles[id].speed, 0.0);
        }
        let me = &sut.vehicles[id];
        let d = me.dir as f64;
        let mut behind: Vec<&Vehicle> = sut
            .vehicles
            .iter()
            .filter(|v| lay.lane_key(v.axis, v.road, v.dir) == lane && d * (me.s - v.s) > 0.0)
            .collect();
        behind.sort_by(|a, b| (d * b.s).total_cmp(&(d * a.s)));
        assert!(behind.len() >= 2, "{}", behind.len());
        let gap1 = d * (me.s - behind[0].s);
        let gap2 = d * (behind[0].s - behind[1].s);
        assert!((MIN_GAP_M - 1e-9..=QUEUE_GAP + 0.5).contains(&gap1), "{gap1}");
        assert!((MIN_GAP_M - 1e-9..=QUEUE_GAP + 0.5).contains(&gap2), "{gap2}");
        assert!(behind[0].speed < 0.1 && behind[1].speed < 0.1);
        // Once the stall ends it drives off again.
        for _ in 0..300 {
            sut.step(&city, &p, 0.1, &mut rng);
        }
        assert_ne!(sut.vehicles[id].pos, pos);
    }

    #[test]
    fn a_faulted_light_acts_as_an_all_way_stop() {
        let city = city();
        let lay = Layout::from_city(&city).unwrap();
        let p = TrafficParams { vehicles: 300, ..TrafficParams::default() };
        let (mut sut, mut rng) = spawn(&city, &p, 17);
        for l in &mut sut.lights {
            l.fault_until = 1e9;
        }
        let mut rest_since: Vec<Option<f64>> = vec![None; sut.vehicles.len()];
        let mut crossings = [0usize; 2];
        for _ in 0..3000 {
            let before: Vec<_> = sut.vehicles.iter().map(|v| line_state(&lay, v)).collect();
            sut.step(&city, &p, 0.1, &mut rng);
            for (i, v) in sut.vehicles.iter().enumerate() {
                let (lane, next, upstream) = before[i];
                let now = line_state(&lay, v);
                if upstream && (now.0 != lane || now.1 != next || !now.2) {
                    let axis = if lane / 2 < lay.n { Axis::NorthSouth } else { Axis::EastWest };
                    let since = rest_since[i].expect("crossed a dark light without stopping");
                    assert!(sut.t - since >= ALL_WAY_STOP_S - 0.05, "waited only {}", sut.t - since);
                    crossings[(axis == Axis::EastWest) as usize] += 1;
                }
                let (_, _, up) = line_state(&lay, v);
                let to_stop = v.dir as f64 * (lay.stop_s(v.axis, v.next, v.dir) - v.s);
                if up && to_stop < 0.5 && v.speed < 0.1 {
                    rest_since[i].get_or_insert(sut.t);
                } else {
                    rest_since[i] = None;
                }
            }
        }
        // Traffic keeps flowing on both axes although every light shows red.
        assert!(crossings[0] > 50 && crossings[1] > 50, "{crossings:?}");
    }

    #[test]
    fn pedestrians_never_step_onto_a_crosswalk_against_the_signal() {
        let city = city();
        let p = TrafficParams { pedestrians: 800, ..TrafficParams::default() };
        let (mut sut, mut rng) = spawn(&city, &p, 5);
        let mut started = 0;
        let mut waiting_seen = 0;
        for _ in 0..4000 {
            let before: Vec<_> = sut.pedestrians.iter().map(|q| (q.crossing(), q.from, q.to)).collect();
            sut.step(&city, &p, 0.1, &mut rng);
            for (q, b) in sut.pedestrians.iter().zip(&before) {
                if let Some((ix, axis)) = q.crossing()
                    && (b.0.is_none() || (b.1, b.2) != (q.from, q.to))
                {
                    started += 1;
                    assert_eq!(sut.lights[ix].signal(&p, sut.t, axis), Signal::Green, "ped {} at t={}", q.id, sut.t);
                }
                if q.is_waiting() {
                    waiting_seen += 1;
                    assert_eq!(q.pos, city_corner(&city, q.from));
                }
            }
        }
        assert!(started > 300, "{started}");
        assert!(waiting_seen > 1000, "{waiting_seen}");
    }

    fn city_corner(city: &City, c: u32) -> Vec2 {
        Layout::from_city(city).unwrap().corner_pos(c)
    }

    #[test]
    fn pedestrians_stay_on_sidewalk_lines_and_held_ones_stand_still() {
        let city = city();
        let lay = Layout::from_city(&city).unwrap();
        let p = TrafficParams::default();
        let (mut sut, mut rng) = spawn(&city, &p, 6);
        sut.pedestrians[3].hold_until = 50.0;
        let held = sut.pedestrians[3].pos;
        for _ in 0..1000 {
            sut.step(&city, &p, 0.1, &mut rng);
            if sut.t < 50.0 - 1e-9 {
                assert_eq!(sut.pedestrians[3].pos, held);
            }
            for q in &sut.pedestrians {
                let on_x = lay.xs.iter().any(|x| ((q.pos.x - x).abs() - lay.sw).abs() < 1e-6);
                let on_y = lay.ys.iter().any(|y| ((q.pos.y - y).abs() - lay.sw).abs() < 1e-6);
                assert!(on_x || on_y, "{:?}", q.pos);
            }
        }
        assert_ne!(sut.pedestrians[3].pos, held);
    }

    #[test]
    fn vehicles_keep_to_the_right_and_never_leave_the_road_grid() {
        let city = city();
        let lay = Layout::from_city(&city).unwrap();
        let p = TrafficParams::default();
        let (mut sut, mut rng) = spawn(&city, &p, 8);
        for _ in 0..3000 {
            sut.step(&city, &p, 0.1, &mut rng);
            for v in &sut.vehicles {
                let right = v2(v.heading.y, -v.heading.x);
                let centre = match v.axis {
                    Axis::NorthSouth => v2(lay.xs[v.road], v.pos.y),
                    Axis::EastWest => v2(v.pos.x, lay.ys[v.road]),
                };
                assert!(((v.pos - centre).dot(&right) - 5.0).abs() < 1e-9);
                let c = lay.cross(v.axis);
                assert!(v.s >= c[0] - 10.0 && v.s <= c[lay.n - 1] + 10.0, "{:?}", v.pos);
            }
        }
    }

    #[test]
    fn silly_inputs_do_not_panic() {
        let city = City::generate(&CityParams { size_m: 150.0, street_spacing_m: 75.0, ..CityParams::default() }, 1);
        let p = TrafficParams {
            vehicles: 100_000,
            pedestrians: 50,
            green_s: f64::NAN,
            yellow_s: -3.0,
            all_red_s: f64::INFINITY,
            vehicle_speed: 1e9,
            pedestrian_speed: -1.0,
        };
        let (mut sut, mut rng) = spawn(&city, &p, 1);
        for dt in [0.1, -1.0, f64::NAN, 0.0, 7.3, 1e-9] {
            sut.step(&city, &p, dt, &mut rng);
        }
        for v in &sut.vehicles {
            assert!(city.is_free(v.pos));
        }
        // A traffic state stepped with a mismatched city just advances time.
        let other = City::generate(&CityParams { street_spacing_m: 50.0, ..CityParams::default() }, 1);
        let t = sut.t;
        sut.step(&other, &p, 1.0, &mut rng);
        assert!((sut.t - t - 1.0).abs() < 1e-9);
    }

    #[test]
    #[ignore]
    fn step_cost_at_defaults() {
        let city = city();
        let p = TrafficParams::default();
        let (mut sut, mut rng) = spawn(&city, &p, 1);
        for _ in 0..500 {
            sut.step(&city, &p, 0.1, &mut rng);
        }
        // Best and median of 40 batches of 100 steps (the box may be shared).
        let mut per: Vec<f64> = (0..40)
            .map(|_| {
                let t0 = std::time::Instant::now();
                for _ in 0..100 {
                    sut.step(&city, &p, 0.1, &mut rng);
                }
                t0.elapsed().as_secs_f64() / 100.0 * 1e6
            })
            .collect();
        per.sort_by(f64::total_cmp);
        println!(
            "Traffic::step (120 vehicles, 400 pedestrians, 100 lights), best/median: {:.1}/{:.1} us",
            per[0], per[20]
        );
    }
}
