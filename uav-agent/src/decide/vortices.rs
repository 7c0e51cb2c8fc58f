//! Stage 5, the vortices: each UAV's circulation, and the neighbours' vortex velocities.

use citymap::geom::{Vec2, finite, v2};

use super::{Agent, Observation};
use crate::field;

impl Agent {
    /// **5. Vortices.** This UAV's circulation is `Γ_i = gamma_gain · c_i·φ(x_i) / Σ_j c_j`,
    /// `c_i` the mean of its capability vector and the sum over itself and the neighbours it
    /// heard (those with a finite position, velocity and positive score); `gamma_gain` gives
    /// Γ units of m²/s. With `vortex = true` it adds the Lamb–Oseen velocity
    /// `v_θ,k = Γ_k/(2πr)·(1 − exp(−(r/r0)²))` of every neighbour within `5·r0`: tangential,
    /// counter-clockwise for Γ > 0. The paper's control is `v_new = v + Σ v_θ,k`: the sum is
    /// an offset added once to the fluid velocity of this tick, never fed back into the
    /// velocity the next fluid step starts from ([`Agent::decide`] removes it from the
    /// measured velocity). Reads the neighbours' positions and published Γ_k; returns the
    /// offset `Σ v_θ,k` and Γ_i (to publish).
    pub(super) fn vortices(&self, obs: &Observation<'_>, p: Vec2, phi: f64) -> (Vec2, f64) {
        let mut offset = Vec2::zeros();
        let fp = &self.params;
        let mut sum_c = self.capability.score();
        for k in obs.neighbours {
            if !finite(v2(k.pos[0], k.pos[1])) || !finite(v2(k.vel[0], k.vel[1])) {
                continue;
            }
            if k.capability_score.is_finite() && k.capability_score > 0.0 {
                sum_c += k.capability_score;
            }
        }
        let gamma = field::circulation(fp.gamma_gain, self.capability.score(), phi, sum_c);
        if fp.vortex {
            for k in obs.neighbours {
                let xk = v2(k.pos[0], k.pos[1]);
                if finite(xk) && k.gamma.is_finite() && (p - xk).norm() < 5.0 * fp.r0 {
                    offset += field::vortex_velocity(p, xk, k.gamma, fp.r0);
                }
            }
        }
        (offset, gamma)
    }
}
