//! Stage 3, the task potential: log-space φ, its direction and the preferred velocity.

use citymap::geom::{Vec2, clamp_norm, finite, v2};
use ipc_types::{AgentState, state_flags, task_kind};

use super::attractors::Attractor;
use super::{Agent, Observation};
use crate::field;

/// Pulls whose resultant is below this share of their summed magnitudes cancel: the UAV
/// heads for the dominant attractor instead of following their (near-zero) sum.
pub(super) const CANCELLING: f64 = 0.5;

/// What the potential hands on to the later stages.
#[derive(Clone, Copy, Debug)]
pub(super) struct Preference {
    /// φ at the UAV (0 with no attractor).
    pub(super) phi: f64,
    /// The velocity the task field asks for.
    pub(super) v_pref: Vec2,
    /// The dominant attractor is a point task (its claim is relayed).
    pub(super) target_is_point: bool,
}

/// The four indices with the largest `logs` (finite ones only), largest first, ties by
/// lower index: the first four of a full sort, without sorting everything.
fn top_four(logs: &[f64]) -> ([usize; 4], usize) {
    let mut best = [usize::MAX; 4];
    let mut n = 0;
    let better = |i: usize, j: usize| logs[i].total_cmp(&logs[j]).then(j.cmp(&i)).is_gt();
    for (i, l) in logs.iter().enumerate() {
        if !l.is_finite() {
            continue;
        }
        if n < 4 {
            best[n] = i;
            n += 1;
        } else if better(i, best[3]) {
            best[3] = i;
        } else {
            continue;
        }
        // Insertion step: move the new entry up to its place.
        let mut k = n - 1;
        while k > 0 && better(best[k], best[k - 1]) {
            best.swap(k, k - 1);
            k -= 1;
        }
    }
    (best, n)
}

impl Agent {
    /// **3. Potential.** Each attractor contributes `l_a = ln w'_a − d_a²/2σ_a²` (−∞ for zero
    /// weight or infinite distance) and `ln φ = logsumexp(l_a)`, so far tasks never underflow
    /// to zero (the "vanishing tails" trap). The dominant attractor is the largest term; the
    /// UAV publishes it as its target (task, point, geodesic distance, and `SERVING` within
    /// its service radius). The preferred velocity follows `∇ log φ`
    /// ([`Agent::preferred_velocity`]); with no attractor an idle UAV spreads out
    /// ([`Agent::idle_drift`]).
    ///
    /// Reads the attractors; writes the target fields of `state`.
    pub(super) fn potential(
        &mut self,
        obs: &Observation<'_>,
        p: Vec2,
        attractors: &[Attractor],
        state: &mut AgentState,
    ) -> Preference {
        let mut logs = std::mem::take(&mut self.scratch.logs);
        logs.clear();
        logs.extend(attractors.iter().map(|a| field::log_term_tailed(a.weight, a.dist, a.sigma, a.tail_m)));
        let log_phi = field::log_sum_exp(&logs);
        let phi = if log_phi.is_finite() { log_phi.exp() } else { 0.0 };
        let (top, n_top) = top_four(&logs);
        let order = &top[..n_top];
        let mut out = Preference { phi, v_pref: Vec2::zeros(), target_is_point: false };
        let star = order.first().map(|&best| self.committed(obs, attractors, &logs, best).unwrap_or(best));
        if let Some(star) = star.map(|i| attractors[i]) {
            let committed = order.first().is_some_and(|&best| attractors[best].pos != star.pos);
            out.v_pref = if committed {
                self.toward(p, &star, None)
            } else {
                self.preferred_velocity(p, attractors, &logs, order, log_phi, &star)
            };
            out.target_is_point = star.kind != task_kind::PATROL;
            state.target_task = star.task_id;
            state.target_pos = [star.pos.x, star.pos.y];
            state.target_dist = star.dist;
            if (p - star.serve_centre).norm() <= star.serve_radius {
                state.flags |= state_flags::SERVING;
            }
        } else if self.params.pressure {
            out.v_pref = self.idle_drift(obs, p).unwrap_or(out.v_pref);
        }
        self.scratch.logs = logs;
        out
    }

    /// **Commitment** (the execution layer must trap nobody, DESIGN.md §6): the attractor this
    /// UAV targeted last tick stays its target while its term is within `commit_margin` of
    /// the best (`l_a ≥ l_best − commit_margin`), so that it does not flip between two
    /// attractors of nearly equal pull. `None`: no commitment (no target last tick, it is
    /// gone, weighed out by the workload, or too far behind).
    fn committed(&self, obs: &Observation<'_>, attractors: &[Attractor], logs: &[f64], best: usize) -> Option<usize> {
        let last =
            self.last.filter(|s| s.tick.checked_add(1) == Some(obs.tick) && s.target_task != ipc_types::NONE_ID)?;
        let target = v2(last.target_pos[0], last.target_pos[1]);
        let i = attractors.iter().position(|a| a.task_id == last.target_task && (a.pos - target).norm() < 1.0)?;
        (logs[i].is_finite() && logs[i] >= logs[best] - self.params.commit_margin).then_some(i)
    }

    /// The preferred velocity towards the dominant attractor `star`. The **direction** is
    /// that of `∇ log φ = Σ π_a · (d_a/σ_a²) · u_a` over the four largest terms (`order`)
    /// with share `π_a = exp(l_a − ln φ) ≥ 0.01`, `u_a` the unit free-space direction
    /// towards the attractor's aim point; when those pulls nearly cancel (their resultant is
    /// less than [`CANCELLING`] of their summed magnitudes: two cells whose paths leave in
    /// opposite directions), it heads for `star` itself instead of sitting between them.
    /// The **speed comes from distance, not from |∇φ|** ([`Agent::toward`]).
    fn preferred_velocity(
        &mut self,
        p: Vec2,
        attractors: &[Attractor],
        logs: &[f64],
        order: &[usize],
        log_phi: f64,
        star: &Attractor,
    ) -> Vec2 {
        let mut grad = Vec2::zeros();
        let mut pulls = 0.0;
        for &i in order {
            let a = &attractors[i];
            let pi = (logs[i] - log_phi).exp();
            if pi < 0.01 {
                continue;
            }
            if let Some(dir) = self.distances.direction(p, a.aim) {
                let pull = pi * field::log_slope_tailed(a.dist, a.sigma, a.tail_m);
                grad += dir * pull;
                pulls += pull;
            }
        }
        let along = grad.norm() > 1e-12 && grad.norm() >= CANCELLING * pulls;
        self.toward(p, star, along.then(|| grad.normalize()))
    }

    /// The preferred velocity towards `star` along `dir` (or the free-space direction to it):
    /// far away `v_max`; within `slow_radius` of `star` and in line of sight a proportional
    /// capture with feed-forward, `v_pref = v_target + (x_a − x)·v_max/slow_radius`; in every
    /// case clamped to `max(0.5, √(2·a_max·r) + |v_target|)` so that the UAV can always stop at
    /// the attractor.
    fn toward(&mut self, p: Vec2, star: &Attractor, dir: Option<Vec2>) -> Vec2 {
        let v_max = self.limits.max_speed;
        let mut v_pref = Vec2::zeros();
        let dir = dir.or_else(|| self.distances.direction(p, star.aim));
        let capture = self.params.slow_radius;
        if star.dist <= capture && self.city.grid.line_of_sight(p, star.pos) {
            // Near the peak the Gaussian's gradient is linear: a proportional capture,
            // with the target's own motion fed forward.
            v_pref = star.vel + (star.pos - p) * (v_max / capture);
        } else if let Some(dir) = dir {
            v_pref = dir * v_max;
        }
        // Never faster than a stop at the attractor allows.
        let rel = (star.pos - p).norm();
        let stop = (2.0 * self.limits.max_accel * rel).sqrt() + star.vel.norm();
        clamp_norm(v_pref, v_max.min(stop.max(0.5)))
    }

    /// **Idle UAVs spread out** (no demand it can serve, `pressure = true`): drift away from
    /// the neighbours along `−Σ_k spiky_grad(x − x_k, idle_spread_m)` at up to 0.4 · v_max, so
    /// that the free part of the swarm covers the city and the next task is near someone.
    /// `None` when the neighbours' pushes cancel.
    fn idle_drift(&self, obs: &Observation<'_>, p: Vec2) -> Option<Vec2> {
        let spread = self.params.idle_spread_m;
        let mut away = Vec2::zeros();
        for k in obs.neighbours {
            let xk = v2(k.pos[0], k.pos[1]);
            if finite(xk) {
                away -= field::spiky_grad(p - xk, spread);
            }
        }
        if away.norm() > 1e-9 {
            let dir = away.normalize();
            let s = (away.norm() * spread / 3.0).min(1.0) * self.limits.max_speed * 0.4;
            Some(dir * s)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::top_four;

    #[test]
    fn top_four_is_the_head_of_a_full_sort() {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        for len in 0..40 {
            let logs: Vec<f64> = (0..len)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    match state % 7 {
                        0 => f64::NEG_INFINITY,
                        1 => -3.0, // ties
                        _ => -((state % 1000) as f64) / 100.0,
                    }
                })
                .collect();
            let mut order: Vec<usize> = (0..logs.len()).filter(|&i| logs[i].is_finite()).collect();
            order.sort_by(|&a, &b| logs[b].total_cmp(&logs[a]).then(a.cmp(&b)));
            order.truncate(4);
            let (sut, n) = top_four(&logs);
            assert_eq!(&sut[..n], &order[..], "logs {logs:?}");
        }
    }
}
