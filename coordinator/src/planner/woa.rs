//! The paper's WOA baseline: the whale optimisation algorithm (Mirjalili & Lewis 2016,
//! "The Whale Optimization Algorithm", Adv. Eng. Softw. 95) over the task → UAV assignment.
//!
//! **Encoding and fitness:** as GWO ([`super::gwo`]): a whale is `x ∈ [0, m+1)^n`, component
//! `x_u` floored to a task index (`m` = idle), the decoded plan repaired with
//! [`Problem::repair`] and scored with [`Problem::objective`] (minimised).
//!
//! **Parameters** (the standard ones; scenario keys `[planner] woa_whales`, `woa_iterations`):
//! 20 whales × 40 iterations by default; `X*` is the best position
//! found so far; `a` decreases linearly from 2 to 0; per whale and iteration
//! `A = 2a·r1 − a`, `C = 2·r2`, `p ∈ [0, 1)`, `l ∈ [−1, 1]` (fresh uniform draws), spiral
//! constant `b = 1`. With `p < 0.5`: if `|A| < 1` encircling, `X ← X* − A·|C·X* − X|`,
//! else search, `X ← X_rand − A·|C·X_rand − X|` around a random whale; with `p ≥ 0.5` the
//! bubble-net spiral `X ← |X* − X|·e^{bl}·cos(2πl) + X*`. Positions are clamped to the box.
//!
//! **Initial population (warm start):** uniform in the box, whale 0 the greedy nearest-first
//! plan ([`super::greedy::NearestFirst`]) and whale 1 the previous plan repaired to
//! feasibility ([`Problem::warm_start`], when the problem has one), encoded at cell centres
//! (common practice; the search never returns a plan worse than either).
//!
//! **Randomness:** one run generator per call from the seed and a fingerprint of the
//! problem ([`super::gwo::run_rng`]); [`super::allocator_for`] uses [`DEFAULT_SEED`].

use citymap::scenario::PlannerParams;

use super::gwo::{Search, Space, run_rng, seed_plans};
use super::{Allocator, Problem};

/// The seed of the allocator built by [`super::allocator_for`].
pub const DEFAULT_SEED: u64 = 0x3A_2016;

/// Stream label mixed into the seed.
const STREAM: u64 = 0x77_6F_61; // "woa"

/// The spiral's shape constant.
const B: f64 = 1.0;

/// The whale optimisation algorithm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Woa {
    pub seed: u64,
    /// Pod size.
    pub whales: usize,
    pub iterations: usize,
    /// Put the greedy plan in the initial population.
    pub seed_with_greedy: bool,
    /// Put the previous plan (when the problem has one) in the initial population.
    pub warm_start: bool,
}

impl Woa {
    /// The standard parameters (20 whales × 40 iterations, greedy-seeded, warm-started) with
    /// `seed`.
    pub fn new(seed: u64) -> Self {
        Self::with_params(seed, &PlannerParams::default())
    }

    /// The parameters of `params` (`woa_whales`, `woa_iterations`), greedy-seeded and
    /// warm-started, with `seed`.
    pub fn with_params(seed: u64, params: &PlannerParams) -> Self {
        Self {
            seed,
            whales: params.woa_whales as usize,
            iterations: params.woa_iterations as usize,
            seed_with_greedy: true,
            warm_start: true,
        }
    }

    /// The search with its trace.
    pub fn search(&self, problem: &Problem) -> Search {
        let n = problem.uavs.len();
        let m = problem.tasks.len();
        if n == 0 || m == 0 {
            return Search::empty(n);
        }
        let mut rng = run_rng(self.seed, STREAM, problem);
        let space = Space::new(problem);
        let size = self.whales.max(1);
        let seeds = seed_plans(problem, self.seed_with_greedy, self.warm_start);
        let mut pod = space.initial_population(size, &seeds, &mut rng);
        let mut best_x = pod[0].clone();
        let mut best_f = f64::INFINITY;
        for x in &pod {
            let f = space.evaluate(problem, x).1;
            if f < best_f {
                best_f = f;
                best_x.clone_from(x);
            }
        }
        let mut trace = vec![best_f];
        for it in 0..self.iterations {
            let a = 2.0 - 2.0 * it as f64 / self.iterations as f64;
            for i in 0..size {
                let big_a = 2.0 * a * rng.unit() - a;
                let big_c = 2.0 * rng.unit();
                let p = rng.unit();
                let l = rng.range(-1.0, 1.0);
                if p < 0.5 {
                    // Encircle the best (exploit) or a random whale (explore).
                    let target = if big_a.abs() < 1.0 { best_x.clone() } else { pod[rng.below(size)].clone() };
                    for (xj, &tj) in pod[i].iter_mut().zip(&target) {
                        let d = (big_c * tj - *xj).abs();
                        *xj = space.clamp(tj - big_a * d);
                    }
                } else {
                    let spiral = (B * l).exp() * (std::f64::consts::TAU * l).cos();
                    for (xj, &bj) in pod[i].iter_mut().zip(&best_x) {
                        let d = (bj - *xj).abs();
                        *xj = space.clamp(d * spiral + bj);
                    }
                }
            }
            for x in &pod {
                let f = space.evaluate(problem, x).1;
                if f < best_f {
                    best_f = f;
                    best_x.clone_from(x);
                }
            }
            trace.push(best_f);
        }
        let (plan, best) = space.evaluate(problem, &best_x);
        Search { plan, best, trace }
    }
}

impl Allocator for Woa {
    fn name(&self) -> &'static str {
        "woa"
    }

    fn assign(&mut self, problem: &Problem) -> Vec<Option<usize>> {
        self.search(problem).plan
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::tests::random_problem;
    use crate::planner::tests::{
        assert_empty_problems_give_plans_of_the_right_length, assert_feasible_with_incapable_uavs_and_shared_tasks,
        assert_never_worse_than_the_previous_plan, assert_same_seed_same_plan,
    };

    #[test]
    fn a_warm_started_pod_is_never_worse_than_the_previous_plan_on_an_unchanged_problem() {
        assert_never_worse_than_the_previous_plan(|warm| {
            let sut = Woa { warm_start: warm, ..Woa::new(5) };
            move |p: &Problem| sut.search(p)
        });
    }

    #[test]
    fn the_best_fitness_never_gets_worse_than_the_initial_pod_and_improves_somewhere() {
        let mut improved = 0;
        for seed in 0..6 {
            let problem = random_problem(seed, 8, 12);
            let sut = Woa::new(7);
            let run = sut.search(&problem);
            assert_eq!(run.trace.len(), sut.iterations + 1);
            assert!(run.trace.windows(2).all(|w| w[1] <= w[0]), "trace not monotone: {:?}", run.trace);
            assert!(run.best <= run.trace[0]);
            assert_eq!(run.best, problem.objective(&run.plan));
            if run.best < run.trace[0] - 1e-9 {
                improved += 1;
            }
        }
        assert!(improved >= 1, "no instance improved on its initial pod");
    }

    #[test]
    fn the_search_improves_on_a_random_pod_without_the_greedy_seed() {
        let problem = random_problem(11, 20, 40);
        let sut = Woa { seed_with_greedy: false, ..Woa::new(3) };
        let run = sut.search(&problem);
        assert!(run.best < run.trace[0], "{:?}", run.trace);
    }

    #[test]
    fn the_returned_plan_is_feasible_even_with_incapable_uavs_and_shared_tasks() {
        assert_feasible_with_incapable_uavs_and_shared_tasks(&mut Woa::new(1));
    }

    #[test]
    fn the_same_seed_and_problem_give_the_same_plan() {
        assert_same_seed_same_plan(Woa::new);
    }

    #[test]
    fn an_empty_problem_gives_a_plan_of_the_right_length() {
        assert_empty_problems_give_plans_of_the_right_length(&mut Woa::new(1));
    }
}
