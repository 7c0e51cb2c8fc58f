//! The coordination field's formulas, each a small pure function (DESIGN.md §3).
//!
//! - task potential: `φ(x) = Σ_j w_j exp(−d_j(x)² / 2σ_j²)`, summed in log space so that far
//!   tasks never vanish into underflow (the "vanishing tails" trap);
//! - the swarm fluid: UAV density `ρ(x) = Σ_k W(|x − x_k|)` with a Gaussian kernel, pressure
//!   `p = κ ρ`, viscosity as SPH velocity smoothing;
//! - the per-UAV Lamb–Oseen vortex `v_θ(r) = Γ/(2πr) (1 − exp(−(r/r0)²))`.

use citymap::geom::{Vec2, v2};

/// One Gaussian term of φ seen from a point at distance `d`: its log weight
/// `ln w − d²/2σ²` (−∞ for a zero weight).
pub fn log_term(weight: f64, d: f64, sigma: f64) -> f64 {
    if weight <= 0.0 || !d.is_finite() {
        return f64::NEG_INFINITY;
    }
    weight.ln() - d * d / (2.0 * sigma * sigma)
}

/// [`log_term`] with a path-time tail: within σ the Gaussian `ln w − d²/2σ²`; beyond it the
/// log weight falls linearly with the path, `ln w − ½ − (d − σ)/tail_m` (one per `tail_m`
/// metres, the path flown in the tail's time at top speed), so a far task keeps a pull that
/// does not vanish with distance. Continuous at σ; `tail_m ≤ 0` is the plain Gaussian.
pub fn log_term_tailed(weight: f64, d: f64, sigma: f64, tail_m: f64) -> f64 {
    if tail_m <= 0.0 || d <= sigma {
        return log_term(weight, d, sigma);
    }
    if weight <= 0.0 || !d.is_finite() {
        return f64::NEG_INFINITY;
    }
    weight.ln() - 0.5 - (d - sigma) / tail_m
}

/// The slope `−∂l/∂d` of [`log_term_tailed`] at distance `d` (what the gradient of `log φ`
/// weighs this term's direction by).
pub fn log_slope_tailed(d: f64, sigma: f64, tail_m: f64) -> f64 {
    if tail_m > 0.0 && d > sigma { 1.0 / tail_m } else { d.max(1.0) / (sigma * sigma) }
}

/// `ln Σ exp(l_i)` without overflow or underflow (−∞ for an empty or all −∞ input).
pub fn log_sum_exp(ls: &[f64]) -> f64 {
    let m = ls.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return m;
    }
    m + ls.iter().map(|l| (l - m).exp()).sum::<f64>().ln()
}

/// φ at `p` for point sources `(position, weight, sigma)` with Euclidean distance (the
/// paper's formula as written; used by tests and by the Euclidean ablation).
pub fn phi_euclidean(p: Vec2, sources: &[(Vec2, f64, f64)]) -> f64 {
    sources.iter().map(|(q, w, s)| w * (-(p - q).norm_squared() / (2.0 * s * s)).exp()).sum()
}

/// ∇φ at `p` for the same sources (analytic).
pub fn grad_phi_euclidean(p: Vec2, sources: &[(Vec2, f64, f64)]) -> Vec2 {
    sources
        .iter()
        .map(|(q, w, s)| {
            let g = w * (-(p - q).norm_squared() / (2.0 * s * s)).exp();
            (q - p) * (g / (s * s))
        })
        .fold(Vec2::zeros(), |a, b| a + b)
}

/// φ at `x` for tasks given as `(distance field from the task, weight, sigma)`: the
/// Gaussian of the distance through free space, and exactly zero inside buildings (the paper:
/// "obstacles such as buildings are excluded from the field domain").
pub fn phi_geodesic(city: &citymap::city::City, x: Vec2, sources: &[(&citymap::grid::DistanceField, f64, f64)]) -> f64 {
    if !city.is_free(x) {
        return 0.0;
    }
    let ls: Vec<f64> = sources.iter().map(|(f, w, s)| log_term(*w, f.distance(&city.grid, x), *s)).collect();
    let l = log_sum_exp(&ls);
    if l.is_finite() { l.exp() } else { 0.0 }
}

/// The density kernel `W(r) = exp(−r²/h²)`.
pub fn kernel(r: f64, h: f64) -> f64 {
    (-(r * r) / (h * h)).exp()
}

/// `∇_x W(|x − x_k|)` for `delta = x − x_k`.
pub fn kernel_grad(delta: Vec2, h: f64) -> Vec2 {
    let r2 = delta.norm_squared();
    delta * (-2.0 / (h * h) * (-r2 / (h * h)).exp())
}

/// Gradient of the "spiky" kernel `W(r) = (1 − r/h)³` (SPH pressure kernel, Müller et al.
/// 2003): unlike the Gaussian its gradient does not vanish as `r → 0`, so pressure keeps
/// UAVs apart at close range.
pub fn spiky_grad(delta: Vec2, h: f64) -> Vec2 {
    let r = delta.norm();
    if r >= h || r <= 1e-9 {
        return Vec2::zeros();
    }
    let q = 1.0 - r / h;
    delta * (-3.0 * q * q / (h * r))
}

/// Tangential speed of a Lamb–Oseen vortex of circulation `gamma` at distance `r`.
pub fn vortex_speed(gamma: f64, r: f64, r0: f64) -> f64 {
    if r <= 1e-9 {
        return 0.0;
    }
    gamma / (std::f64::consts::TAU * r) * (1.0 - (-(r / r0).powi(2)).exp())
}

/// The paper's ω_i(r) profile, `Γ/(2πr) exp(−(r/r0)²)` (reported for completeness).
pub fn vortex_omega(gamma: f64, r: f64, r0: f64) -> f64 {
    if r <= 1e-9 {
        return 0.0;
    }
    gamma / (std::f64::consts::TAU * r) * (-(r / r0).powi(2)).exp()
}

/// The vortex velocity a UAV at `centre` induces at `p` (counter-clockwise for Γ > 0).
pub fn vortex_velocity(p: Vec2, centre: Vec2, gamma: f64, r0: f64) -> Vec2 {
    let d = p - centre;
    let r = d.norm();
    if r <= 1e-9 {
        return Vec2::zeros();
    }
    let t = v2(-d.y, d.x) / r;
    t * vortex_speed(gamma, r, r0)
}

/// Circulation `Γ_i = G · c_i φ(x_i) / Σ_j c_j` (G gives it units of m²/s).
pub fn circulation(gain: f64, c_i: f64, phi_i: f64, sum_c: f64) -> f64 {
    if sum_c <= 0.0 || !phi_i.is_finite() {
        return 0.0;
    }
    gain * c_i * phi_i / sum_c
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sources() -> Vec<(Vec2, f64, f64)> {
        vec![(v2(100.0, 200.0), 0.5, 80.0), (v2(300.0, 250.0), 1.0, 120.0), (v2(-50.0, 0.0), 0.25, 60.0)]
    }

    #[test]
    fn phi_gradient_matches_finite_differences() {
        let src = sources();
        for p in [v2(120.0, 180.0), v2(250.0, 240.0), v2(0.0, 50.0), v2(400.0, 400.0)] {
            let g = grad_phi_euclidean(p, &src);
            let h = 1e-4;
            let gx = (phi_euclidean(p + v2(h, 0.0), &src) - phi_euclidean(p - v2(h, 0.0), &src)) / (2.0 * h);
            let gy = (phi_euclidean(p + v2(0.0, h), &src) - phi_euclidean(p - v2(0.0, h), &src)) / (2.0 * h);
            assert!((g.x - gx).abs() < 1e-8 && (g.y - gy).abs() < 1e-8, "{g:?} vs ({gx}, {gy})");
        }
    }

    #[test]
    fn log_sum_exp_equals_the_direct_sum_and_survives_far_tasks() {
        let src = sources();
        let p = v2(150.0, 220.0);
        let ls: Vec<f64> = src.iter().map(|(q, w, s)| log_term(*w, (p - q).norm(), *s)).collect();
        assert!((log_sum_exp(&ls).exp() - phi_euclidean(p, &src)).abs() < 1e-12);
        // 3000 m away with σ = 60 m the direct sum is exactly zero, the log stays finite.
        let far = [log_term(1.0, 3000.0, 60.0), log_term(0.5, 3100.0, 60.0)];
        assert!(log_sum_exp(&far).is_finite());
        assert_eq!((-(3000.0f64 * 3000.0) / (2.0 * 60.0 * 60.0)).exp(), 0.0);
    }

    #[test]
    fn phi_is_zero_inside_buildings_and_follows_the_streets_outside() {
        let city = citymap::city::City::generate(&citymap::city::CityParams::default(), 1);
        let task = v2(450.0, 550.0); // an intersection
        let f = citymap::grid::DistanceField::compute(&city.grid, task);
        let sources = [(&f, 1.0, 150.0)];
        let inside = city.buildings[0].centre();
        assert_eq!(phi_geodesic(&city, inside, &sources), 0.0);
        let at = phi_geodesic(&city, task, &sources);
        assert!((at - 1.0).abs() < 1e-6, "{at}");
        // Along the street the potential decays with the distance travelled.
        let near = phi_geodesic(&city, v2(450.0, 500.0), &sources);
        let far = phi_geodesic(&city, v2(450.0, 350.0), &sources);
        assert!(at > near && near > far && far > 0.0);
    }

    #[test]
    fn vortex_profile_matches_the_formula() {
        let (g, r0) = (5.0, 30.0);
        for r in [1.0, 10.0, 30.0, 90.0] {
            let expect = g / (2.0 * std::f64::consts::PI * r) * (1.0 - (-(r / r0) * (r / r0)).exp());
            assert!((vortex_speed(g, r, r0) - expect).abs() < 1e-12);
        }
        assert_eq!(vortex_speed(g, 0.0, r0), 0.0);
        // Tangential: perpendicular to the radius, counter-clockwise.
        let v = vortex_velocity(v2(10.0, 0.0), v2(0.0, 0.0), g, r0);
        assert!(v.x.abs() < 1e-12 && v.y > 0.0);
    }

    #[test]
    fn spiky_gradient_matches_finite_differences_and_points_inward() {
        let d = v2(8.0, 5.0);
        let h = 40.0;
        let w = |d: Vec2| (1.0 - d.norm() / h).max(0.0).powi(3);
        let g = spiky_grad(d, h);
        let e = 1e-6;
        let gx = (w(d + v2(e, 0.0)) - w(d - v2(e, 0.0))) / (2.0 * e);
        let gy = (w(d + v2(0.0, e)) - w(d - v2(0.0, e))) / (2.0 * e);
        assert!((g.x - gx).abs() < 1e-7 && (g.y - gy).abs() < 1e-7);
        assert!(g.dot(&d) < 0.0);
        assert_eq!(spiky_grad(v2(50.0, 0.0), h), Vec2::zeros());
    }

    #[test]
    fn kernel_gradient_matches_finite_differences() {
        let d = v2(13.0, -7.0);
        let h = 40.0;
        let g = kernel_grad(d, h);
        let e = 1e-5;
        let gx = (kernel((d + v2(e, 0.0)).norm(), h) - kernel((d - v2(e, 0.0)).norm(), h)) / (2.0 * e);
        assert!((g.x - gx).abs() < 1e-9);
    }
}
