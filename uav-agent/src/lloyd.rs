//! Lloyd coverage (Cortés, Martínez, Karataş & Bullo, 2004) as a decentralized baseline:
//! each UAV moves to the φ-weighted centroid of its Voronoi cell, computed from the
//! neighbours it hears.
//!
//! The cell is taken over the free cells of the building grid within `reach` of the UAV,
//! each assigned to the nearest UAV by straight-line distance (a grid Voronoi restricted to
//! free space; truly geodesic cells would need every neighbour's distance field). The
//! density is the agent's own type-aware task potential φ (Gaussian, straight distance),
//! plus a small floor so an empty cell still has a centroid (its geometric centre).

use citymap::city::City;
use citymap::geom::{Vec2, v2};

/// Density floor relative to the peak, so cells without demand stay spread out.
pub const DENSITY_FLOOR: f64 = 1e-3;

/// The φ-weighted centroid of the Voronoi cell of the UAV at `me` among `others`, over free
/// grid cells within `reach`; `sources` are `(position, weight, sigma)`. `None` when the cell
/// has no free grid cell.
pub fn weighted_centroid(
    city: &City,
    me: Vec2,
    others: &[Vec2],
    sources: &[(Vec2, f64, f64)],
    reach: f64,
) -> Option<Vec2> {
    let g = &city.grid;
    let (cx, cy) = g.cell_of(me)?;
    let r = (reach / g.cell).ceil() as i64;
    let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for dy in -r..=r {
        for dx in -r..=r {
            let (ix, iy) = (cx as i64 + dx, cy as i64 + dy);
            if ix < 0 || iy < 0 || ix >= g.nx as i64 || iy >= g.ny as i64 {
                continue;
            }
            let (ix, iy) = (ix as usize, iy as usize);
            if g.is_blocked_cell(ix, iy) {
                continue;
            }
            let c = g.centre(ix, iy);
            let d_me = (c - me).norm_squared();
            if d_me > reach * reach || others.iter().any(|o| (c - o).norm_squared() < d_me) {
                continue;
            }
            let phi: f64 = sources.iter().map(|(q, w, s)| w * (-(c - q).norm_squared() / (2.0 * s * s)).exp()).sum();
            let w = phi + DENSITY_FLOOR;
            sw += w;
            sx += w * c.x;
            sy += w * c.y;
        }
    }
    if sw <= 0.0 {
        return None;
    }
    let centroid = v2(sx / sw, sy / sw);
    Some(g.nearest_free(centroid).unwrap_or(centroid))
}

#[cfg(test)]
mod tests {
    use super::*;
    use citymap::city::CityParams;

    #[test]
    fn the_centroid_is_pulled_toward_demand_and_stays_in_free_space() {
        let city = City::generate(&CityParams::default(), 1);
        let me = v2(450.0, 450.0);
        let empty = weighted_centroid(&city, me, &[], &[], 150.0).expect("cell");
        let task = v2(550.0, 450.0);
        let pulled = weighted_centroid(&city, me, &[], &[(task, 1.0, 60.0)], 150.0).expect("cell");
        assert!((pulled - task).norm() < (empty - task).norm());
        assert!(city.is_free(pulled));
    }

    #[test]
    fn a_neighbour_takes_its_half_of_the_cell() {
        let city = City::generate(&CityParams::default(), 1);
        let me = v2(450.0, 450.0);
        let alone = weighted_centroid(&city, me, &[], &[], 150.0).expect("cell");
        let shared = weighted_centroid(&city, me, &[v2(550.0, 450.0)], &[], 150.0).expect("cell");
        assert!(shared.x < alone.x, "{shared:?} vs {alone:?}");
    }
}
