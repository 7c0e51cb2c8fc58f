//! The seeded procedural city: a Manhattan grid of named avenues and streets, one
//! building per block (some blocks are parks), named landmarks and an occupancy grid.
//!
//! Layout (defaults): a 1000 × 1000 m map, street centrelines at `spacing/2 + i·spacing`
//! (50, 150, …, 950), 20 m wide roads, 80 × 80 m blocks between roads, each non-park block
//! holding one building inset 1 m from the road edges. The strips beyond the outermost
//! roads are open. Roads and parks are free space (UAVs fly above them).

use crate::geom::{Rect, Vec2, finite, v2};
use crate::grid::Grid;
use crate::rng::Rng;

/// Inset of a building from the road edge (m).
const BUILDING_INSET: f64 = 1.0;
/// How far outside a wall "just outside" is (m).
const WALL_EPS: f64 = 0.01;

/// Street names, south to north (the first ten are the default city's).
const STREET_NAMES: [&str; 20] = [
    "Ash", "Birch", "Cedar", "Elm", "Maple", "Oak", "Pine", "Spruce", "Walnut", "Willow", "Alder", "Beech", "Chestnut",
    "Cypress", "Hazel", "Hickory", "Linden", "Poplar", "Sycamore", "Yew",
];

/// Landmarks that sit on building blocks, in placement order.
const BUILDING_LANDMARKS: [&str; 9] = [
    "City Hall",
    "Central Station",
    "General Hospital",
    "Stadium",
    "University",
    "Harbor Market",
    "Museum",
    "Police HQ",
    "Fire Station",
];

/// Parameters of the generated city. Out-of-range values are clamped by
/// [`CityParams::sanitized`] (which [`City::generate`] applies).
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct CityParams {
    /// Edge of the square map in metres (default 1000; clamped to 100..=10000).
    pub size_m: f64,
    /// Distance between parallel road centrelines (default 100; 20..=size/2).
    pub street_spacing_m: f64,
    /// Road width (default 20; 4..=0.8·spacing).
    pub road_width_m: f64,
    /// Fraction of blocks that are parks (default 0.15; 0..=1).
    pub park_fraction: f64,
    /// Occupancy grid cell size (default 10; 1..=spacing, at least size/2000).
    pub grid_cell_m: f64,
}

impl Default for CityParams {
    fn default() -> Self {
        CityParams {
            size_m: 1000.0,
            street_spacing_m: 100.0,
            road_width_m: 20.0,
            park_fraction: 0.15,
            grid_cell_m: 10.0,
        }
    }
}

impl CityParams {
    /// A copy with every field clamped to a sane range (non-finite values take defaults).
    pub fn sanitized(&self) -> CityParams {
        let d = CityParams::default();
        let pick = |v: f64, def: f64| if v.is_finite() { v } else { def };
        let size_m = pick(self.size_m, d.size_m).clamp(100.0, 10_000.0);
        let street_spacing_m = pick(self.street_spacing_m, d.street_spacing_m).clamp(20.0, size_m / 2.0);
        let road_width_m = pick(self.road_width_m, d.road_width_m).clamp(4.0, 0.8 * street_spacing_m);
        let park_fraction = pick(self.park_fraction, d.park_fraction).clamp(0.0, 1.0);
        let grid_cell_m = pick(self.grid_cell_m, d.grid_cell_m).clamp(1.0, street_spacing_m).max(size_m / 2000.0);
        CityParams { size_m, street_spacing_m, road_width_m, park_fraction, grid_cell_m }
    }
}

/// Orientation of a road.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// An avenue, running south–north (constant x).
    NorthSouth,
    /// A street, running west–east (constant y).
    EastWest,
}

/// A straight road crossing the whole map.
#[derive(Clone, Debug, PartialEq)]
pub struct Road {
    /// Index into [`City::roads`]: avenues `0..n` west to east, then streets `n..2n` south
    /// to north.
    pub id: usize,
    /// "3rd Avenue", "Oak Street", …
    pub name: String,
    /// Orientation.
    pub axis: Axis,
    /// Centreline: x for a north–south avenue, y for an east–west street.
    pub coord: f64,
    /// Full width in metres.
    pub width: f64,
}

/// Where an avenue crosses a street.
#[derive(Clone, Debug, PartialEq)]
pub struct Intersection {
    /// Index into [`City::intersections`]: `street_index · n + avenue_index`.
    pub id: usize,
    /// "3rd Avenue & Oak Street".
    pub name: String,
    /// Crossing of the two centrelines.
    pub pos: Vec2,
    /// Road id of the avenue.
    pub ns_road: usize,
    /// Road id of the street.
    pub ew_road: usize,
}

/// What a named place is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlaceKind {
    /// A named building landmark (city hall, hospital, …).
    Landmark,
    /// A named park.
    Park,
    /// A road intersection.
    Intersection,
    /// A whole road.
    Road,
}

/// A named location that tasks can refer to.
#[derive(Clone, Debug, PartialEq)]
pub struct Place {
    /// Unique name (compare case-insensitively).
    pub name: String,
    /// Kind of place.
    pub kind: PlaceKind,
    /// Representative point; always free space.
    pub pos: Vec2,
    /// Rough extent in metres (landmarks 60, intersections 20, roads 500).
    pub radius: f64,
}

/// The generated city.
#[derive(Clone, Debug, PartialEq)]
pub struct City {
    /// The sanitized parameters actually used.
    pub params: CityParams,
    /// The generation seed.
    pub seed: u64,
    /// Avenues (west to east) then streets (south to north).
    pub roads: Vec<Road>,
    /// All avenue × street crossings, id = `street_index · n + avenue_index`.
    pub intersections: Vec<Intersection>,
    /// Building footprints (disjoint, axis-aligned).
    pub buildings: Vec<Rect>,
    /// Park blocks (free space).
    pub parks: Vec<Rect>,
    /// Landmarks, then intersections, then roads.
    pub places: Vec<Place>,
    /// Occupancy grid: a cell is blocked iff its centre is inside a building.
    pub grid: Grid,
    /// Per-cell building index (CSR): buildings overlapping cell `k` are
    /// `cell_items[cell_start[k]..cell_start[k + 1]]`.
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
    /// Number of avenues (= number of streets).
    n_roads: usize,
}

/// "1st", "2nd", "3rd", "4th", …, "11th", "21st", …
fn ordinal(k: usize) -> String {
    let suffix = match (k % 10, k % 100) {
        (_, 11..=13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{k}{suffix}")
}

fn avenue_name(i: usize) -> String {
    format!("{} Avenue", ordinal(i + 1))
}

fn street_name(j: usize) -> String {
    match STREET_NAMES.get(j) {
        Some(s) => format!("{s} Street"),
        None => format!("Street {}", j + 1),
    }
}

/// In-place Fisher–Yates shuffle driven by `rng`.
fn shuffle<T>(v: &mut [T], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.below(i + 1);
        v.swap(i, j);
    }
}

/// Entry parameter `t ∈ [0, 1]` of the segment `a + t·d` into the closed rectangle `r`
/// (Liang–Barsky), `None` when they do not touch.
fn segment_rect_entry(a: Vec2, d: Vec2, r: &Rect) -> Option<f64> {
    let mut t0: f64 = 0.0;
    let mut t1: f64 = 1.0;
    for (p, q) in [(-d.x, a.x - r.x0), (d.x, r.x1 - a.x), (-d.y, a.y - r.y0), (d.y, r.y1 - a.y)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                if t > t1 {
                    return None;
                }
                t0 = t0.max(t);
            } else {
                if t < t0 {
                    return None;
                }
                t1 = t1.min(t);
            }
        }
    }
    Some(t0)
}

/// The road lattice of a generated city: `n` avenues and `n` streets, centrelines at
/// `spacing/2 + i·spacing`, and the blocks between them.
#[derive(Clone, Copy, Debug)]
struct Lattice {
    n: usize,
    spacing: f64,
    road_width: f64,
}

impl Lattice {
    fn new(params: &CityParams) -> Self {
        let (size, sp) = (params.size_m, params.street_spacing_m);
        let n = (((size - sp / 2.0) / sp).floor() as usize + 1).clamp(2, 500);
        Self { n, spacing: sp, road_width: params.road_width_m }
    }

    /// Centreline of road `i` of either axis.
    fn coord(&self, i: usize) -> f64 {
        self.spacing / 2.0 + i as f64 * self.spacing
    }

    /// Blocks per axis.
    fn blocks(&self) -> usize {
        self.n - 1
    }

    /// The block between avenues `bi`, `bi + 1` and streets `bj`, `bj + 1`.
    fn block(&self, bi: usize, bj: usize) -> Rect {
        let w = self.road_width;
        Rect {
            x0: self.coord(bi) + w / 2.0,
            x1: self.coord(bi + 1) - w / 2.0,
            y0: self.coord(bj) + w / 2.0,
            y1: self.coord(bj + 1) - w / 2.0,
        }
    }

    /// The named avenues (west to east), then streets (south to north), and their crossings.
    fn roads(&self) -> (Vec<Road>, Vec<Intersection>) {
        let (n, w) = (self.n, self.road_width);
        let mut roads = Vec::with_capacity(2 * n);
        for i in 0..n {
            roads.push(Road { id: i, name: avenue_name(i), axis: Axis::NorthSouth, coord: self.coord(i), width: w });
        }
        for j in 0..n {
            roads.push(Road { id: n + j, name: street_name(j), axis: Axis::EastWest, coord: self.coord(j), width: w });
        }
        let mut intersections = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                intersections.push(Intersection {
                    id: j * n + i,
                    name: format!("{} & {}", roads[i].name, roads[n + j].name),
                    pos: v2(self.coord(i), self.coord(j)),
                    ns_road: i,
                    ew_road: n + j,
                });
            }
        }
        (roads, intersections)
    }

    /// Which blocks are parks (`park_fraction` of them): one near the centre (the centre
    /// block or, on a coin flip, one of its eight neighbours) becomes Central Park, the
    /// rest are drawn at random. Returns the park flags and Central Park's block.
    fn parks(&self, park_fraction: f64, rng: &mut Rng) -> (Vec<bool>, Option<usize>) {
        let nb = self.blocks();
        let total_blocks = nb * nb;
        let n_parks = ((park_fraction * total_blocks as f64).round() as usize).min(total_blocks);
        let mut is_park = vec![false; total_blocks];
        if n_parks == 0 {
            return (is_park, None);
        }
        let c = (nb - 1) / 2;
        let mut cands = vec![(c, c)];
        if !rng.chance(0.5) {
            cands.clear();
            for dj in -1i64..=1 {
                for di in -1i64..=1 {
                    let (bi, bj) = (c as i64 + di, c as i64 + dj);
                    if (di, dj) != (0, 0) && bi >= 0 && bj >= 0 && (bi as usize) < nb && (bj as usize) < nb {
                        cands.push((bi as usize, bj as usize));
                    }
                }
            }
            if cands.is_empty() {
                cands.push((c, c));
            }
        }
        let (bi, bj) = cands[rng.below(cands.len())];
        let k = bj * nb + bi;
        is_park[k] = true;
        let mut rest: Vec<usize> = (0..total_blocks).filter(|&b| b != k).collect();
        shuffle(&mut rest, rng);
        for &b in rest.iter().take(n_parks - 1) {
            is_park[b] = true;
        }
        (is_park, Some(k))
    }

    /// The buildings (one per non-park block, inset from the road edges) and the parks, in
    /// block order, with the block of each building: `(block index, building index)`.
    fn buildings(&self, is_park: &[bool]) -> (Vec<Rect>, Vec<Rect>, Vec<(usize, usize)>) {
        let nb = self.blocks();
        let mut buildings = Vec::new();
        let mut parks = Vec::new();
        let mut building_blocks = Vec::new();
        for (b, &park) in is_park.iter().enumerate() {
            let r = self.block(b % nb, b / nb);
            if park {
                parks.push(r);
            } else {
                building_blocks.push((b, buildings.len()));
                buildings.push(Rect {
                    x0: r.x0 + BUILDING_INSET,
                    x1: r.x1 - BUILDING_INSET,
                    y0: r.y0 + BUILDING_INSET,
                    y1: r.y1 - BUILDING_INSET,
                });
            }
        }
        (buildings, parks, building_blocks)
    }
}

/// Mark the grid cells whose centre lies in a building as blocked, and index the buildings
/// by the cells they overlap: `(cell_start, cell_items)`, the buildings of cell `k` being
/// `cell_items[cell_start[k]..cell_start[k + 1]]`.
fn index_buildings(grid: &mut Grid, buildings: &[Rect]) -> (Vec<u32>, Vec<u32>) {
    let ncell = grid.nx * grid.ny;
    let cell = grid.cell;
    let span = |lo: f64, hi: f64, nmax: usize| {
        let a = ((lo / cell).floor().max(0.0) as usize).min(nmax - 1);
        let b = ((hi / cell).floor().max(0.0) as usize).min(nmax - 1);
        (a, b)
    };
    let mut counts = vec![0u32; ncell + 1];
    for r in buildings {
        let (x0, x1) = span(r.x0, r.x1, grid.nx);
        let (y0, y1) = span(r.y0, r.y1, grid.ny);
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                counts[iy * grid.nx + ix + 1] += 1;
                if r.contains(grid.centre(ix, iy)) {
                    grid.blocked[iy * grid.nx + ix] = true;
                }
            }
        }
    }
    for k in 0..ncell {
        counts[k + 1] += counts[k];
    }
    let cell_start = counts;
    let mut fill = cell_start.clone();
    let mut cell_items = vec![0u32; cell_start[ncell] as usize];
    for (bi, r) in buildings.iter().enumerate() {
        let (x0, x1) = span(r.x0, r.x1, grid.nx);
        let (y0, y1) = span(r.y0, r.y1, grid.ny);
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                let k = iy * grid.nx + ix;
                cell_items[fill[k] as usize] = bi as u32;
                fill[k] += 1;
            }
        }
    }
    (cell_start, cell_items)
}

impl City {
    /// Generates the city for `params` (sanitized first) and `seed`. Deterministic in both;
    /// never panics.
    pub fn generate(params: &CityParams, seed: u64) -> City {
        let params = params.sanitized();
        let lattice = Lattice::new(&params);
        let (roads, intersections) = lattice.roads();
        let mut rng = Rng::stream(seed, 0xC17E);
        let (is_park, central_park) = lattice.parks(params.park_fraction, &mut rng);
        let (buildings, parks, building_blocks) = lattice.buildings(&is_park);
        let mut grid = Grid::new(params.size_m, params.size_m, params.grid_cell_m);
        let (cell_start, cell_items) = index_buildings(&mut grid, &buildings);
        let mut city = City {
            params,
            seed,
            roads,
            intersections,
            buildings,
            parks,
            places: Vec::new(),
            grid,
            cell_start,
            cell_items,
            n_roads: lattice.n,
        };
        city.places = city.gazetteer(&lattice, &building_blocks, central_park, &mut rng);
        city
    }

    /// The named places, in lookup order: the landmarks (each on a building drawn at random,
    /// at one of its four wall mid-points), Central Park, every intersection, every road.
    fn gazetteer(
        &self,
        lattice: &Lattice,
        building_blocks: &[(usize, usize)],
        central_park: Option<usize>,
        rng: &mut Rng,
    ) -> Vec<Place> {
        let size = self.params.size_m;
        let mut places = Vec::new();
        let mut order: Vec<usize> = (0..building_blocks.len()).collect();
        shuffle(&mut order, rng);
        for (name, &o) in BUILDING_LANDMARKS.iter().zip(order.iter()) {
            let (_, bidx) = building_blocks[o];
            let r = self.buildings[bidx];
            let c = r.centre();
            // The four wall mid-points are equally near the centre; pick one by seed.
            let pos = match rng.below(4) {
                0 => v2(r.x0 - WALL_EPS, c.y),
                1 => v2(r.x1 + WALL_EPS, c.y),
                2 => v2(c.x, r.y0 - WALL_EPS),
                _ => v2(c.x, r.y1 + WALL_EPS),
            };
            let pos = if self.is_free(pos) { pos } else { self.nearest_free(c) };
            places.push(Place { name: name.to_string(), kind: PlaceKind::Landmark, pos, radius: 60.0 });
        }
        if let Some(k) = central_park {
            let nb = lattice.blocks();
            let r = lattice.block(k % nb, k / nb);
            places.push(Place { name: "Central Park".into(), kind: PlaceKind::Park, pos: r.centre(), radius: 60.0 });
        }
        for it in &self.intersections {
            places.push(Place { name: it.name.clone(), kind: PlaceKind::Intersection, pos: it.pos, radius: 20.0 });
        }
        for r in &self.roads {
            let pos = match r.axis {
                Axis::NorthSouth => v2(r.coord, size / 2.0),
                Axis::EastWest => v2(size / 2.0, r.coord),
            };
            places.push(Place { name: r.name.clone(), kind: PlaceKind::Road, pos, radius: size / 2.0 });
        }
        places
    }

    /// Number of avenues (equal to the number of streets).
    pub fn road_count_per_axis(&self) -> usize {
        self.n_roads
    }

    /// The intersection of avenue index `i` (west to east) and street index `j` (south to
    /// north), if both exist.
    pub fn intersection_index(&self, i: usize, j: usize) -> Option<usize> {
        (i < self.n_roads && j < self.n_roads).then(|| j * self.n_roads + i)
    }

    /// True when `p` lies in the map.
    pub fn in_map(&self, p: Vec2) -> bool {
        let s = self.params.size_m;
        finite(p) && p.x >= 0.0 && p.y >= 0.0 && p.x <= s && p.y <= s
    }

    /// Buildings registered in the grid cell containing `p` (empty outside the grid).
    fn buildings_near(&self, p: Vec2) -> &[u32] {
        match self.grid.cell_of(p) {
            Some((ix, iy)) => self.buildings_in_cell(ix, iy),
            None => &[],
        }
    }

    fn buildings_in_cell(&self, ix: usize, iy: usize) -> &[u32] {
        let k = iy * self.grid.nx + ix;
        &self.cell_items[self.cell_start[k] as usize..self.cell_start[k + 1] as usize]
    }

    /// True when `p` is inside the map and not inside (or on the wall of) any building.
    /// O(1) via the per-cell building index.
    pub fn is_free(&self, p: Vec2) -> bool {
        self.in_map(p) && !self.buildings_near(p).iter().any(|&b| self.buildings[b as usize].contains(p))
    }

    /// True when the straight segment `a–b` stays in the map and touches no building
    /// (exact rectangle tests on the buildings registered along the segment's cells).
    pub fn segment_free(&self, a: Vec2, b: Vec2) -> bool {
        if !self.in_map(a) || !self.in_map(b) {
            return false;
        }
        let d = b - a;
        self.grid.walk_segment(a, b, |ix, iy| {
            self.buildings_in_cell(ix, iy)
                .iter()
                .all(|&k| segment_rect_entry(a, d, &self.buildings[k as usize]).is_none())
        })
    }

    /// The farthest point along `a → b` before the segment enters a building or leaves
    /// the map, backed off 0.01 m from the wall; `b` itself when the whole segment is free,
    /// `a` itself when `a` is not free (or `b` is not finite).
    pub fn clip_segment(&self, a: Vec2, b: Vec2) -> Vec2 {
        if !self.is_free(a) || !finite(b) {
            return a;
        }
        let d = b - a;
        let len = d.norm();
        if !len.is_finite() || len <= 1e-12 {
            return a;
        }
        let s = self.params.size_m;
        let mut t_exit: f64 = 1.0;
        if d.x > 0.0 {
            t_exit = t_exit.min((s - a.x) / d.x);
        } else if d.x < 0.0 {
            t_exit = t_exit.min(-a.x / d.x);
        }
        if d.y > 0.0 {
            t_exit = t_exit.min((s - a.y) / d.y);
        } else if d.y < 0.0 {
            t_exit = t_exit.min(-a.y / d.y);
        }
        let t_exit = t_exit.clamp(0.0, 1.0);
        let end = a + d * t_exit;
        let end = v2(end.x.clamp(0.0, s), end.y.clamp(0.0, s));
        let mut t_stop = t_exit;
        let mut hit = t_exit < 1.0;
        self.grid.walk_segment(a, end, |ix, iy| {
            for &k in self.buildings_in_cell(ix, iy) {
                if let Some(t) = segment_rect_entry(a, d, &self.buildings[k as usize])
                    && t <= t_stop
                {
                    t_stop = t;
                    hit = true;
                }
            }
            true
        });
        if !hit {
            return b;
        }
        let mut t = (t_stop - WALL_EPS / len).max(0.0);
        for _ in 0..60 {
            let q = a + d * t;
            if self.is_free(q) {
                return q;
            }
            t *= 0.5;
        }
        a
    }

    /// The nearest free point to `p`: `p` clamped into the map, pushed 0.01 m out of the
    /// building it is in through the nearest wall. Non-finite coordinates count as 0.
    pub fn nearest_free(&self, p: Vec2) -> Vec2 {
        let s = self.params.size_m;
        let c = |x: f64| if x.is_nan() { 0.0 } else { x.clamp(0.0, s) };
        let q = v2(c(p.x), c(p.y));
        if self.is_free(q) {
            return q;
        }
        let mut best: Option<(f64, Vec2)> = None;
        for &k in self.buildings_near(q) {
            let r = &self.buildings[k as usize];
            if !r.contains(q) {
                continue;
            }
            for cand in
                [v2(r.x0 - WALL_EPS, q.y), v2(r.x1 + WALL_EPS, q.y), v2(q.x, r.y0 - WALL_EPS), v2(q.x, r.y1 + WALL_EPS)]
            {
                let dd = (cand - q).norm();
                if best.is_none_or(|(bd, _)| dd < bd) && self.is_free(cand) {
                    best = Some((dd, cand));
                }
            }
        }
        if let Some((_, b)) = best {
            return b;
        }
        match self.grid.nearest_free(q) {
            Some(g) if self.is_free(g) => g,
            _ => v2(0.0, 0.0),
        }
    }

    /// The place with exactly this name, ignoring ASCII case.
    pub fn place(&self, name: &str) -> Option<&Place> {
        self.places.iter().find(|p| p.name.eq_ignore_ascii_case(name))
    }

    /// The id of the intersection nearest to `p` if it is within `tol` metres.
    pub fn intersection_at(&self, p: Vec2, tol: f64) -> Option<usize> {
        if !finite(p) || tol.is_nan() || tol < 0.0 || self.n_roads == 0 {
            return None;
        }
        let sp = self.params.street_spacing_m;
        let idx = |x: f64| (((x - sp / 2.0) / sp).round().max(0.0) as usize).min(self.n_roads - 1);
        let id = idx(p.y) * self.n_roads + idx(p.x);
        let it = self.intersections.get(id)?;
        ((it.pos - p).norm() <= tol).then_some(id)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    fn sut() -> City {
        City::generate(&CityParams::default(), 42)
    }

    #[test]
    fn the_default_city_has_100_intersections_and_20_named_roads() {
        let sut = sut();
        assert_eq!(sut.intersections.len(), 100);
        assert_eq!(sut.roads.len(), 20);
        assert_eq!(sut.roads[0].name, "1st Avenue");
        assert_eq!(sut.roads[2].name, "3rd Avenue");
        assert_eq!(sut.roads[9].name, "10th Avenue");
        assert_eq!(sut.roads[10].name, "Ash Street");
        assert_eq!(sut.roads[19].name, "Willow Street");
        assert_eq!(sut.roads[0].coord, 50.0);
        assert_eq!(sut.roads[19].coord, 950.0);
        let it = &sut.intersections[sut.intersection_index(2, 5).unwrap()];
        assert_eq!(it.name, "3rd Avenue & Oak Street");
        assert_eq!(it.pos, v2(250.0, 550.0));
    }

    #[test]
    fn about_fifteen_percent_of_blocks_are_parks() {
        let sut = sut();
        assert_eq!(sut.parks.len() + sut.buildings.len(), 81);
        assert_eq!(sut.parks.len(), 12);
        for b in &sut.buildings {
            assert!((b.x1 - b.x0 - 78.0).abs() < 1e-9 && (b.y1 - b.y0 - 78.0).abs() < 1e-9);
        }
    }

    #[test]
    fn grid_cells_are_blocked_exactly_where_their_centres_are_in_buildings() {
        let sut = sut();
        let mut blocked = 0;
        for iy in 0..sut.grid.ny {
            for ix in 0..sut.grid.nx {
                let c = sut.grid.centre(ix, iy);
                assert_eq!(sut.grid.is_blocked_cell(ix, iy), !sut.is_free(c), "{c:?}");
                blocked += sut.grid.is_blocked_cell(ix, iy) as usize;
            }
        }
        assert_eq!(blocked, sut.buildings.len() * 64);
    }

    #[test]
    fn generation_is_deterministic_and_seed_dependent() {
        let a = City::generate(&CityParams::default(), 7);
        let b = City::generate(&CityParams::default(), 7);
        let c = City::generate(&CityParams::default(), 8);
        assert_eq!(a, b);
        assert_ne!(a.buildings, c.buildings);
    }

    #[test]
    fn central_park_is_at_or_next_to_the_centre() {
        for seed in 0..20 {
            let sut = City::generate(&CityParams::default(), seed);
            let p = sut.place("central park").unwrap();
            assert_eq!(p.kind, PlaceKind::Park);
            assert!((p.pos - v2(500.0, 500.0)).norm() <= 100.0 * 2f64.sqrt() + 1e-9);
            assert!(sut.parks.iter().any(|r| r.contains(p.pos)));
        }
    }

    #[test]
    fn places_are_found_case_insensitively_and_are_free() {
        let sut = sut();
        for name in [
            "CITY HALL",
            "central station",
            "General Hospital",
            "stadium",
            "University",
            "harbor market",
            "Museum",
            "police hq",
            "Fire Station",
            "3rd avenue & oak street",
            "WILLOW STREET",
            "10th Avenue",
        ] {
            assert!(sut.place(name).is_some(), "{name}");
        }
        assert!(sut.place("Atlantis").is_none());
        assert!(sut.place("City Hal").is_none());
        assert_eq!(sut.places.len(), 10 + 100 + 20);
        for p in &sut.places {
            assert!(sut.is_free(p.pos), "{} at {:?}", p.name, p.pos);
        }
        let hall = sut.place("city hall").unwrap();
        assert_eq!((hall.kind, hall.radius), (PlaceKind::Landmark, 60.0));
        let road = sut.place("oak street").unwrap();
        assert_eq!((road.kind, road.radius, road.pos), (PlaceKind::Road, 500.0, v2(500.0, 550.0)));
    }

    #[test]
    fn building_landmarks_sit_just_outside_a_building() {
        let sut = sut();
        for p in sut.places.iter().filter(|p| p.kind == PlaceKind::Landmark) {
            let near = sut.buildings.iter().any(|b| {
                let dx = (b.x0 - p.pos.x).max(p.pos.x - b.x1).max(0.0);
                let dy = (b.y0 - p.pos.y).max(p.pos.y - b.y1).max(0.0);
                dx.hypot(dy) < 0.02
            });
            assert!(near, "{}", p.name);
        }
    }

    #[test]
    fn is_free_matches_a_brute_force_building_test() {
        let sut = sut();
        let mut rng = Rng::new(3);
        for _ in 0..20_000 {
            let p = v2(rng.range(-10.0, 1010.0), rng.range(-10.0, 1010.0));
            let brute = p.x >= 0.0
                && p.y >= 0.0
                && p.x <= 1000.0
                && p.y <= 1000.0
                && !sut.buildings.iter().any(|b| b.contains(p));
            assert_eq!(sut.is_free(p), brute, "{p:?}");
        }
        assert!(sut.is_free(v2(50.0, 500.0))); // on an avenue
        assert!(sut.is_free(v2(5.0, 5.0))); // border strip
        assert!(!sut.is_free(v2(f64::NAN, 5.0)));
    }

    #[test]
    fn segment_free_agrees_with_dense_sampling() {
        let sut = sut();
        let mut rng = Rng::new(9);
        let mut blocked = 0;
        for _ in 0..2000 {
            let a = v2(rng.range(0.0, 1000.0), rng.range(0.0, 1000.0));
            let b = a + v2(rng.range(-150.0, 150.0), rng.range(-150.0, 150.0));
            let sampled_free = (0..=3000).all(|k| sut.is_free(a + (b - a) * (k as f64 / 3000.0)));
            let got = sut.segment_free(a, b);
            if sampled_free != got {
                // Sampling can only miss a building the segment barely grazes.
                assert!(!got && sampled_free, "{a:?} {b:?}");
            }
            blocked += (!got) as usize;
        }
        assert!(blocked > 200);
        assert!(sut.segment_free(v2(50.0, 10.0), v2(50.0, 990.0)));
        assert!(!sut.segment_free(v2(50.0, 10.0), v2(50.0, 1001.0)));
    }

    #[test]
    fn clip_segment_stops_before_walls_and_map_edges() {
        let sut = sut();
        let b = sut.buildings[0];
        let a = v2(b.x0 - 15.0, b.centre().y);
        let q = sut.clip_segment(a, b.centre());
        assert!(sut.is_free(q));
        assert!((q.x - (b.x0 - 0.01)).abs() < 1e-6, "{q:?}");
        let edge = sut.clip_segment(v2(500.0, 50.0), v2(500.0, -100.0));
        assert!(sut.is_free(edge) && edge.y < 0.02 && edge.y >= 0.0);
        let clear = v2(50.0, 900.0);
        assert_eq!(sut.clip_segment(v2(50.0, 100.0), clear), clear);
        let inside = b.centre();
        assert_eq!(sut.clip_segment(inside, v2(0.0, 0.0)), inside);
        let mut rng = Rng::new(4);
        for _ in 0..3000 {
            let a = sut.nearest_free(v2(rng.range(0.0, 1000.0), rng.range(0.0, 1000.0)));
            let b = a + v2(rng.range(-300.0, 300.0), rng.range(-300.0, 300.0));
            let q = sut.clip_segment(a, b);
            assert!(sut.is_free(q), "{a:?}->{b:?} gave {q:?}");
            assert!(sut.segment_free(a, q), "{a:?}->{q:?}");
        }
    }

    #[test]
    fn nearest_free_returns_free_points_close_by() {
        let sut = sut();
        let mut rng = Rng::new(8);
        for _ in 0..5000 {
            let p = v2(rng.range(-50.0, 1050.0), rng.range(-50.0, 1050.0));
            let q = sut.nearest_free(p);
            assert!(sut.is_free(q), "{p:?} -> {q:?}");
            if sut.is_free(p) {
                assert_eq!(p, q);
            } else if sut.in_map(p) {
                assert!((q - p).norm() <= 39.0 + 0.02);
            }
        }
        assert!(sut.is_free(sut.nearest_free(v2(f64::NAN, f64::INFINITY))));
    }

    #[test]
    fn intersection_at_finds_the_crossing_within_tolerance() {
        let sut = sut();
        let id = sut.intersection_at(v2(252.0, 548.0), 5.0).unwrap();
        assert_eq!(sut.intersections[id].name, "3rd Avenue & Oak Street");
        assert_eq!(sut.intersection_at(v2(300.0, 548.0), 5.0), None);
        assert_eq!(sut.intersection_at(v2(f64::NAN, 548.0), 5.0), None);
        assert_eq!(sut.intersection_at(v2(-500.0, -500.0), 1000.0), Some(0));
    }

    #[test]
    fn silly_parameters_are_clamped_without_panicking() {
        let sillies = [
            CityParams {
                size_m: f64::NAN,
                street_spacing_m: -1.0,
                road_width_m: 1e9,
                park_fraction: 7.0,
                grid_cell_m: 0.0,
            },
            CityParams {
                size_m: 1e9,
                street_spacing_m: 1e-3,
                road_width_m: f64::INFINITY,
                park_fraction: f64::NAN,
                grid_cell_m: 1e9,
            },
            CityParams {
                size_m: 0.0,
                street_spacing_m: 0.0,
                road_width_m: 0.0,
                park_fraction: 0.0,
                grid_cell_m: f64::NAN,
            },
            CityParams {
                size_m: 333.0,
                street_spacing_m: 47.0,
                road_width_m: 9.0,
                park_fraction: 1.0,
                grid_cell_m: 3.0,
            },
        ];
        for p in sillies {
            let sut = City::generate(&p, 1);
            assert!(sut.intersections.len() >= 4);
            assert!(sut.is_free(sut.places[0].pos));
            for pl in &sut.places {
                assert!(sut.is_free(pl.pos));
            }
        }
    }

    #[test]
    fn city_params_deserialize_with_defaults_and_reject_unknown_fields() {
        use serde::Deserialize;
        use serde::de::value::{Error, MapDeserializer};
        let sut =
            CityParams::deserialize(MapDeserializer::<_, Error>::new(vec![("size_m", 500.0)].into_iter())).unwrap();
        assert_eq!(sut, CityParams { size_m: 500.0, ..CityParams::default() });
        let bad = CityParams::deserialize(MapDeserializer::<_, Error>::new(vec![("size", 500.0)].into_iter()));
        assert!(bad.is_err());
        assert_eq!(CityParams::default().sanitized(), CityParams::default());
    }
}
