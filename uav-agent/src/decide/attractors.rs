//! Stage 1, perception mapping: the tasks this UAV's type can serve become attractors.

use citymap::geom::{Vec2, finite, v2};
use ipc_types::{NONE_ID, TaskWire, task_kind};

use super::allocation::Focus;
use super::{Agent, Observation};

/// One attractor of the field.
#[derive(Clone, Copy, Debug)]
pub(super) struct Attractor {
    pub(super) task_id: u32,
    pub(super) kind: u8,
    pub(super) pos: Vec2,
    /// Where to head while far: `pos`, or for a moving target the point it will be at.
    pub(super) aim: Vec2,
    pub(super) vel: Vec2,
    pub(super) weight: f64,
    pub(super) sigma: f64,
    pub(super) dist: f64,
    /// For SERVING: within this distance of `serve_centre`.
    pub(super) serve_radius: f64,
    pub(super) serve_centre: Vec2,
    /// Point tasks: the service this agent believes left (s); 0 for a cell, a pad, a centroid.
    pub(super) remaining_s: f64,
    /// The task's deadline (sim s; infinite for a pad or a centroid).
    pub(super) deadline: f64,
    /// Point tasks with a path-time tail (`[field] tail_s` > 0): beyond σ the log term falls
    /// by one per this many metres of path (`tail_s · v_max`); 0: Gaussian to the end.
    pub(super) tail_m: f64,
}

impl Agent {
    /// **1. Perception mapping.** Every task the allocation focuses on that this UAV's type
    /// can serve (capability > 0; with `type_matching = false` every UAV counts as fully
    /// capable) and whose urgency is finite and positive becomes attractors:
    /// * a **point task** (inspection, tracking) is one attractor at its anchor with weight
    ///   `w' = urgency · capability`; its service radius is the task radius (for tracking,
    ///   `min(own sensing radius, task radius)`);
    /// * a **patrol area** decomposes into the sweep cells this agent believes unswept (the
    ///   believed view's `cells` of the 8 × 8 grid), each an attractor at the free point
    ///   nearest its centre with weight `urgency · capability · patrol_cell_weight`; under an
    ///   assignment or a CBBA bundle naming a sector, only that sector's open cells, until the
    ///   UAV believes them swept and then every open cell of the area
    ///   ([`Focus::patrol_cells`]);
    /// * σ_j comes from the broadcast (`σ_j² = σ² + 2·D·age`);
    /// * a **moving target is led** (see [`Agent::measure_and_lead`]).
    ///
    /// Under Lloyd the one attractor is the centroid of the UAV's Voronoi cell instead; a UAV
    /// heading to charge has its pad as the one attractor, whatever the algorithm.
    /// Reads the tasks, the capability and the distances; returns the attractors (in the
    /// buffer kept in the scratch space).
    pub(super) fn attractors(&mut self, obs: &Observation<'_>, p: Vec2) -> Vec<Attractor> {
        let mut attractors = std::mem::take(&mut self.scratch.attractors);
        attractors.clear();
        if let Some(pad) = self.energy.pad() {
            attractors.push(Attractor {
                task_id: NONE_ID,
                kind: task_kind::INSPECTION,
                pos: pad,
                aim: pad,
                vel: Vec2::zeros(),
                weight: 1.0,
                sigma: self.params.sigma,
                dist: self.distances.distance(p, pad),
                serve_radius: 0.0,
                serve_centre: pad,
                remaining_s: 0.0,
                deadline: f64::INFINITY,
                tail_m: 0.0,
            });
            return attractors;
        }
        match self.allocation.focus(obs) {
            Focus::Centroid => {
                if let Some(c) = self.centroid(obs, p) {
                    attractors.push(Attractor {
                        task_id: NONE_ID,
                        kind: task_kind::INSPECTION,
                        pos: c,
                        aim: c,
                        vel: Vec2::zeros(),
                        weight: 1.0,
                        sigma: self.params.sigma,
                        dist: self.distances.distance(p, c),
                        serve_radius: 0.0,
                        serve_centre: c,
                        remaining_s: 0.0,
                        deadline: f64::INFINITY,
                        tail_m: 0.0,
                    });
                }
            }
            focus => {
                for task in obs.tasks.iter().filter(|t| focus.includes(t)) {
                    self.map_task(task, focus.patrol_cells(task), p, &mut attractors);
                }
                self.measure_and_lead(p, &mut attractors);
            }
        }
        attractors
    }

    /// The attractors of one task (none when this type cannot serve it), appended to
    /// `attractors`; a patrol area's are its sweep cells in `open`. A point task's distance is
    /// left `NaN` for [`Agent::measure_and_lead`].
    fn map_task(&mut self, task: &TaskWire, open: u64, p: Vec2, attractors: &mut Vec<Attractor>) {
        let cap = self.capability.can_serve(task.kind);
        if cap <= 0.0 || !(task.urgency.is_finite() && task.urgency > 0.0) {
            return;
        }
        let sigma = if task.sigma.is_finite() && task.sigma > 1.0 { task.sigma } else { self.params.sigma };
        let centre = v2(task.pos[0], task.pos[1]);
        if !finite(centre) {
            return;
        }
        if task.kind == task_kind::PATROL {
            let weight = task.urgency * cap * self.params.patrol_cell_weight;
            self.distances.patrol_cells(task, open, p, |q, dist| {
                attractors.push(Attractor {
                    task_id: task.id,
                    kind: task.kind,
                    pos: q,
                    aim: q,
                    vel: Vec2::zeros(),
                    weight,
                    sigma,
                    dist,
                    serve_radius: task.radius,
                    serve_centre: centre,
                    remaining_s: 0.0,
                    deadline: task.deadline,
                    tail_m: 0.0,
                });
            });
        } else {
            let serve_radius =
                if task.kind == task_kind::TRACKING { self.sensing.min(task.radius.max(1.0)) } else { task.radius };
            attractors.push(Attractor {
                task_id: task.id,
                kind: task.kind,
                pos: centre,
                aim: centre,
                vel: v2(task.vel[0], task.vel[1]),
                weight: task.urgency * cap,
                sigma,
                dist: f64::NAN,
                serve_radius,
                serve_centre: centre,
                remaining_s: self.beliefs.service_left(task),
                deadline: task.deadline,
                tail_m: self.params.tail_s * self.limits.max_speed,
            });
        }
    }

    /// The geodesic distance of every point attractor; and a moving target is led: the UAV
    /// aims at `pos + vel·τ` with `τ = min(distance / v_max, 8 s)`, where it will be when the
    /// UAV could get there, if that point is free.
    fn measure_and_lead(&self, p: Vec2, attractors: &mut [Attractor]) {
        for a in attractors.iter_mut() {
            if a.dist.is_nan() {
                a.dist = self.distances.distance(p, a.pos);
            }
            let speed = a.vel.norm();
            if speed > 0.5 && a.dist.is_finite() {
                let tau = (a.dist / self.limits.max_speed).min(8.0);
                let ahead = a.pos + a.vel * tau;
                if self.city.is_free(ahead) {
                    a.aim = ahead;
                }
            }
        }
    }
}
