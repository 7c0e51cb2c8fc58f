//! The paper's GWO baseline: the grey wolf optimiser (Mirjalili, Mirjalili & Lewis 2014,
//! "Grey Wolf Optimizer", Adv. Eng. Softw. 69) over the task → UAV assignment.
//!
//! **Encoding** (shared with [`super::woa`]): a wolf is a continuous vector
//! `x ∈ [0, m+1)^n`, one component per UAV (`n` UAVs, `m` tasks). Component `x_u` decodes to
//! `⌊x_u⌋`: a task index below `m`, idle at `m`. The decoded plan is made feasible with
//! [`Problem::repair`] (infeasible pairs and capacity overflow dropped, the cheapest UAVs
//! kept on each task) before it is scored; the position itself is left as it is.
//!
//! **Fitness** (minimised, shared by ACO, GWO and WOA): [`Problem::objective`] of the
//! repaired plan, the priority-weighted waiting `Σ w_t (T_ut/cap − H)` over assigned pairs
//! (capacity overflow and type mismatch would cost [`super::INFEASIBLE`], but repair has
//! already removed them).
//!
//! **Parameters** (the standard ones; scenario keys `[planner] gwo_wolves`, `gwo_iterations`):
//! 20 wolves × 40 iterations by default; the α, β, δ leaders are the
//! three best positions found so far; `a` decreases linearly from 2 to 0 over the iterations;
//! per component and per leader `A = 2a·r1 − a`, `C = 2·r2` with fresh `r1, r2 ∈ [0, 1)`,
//! `D = |C·X_L − X|`, `X_L' = X_L − A·D`, and the new position is `(X_α' + X_β' + X_δ')/3`,
//! clamped to the search box.
//!
//! **Initial population (warm start):** uniform in the box, except that wolf 0 is the greedy
//! nearest-first plan ([`super::greedy::NearestFirst`]) and wolf 1 the previous plan repaired
//! to feasibility ([`Problem::warm_start`], when the problem has one), both encoded at the
//! cell centres (`x_u = t + 0.5`). Seeding a metaheuristic with constructive solutions is
//! common practice; it means the search never returns a plan worse than either.
//!
//! **Randomness:** one [`Rng`] per call, derived from the allocator's seed and a fingerprint
//! of the problem ([`run_rng`]), so `assign` is a pure function of (seed, problem). The
//! allocator built by [`super::allocator_for`] uses [`DEFAULT_SEED`].

use citymap::rng::{Rng, splitmix64};
use citymap::scenario::PlannerParams;

use super::greedy::NearestFirst;
use super::{Allocator, Problem};

/// The seed of the allocator built by [`super::allocator_for`].
pub const DEFAULT_SEED: u64 = 0x6E0_2014;

/// Stream label mixed into the seed, so the three metaheuristics draw different numbers
/// from the same seed.
const STREAM: u64 = 0x67_77_6F; // "gwo"

/// The grey wolf optimiser.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gwo {
    pub seed: u64,
    /// Pack size.
    pub wolves: usize,
    pub iterations: usize,
    /// Put the greedy plan in the initial population.
    pub seed_with_greedy: bool,
    /// Put the previous plan (when the problem has one) in the initial population.
    pub warm_start: bool,
}

impl Gwo {
    /// The standard parameters (20 wolves × 40 iterations, greedy-seeded, warm-started) with
    /// `seed`.
    pub fn new(seed: u64) -> Self {
        Self::with_params(seed, &PlannerParams::default())
    }

    /// The parameters of `params` (`gwo_wolves`, `gwo_iterations`), greedy-seeded and
    /// warm-started, with `seed`.
    pub fn with_params(seed: u64, params: &PlannerParams) -> Self {
        Self {
            seed,
            wolves: params.gwo_wolves as usize,
            iterations: params.gwo_iterations as usize,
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
        let seeds = seed_plans(problem, self.seed_with_greedy, self.warm_start);
        let mut pack = space.initial_population(self.wolves.max(1), &seeds, &mut rng);
        let mut scores: Vec<f64> = pack.iter().map(|x| space.evaluate(problem, x).1).collect();
        // Leaders: (score, position), best first.
        let mut leaders: Vec<(f64, Vec<f64>)> = Vec::with_capacity(3);
        for (x, &f) in pack.iter().zip(&scores) {
            offer_leader(&mut leaders, f, x);
        }
        let mut trace = vec![leaders[0].0];
        for it in 0..self.iterations {
            let a = 2.0 - 2.0 * it as f64 / self.iterations as f64;
            for x in pack.iter_mut() {
                for (j, xj) in x.iter_mut().enumerate() {
                    let mut sum = 0.0;
                    for k in 0..3 {
                        let lead = &leaders[k.min(leaders.len() - 1)].1;
                        let big_a = 2.0 * a * rng.unit() - a;
                        let big_c = 2.0 * rng.unit();
                        let d = (big_c * lead[j] - *xj).abs();
                        sum += lead[j] - big_a * d;
                    }
                    *xj = space.clamp(sum / 3.0);
                }
            }
            for (x, f) in pack.iter().zip(scores.iter_mut()) {
                *f = space.evaluate(problem, x).1;
            }
            for (x, &f) in pack.iter().zip(&scores) {
                offer_leader(&mut leaders, f, x);
            }
            trace.push(leaders[0].0);
        }
        let (plan, best) = space.evaluate(problem, &leaders[0].1);
        Search { plan, best, trace }
    }
}

impl Allocator for Gwo {
    fn name(&self) -> &'static str {
        "gwo"
    }

    fn assign(&mut self, problem: &Problem) -> Vec<Option<usize>> {
        self.search(problem).plan
    }
}

/// Keep the three best distinct positions (best first).
fn offer_leader(leaders: &mut Vec<(f64, Vec<f64>)>, f: f64, x: &[f64]) {
    if leaders.iter().any(|(g, y)| *g == f && y.as_slice() == x) {
        return;
    }
    let at = leaders.iter().position(|(g, _)| f < *g).unwrap_or(leaders.len());
    if at < 3 {
        leaders.insert(at, (f, x.to_vec()));
        leaders.truncate(3);
    }
}

/// One run of a metaheuristic: the plan, its fitness and the best fitness after the
/// initial population (`trace[0]`) and after each iteration.
#[derive(Clone, Debug, PartialEq)]
pub struct Search {
    /// The repaired (feasible) best plan.
    pub plan: Vec<Option<usize>>,
    /// Its fitness, [`Problem::objective`].
    pub best: f64,
    /// Best-so-far fitness: initial population, then after each iteration.
    pub trace: Vec<f64>,
}

impl Search {
    /// The run of an empty problem: everyone idle.
    pub fn empty(n: usize) -> Self {
        Self { plan: vec![None; n], best: 0.0, trace: vec![0.0] }
    }
}

/// The continuous search box `[0, m+1)^n` and its decoding (shared by GWO and WOA).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Space {
    /// Number of tasks; `m` itself decodes to idle.
    pub m: usize,
    /// Number of UAVs (dimensions).
    pub n: usize,
}

impl Space {
    /// The box of `problem`.
    pub fn new(problem: &Problem) -> Self {
        Self { m: problem.tasks.len(), n: problem.uavs.len() }
    }

    /// Upper bound of the box (exclusive).
    pub fn upper(&self) -> f64 {
        (self.m + 1) as f64
    }

    /// Clamp a component into the box.
    pub fn clamp(&self, v: f64) -> f64 {
        if v.is_nan() {
            return self.m as f64 + 0.5;
        }
        v.clamp(0.0, self.upper() - 1e-9)
    }

    /// The raw decoded plan (before repair).
    pub fn decode(&self, x: &[f64]) -> Vec<Option<usize>> {
        x.iter()
            .map(|&v| {
                let t = (self.clamp(v).floor() as usize).min(self.m);
                (t < self.m).then_some(t)
            })
            .collect()
    }

    /// A plan at the centres of its cells.
    pub fn encode(&self, plan: &[Option<usize>]) -> Vec<f64> {
        (0..self.n).map(|u| plan.get(u).copied().flatten().map_or(self.m, |t| t.min(self.m)) as f64 + 0.5).collect()
    }

    /// Decode, repair, score.
    pub fn evaluate(&self, problem: &Problem, x: &[f64]) -> (Vec<Option<usize>>, f64) {
        let mut plan = self.decode(x);
        problem.repair(&mut plan);
        let f = problem.objective(&plan);
        (plan, f)
    }

    /// `size` positions: the plans of `seeds` first (as many as fit), then uniform ones.
    pub fn initial_population(&self, size: usize, seeds: &[Vec<Option<usize>>], rng: &mut Rng) -> Vec<Vec<f64>> {
        (0..size)
            .map(|i| match seeds.get(i) {
                Some(plan) => self.encode(plan),
                None => (0..self.n).map(|_| rng.range(0.0, self.upper())).collect(),
            })
            .collect()
    }
}

/// The constructive plans a metaheuristic starts from, feasible: the greedy nearest-first
/// plan if `greedy`, then the previous plan ([`Problem::warm_start`]) if `warm` and the
/// problem has one.
pub fn seed_plans(problem: &Problem, greedy: bool, warm: bool) -> Vec<Vec<Option<usize>>> {
    let mut out = Vec::new();
    if greedy {
        let mut plan = NearestFirst.assign(problem);
        plan.resize(problem.uavs.len(), None);
        problem.repair(&mut plan);
        out.push(plan);
    }
    if warm && !problem.current.is_empty() {
        out.push(problem.warm_start());
    }
    out
}

/// The generator of one run: derived from the allocator's `seed`, a per-algorithm `stream`
/// label and a fingerprint of everything in `problem` that the search reads, so the same
/// (seed, problem) always gives the same plan whatever was planned before.
pub fn run_rng(seed: u64, stream: u64, problem: &Problem) -> Rng {
    let mut st = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut h = splitmix64(&mut st);
    let mut mix = |v: u64| {
        st ^= v.wrapping_mul(0xD6E8_FEB8_6659_FD93);
        h ^= splitmix64(&mut st);
    };
    mix(problem.uavs.len() as u64);
    mix(problem.tasks.len() as u64);
    mix(problem.horizon_s.to_bits());
    mix(problem.keep_s.to_bits());
    for u in &problem.uavs {
        mix(u64::from(u.id) << 1 | u64::from(u.alive));
    }
    for t in &problem.tasks {
        mix(u64::from(t.id) << 16 | u64::from(t.sector) << 8 | u64::from(t.kind));
        mix(t.urgency.to_bits());
        mix(t.capacity as u64);
        mix(t.service_s.to_bits());
        mix(t.sweep_m.to_bits());
    }
    for c in &problem.current {
        mix(c.map_or(u64::MAX, |t| t as u64));
    }
    for row in &problem.travel_s {
        for v in row {
            mix(v.to_bits());
        }
    }
    Rng::new(h)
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
    fn a_warm_started_pack_is_never_worse_than_the_previous_plan_on_an_unchanged_problem() {
        assert_never_worse_than_the_previous_plan(|warm| {
            let sut = Gwo { warm_start: warm, ..Gwo::new(5) };
            move |p: &Problem| sut.search(p)
        });
    }

    #[test]
    fn the_best_fitness_never_gets_worse_than_the_initial_pack_and_improves_somewhere() {
        let mut improved = 0;
        for seed in 0..6 {
            let problem = random_problem(seed, 8, 12);
            let sut = Gwo::new(7);
            let run = sut.search(&problem);
            assert_eq!(run.trace.len(), sut.iterations + 1);
            assert!(run.trace.windows(2).all(|w| w[1] <= w[0]), "trace not monotone: {:?}", run.trace);
            assert!(run.best <= run.trace[0]);
            assert_eq!(run.best, problem.objective(&run.plan));
            if run.best < run.trace[0] - 1e-9 {
                improved += 1;
            }
        }
        assert!(improved >= 1, "no instance improved on its initial pack");
    }

    #[test]
    fn the_search_improves_on_a_random_pack_without_the_greedy_seed() {
        let problem = random_problem(11, 20, 40);
        let sut = Gwo { seed_with_greedy: false, ..Gwo::new(3) };
        let run = sut.search(&problem);
        assert!(run.best < run.trace[0], "{:?}", run.trace);
    }

    #[test]
    fn the_returned_plan_is_feasible_even_with_incapable_uavs_and_shared_tasks() {
        assert_feasible_with_incapable_uavs_and_shared_tasks(&mut Gwo::new(1));
    }

    #[test]
    fn the_same_seed_and_problem_give_the_same_plan() {
        assert_same_seed_same_plan(Gwo::new);
    }

    #[test]
    fn an_empty_problem_gives_a_plan_of_the_right_length() {
        assert_empty_problems_give_plans_of_the_right_length(&mut Gwo::new(1));
    }

    #[test]
    fn decoding_floors_components_and_maps_the_top_cell_to_idle() {
        let sut = Space { m: 3, n: 4 };
        assert_eq!(sut.decode(&[0.0, 2.99, 3.5, 7.0]), vec![Some(0), Some(2), None, None]);
        assert_eq!(sut.decode(&sut.encode(&[Some(1), None, Some(2), Some(0)])), vec![Some(1), None, Some(2), Some(0)]);
    }
}
