//! The task lifecycle (DESIGN.md §3): release, binding to entities, urgency aging, service,
//! completion and expiry.

use ipc_types::{PATROL_GRID, TaskWire};

use citymap::city::City;
use citymap::geom::{Vec2, v2};
use citymap::scenario::{Target, TaskParams, TaskType};

/// What a task watches in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Entity {
    /// A fixed place (points, areas, crowds, traffic lights).
    Fixed,
    /// A vehicle, by id: the task follows it.
    Vehicle(u32),
    /// A pedestrian, by id: the task follows it.
    Pedestrian(u32),
    /// A traffic light, by index.
    Light(usize),
}

/// Where a task came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// The n-th instruction of the scenario or the command line.
    Instruction(u32),
    Crowd,
    Incident,
    SignalFault,
    Suspect,
}

/// Where a task is in its life.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Live,
    /// Its required service was delivered (the world's truth, for the metrics). The operator
    /// keeps broadcasting it until a completion report reaches the ground station.
    Completed,
    Expired,
    /// Removed from the broadcast on a completion report while it was not complete: it counts
    /// as not completed (`reported_unfinished`).
    Withdrawn,
}

/// The sweep grid of a patrol area.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatrolGrid {
    pub origin: Vec2,
    pub cell: f64,
    /// Cells that belong to the area (bit `iy * PATROL_GRID + ix`).
    pub cells: u64,
    /// Cells swept so far.
    pub swept: u64,
}

impl PatrolGrid {
    /// The grid over the disc `(centre, radius)`: cells whose centre lies in the disc.
    pub fn new(centre: Vec2, radius: f64) -> Self {
        let cell = 2.0 * radius / PATROL_GRID as f64;
        let origin = centre - v2(radius, radius);
        let mut cells = 0u64;
        for iy in 0..PATROL_GRID {
            for ix in 0..PATROL_GRID {
                let c = Self::centre_of(origin, cell, ix, iy);
                if (c - centre).norm() <= radius {
                    cells |= 1 << (iy * PATROL_GRID + ix);
                }
            }
        }
        Self { origin, cell, cells, swept: 0 }
    }

    /// Centre of cell `(ix, iy)`.
    pub fn centre_of(origin: Vec2, cell: f64, ix: usize, iy: usize) -> Vec2 {
        origin + v2((ix as f64 + 0.5) * cell, (iy as f64 + 0.5) * cell)
    }

    /// Share of the area's cells swept.
    pub fn progress(&self) -> f64 {
        let n = self.cells.count_ones();
        if n == 0 { 1.0 } else { (self.swept & self.cells).count_ones() as f64 / n as f64 }
    }
}

/// One task.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    pub id: u32,
    pub kind: TaskType,
    pub target: Target,
    pub origin: Origin,
    pub entity: Entity,
    /// Current anchor (follows the entity).
    pub pos: Vec2,
    pub vel: Vec2,
    /// Service radius (m); for patrol the area's radius.
    pub radius: f64,
    pub sigma: f64,
    pub base_weight: f64,
    pub urgency: f64,
    pub release_t: f64,
    pub deadline_t: f64,
    /// Seconds of service needed (dwell, tracking); unused for patrol.
    pub service_needed: f64,
    pub service_done: f64,
    pub patrol: Option<PatrolGrid>,
    pub status: Status,
    pub end_t: f64,
    pub first_service_t: Option<f64>,
    pub unserved_s: f64,
    /// Covered at the last tick (a capable UAV within the service radius).
    pub covered: bool,
    /// Seconds covered so far.
    pub covered_s: f64,
    /// Tracking: the target's position and velocity as the ground sensor last reported them,
    /// and when (the release for fixed anchors). This, not `pos`, is what the broadcast says.
    pub report_pos: Vec2,
    pub report_vel: Vec2,
    pub report_t: f64,
    /// When the task left the operator's broadcast (a completion report arrived, or its
    /// deadline passed); `None` while it is broadcast.
    pub removed_t: Option<f64>,
    /// A completion report removed it (not its deadline).
    pub reported: bool,
}

impl Task {
    /// Is the task in the operator's broadcast? Live, or complete but not yet reported.
    pub fn in_broadcast(&self) -> bool {
        self.removed_t.is_none() && matches!(self.status, Status::Live | Status::Completed)
    }

    /// Service progress in `[0, 1]`.
    pub fn progress(&self) -> f64 {
        match &self.patrol {
            Some(g) => g.progress(),
            None => {
                if self.service_needed <= 0.0 {
                    1.0
                } else {
                    (self.service_done / self.service_needed).min(1.0)
                }
            }
        }
    }

    /// Is the task complete under `params`?
    pub fn is_done(&self, params: &TaskParams) -> bool {
        match &self.patrol {
            Some(g) => g.progress() >= params.patrol_coverage - 1e-9,
            None => self.service_done >= self.service_needed - 1e-9,
        }
    }

    /// The world's urgency `w_j(t)`: grows while unserved, partly consumed by service. It
    /// depends on service, so it stays in the world (metrics, the ground station's view).
    pub fn compute_urgency(&self, params: &TaskParams) -> f64 {
        let aged = (1.0 + params.aging_per_s * self.unserved_s).min(params.max_urgency_factor);
        self.base_weight * aged * (1.0 - params.consumed_share * self.progress())
    }

    /// The broadcast urgency at time `t`: the base priority aged by the time since release,
    /// whatever the service (an operator knows it without watching the swarm).
    pub fn broadcast_urgency(&self, params: &TaskParams, t: f64) -> f64 {
        broadcast_urgency(self.base_weight, params, (t - self.release_t).max(0.0))
    }

    /// The task as the operator's ground station broadcasts it at time `t` (DESIGN.md §2):
    /// no progress, no swept cells, no service-dependent urgency; a tracking target's
    /// position as the ground sensor last reported it. `sigma0` and `diffusion` are the
    /// field's σ and its growth with age.
    pub fn to_wire(&self, params: &TaskParams, sigma0: f64, diffusion: f64, t: f64) -> TaskWire {
        let age = (t - self.release_t).max(0.0);
        let mut w = TaskWire::EMPTY;
        w.id = self.id;
        w.kind = self.kind.code();
        w.target = self.target.code();
        w.pos = [self.report_pos.x, self.report_pos.y];
        w.vel = [self.report_vel.x, self.report_vel.y];
        w.reported_at = self.report_t;
        w.radius = self.radius;
        w.sigma = (sigma0 * sigma0 + 2.0 * diffusion * age).sqrt();
        w.urgency = self.broadcast_urgency(params, t);
        w.released_at = self.release_t;
        w.deadline = self.deadline_t;
        w.service_s = self.service_needed;
        if let Some(g) = &self.patrol {
            w.grid_origin = [g.origin.x, g.origin.y];
            w.cell_size = g.cell;
            w.cells = g.cells;
        }
        w
    }
}

/// The broadcast urgency of a task of base priority `base`, `age` seconds after release.
pub fn broadcast_urgency(base: f64, params: &TaskParams, age: f64) -> f64 {
    base * (1.0 + params.aging_per_s * age).min(params.max_urgency_factor)
}

/// Make the patrol grid of an area, dropping cells that no UAV can see: those whose centre
/// is further than `reach` from any free point (for example in the middle of a huge block).
pub fn patrol_grid_for(city: &City, centre: Vec2, radius: f64, reach: f64) -> PatrolGrid {
    let mut g = PatrolGrid::new(centre, radius);
    for iy in 0..PATROL_GRID {
        for ix in 0..PATROL_GRID {
            let bit = 1u64 << (iy * PATROL_GRID + ix);
            if g.cells & bit == 0 {
                continue;
            }
            let c = PatrolGrid::centre_of(g.origin, g.cell, ix, iy);
            let inside = c.x >= 0.0 && c.y >= 0.0 && c.x <= city.params.size_m && c.y <= city.params.size_m;
            let free = city.nearest_free(c);
            if !inside || (free - c).norm() > reach {
                g.cells &= !bit;
            }
        }
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_patrol_grid_keeps_the_cells_inside_its_disc() {
        let sut = PatrolGrid::new(v2(250.0, 250.0), 250.0);
        let n = sut.cells.count_ones();
        // π/4 of the 64 cells, give or take the rim.
        assert!((44..=56).contains(&n), "{n} cells");
        assert_eq!(sut.progress(), 0.0);
    }

    #[test]
    fn urgency_grows_while_unserved_and_shrinks_with_service() {
        let params = TaskParams::default();
        let mut sut = Task {
            id: 0,
            kind: TaskType::Inspection,
            target: Target::Point,
            origin: Origin::Instruction(0),
            entity: Entity::Fixed,
            pos: v2(0.0, 0.0),
            vel: v2(0.0, 0.0),
            radius: 30.0,
            sigma: 100.0,
            base_weight: 0.5,
            urgency: 0.5,
            release_t: 0.0,
            deadline_t: 100.0,
            service_needed: 10.0,
            service_done: 0.0,
            patrol: None,
            status: Status::Live,
            end_t: 0.0,
            first_service_t: None,
            unserved_s: 0.0,
            covered: false,
            covered_s: 0.0,
            report_pos: v2(0.0, 0.0),
            report_vel: v2(0.0, 0.0),
            report_t: 0.0,
            removed_t: None,
            reported: false,
        };
        let w0 = sut.compute_urgency(&params);
        sut.unserved_s = 50.0;
        let w1 = sut.compute_urgency(&params);
        assert!(w1 > w0);
        sut.service_done = 5.0;
        let w2 = sut.compute_urgency(&params);
        assert!(w2 < w1);
        sut.unserved_s = 1e9;
        assert!(sut.compute_urgency(&params) <= 0.5 * params.max_urgency_factor + 1e-12);
    }

    #[test]
    fn the_broadcast_urgency_ages_with_time_and_ignores_service() {
        let params = TaskParams::default();
        let sut = |age: f64| broadcast_urgency(0.5, &params, age);
        assert_eq!(sut(0.0), 0.5);
        assert!(sut(100.0) > sut(10.0));
        assert!(sut(1e9) <= 0.5 * params.max_urgency_factor + 1e-12);
    }
}
