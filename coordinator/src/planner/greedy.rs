//! The paper's "A*" baseline: nearest-first greedy assignment on A* (grid shortest path)
//! travel cost. Repeatedly gives the free capable UAV–item pair with the fewest seconds of
//! the shared cost ([`Problem::seconds`]: flight over capability plus remaining service,
//! less the keep-bonus of a UAV's current item), urgency breaking ties, until no UAV or item
//! slot is left.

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
                    pairs.push((problem.seconds(u, t), -problem.tasks[t].urgency, u, t));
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

    #[test]
    fn a_uav_keeps_its_current_item_when_another_is_only_marginally_nearer() {
        let mut sut = random_problem(3, 1, 2);
        sut.travel_s = vec![vec![20.0, 12.0]];
        assert_eq!(NearestFirst.assign(&sut), vec![Some(1)]);
        sut.current = vec![Some(0)];
        sut.keep_s = 15.0;
        assert_eq!(NearestFirst.assign(&sut), vec![Some(0)], "8 s nearer is within the keep-bonus");
        sut.travel_s = vec![vec![40.0, 12.0]];
        assert_eq!(NearestFirst.assign(&sut), vec![Some(1)], "28 s nearer is not");
    }
}
