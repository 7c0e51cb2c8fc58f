//! Plane geometry shared by the world and the agents. Map metres, origin at the south-west
//! corner, x east, y north.

/// A point or vector in map metres.
pub type Vec2 = nalgebra::Vector2<f64>;

/// Shorthand constructor.
pub fn v2(x: f64, y: f64) -> Vec2 {
    Vec2::new(x, y)
}

/// An axis-aligned rectangle `[x0, x1] × [y0, y1]`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Rect {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Rect {
    /// True when `p` lies inside or on the border.
    pub fn contains(&self, p: Vec2) -> bool {
        p.x >= self.x0 && p.x <= self.x1 && p.y >= self.y0 && p.y <= self.y1
    }

    /// The rectangle's centre.
    pub fn centre(&self) -> Vec2 {
        v2(0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))
    }

    /// Width times height.
    pub fn area(&self) -> f64 {
        (self.x1 - self.x0).max(0.0) * (self.y1 - self.y0).max(0.0)
    }
}

/// True when every component is finite.
pub fn finite(v: Vec2) -> bool {
    v.x.is_finite() && v.y.is_finite()
}

/// `v` scaled down so that its norm is at most `max` (non-finite input gives zero).
pub fn clamp_norm(v: Vec2, max: f64) -> Vec2 {
    if !finite(v) {
        return Vec2::zeros();
    }
    let n = v.norm();
    if n > max && n > 0.0 { v * (max / n) } else { v }
}
