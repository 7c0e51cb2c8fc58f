//! A uniform grid over points (the UAVs' positions of one tick), so that "who is within r of
//! p" costs the points near p, not all of them (issue 24: the world's tick grows with N, not
//! N²). Pure; the answers are in index order, so a loop over them visits the same points in
//! the same order as a full scan that skips the far ones.

use std::collections::HashMap;

use citymap::geom::Vec2;

/// Points bucketed by square cells of side `cell`.
#[derive(Debug)]
pub struct PointGrid {
    cell: f64,
    cells: HashMap<(i64, i64), Vec<usize>>,
}

impl PointGrid {
    /// The grid over the finite points of `pos` (index = position in `pos`) for which `keep`
    /// holds, with cells of side `cell` (a non-finite or non-positive one: a single cell).
    pub fn new(pos: &[Vec2], cell: f64, keep: impl Fn(usize) -> bool) -> Self {
        let cell = if cell.is_finite() && cell > 0.0 { cell } else { f64::MAX };
        let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (i, p) in pos.iter().enumerate() {
            if keep(i) && p.x.is_finite() && p.y.is_finite() {
                cells.entry(Self::key(cell, *p)).or_default().push(i);
            }
        }
        Self { cell, cells }
    }

    fn key(cell: f64, p: Vec2) -> (i64, i64) {
        ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64)
    }

    /// Every kept point in the cells that the square `[p − r, p + r]` touches (a superset of
    /// those within `r`), in ascending index order, into `out` (cleared first). A non-finite
    /// `p` or `r` gives every kept point.
    pub fn near(&self, p: Vec2, r: f64, out: &mut Vec<usize>) {
        out.clear();
        let bounded = p.x.is_finite() && p.y.is_finite() && r.is_finite() && r >= 0.0;
        let (lo, hi) = if bounded {
            (Self::key(self.cell, p - Vec2::new(r, r)), Self::key(self.cell, p + Vec2::new(r, r)))
        } else {
            ((i64::MIN, i64::MIN), (i64::MAX, i64::MAX))
        };
        let span = (hi.0.saturating_sub(lo.0) as u128 + 1) * (hi.1.saturating_sub(lo.1) as u128 + 1);
        if span > self.cells.len() as u128 {
            for (k, v) in &self.cells {
                if (lo.0..=hi.0).contains(&k.0) && (lo.1..=hi.1).contains(&k.1) {
                    out.extend_from_slice(v);
                }
            }
        } else {
            for cy in lo.1..=hi.1 {
                for cx in lo.0..=hi.0 {
                    if let Some(v) = self.cells.get(&(cx, cy)) {
                        out.extend_from_slice(v);
                    }
                }
            }
        }
        out.sort_unstable();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_points_near_a_query_are_every_point_a_full_scan_finds_within_its_radius_in_index_order() {
        let mut rng = citymap::rng::Rng::new(5);
        let pos: Vec<Vec2> = (0..400).map(|_| Vec2::new(rng.range(-50.0, 950.0), rng.range(0.0, 700.0))).collect();
        let keep = |i: usize| i % 7 != 3;
        let sut = PointGrid::new(&pos, 60.0, keep);
        let mut out = Vec::new();
        for (q, r) in [(Vec2::new(300.0, 300.0), 45.0), (Vec2::new(-20.0, 10.0), 200.0), (Vec2::new(500.0, 350.0), 1e6)]
        {
            sut.near(q, r, &mut out);
            assert!(out.windows(2).all(|w| w[0] < w[1]), "ascending, no repeats");
            let want: Vec<usize> = (0..pos.len()).filter(|&i| keep(i) && (pos[i] - q).norm() <= r).collect();
            let got: Vec<usize> = out.iter().copied().filter(|&i| (pos[i] - q).norm() <= r).collect();
            assert_eq!(got, want, "query {q:?} r {r}");
            assert!(out.iter().all(|&i| keep(i)));
        }
        sut.near(Vec2::new(f64::NAN, 0.0), 10.0, &mut out);
        assert_eq!(out.len(), (0..pos.len()).filter(|&i| keep(i)).count(), "a non-finite query: every point");
    }
}
