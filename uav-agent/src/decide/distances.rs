//! Geodesic distances and directions from the UAV, and the caches that keep the ticks
//! between re-plans cheap.
//!
//! The agent keeps one Dijkstra [`DistanceField`] computed *from its own position* and reads
//! every attractor's distance from it (distance is symmetric, so this equals a field per
//! task). It is renewed every `replan_ticks` ticks (staggered by UAV id), at the latest after
//! twice that, or as soon as the UAV has flown 0.2 cells per re-plan tick. Until then the
//! free points and distances of patrol cells and the UAV ends of paths are cached: the caches
//! hold exactly what would be computed again, so they change no result. With
//! `geodesic = false` (the "wall trap" ablation) distances are straight lines.

use std::collections::HashMap;
use std::sync::Arc;

use citymap::city::City;
use citymap::geom::{Vec2, v2};
use citymap::grid::DistanceField;
use citymap::scenario::FieldParams;
use ipc_types::{PATROL_CELLS, PATROL_GRID, TaskWire};

/// The UAV end of a path, and whether it is the whole path.
type PathTail = (Vec<Vec2>, bool);

/// With `[field] horizon_m`, the distance field is searched to this many horizons: a task
/// within the horizon in a straight line is reached through the streets within about 1.4 of
/// it (the grid's diagonal), so farther counts as out of reach.
const SEARCH_PER_HORIZON: f64 = 1.5;

/// Waypoints kept of each path's UAV end (the direction looks at the last 12).
const PATH_TAIL: usize = 24;

/// The sweep cells of one patrol task: their free points (found once) and their geodesic
/// distances, valid for the distance field computed at tick `stamp[c]`.
#[derive(Debug)]
struct PatrolCells {
    point: [Option<Vec2>; PATROL_CELLS],
    dist: [f64; PATROL_CELLS],
    stamp: [u64; PATROL_CELLS],
}

impl Default for PatrolCells {
    fn default() -> Self {
        Self { point: [None; PATROL_CELLS], dist: [f64::INFINITY; PATROL_CELLS], stamp: [u64::MAX; PATROL_CELLS] }
    }
}

/// One UAV's distances through free space and their caches.
#[derive(Debug)]
pub(super) struct Distances {
    /// The UAV's id (staggers the re-plans).
    id: u32,
    geodesic: bool,
    replan_ticks: u32,
    /// How far its distance field is searched (m; [`SEARCH_PER_HORIZON`] horizons; ∞ = all).
    search_m: f64,
    city: Arc<City>,
    /// Geodesic distance from (near) this UAV to everywhere, and when and where it was computed.
    from_me: Option<(u64, Vec2, DistanceField)>,
    /// Free points of patrol cells and their distances, by task.
    cell_points: HashMap<u32, Box<PatrolCells>>,
    /// The last [`PATH_TAIL`] waypoints of the path from a point back to this UAV's field
    /// goal, by the point's bits, for the field computed at tick `path_tails.0`.
    path_tails: (u64, HashMap<[u64; 2], PathTail>),
}

impl Distances {
    pub(super) fn new(id: u32, params: &FieldParams, city: Arc<City>) -> Self {
        Self {
            id,
            geodesic: params.geodesic,
            replan_ticks: params.replan_ticks,
            search_m: if params.horizon_m > 0.0 { SEARCH_PER_HORIZON * params.horizon_m } else { f64::INFINITY },
            city,
            from_me: None,
            cell_points: HashMap::new(),
            path_tails: (u64::MAX, HashMap::new()),
        }
    }

    /// Renew the distance field from `p` at `tick` when it is due (see the module doc), and
    /// keep the patrol-cell cache bounded.
    pub(super) fn refresh(&mut self, tick: u64, p: Vec2) {
        if self.geodesic {
            let stale = match &self.from_me {
                None => true,
                Some((t, at, _)) => {
                    // Staggered by id so that the swarm's re-plans do not all land on one tick.
                    let every = u64::from(self.replan_ticks);
                    // A UAV that has not left its spot keeps its distances: they are still exact.
                    let moved = (at - p).norm();
                    let due = tick >= t + every && (tick + u64::from(self.id)).is_multiple_of(every);
                    // Forced after flying 0.2 cells per re-plan tick (4 cells at the default 20).
                    (moved > 0.25 * self.city.grid.cell && (due || tick >= t + 2 * every))
                        || moved > 0.2 * every as f64 * self.city.grid.cell
                }
            };
            if stale {
                self.from_me = Some((tick, p, DistanceField::compute_within(&self.city.grid, p, self.search_m)));
            }
        }
        if self.cell_points.len() > 256 {
            self.cell_points.clear();
        }
    }

    /// Geodesic (or, in the ablation, Euclidean) distance from `p` to `q`.
    pub(super) fn distance(&self, p: Vec2, q: Vec2) -> f64 {
        match (&self.from_me, self.geodesic) {
            (Some((_, _, f)), true) => {
                let d = f.distance(&self.city.grid, q);
                if d.is_finite() { d } else { f64::INFINITY }
            }
            _ => (q - p).norm(),
        }
    }

    /// Direction of shortest free travel from `p` to `q`: straight when `q` is in line of
    /// sight; otherwise along the shortest path back from `q`, aiming at the farthest
    /// waypoint it can see (among the 12 nearest); from the strip along a wall, first out
    /// towards the nearest free cell.
    pub(super) fn direction(&mut self, p: Vec2, q: Vec2) -> Option<Vec2> {
        let straight = q - p;
        if straight.norm() < 0.5 {
            return None;
        }
        if !self.geodesic || self.city.grid.line_of_sight(p, q) {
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

    /// Call `each(point, distance)` for every cell of patrol `task` in `open` (a bit set of
    /// cells), in cell order, with the cell's free point and its distance from `p`.
    pub(super) fn patrol_cells(&mut self, task: &TaskWire, open: u64, p: Vec2, mut each: impl FnMut(Vec2, f64)) {
        let mut cells = self.cell_points.remove(&task.id).unwrap_or_default();
        for cell in 0..PATROL_CELLS {
            if open & (1u64 << cell) == 0 {
                continue;
            }
            let (q, dist) = self.cell_point(&mut cells, task, cell, p);
            each(q, dist);
        }
        self.cell_points.insert(task.id, cells);
    }

    /// The free point of sweep cell `cell` of `task` and its distance from this UAV (`p`).
    /// Both are cached: the point for good, the distance until the distance field is renewed.
    fn cell_point(&self, cells: &mut PatrolCells, task: &TaskWire, cell: usize, p: Vec2) -> (Vec2, f64) {
        let stamp = match (&self.from_me, self.geodesic) {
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
}
