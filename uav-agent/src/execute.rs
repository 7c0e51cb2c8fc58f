//! The execution side: turn a field velocity into a velocity setpoint the vehicle can fly
//! without touching a building.
//!
//! The filter models the world's kinematics exactly (acceleration clamp, then speed clamp)
//! and keeps an invariant: from the next state, full braking in a straight line stops short
//! of every wall. Candidates are tried from the wanted velocity down to a full brake; the
//! brake always passes while the invariant holds.

use citymap::city::City;
use citymap::geom::{Vec2, clamp_norm, finite};

/// Vehicle limits the filter respects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    pub max_speed: f64,
    pub max_accel: f64,
    pub dt: f64,
}

/// One tick of the world's kinematics for command `cmd` (the same clamps, in the same order).
pub fn predict(limits: &Limits, v: Vec2, cmd: Vec2) -> Vec2 {
    let dv = clamp_norm(cmd - v, limits.max_accel * limits.dt);
    clamp_norm(v + dv, limits.max_speed)
}

/// Is the state `(p, v)` reached with `cmd` safe: the next step is free, and from there a
/// straight full brake stops before any wall?
pub fn is_safe(city: &City, limits: &Limits, p: Vec2, v: Vec2, cmd: Vec2) -> bool {
    let v1 = predict(limits, v, cmd);
    let p1 = p + v1 * limits.dt;
    if !city.segment_free(p, p1) {
        return false;
    }
    let s = v1.norm();
    if s < 1e-9 {
        return true;
    }
    let brake = s * s / (2.0 * limits.max_accel) + s * limits.dt + 1.0;
    city.segment_free(p1, p1 + v1 * (brake / s))
}

/// The setpoint closest to `want` (in the order tried) that keeps the UAV out of buildings.
pub fn safe_setpoint(city: &City, limits: &Limits, p: Vec2, v: Vec2, want: Vec2) -> Vec2 {
    let want = if finite(want) { clamp_norm(want, limits.max_speed) } else { Vec2::zeros() };
    let v = if finite(v) { v } else { Vec2::zeros() };
    for scale in [1.0, 0.75, 0.5, 0.3, 0.15] {
        let c = want * scale;
        if is_safe(city, limits, p, v, c) {
            return c;
        }
    }
    // Keep the wanted direction's component that is free, braking the rest.
    for c in [Vec2::new(want.x, 0.0), Vec2::new(0.0, want.y)] {
        if is_safe(city, limits, p, v, c) {
            return c;
        }
    }
    Vec2::zeros()
}
