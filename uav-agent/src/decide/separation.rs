//! Stage 6, hard-core separation: neighbours that come too close push apart directly.

use citymap::geom::{Vec2, clamp_norm, finite, v2};

use super::Agent;

impl Agent {
    /// **6. Separation.** With `separation_m > 0` (0 switches it off), every neighbour closer
    /// than `separation_m` pushes this UAV directly away with
    /// `(separation_m − r)·1.5` m/s; two UAVs at the same point split along an angle derived
    /// from the id. The result is then clamped to `v_max`. Reads the neighbours' positions;
    /// returns the velocity the execution filter is asked for. `neighbours`: where they are
    /// now ([`Agent::positions_now`]).
    pub(super) fn separation(&self, neighbours: &[Vec2], p: Vec2, mut v_new: Vec2) -> Vec2 {
        let sep = self.params.separation_m;
        if sep > 0.0 {
            for &xk in neighbours {
                if !finite(xk) {
                    continue;
                }
                let d = p - xk;
                let r = d.norm();
                if r < sep {
                    let dir = if r > 1e-6 {
                        d / r
                    } else {
                        let a = f64::from(self.id.wrapping_mul(2_654_435_761) % 360).to_radians();
                        v2(a.cos(), a.sin())
                    };
                    v_new += dir * ((sep - r) * 1.5);
                }
            }
        }
        clamp_norm(v_new, self.limits.max_speed)
    }
}
