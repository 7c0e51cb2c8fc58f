//! The Hungarian algorithm (Kuhn–Munkres, O(n³), potentials form): the optimal assignment
//! of the per-epoch problem, each item slot (a point task, or one sector of a patrol area)
//! to at most one UAV. It is optimal for one re-plan epoch, not for the whole dynamic run;
//! the shared cost's hysteresis makes it the strongest centralized reference (DESIGN.md §6):
//! the keep-bonus `keep_s` on each UAV's current item, the remaining service in the cost, and
//! the broadcast urgency, which service does not consume ([`super`] has the cost).
//!
//! Kept by hand rather than `pathfinding::kuhn_munkres`: the per-epoch problem has exact
//! ties (two UAVs of a type reaching two equally urgent tasks through a common waypoint
//! cost the same either way round), so the optimum is not unique and which plan wins is
//! part of the results. This solver breaks ties by its own order of `f64` operations;
//! `kuhn_munkres` needs totally ordered (integer) weights, and with the costs quantised it
//! picked the other, equally cheap plan in 6 re-plans of `bench --rounds 5 --algorithms
//! hungarian`, which changed every allocation metric of that bench.

use super::{Allocator, INFEASIBLE, Problem};

/// The Hungarian allocator.
#[derive(Debug, Clone, Copy, Default)]
pub struct Hungarian;

/// Minimum-cost perfect assignment of a square matrix: `result[row] = column`.
pub fn solve_square(cost: &[Vec<f64>]) -> Vec<usize> {
    let n = cost.len();
    if n == 0 {
        return Vec::new();
    }
    // 1-based potentials formulation (e-maxx).
    let inf = f64::INFINITY;
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; n + 1];
    let mut p = vec![0usize; n + 1];
    let mut way = vec![0usize; n + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        let mut minv = vec![inf; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = inf;
            let mut j1 = 0usize;
            for j in 1..=n {
                if !used[j] {
                    let cur = cost[i0 - 1][j - 1] - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=n {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut result = vec![0usize; n];
    for j in 1..=n {
        if p[j] > 0 {
            result[p[j] - 1] = j - 1;
        }
    }
    result
}

impl Allocator for Hungarian {
    fn name(&self) -> &'static str {
        "hungarian"
    }

    fn assign(&mut self, problem: &Problem) -> Vec<Option<usize>> {
        // Columns: one per task slot, then one "idle" column per UAV (cost 0).
        let slots: Vec<usize> =
            problem.tasks.iter().enumerate().flat_map(|(t, task)| std::iter::repeat_n(t, task.capacity)).collect();
        let n_u = problem.uavs.len();
        let n = n_u.max(slots.len() + n_u);
        let big = INFEASIBLE;
        let mut cost = vec![vec![0.0; n]; n];
        for (r, row) in cost.iter_mut().enumerate() {
            for (c, cell) in row.iter_mut().enumerate() {
                *cell = if r < n_u && c < slots.len() { problem.cost(r, slots[c]).min(big) } else { 0.0 };
            }
        }
        let cols = solve_square(&cost);
        (0..n_u)
            .map(|u| {
                let c = cols[u];
                (c < slots.len() && problem.cost(u, slots[c]) < big).then(|| slots[c])
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::tests::random_problem;

    fn brute_force(cost: &[Vec<f64>]) -> f64 {
        fn go(cost: &[Vec<f64>], row: usize, used: &mut Vec<bool>) -> f64 {
            if row == cost.len() {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for c in 0..cost.len() {
                if !used[c] {
                    used[c] = true;
                    best = best.min(cost[row][c] + go(cost, row + 1, used));
                    used[c] = false;
                }
            }
            best
        }
        go(cost, 0, &mut vec![false; cost.len()])
    }

    #[test]
    fn the_hungarian_solution_equals_brute_force_on_random_matrices() {
        let mut rng = citymap::rng::Rng::new(42);
        for n in 1..=7 {
            for _ in 0..20 {
                let cost: Vec<Vec<f64>> = (0..n).map(|_| (0..n).map(|_| rng.range(-50.0, 100.0)).collect()).collect();
                let sut = solve_square(&cost);
                let total: f64 = sut.iter().enumerate().map(|(r, &c)| cost[r][c]).sum();
                let mut cols = sut.clone();
                cols.sort_unstable();
                cols.dedup();
                assert_eq!(cols.len(), n, "not a permutation");
                assert!((total - brute_force(&cost)).abs() < 1e-6, "n={n}: {total} vs {}", brute_force(&cost));
            }
        }
    }

    #[test]
    fn the_keep_bonus_keeps_a_uav_on_its_current_item_when_an_alternative_is_marginally_cheaper() {
        let mut sut = random_problem(4, 2, 3);
        for t in sut.tasks.iter_mut() {
            t.urgency = 0.5;
        }
        // UAV 0 serves item 0 (20 s away); item 2 is 6 s nearer. UAV 1 is far from both.
        sut.travel_s = vec![vec![20.0, 90.0, 14.0], vec![80.0, 30.0, 85.0]];
        assert_eq!(Hungarian.assign(&sut), vec![Some(2), Some(1)], "without hysteresis it hops");
        sut.current = vec![Some(0), Some(1)];
        sut.keep_s = 15.0;
        assert_eq!(Hungarian.assign(&sut), vec![Some(0), Some(1)]);
        // A much cheaper alternative still wins.
        sut.travel_s[0][2] = 2.0;
        sut.travel_s[0][0] = 60.0;
        assert_eq!(Hungarian.assign(&sut)[0], Some(2));
    }

    #[test]
    fn the_allocator_is_no_worse_than_any_random_feasible_plan() {
        for seed in 0..10 {
            let problem = random_problem(seed, 5, 4);
            let mut sut = Hungarian;
            let plan = sut.assign(&problem);
            let best = problem.objective(&plan);
            let mut rng = citymap::rng::Rng::new(seed + 100);
            for _ in 0..200 {
                let mut other: Vec<Option<usize>> =
                    (0..5).map(|_| if rng.chance(0.2) { None } else { Some(rng.below(4)) }).collect();
                problem.repair(&mut other);
                assert!(best <= problem.objective(&other) + 1e-6);
            }
        }
    }
}
