//! Occupancy grid, geodesic distance fields and line of sight.
//!
//! The grid covers `[0, nx·cell] × [0, ny·cell]` in map metres (origin at the south-west
//! corner, x east, y north). Cells are stored row-major: `index = iy * nx + ix`.
//! Everything here is pure, allocation-light and never panics on any input
//! (non-finite points are simply "outside the map").

use crate::geom::{Vec2, finite, v2};

/// Upper bound on the number of cells along one axis; larger requests get coarser cells.
const MAX_CELLS_PER_AXIS: usize = 4096;

/// Relative tolerance (in segment parameter units) under which a grid traversal treats
/// an x- and a y-boundary crossing as simultaneous, i.e. as passing through a corner.
const CORNER_EPS: f64 = 1e-9;

/// Chain length followed by [`DistanceField::direction`] when the goal is not visible.
const DIRECTION_CHAIN: usize = 8;

/// An occupancy grid over the map.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// Cell edge length in metres (always finite and positive).
    pub cell: f64,
    /// Number of cells along x (at least 1).
    pub nx: usize,
    /// Number of cells along y (at least 1).
    pub ny: usize,
    /// Row-major occupancy, `index = iy * nx + ix`; `true` means blocked.
    pub blocked: Vec<bool>,
}

/// The 8-neighbourhood as `(dx, dy, diagonal)`; orthogonal moves first.
const NEIGHBOURS: [(i64, i64, bool); 8] = [
    (1, 0, false),
    (-1, 0, false),
    (0, 1, false),
    (0, -1, false),
    (1, 1, true),
    (-1, 1, true),
    (1, -1, true),
    (-1, -1, true),
];

impl Grid {
    /// An all-free grid covering `size_x × size_y` metres with square cells of `cell` metres.
    ///
    /// Non-finite or non-positive inputs are replaced by sane values (cell 1 m, one cell
    /// per axis); cells are enlarged if more than 4096 would be needed along an axis.
    pub fn new(size_x: f64, size_y: f64, cell: f64) -> Grid {
        let mut cell = if cell.is_finite() && cell > 0.0 { cell } else { 1.0 };
        let sx = if size_x.is_finite() && size_x > 0.0 { size_x } else { cell };
        let sy = if size_y.is_finite() && size_y > 0.0 { size_y } else { cell };
        cell = cell.max(sx / MAX_CELLS_PER_AXIS as f64).max(sy / MAX_CELLS_PER_AXIS as f64);
        let count = |s: f64| ((s / cell).ceil() as usize).clamp(1, MAX_CELLS_PER_AXIS);
        let (nx, ny) = (count(sx), count(sy));
        Grid { cell, nx, ny, blocked: vec![false; nx * ny] }
    }

    /// The cell containing `p`, or `None` when `p` is outside the grid or not finite.
    /// Points on the far (east / north) border belong to the last cell.
    pub fn cell_of(&self, p: Vec2) -> Option<(usize, usize)> {
        if !finite(p) {
            return None;
        }
        let fx = p.x / self.cell;
        let fy = p.y / self.cell;
        if fx < 0.0 || fy < 0.0 || fx > self.nx as f64 || fy > self.ny as f64 {
            return None;
        }
        Some(((fx as usize).min(self.nx - 1), (fy as usize).min(self.ny - 1)))
    }

    /// The centre of cell `(ix, iy)` in map metres (not range-checked).
    pub fn centre(&self, ix: usize, iy: usize) -> Vec2 {
        v2((ix as f64 + 0.5) * self.cell, (iy as f64 + 0.5) * self.cell)
    }

    /// True when the cell is blocked; cells outside the grid count as blocked.
    pub fn is_blocked_cell(&self, ix: usize, iy: usize) -> bool {
        if ix >= self.nx || iy >= self.ny {
            return true;
        }
        self.blocked[iy * self.nx + ix]
    }

    /// Marks one cell blocked or free (out-of-range cells are ignored).
    pub fn set_blocked(&mut self, ix: usize, iy: usize, blocked: bool) {
        if ix < self.nx && iy < self.ny {
            self.blocked[iy * self.nx + ix] = blocked;
        }
    }

    /// Calls `visit(ix, iy)` for every cell the segment `a–b` touches, in order from `a`
    /// to `b` (Amanatides–Woo traversal). Where the segment passes exactly through a cell
    /// corner both side cells are visited too, so the traversal is conservative.
    /// Stops early and returns `false` as soon as `visit` returns `false`; also returns
    /// `false` (visiting nothing) when either endpoint is outside the grid.
    pub fn walk_segment(&self, a: Vec2, b: Vec2, mut visit: impl FnMut(usize, usize) -> bool) -> bool {
        let (Some((ax, ay)), Some((bx, by))) = (self.cell_of(a), self.cell_of(b)) else {
            return false;
        };
        if !visit(ax, ay) {
            return false;
        }
        let d = b - a;
        let (sx, tdx, mut tmx) = axis_setup(a.x, d.x, ax, self.cell);
        let (sy, tdy, mut tmy) = axis_setup(a.y, d.y, ay, self.cell);
        let (mut ix, mut iy) = (ax as i64, ay as i64);
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        let in_range = |x: i64, y: i64| x >= 0 && y >= 0 && x < nx && y < ny;
        let max_steps = ax.abs_diff(bx) + ay.abs_diff(by) + 4;
        for _ in 0..max_steps {
            if ix == bx as i64 && iy == by as i64 {
                return true;
            }
            let tmin = tmx.min(tmy);
            if tmin.is_nan() || tmin > 1.0 + CORNER_EPS {
                return true; // numerically at the end already
            }
            if (tmx - tmy).abs() <= CORNER_EPS {
                // Through a corner: be conservative and visit both side cells.
                if in_range(ix + sx, iy) && !visit((ix + sx) as usize, iy as usize) {
                    return false;
                }
                if in_range(ix, iy + sy) && !visit(ix as usize, (iy + sy) as usize) {
                    return false;
                }
                ix += sx;
                iy += sy;
                tmx += tdx;
                tmy += tdy;
            } else if tmx < tmy {
                ix += sx;
                tmx += tdx;
            } else {
                iy += sy;
                tmy += tdy;
            }
            if !in_range(ix, iy) {
                return true; // only happens at the far border at t ≈ 1
            }
            if !visit(ix as usize, iy as usize) {
                return false;
            }
        }
        true
    }

    /// True when the segment `a–b` lies inside the grid and crosses no blocked cell
    /// (exact grid traversal, conservative at corners).
    pub fn line_of_sight(&self, a: Vec2, b: Vec2) -> bool {
        self.walk_segment(a, b, |ix, iy| !self.blocked[iy * self.nx + ix])
    }

    /// The nearest free location to `p`: `p` itself when its cell is free, otherwise the
    /// centre of the free cell whose centre is nearest to `p` (searched ring by ring).
    /// Points outside the grid are first clamped onto it. `None` when `p` is not finite
    /// or no cell is free.
    pub fn nearest_free(&self, p: Vec2) -> Option<Vec2> {
        if !finite(p) {
            return None;
        }
        let q = v2(p.x.clamp(0.0, self.nx as f64 * self.cell), p.y.clamp(0.0, self.ny as f64 * self.cell));
        let (cx, cy) = self.cell_of(q)?;
        if !self.is_blocked_cell(cx, cy) {
            return Some(q);
        }
        let (cx, cy) = (cx as i64, cy as i64);
        let mut best: Option<(f64, Vec2)> = None;
        let max_r = self.nx.max(self.ny) as i64;
        for r in 1..=max_r {
            if let Some((bd, _)) = best
                && (r as f64 - 0.5) * self.cell > bd
            {
                break;
            }
            let mut consider = |x: i64, y: i64| {
                if x < 0 || y < 0 || x >= self.nx as i64 || y >= self.ny as i64 {
                    return;
                }
                let (x, y) = (x as usize, y as usize);
                if self.blocked[y * self.nx + x] {
                    return;
                }
                let c = self.centre(x, y);
                let d = (c - q).norm();
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, c));
                }
            };
            for x in cx - r..=cx + r {
                consider(x, cy - r);
                consider(x, cy + r);
            }
            for y in cy - r + 1..=cy + r - 1 {
                consider(cx - r, y);
                consider(cx + r, y);
            }
        }
        best.map(|(_, c)| c)
    }

    /// True when moving from cell `(ix, iy)` by `(dx, dy)` is an allowed 8-connected move:
    /// the target is free and, for diagonals, both orthogonal neighbours are free too.
    fn move_ok(&self, ix: usize, iy: usize, dx: i64, dy: i64, diagonal: bool) -> Option<usize> {
        let x = ix as i64 + dx;
        let y = iy as i64 + dy;
        if x < 0 || y < 0 || x >= self.nx as i64 || y >= self.ny as i64 {
            return None;
        }
        let (x, y) = (x as usize, y as usize);
        if self.blocked[y * self.nx + x] {
            return None;
        }
        if diagonal && (self.blocked[iy * self.nx + x] || self.blocked[y * self.nx + ix]) {
            return None;
        }
        Some(y * self.nx + x)
    }
}

/// The bucket (of width `width`) of distance `d` reached from bucket `from`: always one or
/// two buckets later, whatever the rounding of `d / width`.
fn bucket_after(d: f64, width: f64, from: usize) -> usize {
    let b = (d / width) as usize;
    b.clamp(from + 1, from + 2)
}

/// Amanatides–Woo set-up for one axis: (step, t per cell, t of the first boundary).
fn axis_setup(a: f64, d: f64, i: usize, cell: f64) -> (i64, f64, f64) {
    if d > 0.0 {
        (1, cell / d, ((i + 1) as f64 * cell - a) / d)
    } else if d < 0.0 {
        (-1, -cell / d, (i as f64 * cell - a) / d)
    } else {
        (0, f64::INFINITY, f64::INFINITY)
    }
}

/// Geodesic distance (metres) from every free cell to one goal, through free cells.
#[derive(Clone, Debug, PartialEq)]
pub struct DistanceField {
    goal: Vec2,
    cell: f64,
    /// The grid's size (cell indices are the grid's, `iy · nx + ix`).
    nx: usize,
    ny: usize,
    /// The window searched and stored: cells `ox .. ox + wx` × `oy .. oy + wy` (the whole
    /// grid unless the search was bounded); every cell outside it is at +∞.
    ox: usize,
    oy: usize,
    wx: usize,
    wy: usize,
    /// Per-cell distance over the window (`(iy − oy) · wx + ix − ox`), `f64::INFINITY` for
    /// blocked or unreachable cells.
    dist: Vec<f64>,
    /// The cell the search was seeded from (`None`: nothing reachable).
    seed: Option<usize>,
}

impl DistanceField {
    /// Dijkstra over the 8-connected free cells of `grid` (diagonal moves only when both
    /// orthogonal neighbours are free). The goal's cell starts at `|goal − centre|`; when
    /// that cell is blocked (or the goal lies outside the grid) the search is seeded from
    /// the nearest free cell with the straight distance to the goal added.
    /// Unreachable cells hold `f64::INFINITY`.
    pub fn compute(grid: &Grid, goal: Vec2) -> DistanceField {
        Self::compute_within(grid, goal, f64::INFINITY)
    }

    /// [`DistanceField::compute`], with the search stopped at `max_m` metres: cells farther
    /// than that hold `f64::INFINITY` as if unreachable (the seed cell keeps its distance),
    /// and only the square around the goal that the search can reach is stored, so the cost
    /// grows with the disc searched, not with the map. `max_m = ∞` is `compute`, exactly.
    pub fn compute_within(grid: &Grid, goal: Vec2, max_m: f64) -> DistanceField {
        let (mut field, (sx, sy)) = match Self::seeded(grid, goal, max_m) {
            Ok(seeded) => seeded,
            Err(unreachable) => return unreachable,
        };
        let (nx, ox, oy, wx, wy) = (grid.nx, field.ox, field.oy, field.wx, field.wy);
        let s = (sy - oy) * wx + (sx - ox);
        let orth = grid.cell;
        let diag = grid.cell * std::f64::consts::SQRT_2;
        // Work on a copy padded with a blocked border so neighbours need no bounds checks.
        // Blocked cells hold −1, so that `nd < pd[j]` alone rejects them, and "free" is
        // `pd ≥ 0` (free cells hold a distance or +∞).
        const BLOCKED: f64 = -1.0;
        let pw = wx + 2;
        let mut pd = vec![BLOCKED; pw * (wy + 2)];
        for iy in 0..wy {
            let row = &mut pd[(iy + 1) * pw + 1..(iy + 1) * pw + 1 + wx];
            let grow = (oy + iy) * nx + ox;
            for (ix, c) in row.iter_mut().enumerate() {
                if !grid.blocked[grow + ix] {
                    *c = f64::INFINITY;
                }
            }
        }
        let pw_i = pw as isize;
        let orth_moves = [1isize, -1, pw_i, -pw_i];
        // (diagonal offset, its two orthogonal components)
        let diag_moves =
            [(pw_i + 1, 1isize, pw_i), (pw_i - 1, -1, pw_i), (-pw_i + 1, 1, -pw_i), (-pw_i - 1, -1, -pw_i)];
        // Dial's bucket queue: buckets `orth` metres wide. Every edge is at least `orth` long,
        // so relaxing a cell of bucket b only reaches buckets b+1 and b+2 (diagonal); by the
        // time bucket b is processed, all of its cells hold their final distance (and a
        // processed cell can never be improved again). Exact, and O(1) per push and pop; four
        // ring slots suffice. A cell pushed twice is skipped the second time by `done`.
        let ps = (sy - oy + 1) * pw + (sx - ox) + 1;
        pd[ps] = field.dist[s];
        let mut done = vec![false; pd.len()];
        let mut ring: [Vec<u32>; 4] = std::array::from_fn(|_| Vec::with_capacity(256));
        ring[0].push(ps as u32);
        let mut pending = 1usize;
        let mut b = 0usize;
        let mut current: Vec<u32> = Vec::with_capacity(256);
        while pending > 0 {
            std::mem::swap(&mut current, &mut ring[b % 4]);
            pending -= current.len();
            for &c in &current {
                let idx = c as usize;
                if std::mem::replace(&mut done[idx], true) {
                    continue;
                }
                let d = pd[idx];
                let nd = d + orth;
                if nd > max_m {
                    continue;
                }
                for o in orth_moves {
                    let j = idx.wrapping_add_signed(o);
                    if nd < pd[j] {
                        pd[j] = nd;
                        ring[bucket_after(nd, orth, b) % 4].push(j as u32);
                        pending += 1;
                    }
                }
                let nd = d + diag;
                if nd > max_m {
                    continue;
                }
                for (o, a, bb) in diag_moves {
                    let j = idx.wrapping_add_signed(o);
                    if nd < pd[j] && pd[idx.wrapping_add_signed(a)] >= 0.0 && pd[idx.wrapping_add_signed(bb)] >= 0.0 {
                        pd[j] = nd;
                        ring[bucket_after(nd, orth, b) % 4].push(j as u32);
                        pending += 1;
                    }
                }
            }
            current.clear();
            b += 1;
        }
        for c in pd.iter_mut() {
            if *c < 0.0 {
                *c = f64::INFINITY;
            }
        }
        for iy in 0..wy {
            let row = (iy + 1) * pw + 1;
            field.dist[iy * wx..(iy + 1) * wx].copy_from_slice(&pd[row..row + wx]);
        }
        field
    }

    /// The field before the search: its window (the square a search bounded by `max_m` can
    /// reach from the seed, two cells wider; the whole grid when unbounded) at +∞ but for the
    /// seed cell, and the seed cell; or, when nothing is reachable, the finished field.
    fn seeded(grid: &Grid, goal: Vec2, max_m: f64) -> Result<(DistanceField, (usize, usize)), DistanceField> {
        let (nx, ny) = (grid.nx, grid.ny);
        let mut field =
            DistanceField { goal, cell: grid.cell, nx, ny, ox: 0, oy: 0, wx: nx, wy: ny, dist: Vec::new(), seed: None };
        let seed = if finite(goal) {
            match grid.cell_of(goal) {
                Some((x, y)) if !grid.is_blocked_cell(x, y) => Some((x, y)),
                _ => grid.nearest_free(goal).and_then(|p| grid.cell_of(p)),
            }
        } else {
            None
        };
        let Some((sx, sy)) = seed.filter(|&(x, y)| !grid.is_blocked_cell(x, y)) else {
            field.dist = vec![f64::INFINITY; nx * ny];
            return Err(field);
        };
        // A bounded search stays within max_m of the seed's centre (every step is at least a
        // cell long).
        if max_m.is_finite() {
            let r = ((max_m.max(0.0) / grid.cell).ceil() as usize).saturating_add(2);
            field.ox = sx.saturating_sub(r);
            field.oy = sy.saturating_sub(r);
            field.wx = sx.saturating_add(r + 1).min(nx) - field.ox;
            field.wy = sy.saturating_add(r + 1).min(ny) - field.oy;
        }
        field.dist = vec![f64::INFINITY; field.wx * field.wy];
        let s = (sy - field.oy) * field.wx + (sx - field.ox);
        field.seed = Some(sy * nx + sx);
        field.dist[s] = (goal - grid.centre(sx, sy)).norm();
        Ok((field, (sx, sy)))
    }

    /// The stored distance of grid cell `(ix, iy)`: +∞ outside the window.
    fn at_xy(&self, ix: usize, iy: usize) -> f64 {
        if ix < self.ox || iy < self.oy || ix >= self.ox + self.wx || iy >= self.oy + self.wy {
            return f64::INFINITY;
        }
        self.dist[(iy - self.oy) * self.wx + (ix - self.ox)]
    }

    /// The stored distance of grid cell index `idx` (`iy · nx + ix`).
    fn at(&self, idx: usize) -> f64 {
        self.at_xy(idx % self.nx.max(1), idx / self.nx.max(1))
    }

    /// The goal this field leads to.
    pub fn goal(&self) -> Vec2 {
        self.goal
    }

    /// True when at least one cell can reach the goal.
    pub fn is_reachable(&self) -> bool {
        self.seed.is_some()
    }

    /// The stored distance of cell `(ix, iy)` (`f64::INFINITY` when blocked, unreachable
    /// or out of range).
    pub fn cell_distance(&self, ix: usize, iy: usize) -> f64 {
        if ix >= self.nx || iy >= self.ny {
            return f64::INFINITY;
        }
        self.at_xy(ix, iy)
    }

    /// Line of sight from `p` to the goal, where the goal's own cell may be blocked
    /// (a goal just outside a wall still counts as visible).
    fn sees_goal(&self, grid: &Grid, p: Vec2) -> bool {
        let gc = grid.cell_of(self.goal);
        grid.walk_segment(p, self.goal, |ix, iy| Some((ix, iy)) == gc || !grid.blocked[iy * grid.nx + ix])
    }

    /// Geodesic distance from `p` to the goal: bilinear interpolation of the four
    /// surrounding cell-centre values, ignoring non-finite ones (weights renormalised),
    /// never less than the straight-line distance. Within 3 cells of a visible goal it is
    /// exactly `|p − goal|`. `f64::INFINITY` when unreachable (or `p` is not finite).
    pub fn distance(&self, grid: &Grid, p: Vec2) -> f64 {
        if self.seed.is_none() || !finite(p) || !self.compatible(grid) {
            return f64::INFINITY;
        }
        let dg = (p - self.goal).norm();
        if dg <= 3.0 * self.cell && self.sees_goal(grid, p) {
            return dg;
        }
        let u = p.x / self.cell - 0.5;
        let v = p.y / self.cell - 0.5;
        let (u0, v0) = (u.floor(), v.floor());
        let (fu, fv) = (u - u0, v - v0);
        let (i0, j0) = (u0 as i64, v0 as i64);
        let mut sum = 0.0;
        let mut wsum = 0.0;
        let mut min_val = f64::INFINITY;
        for (di, dj, w) in
            [(0, 0, (1.0 - fu) * (1.0 - fv)), (1, 0, fu * (1.0 - fv)), (0, 1, (1.0 - fu) * fv), (1, 1, fu * fv)]
        {
            let (i, j) = (i0 + di, j0 + dj);
            if i < 0 || j < 0 || i >= self.nx as i64 || j >= self.ny as i64 {
                continue;
            }
            let val = self.at_xy(i as usize, j as usize);
            if val.is_finite() {
                sum += w * val;
                wsum += w;
                min_val = min_val.min(val);
            }
        }
        let r = if wsum > 1e-12 { sum / wsum } else { min_val };
        if r.is_finite() { r.max(dg) } else { f64::INFINITY }
    }

    /// The neighbour of `idx` with the smallest distance, if strictly smaller (the parent).
    fn parent(&self, grid: &Grid, idx: usize) -> Option<usize> {
        let (ix, iy) = (idx % self.nx, idx / self.nx);
        let mut best: Option<(f64, usize)> = None;
        for &(dx, dy, diagonal) in &NEIGHBOURS {
            if let Some(j) = grid.move_ok(ix, iy, dx, dy, diagonal) {
                let d = self.at(j);
                if d < self.at(idx) && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, j));
                }
            }
        }
        best.map(|(_, j)| j)
    }

    fn compatible(&self, grid: &Grid) -> bool {
        grid.nx == self.nx && grid.ny == self.ny && grid.blocked.len() == self.nx * self.ny
    }

    /// A unit vector from `p` along a shortest free path to the goal.
    ///
    /// With line of sight to the goal this is `(goal − p).normalize()`; otherwise the
    /// parent chain is followed from `p`'s cell for up to 8 cells and the farthest chain
    /// cell centre visible from `p` is aimed at. A direction is only returned when the
    /// first 1 m step along it enters no blocked cell and stays on the map. When `p`'s
    /// own cell is blocked (e.g. a point hugging a wall) the result points at the nearest
    /// free cell centre instead, so the caller can escape.
    /// `None` within 0.5 m of the goal, when unreachable, or when no safe direction exists.
    pub fn direction(&self, grid: &Grid, p: Vec2) -> Option<Vec2> {
        if self.seed.is_none() || !finite(p) || !self.compatible(grid) {
            return None;
        }
        let dg = (self.goal - p).norm();
        if dg <= 0.5 {
            return None;
        }
        let (cx, cy) = grid.cell_of(p)?;
        if grid.is_blocked_cell(cx, cy) {
            let q = grid.nearest_free(p)?;
            let (qx, qy) = grid.cell_of(q)?;
            if !self.cell_distance(qx, qy).is_finite() {
                return None;
            }
            let d = q - p;
            let n = d.norm();
            return if n > 1e-9 { Some(d / n) } else { None };
        }
        let start = cy * self.nx + cx;
        if !self.at(start).is_finite() {
            return None;
        }
        let step_ok = |d: Vec2| grid.line_of_sight(p, p + d);
        let aim = |target: Vec2| -> Option<Vec2> {
            let d = target - p;
            let n = d.norm();
            if n > 1e-9 && finite(d) {
                let u = d / n;
                if step_ok(u) {
                    return Some(u);
                }
            }
            None
        };
        if self.sees_goal(grid, p)
            && let Some(u) = aim(self.goal)
        {
            return Some(u);
        }
        let mut chain = [0usize; DIRECTION_CHAIN + 1];
        let mut len = 1;
        chain[0] = start;
        while len <= DIRECTION_CHAIN {
            match self.parent(grid, chain[len - 1]) {
                Some(j) => {
                    chain[len] = j;
                    len += 1;
                }
                None => break,
            }
        }
        for k in (0..len).rev() {
            let c = grid.centre(chain[k] % self.nx, chain[k] / self.nx);
            if grid.line_of_sight(p, c)
                && let Some(u) = aim(c)
            {
                return Some(u);
            }
        }
        // Fallback: any allowed neighbour, best distance first.
        let mut options: Vec<(f64, usize)> = NEIGHBOURS
            .iter()
            .filter_map(|&(dx, dy, diag)| grid.move_ok(cx, cy, dx, dy, diag))
            .map(|j| (self.at(j), j))
            .filter(|(d, _)| d.is_finite())
            .collect();
        options.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (_, j) in options {
            let c = grid.centre(j % self.nx, j / self.nx);
            if grid.line_of_sight(p, c)
                && let Some(u) = aim(c)
            {
                return Some(u);
            }
        }
        None
    }

    /// Waypoints from `from` to the goal: the parent chain from `from`'s cell (or from the
    /// nearest free cell when that one is blocked), simplified greedily by line of sight,
    /// ending at the goal. `from` itself is not included. Empty when unreachable.
    pub fn path(&self, grid: &Grid, from: Vec2) -> Vec<Vec2> {
        if self.seed.is_none() || !finite(from) || !self.compatible(grid) {
            return Vec::new();
        }
        let mut out = Vec::new();
        let mut cur = from;
        let start = match grid.cell_of(from) {
            Some((x, y)) if !grid.is_blocked_cell(x, y) => (x, y),
            _ => {
                let Some((x, y)) = grid.nearest_free(from).and_then(|q| grid.cell_of(q)) else {
                    return Vec::new();
                };
                cur = grid.centre(x, y);
                out.push(cur);
                (x, y)
            }
        };
        let mut idx = start.1 * self.nx + start.0;
        if !self.at(idx).is_finite() {
            return Vec::new();
        }
        let mut pts = Vec::new();
        for _ in 0..self.nx * self.ny {
            match self.parent(grid, idx) {
                Some(j) => {
                    pts.push(grid.centre(j % self.nx, j / self.nx));
                    idx = j;
                }
                None => break,
            }
        }
        pts.push(self.goal);
        let last = pts.len() - 1;
        let visible = |a: Vec2, k: usize, pts: &[Vec2]| {
            if k == last { self.sees_goal(grid, a) } else { grid.line_of_sight(a, pts[k]) }
        };
        let mut i = 0;
        while i < pts.len() {
            let mut j = i;
            while j < last && visible(cur, j + 1, &pts) {
                j += 1;
            }
            out.push(pts[j]);
            cur = pts[j];
            i = j + 1;
        }
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    /// A 100 × 100 grid of 10 m cells with one 8 × 8-cell block in the middle
    /// (x, y in [400, 480]).
    fn grid_with_block() -> Grid {
        let mut g = Grid::new(1000.0, 1000.0, 10.0);
        for iy in 40..48 {
            for ix in 40..48 {
                g.set_blocked(ix, iy, true);
            }
        }
        g
    }

    /// A grid that looks like a small city: 80 m blocks separated by 20 m roads.
    fn blocky_grid() -> Grid {
        let mut g = Grid::new(1000.0, 1000.0, 10.0);
        for by in 0..9 {
            for bx in 0..9 {
                for iy in 0..8 {
                    for ix in 0..8 {
                        g.set_blocked(6 + bx * 10 + ix, 6 + by * 10 + iy, true);
                    }
                }
            }
        }
        g
    }

    #[test]
    fn a_new_grid_is_all_free_and_has_the_requested_size() {
        let sut = Grid::new(1000.0, 500.0, 10.0);
        assert_eq!((sut.nx, sut.ny), (100, 50));
        assert!(sut.blocked.iter().all(|b| !b));
    }

    #[test]
    fn silly_grid_parameters_do_not_panic() {
        for (x, y, c) in [(f64::NAN, 1.0, 1.0), (0.0, 0.0, 0.0), (1e12, 1e12, 1e-9), (-5.0, 3.0, f64::INFINITY)] {
            let sut = Grid::new(x, y, c);
            assert!(sut.nx >= 1 && sut.ny >= 1 && sut.nx <= 4096 && sut.ny <= 4096);
            assert!(sut.cell.is_finite() && sut.cell > 0.0);
            let _ = sut.line_of_sight(v2(0.0, 0.0), v2(f64::NAN, 1.0));
            let _ = sut.nearest_free(v2(1e300, -1e300));
            let f = DistanceField::compute(&sut, v2(0.5, 0.5));
            let _ = f.direction(&sut, v2(f64::INFINITY, 0.0));
            let _ = f.path(&sut, v2(0.2, 0.7));
        }
    }

    #[test]
    fn cell_of_maps_points_and_rejects_outside_ones() {
        let sut = Grid::new(1000.0, 1000.0, 10.0);
        assert_eq!(sut.cell_of(v2(0.0, 0.0)), Some((0, 0)));
        assert_eq!(sut.cell_of(v2(15.0, 25.0)), Some((1, 2)));
        assert_eq!(sut.cell_of(v2(1000.0, 1000.0)), Some((99, 99)));
        assert_eq!(sut.cell_of(v2(-0.1, 5.0)), None);
        assert_eq!(sut.cell_of(v2(5.0, 1000.1)), None);
        assert_eq!(sut.cell_of(v2(f64::NAN, 5.0)), None);
        assert!(sut.is_blocked_cell(100, 0));
        assert_eq!(sut.centre(1, 2), v2(15.0, 25.0));
    }

    #[test]
    fn line_of_sight_is_blocked_by_an_occupied_cell_and_free_around_it() {
        let sut = grid_with_block();
        assert!(!sut.line_of_sight(v2(350.0, 445.0), v2(550.0, 445.0)));
        assert!(sut.line_of_sight(v2(350.0, 495.0), v2(550.0, 495.0)));
        assert!(!sut.line_of_sight(v2(350.0, 445.0), v2(-1.0, 445.0)));
    }

    #[test]
    fn line_of_sight_is_conservative_when_passing_exactly_through_a_corner() {
        let mut sut = Grid::new(100.0, 100.0, 10.0);
        sut.set_blocked(1, 0, true); // cell [10,20]×[0,10]
        // The diagonal from (5,5) to (25,25) passes through the corner (10,10), touching
        // the blocked cell's corner.
        assert!(!sut.line_of_sight(v2(5.0, 5.0), v2(25.0, 25.0)));
        let mut clear = Grid::new(100.0, 100.0, 10.0);
        clear.set_blocked(3, 0, true);
        assert!(clear.line_of_sight(v2(5.0, 5.0), v2(25.0, 25.0)));
    }

    #[test]
    fn nearest_free_returns_the_point_itself_or_a_free_cell_centre() {
        let sut = grid_with_block();
        assert_eq!(sut.nearest_free(v2(10.0, 10.0)), Some(v2(10.0, 10.0)));
        let q = sut.nearest_free(v2(402.0, 441.0)).unwrap();
        let (ix, iy) = sut.cell_of(q).unwrap();
        assert!(!sut.is_blocked_cell(ix, iy));
        assert_eq!(q, v2(395.0, 445.0));
    }

    #[test]
    fn distance_is_euclidean_in_open_space_along_axes_and_diagonals() {
        let g = Grid::new(1000.0, 1000.0, 10.0);
        let goal = v2(505.0, 505.0);
        let sut = DistanceField::compute(&g, goal);
        for p in [v2(905.0, 505.0), v2(505.0, 105.0), v2(805.0, 805.0), v2(205.0, 805.0), v2(515.0, 495.0)] {
            let d = sut.distance(&g, p);
            assert!((d - (p - goal).norm()).abs() < 1e-9, "{p:?}: {d}");
        }
        // Elsewhere the 8-connected metric over-estimates by at most ~8.3 %.
        for p in [v2(905.0, 705.0), v2(100.0, 130.0), v2(533.3, 517.7)] {
            let e = (p - goal).norm();
            let d = sut.distance(&g, p);
            assert!(d >= e - 1e-9 && d <= e * 1.083 + 1e-9, "{p:?}: {d} vs {e}");
        }
    }

    #[test]
    fn a_bounded_search_holds_the_full_distances_within_its_bound_and_infinity_beyond() {
        let mut rng = crate::rng::Rng::new(23);
        let mut g = Grid::new(600.0, 500.0, 10.0);
        for _ in 0..900 {
            g.set_blocked(rng.below(g.nx), rng.below(g.ny), true);
        }
        for (goal, max_m) in [(v2(300.0, 250.0), 120.0), (v2(15.0, 480.0), 200.0), (v2(590.0, 5.0), 0.0)] {
            let full = DistanceField::compute(&g, goal);
            let sut = DistanceField::compute_within(&g, goal, max_m);
            assert!(sut.dist.len() < full.dist.len(), "{goal:?}: the bounded field stores a window");
            for iy in 0..g.ny {
                for ix in 0..g.nx {
                    let d = full.cell_distance(ix, iy);
                    let seed = full.seed == Some(iy * g.nx + ix);
                    let want = if d <= max_m || seed { d } else { f64::INFINITY };
                    assert_eq!(sut.cell_distance(ix, iy).to_bits(), want.to_bits(), "({ix}, {iy}) from {goal:?}");
                }
            }
            for p in [goal + v2(30.0, 20.0), goal - v2(250.0, 0.0), v2(300.0, 10.0)] {
                let (d, b) = (full.distance(&g, p), sut.distance(&g, p));
                assert!(b == d || (b == f64::INFINITY || d <= b), "{p:?}: bounded {b} against {d}");
            }
        }
        let whole = DistanceField::compute_within(&g, v2(300.0, 250.0), f64::INFINITY);
        assert_eq!(whole, DistanceField::compute(&g, v2(300.0, 250.0)), "an unbounded search is compute, exactly");
    }

    #[test]
    fn bucket_queue_distances_equal_a_plain_heap_dijkstra_on_random_grids() {
        use std::cmp::Reverse;
        use std::collections::BinaryHeap;
        let mut rng = crate::rng::Rng::new(17);
        for round in 0..6 {
            let mut g = Grid::new(400.0, 300.0, 10.0);
            for _ in 0..(300 + 150 * round) {
                g.set_blocked(rng.below(g.nx), rng.below(g.ny), true);
            }
            let goal = v2(rng.range(0.0, 400.0), rng.range(0.0, 300.0));
            let sut = DistanceField::compute(&g, goal);
            // The reference: textbook Dijkstra from the same seed cell and seed distance.
            let mut want = vec![f64::INFINITY; g.nx * g.ny];
            let mut heap = BinaryHeap::new();
            if let Some(s) = sut.seed {
                want[s] = sut.dist[s];
                heap.push(Reverse((want[s].to_bits(), s)));
            }
            while let Some(Reverse((bits, i))) = heap.pop() {
                let d = f64::from_bits(bits);
                if d > want[i] {
                    continue;
                }
                for &(dx, dy, diagonal) in &NEIGHBOURS {
                    if let Some(j) = g.move_ok(i % g.nx, i / g.nx, dx, dy, diagonal) {
                        let nd = d + if diagonal { 10.0 * std::f64::consts::SQRT_2 } else { 10.0 };
                        if nd < want[j] {
                            want[j] = nd;
                            heap.push(Reverse((nd.to_bits(), j)));
                        }
                    }
                }
            }
            for (i, (got, want)) in sut.dist.iter().zip(&want).enumerate() {
                assert!(
                    got == want || (got - want).abs() < 1e-9,
                    "round {round}, cell {i}: bucket queue {got}, heap {want}"
                );
            }
        }
    }

    #[test]
    fn distance_is_never_below_the_straight_line() {
        let g = blocky_grid();
        let goal = v2(555.0, 345.0);
        let sut = DistanceField::compute(&g, goal);
        let mut rng = crate::rng::Rng::new(5);
        for _ in 0..2000 {
            let p = v2(rng.range(0.0, 1000.0), rng.range(0.0, 1000.0));
            let d = sut.distance(&g, p);
            assert!(d >= (p - goal).norm() - 1e-9);
        }
    }

    #[test]
    fn distance_detours_around_a_block() {
        let g = grid_with_block();
        let goal = v2(495.0, 445.0);
        let sut = DistanceField::compute(&g, goal);
        let p = v2(385.0, 445.0);
        let d = sut.distance(&g, p);
        // Straight line is 110 m; the way round the 80 m block is much longer.
        assert!(d > 150.0, "{d}");
        assert!(d < 250.0, "{d}");
        assert_eq!(sut.distance(&g, v2(445.0, 445.0)), f64::INFINITY);
    }

    #[test]
    fn distance_is_exact_near_a_visible_goal() {
        let g = grid_with_block();
        let goal = v2(333.0, 222.0);
        let sut = DistanceField::compute(&g, goal);
        let p = v2(350.0, 240.0);
        assert!((sut.distance(&g, p) - (p - goal).norm()).abs() < 1e-12);
    }

    #[test]
    fn a_goal_inside_a_block_is_seeded_from_the_nearest_free_cell() {
        let g = grid_with_block();
        let goal = v2(402.0, 441.0);
        let sut = DistanceField::compute(&g, goal);
        assert!(sut.is_reachable());
        let v = sut.cell_distance(39, 44);
        assert!((v - (goal - v2(395.0, 445.0)).norm()).abs() < 1e-12);
        assert!(sut.distance(&g, v2(100.0, 100.0)).is_finite());
    }

    #[test]
    fn unreachable_regions_have_infinite_distance_and_no_direction_or_path() {
        let mut g = Grid::new(100.0, 100.0, 10.0);
        for i in 0..10 {
            g.set_blocked(5, i, true);
        }
        let sut = DistanceField::compute(&g, v2(15.0, 15.0));
        let p = v2(85.0, 85.0);
        assert_eq!(sut.distance(&g, p), f64::INFINITY);
        assert_eq!(sut.direction(&g, p), None);
        assert!(sut.path(&g, p).is_empty());
    }

    #[test]
    fn direction_never_points_into_a_blocked_cell() {
        let g = blocky_grid();
        let sut = DistanceField::compute(&g, v2(555.0, 345.0));
        let mut rng = crate::rng::Rng::new(11);
        let mut checked = 0;
        for _ in 0..5000 {
            let p = v2(rng.range(0.0, 1000.0), rng.range(0.0, 1000.0));
            let Some((ix, iy)) = g.cell_of(p) else {
                continue;
            };
            if g.is_blocked_cell(ix, iy) {
                continue;
            }
            if let Some(d) = sut.direction(&g, p) {
                assert!((d.norm() - 1.0).abs() < 1e-9);
                assert!(g.line_of_sight(p, p + d), "{p:?} {d:?}");
                checked += 1;
            } else {
                assert!((p - sut.goal()).norm() <= 0.5);
            }
        }
        assert!(checked > 1000);
    }

    #[test]
    fn following_the_direction_reaches_the_goal() {
        let g = blocky_grid();
        let goal = v2(555.0, 345.0);
        let sut = DistanceField::compute(&g, goal);
        let mut p = v2(52.0, 951.0);
        let mut steps = 0;
        while let Some(d) = sut.direction(&g, p) {
            p += d;
            steps += 1;
            let (ix, iy) = g.cell_of(p).unwrap();
            assert!(!g.is_blocked_cell(ix, iy));
            assert!(steps < 3000, "stuck at {p:?}");
        }
        assert!((p - goal).norm() <= 0.5);
        let straight = (v2(52.0, 951.0) - goal).norm();
        assert!((steps as f64) < straight * 1.5);
    }

    #[test]
    fn direction_points_straight_at_a_visible_goal() {
        let g = grid_with_block();
        let goal = v2(100.0, 100.0);
        let sut = DistanceField::compute(&g, goal);
        let p = v2(300.0, 100.0);
        let d = sut.direction(&g, p).unwrap();
        assert!((d - v2(-1.0, 0.0)).norm() < 1e-12);
        assert_eq!(sut.direction(&g, v2(100.2, 100.2)), None);
    }

    #[test]
    fn path_waypoints_are_mutually_visible_and_end_at_the_goal() {
        let g = blocky_grid();
        let goal = v2(555.0, 345.0);
        let sut = DistanceField::compute(&g, goal);
        let from = v2(52.0, 951.0);
        let path = sut.path(&g, from);
        assert_eq!(*path.last().unwrap(), goal);
        let mut cur = from;
        for w in &path {
            assert!(g.line_of_sight(cur, *w), "{cur:?} -> {w:?}");
            cur = *w;
        }
        let len: f64 = std::iter::once(from)
            .chain(path.iter().copied())
            .collect::<Vec<_>>()
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .sum();
        assert!(len <= sut.distance(&g, from) + 1e-6, "{len}");
        assert!(path.len() < 12, "{}", path.len());
    }

    #[test]
    #[ignore]
    fn distance_field_compute_is_fast() {
        // Best and median of 30 batches of 20 computations (the box may be shared).
        let time = |g: &Grid| {
            let mut per: Vec<f64> = (0..30)
                .map(|b| {
                    let t0 = std::time::Instant::now();
                    let mut acc = 0.0;
                    for i in 0..20 {
                        let sut = DistanceField::compute(g, v2(55.0 + (b * 20 + i) as f64, 345.0));
                        acc += sut.cell_distance(0, 0);
                    }
                    assert!(acc.is_finite());
                    t0.elapsed().as_secs_f64() / 20.0 * 1e6
                })
                .collect();
            per.sort_by(f64::total_cmp);
            (per[0], per[15])
        };
        let (cb, cm) = time(&blocky_grid());
        let (ob, om) = time(&Grid::new(1000.0, 1000.0, 10.0));
        println!("DistanceField::compute 100x100 (best/median us): city {cb:.1}/{cm:.1}, open {ob:.1}/{om:.1}");
    }
}
