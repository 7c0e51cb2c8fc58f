//! The paper's ACO baseline: ant colony optimisation (Dorigo's Ant System with an elitist,
//! ACS-style global update by the best-so-far ant) over the task → UAV assignment.
//!
//! **Construction:** each ant visits the UAVs in its own random order and gives each one a
//! task with free capacity, or "idle", with probability `∝ τ_uk^α · η_uk^β`. Capacities are
//! respected during construction, and a pair whose cost is not below idle's (type mismatch,
//! unreachable, or travel beyond the horizon) is never offered, so every ant's plan is
//! feasible ([`Problem::repair`] is still applied, as a no-op guard).
//!
//! **Heuristic:** `η_ut = g_ut / g_max` with `g_ut = −cost(u, t) = w_t (H − T_ut/cap)`, the
//! gain of the pair over leaving the UAV idle (exactly its contribution to the objective),
//! normalised by the largest gain of the problem; idle has `η = 0.1`. (The gain is used
//! rather than `1 / (1 + w T/cap)`, which would steer ants towards low-urgency tasks.)
//!
//! **Fitness** (minimised): [`Problem::objective`] of the plan, as GWO and WOA.
//!
//! **Parameters** (scenario keys `[planner] aco_*`): `α = 1`, `β = 2`, evaporation
//! `ρ = 0.1`, 20 ants × 30 iterations by default, `τ0 = 1` on every (UAV, task or idle)
//! pair. After each iteration every `τ` evaporates, `τ ← (1 − ρ) τ`, and the best-so-far
//! plan deposits `ρ · 1` on each of its pairs.
//!
//! **Initial best (warm start):** the better of the greedy nearest-first plan
//! ([`super::greedy::NearestFirst`]) and the previous plan repaired to feasibility
//! ([`Problem::warm_start`]) is the initial best-so-far, so it deposits from the first
//! iteration on (common practice; the colony never returns a plan worse than either).
//!
//! **Randomness:** one run generator per call from the seed and a fingerprint of the
//! problem ([`super::gwo::run_rng`]); [`super::allocator_for`] uses [`DEFAULT_SEED`].

use citymap::scenario::PlannerParams;

use super::gwo::{Search, run_rng, seed_plans};
use super::{Allocator, Problem};

/// The seed of the allocator built by [`super::allocator_for`].
pub const DEFAULT_SEED: u64 = 0xAC0_1996;

/// Stream label mixed into the seed.
const STREAM: u64 = 0x61_63_6F; // "aco"

/// The heuristic desirability of leaving a UAV idle (a pair's is at most 1).
const IDLE_HEURISTIC: f64 = 0.1;

/// Ant colony optimisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aco {
    pub seed: u64,
    pub ants: usize,
    pub iterations: usize,
    /// Pheromone exponent.
    pub alpha: f64,
    /// Heuristic exponent.
    pub beta: f64,
    /// Evaporation rate.
    pub rho: f64,
    /// Start from the greedy plan as the best-so-far.
    pub seed_with_greedy: bool,
    /// Start from the previous plan (when the problem has one) as the best-so-far.
    pub warm_start: bool,
}

impl Aco {
    /// The standard parameters (α = 1, β = 2, ρ = 0.1, 20 ants × 30 iterations, greedy-
    /// seeded and warm-started) with `seed`.
    pub fn new(seed: u64) -> Self {
        Self::with_params(seed, &PlannerParams::default())
    }

    /// The parameters of `params` (`aco_ants`, `aco_iterations`, `aco_alpha`, `aco_beta`,
    /// `aco_rho`), greedy-seeded and warm-started, with `seed`.
    pub fn with_params(seed: u64, params: &PlannerParams) -> Self {
        Self {
            seed,
            ants: params.aco_ants as usize,
            iterations: params.aco_iterations as usize,
            alpha: params.aco_alpha,
            beta: params.aco_beta,
            rho: params.aco_rho,
            seed_with_greedy: true,
            warm_start: true,
        }
    }

    /// The search with its trace (`trace[0]`: the best after the first colony, greedy plan
    /// included; then after each further iteration).
    pub fn search(&self, problem: &Problem) -> Search {
        let n = problem.uavs.len();
        let m = problem.tasks.len();
        if n == 0 || m == 0 {
            return Search::empty(n);
        }
        let mut rng = run_rng(self.seed, STREAM, problem);
        // η^β, 0 for pairs never offered (cost ≥ 0, which includes INFEASIBLE); column m is idle.
        let gain: Vec<Vec<f64>> = (0..n)
            .map(|u| {
                (0..m)
                    .map(|t| {
                        let c = problem.cost(u, t);
                        if c < 0.0 { -c } else { 0.0 }
                    })
                    .collect()
            })
            .collect();
        let g_max = gain.iter().flatten().copied().fold(0.0, f64::max);
        let eta_beta: Vec<Vec<f64>> = gain
            .iter()
            .map(|row| {
                row.iter()
                    .map(|&g| if g > 0.0 { (g / g_max).powf(self.beta) } else { 0.0 })
                    .chain(std::iter::once(IDLE_HEURISTIC.powf(self.beta)))
                    .collect()
            })
            .collect();
        let mut tau = vec![vec![1.0_f64; m + 1]; n];

        let (mut best_plan, mut best_f) = (vec![None; n], f64::INFINITY);
        for plan in seed_plans(problem, self.seed_with_greedy, self.warm_start) {
            let f = problem.objective(&plan);
            if f < best_f {
                (best_plan, best_f) = (plan, f);
            }
        }
        let mut trace = Vec::with_capacity(self.iterations);
        let mut weight = vec![vec![0.0; m + 1]; n];
        let mut order: Vec<usize> = (0..n).collect();
        let mut load = vec![0usize; m];
        let mut plan = vec![None; n];
        let mut choice = vec![0.0; m + 1];
        for _ in 0..self.iterations.max(1) {
            for u in 0..n {
                for k in 0..=m {
                    weight[u][k] = if eta_beta[u][k] > 0.0 { tau[u][k].powf(self.alpha) * eta_beta[u][k] } else { 0.0 };
                }
            }
            for _ in 0..self.ants.max(1) {
                // Fisher–Yates shuffle of the UAV order.
                for i in (1..n).rev() {
                    order.swap(i, rng.below(i + 1));
                }
                load.fill(0);
                for &u in &order {
                    let mut total = 0.0;
                    for k in 0..=m {
                        let open = k == m || load[k] < problem.tasks[k].capacity;
                        choice[k] = if open { weight[u][k] } else { 0.0 };
                        total += choice[k];
                    }
                    let mut r = rng.unit() * total;
                    let mut pick = m;
                    for (k, &w) in choice.iter().enumerate() {
                        if w > 0.0 {
                            pick = k;
                            if r < w {
                                break;
                            }
                            r -= w;
                        }
                    }
                    if pick < m {
                        load[pick] += 1;
                        plan[u] = Some(pick);
                    } else {
                        plan[u] = None;
                    }
                }
                problem.repair(&mut plan);
                let f = problem.objective(&plan);
                if f < best_f {
                    best_f = f;
                    best_plan.clone_from(&plan);
                }
            }
            // Evaporation everywhere, elitist deposit on the best-so-far pairs.
            for row in tau.iter_mut() {
                for v in row.iter_mut() {
                    *v *= 1.0 - self.rho;
                }
            }
            for (u, t) in best_plan.iter().enumerate() {
                tau[u][t.unwrap_or(m)] += self.rho;
            }
            trace.push(best_f);
        }
        Search { best: problem.objective(&best_plan), plan: best_plan, trace }
    }
}

impl Allocator for Aco {
    fn name(&self) -> &'static str {
        "aco"
    }

    fn assign(&mut self, problem: &Problem) -> Vec<Option<usize>> {
        self.search(problem).plan
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::INFEASIBLE;
    use crate::planner::greedy::NearestFirst;
    use crate::planner::tests::random_problem;
    use crate::planner::tests::{
        assert_empty_problems_give_plans_of_the_right_length, assert_feasible,
        assert_feasible_with_incapable_uavs_and_shared_tasks, assert_never_worse_than_the_previous_plan,
        assert_same_seed_same_plan,
    };

    #[test]
    fn the_best_fitness_never_gets_worse_than_the_first_colony_and_improves_somewhere() {
        let mut improved = 0;
        for seed in 0..6 {
            let problem = random_problem(seed, 8, 12);
            let sut = Aco::new(7);
            let run = sut.search(&problem);
            assert_eq!(run.trace.len(), sut.iterations);
            assert!(run.trace.windows(2).all(|w| w[1] <= w[0]), "trace not monotone: {:?}", run.trace);
            assert!(run.best <= run.trace[0]);
            assert_eq!(run.best, problem.objective(&run.plan));
            if run.best < run.trace[0] - 1e-9 {
                improved += 1;
            }
        }
        assert!(improved >= 1, "no instance improved on its first colony");
    }

    #[test]
    fn the_colony_beats_or_matches_the_greedy_plan_and_beats_it_somewhere() {
        let mut better = 0;
        for seed in 0..6 {
            let problem = random_problem(seed, 20, 40);
            let greedy = problem.objective(&NearestFirst.assign(&problem));
            let run = Aco::new(1).search(&problem);
            assert!(run.best <= greedy);
            if run.best < greedy - 1e-9 {
                better += 1;
            }
        }
        assert!(better >= 1);
    }

    #[test]
    fn the_returned_plan_is_feasible_even_with_incapable_uavs_and_shared_tasks() {
        let problem = assert_feasible_with_incapable_uavs_and_shared_tasks(&mut Aco::new(1));
        // Every ant respects capacities by construction, even without the greedy seed.
        let run = Aco { seed_with_greedy: false, ..Aco::new(2) }.search(&problem);
        assert_feasible(&problem, &run.plan);
        assert!(run.best < INFEASIBLE);
    }

    #[test]
    fn the_same_seed_and_problem_give_the_same_plan() {
        assert_same_seed_same_plan(Aco::new);
    }

    #[test]
    fn a_warm_started_colony_is_never_worse_than_the_previous_plan_on_an_unchanged_problem() {
        assert_never_worse_than_the_previous_plan(|warm| {
            let sut = Aco { warm_start: warm, ..Aco::new(5) };
            move |p: &Problem| sut.search(p)
        });
    }

    #[test]
    fn an_empty_problem_gives_a_plan_of_the_right_length() {
        assert_empty_problems_give_plans_of_the_right_length(&mut Aco::new(1));
    }
}
