//! Stage 2, workload: the demand a UAV feels is net of the work already claimed, and of the
//! work that cannot be done in time.

use citymap::geom::{Vec2, v2};
use ipc_types::{Claim, state_flags, task_kind};

use super::attractors::Attractor;
use super::{Agent, Observation};

/// The time (s) within which the believed demand must be servable by this UAV and the capable
/// neighbours it hears, or work is scarce.
pub(super) const SCARCITY_HORIZON_S: f64 = 150.0;

impl Agent {
    /// **2. Workload** (with `workload = true`; not under Lloyd).
    /// * **Point tasks, by the claims relay** (CoordField): if the relayed claim for the task
    ///   beats this agent's own (serving first, then nearer, then lower id), the attractor's
    ///   weight becomes 0. The own claim uses the distance published last tick if the agent
    ///   already held that target, which gives some hysteresis.
    /// * **Patrol cells.** A cell loses its weight if a patrol-capable neighbour targets the
    ///   same cell and either serves while this UAV does not, or is nearer (ties to the lower
    ///   id) with the same serving status. Each patrol-capable neighbour k also multiplies a
    ///   cell's weight by the Gaussian workload field `1 − exp(−d_k²/2s²)`, `d_k` its distance
    ///   to the cell and `s` this UAV's sensing radius.
    ///
    /// * **Scarcity** (`scarcity = true`, CoordField): a point task it cannot finish before
    ///   its deadline (now + path at top speed + the service left) pulls it not at all; and
    ///   while the believed demand exceeds what it and the capable neighbours it hears can
    ///   serve in [`SCARCITY_HORIZON_S`], a point task's weight is divided by
    ///   `1 + remaining service / scarcity_s`: urgency per second needed to finish.
    ///
    /// Reads the neighbours, the claim table and the state published last tick; writes the
    /// attractors' weights.
    pub(super) fn workload(&self, obs: &Observation<'_>, p: Vec2, attractors: &mut [Attractor]) {
        if !self.params.workload || !self.allocation.shares_workload() {
            return;
        }
        if self.params.scarcity && self.allocation.claim_table().is_some() {
            self.scarcity(obs, attractors);
        }
        let my_last = self.last.filter(|s| s.tick.checked_add(1) == Some(obs.tick));
        let claims = self.allocation.claim_table();
        for a in attractors.iter_mut() {
            let mine_before = my_last.is_some_and(|s| {
                s.target_task == a.task_id && (v2(s.target_pos[0], s.target_pos[1]) - a.pos).norm() < 1.0
            });
            let my_dist = match (mine_before, my_last) {
                (true, Some(s)) => s.target_dist,
                _ => a.dist,
            };
            let i_serve = a.kind != task_kind::PATROL && (p - a.serve_centre).norm() <= a.serve_radius;
            if a.kind != task_kind::PATROL
                && let Some(table) = claims
            {
                let mine = Claim {
                    task: a.task_id,
                    holder: self.id,
                    tick: obs.tick,
                    dist: my_dist,
                    finish_t: self.finish_at(obs.sim_time, my_dist, a.remaining_s),
                    serving: u8::from(i_serve),
                    ..Claim::EMPTY
                };
                if table.beaten(&mine) {
                    a.weight = 0.0;
                    continue;
                }
            }
            if a.kind == task_kind::PATROL {
                self.patrol_workload(obs, a, my_dist, i_serve);
            }
        }
    }

    /// The scarcity rules of [`Agent::workload`].
    fn scarcity(&self, obs: &Observation<'_>, attractors: &mut [Attractor]) {
        let v = self.limits.max_speed.max(0.1);
        let mut demand = 0.0;
        for task in obs.tasks.iter().filter(|t| self.capability.can_serve(t.kind) > 0.0) {
            demand += if task.kind == task_kind::PATROL {
                f64::from(task.cells.count_ones()) * task.cell_size.max(0.0) / v
            } else {
                self.beliefs.service_left(task)
            };
        }
        let helpers = obs.neighbours.iter().filter(|k| k.capability.iter().any(|c| *c > 0.0)).count();
        let scarce = demand > (1 + helpers) as f64 * SCARCITY_HORIZON_S;
        for a in attractors.iter_mut().filter(|a| a.kind != task_kind::PATROL && a.task_id != ipc_types::NONE_ID) {
            if self.finish_at(obs.sim_time, a.dist, a.remaining_s) > a.deadline {
                a.weight = 0.0;
            } else if scarce {
                a.weight /= 1.0 + a.remaining_s / self.params.scarcity_s;
            }
        }
    }

    /// The neighbours' share of patrol cell `a` (see [`Agent::workload`]).
    fn patrol_workload(&self, obs: &Observation<'_>, a: &mut Attractor, my_dist: f64, i_serve: bool) {
        for k in obs.neighbours {
            if k.capability.get(a.kind as usize).copied().unwrap_or(0.0) <= 0.0 {
                continue;
            }
            let same = k.target_task == a.task_id
                && a.kind == task_kind::PATROL
                && (v2(k.target_pos[0], k.target_pos[1]) - a.pos).norm() < 1.0;
            if same {
                let k_serves = k.flags & state_flags::SERVING != 0;
                let k_closer = k.target_dist < my_dist || (k.target_dist == my_dist && k.id < self.id);
                if (k_serves && !i_serve) || (k_closer && (k_serves == i_serve)) {
                    a.weight = 0.0;
                    break;
                }
            }
            if a.kind == task_kind::PATROL && k.capability[task_kind::PATROL as usize] > 0.0 {
                let d2 = (v2(k.pos[0], k.pos[1]) - a.pos).norm_squared();
                let s = self.sensing.max(1.0);
                let x = d2 / (2.0 * s * s);
                // Beyond x = 38, exp(−x) < 2⁻⁵⁴ and the factor is exactly 1.
                if x <= 38.0 {
                    a.weight *= 1.0 - (-x).exp();
                }
            }
        }
    }
}
