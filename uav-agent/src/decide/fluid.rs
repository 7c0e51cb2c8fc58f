//! Stage 4, the compressible swarm fluid (SPH, one parcel per UAV).

use citymap::geom::{Vec2, clamp_norm, finite, v2};

use super::{Agent, Observation};
use crate::field;

impl Agent {
    /// **4. Swarm fluid.** `dv/dt = k (v_pref − v) − (1/ρ)∇p + ν∇²v` with `p = κ ρ_uav`,
    /// estimated from the neighbours within `3·density_h` (h):
    /// * density `ρ = 1 + Σ_k exp(−r²/h²)` (the 1 is the UAV itself);
    /// * the pressure gradient from the **spiky kernel** `(1 − r/h)³` (Müller et al. 2003),
    ///   whose gradient does not vanish at short range;
    /// * viscosity as velocity smoothing `Σ_k (v_k − v)·exp(−r²/h²)`.
    ///
    /// The acceleration is `a = clamp(k·(v_pref − v), a_max) − (κ/ρ)·∇ρ_spiky + (ν/ρ)·Σ_k
    /// (v_k − v)·W`: the task force is relaxation towards `v_pref` with gain k, saturated at
    /// `a_max` so that it never drowns pressure and viscosity (each can be switched off).
    /// Pressure, not an incompressibility projection, is what lets UAVs gather where demand
    /// is. Reads the neighbours' positions and velocities; returns `v_new = v + a·dt`.
    pub(super) fn fluid(&self, obs: &Observation<'_>, p: Vec2, v: Vec2, v_pref: Vec2) -> Vec2 {
        let fp = &self.params;
        let h = fp.density_h;
        let mut rho = 1.0; // self
        let mut grad_rho = Vec2::zeros();
        let mut visc = Vec2::zeros();
        for k in obs.neighbours {
            let xk = v2(k.pos[0], k.pos[1]);
            let vk = v2(k.vel[0], k.vel[1]);
            if !finite(xk) || !finite(vk) {
                continue;
            }
            let delta = p - xk;
            let r = delta.norm();
            if r > 3.0 * h {
                continue;
            }
            let w = field::kernel(r, h);
            rho += w;
            grad_rho += field::spiky_grad(delta, h);
            visc += (vk - v) * w;
        }
        let mut accel = clamp_norm((v_pref - v) * fp.k, self.limits.max_accel);
        if fp.pressure {
            // −(1/ρ)∇p with p = κρ: away from crowded places.
            accel -= grad_rho * (fp.kappa / rho);
        }
        if fp.viscosity {
            accel += visc * (fp.nu / rho);
        }
        v + accel * obs.dt
    }
}
