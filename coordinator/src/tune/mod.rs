//! Equal tuning (`coordfield tune`, DESIGN.md §6): the same search for every algorithm.
//!
//! For an algorithm with the declared parameters of [`space`] (d dimensions) and a budget of
//! K trials, in two stages of K₁ = ⌈K/2⌉ and K₂ = K − K₁ trials ([`stages`]):
//!
//! 1. **Over every parameter's whole range.** Trial 0 is the scenario's own values (the
//!    defaults); trials 1 … K₁−1 are a seeded Latin hypercube of K₁−1 points over the
//!    declared ranges ([`latin_hypercube`]: every dimension is cut into K₁−1 equal strata of
//!    the unit interval and each stratum holds exactly one trial), each unit coordinate
//!    mapped into its parameter's range by that parameter's own scale (linear, log, integer).
//! 2. **Around the best of stage 1.** K₂ more Latin-hypercube points in a box that shrinks
//!    every parameter's own range to [`REFINE_SHARE`] of its width (in its own scale),
//!    centred on stage 1's best trial and shifted to lie inside the range ([`refined`]).
//!
//! The hypercubes are seeded per algorithm ([`seed_for`]: the search seed mixed with the
//! algorithm's name), so two algorithms that share parameters (every centralized planner
//! shares `[planner]`'s) never share their points, and one unlucky draw cannot waste the
//! same trials for all of them. Every trial runs the same episodes, one per tuning seed, and
//! scores the [`objective`]: the mean over the seeds of `(CR + CE) / 2`. The best trial is
//! the one with the highest objective, ties to the earlier trial ([`best`]).
//!
//! This module is the pure part (points, scores, records); the command that runs the
//! episodes is [`crate::commands::tune`].

pub mod record;
pub mod space;

use citymap::rng::Rng;
use citymap::scenario::Scenario;

use self::space::Dim;

/// The stream label of the search's generator ("lhs").
const STREAM: u64 = 0x6C_68_73;

/// `n` points in `[0, 1)^d`: for every dimension, point `i` lies in stratum `π_j(i)` of `n`
/// equal strata (a fresh random permutation `π_j` per dimension) at a uniform position inside
/// it. The same `seed` gives the same points.
pub fn latin_hypercube(n: usize, d: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = Rng::stream(seed, STREAM);
    let mut points = vec![vec![0.0; d]; n];
    for j in 0..d {
        let mut strata: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            strata.swap(i, rng.below(i + 1));
        }
        for (i, p) in points.iter_mut().enumerate() {
            p[j] = (strata[i] as f64 + rng.unit()) / n as f64;
        }
    }
    points
}

/// The share of each parameter's range (in its own scale) that stage 2 searches.
pub const REFINE_SHARE: f64 = 0.5;

/// The sizes of the two stages of a search of `k` trials: ⌈k/2⌉ and the rest.
pub fn stages(k: usize) -> (usize, usize) {
    let first = k.div_ceil(2);
    (first, k - first)
}

/// The hypercube seed of `algorithm` in a search seeded `search_seed`.
pub fn seed_for(search_seed: u64, algorithm: citymap::scenario::Algorithm) -> u64 {
    let name = algorithm
        .name()
        .bytes()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    search_seed ^ name
}

/// Stage 2's `k` points: a Latin hypercube over the box that is [`REFINE_SHARE`] of every
/// dimension's unit interval (its range in its own scale), centred on `best` and shifted to
/// lie inside `[0, 1)`.
pub fn refined(space: &[Dim], best: &[f64], k: usize, seed: u64) -> Vec<Vec<f64>> {
    let half = REFINE_SHARE / 2.0;
    let lows: Vec<f64> =
        space.iter().zip(best).map(|(d, v)| (d.unit_of(*v) - half).clamp(0.0, 1.0 - REFINE_SHARE)).collect();
    latin_hypercube(k, space.len(), seed.wrapping_add(1))
        .into_iter()
        .map(|u| space.iter().zip(&u).zip(&lows).map(|((d, u), lo)| d.value(lo + u * REFINE_SHARE)).collect())
        .collect()
}

/// Stage 1's trials of a search over `space`: trial 0 is `defaults` (one value per
/// dimension), then `k − 1` Latin-hypercube points mapped into the ranges.
pub fn trials(space: &[Dim], defaults: &[f64], k: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut out = Vec::with_capacity(k);
    if k == 0 {
        return out;
    }
    out.push(defaults.to_vec());
    for u in latin_hypercube(k - 1, space.len(), seed) {
        out.push(space.iter().zip(&u).map(|(d, u)| d.value(*u)).collect());
    }
    out
}

/// The objective of one trial from its episodes' `(CR, CE)`: the mean of `(CR + CE) / 2`
/// (NaN without episodes, or when a metric is not a number).
pub fn objective(per_seed: &[(f64, f64)]) -> f64 {
    if per_seed.is_empty() {
        return f64::NAN;
    }
    per_seed.iter().map(|(cr, ce)| (cr + ce) / 2.0).sum::<f64>() / per_seed.len() as f64
}

/// The best trial: the highest objective, the earliest of equals; NaN never wins.
pub fn best(objectives: &[f64]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (i, v) in objectives.iter().enumerate() {
        if v.is_nan() {
            continue;
        }
        if best.is_none_or(|b| *v > objectives[b]) {
            best = Some(i);
        }
    }
    best
}

/// The values of `space`'s keys in `sc` (trial 0); the first key this build's scenario does
/// not have, as the error.
pub fn defaults_of(space: &[Dim], sc: &Scenario) -> Result<Vec<f64>, &'static str> {
    space.iter().map(|d| space::default_in(sc, d.key).ok_or(d.key)).collect()
}

/// A trial's parameters as a parameter file ([`crate::params::Params`]): integers for
/// integer dimensions, floats otherwise.
pub fn params_of(space: &[Dim], values: &[f64]) -> crate::params::Params {
    crate::params::Params::from_pairs(space.iter().zip(values).map(|(d, v)| (d.key, toml_value(d, *v))))
}

/// One value of `d` as TOML.
pub fn toml_value(d: &Dim, v: f64) -> toml::Value {
    match d.scale {
        space::Scale::Integer => toml::Value::Integer(v as i64),
        _ => toml::Value::Float(v),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::space::{Scale, space_of};
    use super::*;
    use citymap::scenario::Algorithm;

    #[test]
    fn the_latin_hypercube_puts_one_point_in_each_stratum_of_every_dimension() {
        for (n, d) in [(1, 3), (7, 12), (15, 2), (63, 5)] {
            let sut = latin_hypercube(n, d, 42);
            assert_eq!(sut.len(), n);
            for j in 0..d {
                let mut strata: Vec<usize> = sut.iter().map(|p| (p[j] * n as f64).floor() as usize).collect();
                strata.sort_unstable();
                assert_eq!(strata, (0..n).collect::<Vec<_>>(), "n {n}, dimension {j}");
                assert!(sut.iter().all(|p| (0.0..1.0).contains(&p[j])));
            }
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_trials_and_another_seed_other_ones() {
        let space = space_of(Algorithm::Coordfield);
        let defaults: Vec<f64> = space.iter().map(|d| d.lo).collect();
        let sut = trials(&space, &defaults, 9, 7);
        assert_eq!(sut, trials(&space, &defaults, 9, 7));
        assert_ne!(sut, trials(&space, &defaults, 9, 8));
        assert_eq!(sut.len(), 9);
        for t in &sut[1..] {
            assert!(space.iter().zip(t).all(|(d, v)| d.contains(*v)), "{t:?}");
        }
    }

    #[test]
    fn trial_zero_is_the_defaults_of_the_scenario() {
        let space = space_of(Algorithm::Coordfield)
            .into_iter()
            .filter(|d| d.key == "field.sigma" || d.key == "field.idle_spread_m")
            .collect::<Vec<_>>();
        let mut sc = Scenario::builtin();
        sc.field.sigma = 162.5;
        let defaults = defaults_of(&space, &sc).unwrap();
        assert_eq!(defaults, [162.5, sc.field.idle_spread_m]);
        let sut = trials(&space, &defaults, 4, 1);
        assert_eq!(sut[0], defaults);
        assert_eq!(params_of(&space, &sut[0]).apply(&sc).unwrap(), sc, "trial 0 leaves the scenario as it is");
        assert_eq!(trials(&space, &defaults, 1, 1), [defaults]);
    }

    #[test]
    fn a_key_this_build_does_not_have_is_named() {
        let space = [space::Dim { key: "field.not_yet", lo: 0.0, hi: 1.0, scale: Scale::Linear, what: "" }];
        assert_eq!(defaults_of(&space, &Scenario::builtin()), Err("field.not_yet"));
    }

    #[test]
    fn the_objective_is_the_mean_of_cr_plus_ce_over_two_and_ties_go_to_the_earlier_trial() {
        assert_eq!(objective(&[(1.0, 0.5), (0.5, 0.0)]), 0.5);
        assert!(objective(&[]).is_nan());
        assert_eq!(best(&[0.5, 0.7, 0.7, 0.6]), Some(1));
        assert_eq!(best(&[f64::NAN, 0.2, f64::NAN]), Some(1));
        assert_eq!(best(&[f64::NAN]), None);
    }

    #[test]
    fn two_algorithms_that_share_parameters_never_share_their_points() {
        let (hungarian, astar) = (space_of(Algorithm::Hungarian), space_of(Algorithm::Astar));
        assert_eq!(hungarian, astar, "both search [planner] only");
        let defaults: Vec<f64> = hungarian.iter().map(|d| d.lo).collect();
        let a = trials(&hungarian, &defaults, 8, seed_for(1, Algorithm::Hungarian));
        let b = trials(&astar, &defaults, 8, seed_for(1, Algorithm::Astar));
        assert_eq!(a[0], b[0], "trial 0 is the defaults for both");
        assert!(a[1..].iter().all(|p| !b.contains(p)), "{a:?}\n{b:?}");
    }

    #[test]
    fn the_second_stage_searches_half_of_every_range_around_the_first_stages_best() {
        let space = space_of(Algorithm::Aco);
        let best: Vec<f64> = space.iter().map(|d| d.value(0.9)).collect();
        let sut = refined(&space, &best, 8, 3);
        assert_eq!(sut.len(), 8);
        for (j, d) in space.iter().enumerate() {
            let units: Vec<f64> = sut.iter().map(|p| d.unit_of(p[j])).collect();
            let (lo, hi) = units.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), u| (a.min(*u), b.max(*u)));
            assert!(lo >= 0.5 - 0.02 && hi <= 1.0, "{}: {lo} … {hi} (the box is shifted inside the range)", d.key);
            assert!(sut.iter().all(|p| d.contains(p[j])), "{}", d.key);
        }
        assert_eq!(stages(16), (8, 8));
        assert_eq!(stages(1), (1, 0));
        assert_eq!(stages(7), (4, 3));
    }

    #[test]
    fn integer_dimensions_are_written_as_integers() {
        let space = space_of(Algorithm::Aco);
        let values: Vec<f64> = space.iter().map(|d| d.value(0.5)).collect();
        let p = params_of(&space, &values);
        assert!(matches!(p.get("planner.aco_ants"), Some(toml::Value::Integer(_))));
        assert!(matches!(p.get("planner.aco_rho"), Some(toml::Value::Float(_))));
    }
}
