//! The paper's "A*" baseline: nearest-first greedy assignment on A* (grid shortest path)
//! travel cost. Repeatedly gives the closest free capable UAV–task pair, urgency breaking
//! ties, until no UAV or task slot is left.

use super::{Allocator, INFEASIBLE, Problem};

/// Nearest-first greedy.
#[derive(Debug, Clone, Copy, Default)]
pub struct NearestFirst;

impl Allocator for NearestFirst {
    fn name(&self) -> &'static str {
        "astar"
    }

    fn assign(&mut self, problem: &Problem) -> Vec<Option<usize>> {
        let mut pairs: Vec<(f64, f64, usize, usize)> = Vec::new();
        for u in 0..problem.uavs.len() {
            for t in 0..problem.tasks.len() {
                if problem.cost(u, t) < INFEASIBLE {
                    pairs.push((problem.travel_s[u][t], -problem.tasks[t].urgency, u, t));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)).then(a.3.cmp(&b.3)));
        let mut plan = vec![None; problem.uavs.len()];
        let mut load = vec![0usize; problem.tasks.len()];
        for (_, _, u, t) in pairs {
            if plan[u].is_none() && load[t] < problem.tasks[t].capacity {
                plan[u] = Some(t);
                load[t] += 1;
            }
        }
        plan
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::tests::random_problem;

    #[test]
    fn the_closest_pair_is_assigned_first_and_capacities_hold() {
        let mut problem = random_problem(3, 3, 2);
        problem.travel_s = vec![vec![5.0, 50.0], vec![6.0, 60.0], vec![70.0, 7.0]];
        let plan = NearestFirst.assign(&problem);
        assert_eq!(plan, vec![Some(0), None, Some(1)]);
    }
}
