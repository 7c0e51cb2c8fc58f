//! The statistics of a bench: mean, 95% confidence half-width (Student t), min and max.

use serde::Serialize;

/// Two-sided 95% critical values of Student's t for 1 to 30 degrees of freedom.
const T_975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131, 2.120,
    2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
];

/// The 0.975 quantile of Student's t with `df` degrees of freedom: the table up to 30, then
/// the Cornish–Fisher expansion around the normal 1.959964 (within 1e-4 of the exact value
/// there, e.g. 2.0096 for 49, the df of 50 rounds; it tends to 1.96).
pub fn t_975(df: usize) -> f64 {
    match df {
        0 => f64::NAN,
        1..=30 => T_975[df - 1],
        _ => {
            let z: f64 = 1.959_963_984_540_054;
            let v = df as f64;
            let (z3, z5, z7) = (z.powi(3), z.powi(5), z.powi(7));
            z + (z3 + z) / (4.0 * v)
                + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * v * v)
                + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * v * v * v)
        }
    }
}

/// Mean, 95% confidence half-width (Student t, sample standard deviation), min and max.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    pub mean: f64,
    pub ci95: f64,
    pub min: f64,
    pub max: f64,
}

/// The [`Stats`] of `xs` (one round: a CI of 0; none: NaN). NaN values (a metric that has
/// no value in a round, such as the distance per completed task when none completed) are
/// left out.
pub fn stats(xs: &[f64]) -> Stats {
    let xs: Vec<f64> = xs.iter().copied().filter(|x| !x.is_nan()).collect();
    let n = xs.len();
    if n == 0 {
        return Stats { mean: f64::NAN, ci95: f64::NAN, min: f64::NAN, max: f64::NAN };
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let min = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let ci95 = if n < 2 {
        0.0
    } else {
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        t_975(n - 1) * (var / n as f64).sqrt()
    };
    Stats { mean, ci95, min, max }
}

/// The [`Stats`] of the paired differences `a[i] − b[i]` (the same seeds for both): how much
/// better `a` is than `b`, with its 95% confidence interval. Pairs with a NaN are left out.
pub fn paired(a: &[f64], b: &[f64]) -> Stats {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).filter(|d| !d.is_nan()).collect();
    stats(&d)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn a_paired_difference_is_tighter_than_the_two_spreads_when_the_seeds_move_both_alike() {
        // Both rise and fall with the seed; a is always 0.1 better.
        let b = [0.5, 0.9, 0.6, 0.8, 0.7];
        let a: Vec<f64> = b.iter().map(|x| x + 0.1).collect();
        let sut = paired(&a, &b);
        assert!(close(sut.mean, 0.1, 1e-12) && sut.ci95 < 1e-12, "{sut:?}");
        assert!(stats(&a).ci95 > 0.1, "the raw intervals overlap");
        let worse = paired(&b, &a);
        assert!(close(worse.mean, -0.1, 1e-12));
        assert_eq!(paired(&[1.0, f64::NAN], &[0.5, 0.5]).mean, 0.5, "a NaN pair is left out");
    }

    #[test]
    fn t_quantiles_match_the_table_and_the_exact_values_beyond_it() {
        assert_eq!(t_975(1), 12.706);
        assert_eq!(t_975(2), 4.303);
        assert_eq!(t_975(9), 2.262);
        assert_eq!(t_975(30), 2.042);
        // Exact values: t(0.975; 40) = 2.0211, 49 = 2.0096, 60 = 2.0003, 120 = 1.9799.
        assert!(close(t_975(40), 2.0211, 2e-4), "{}", t_975(40));
        assert!(close(t_975(49), 2.0096, 2e-4), "{}", t_975(49));
        assert!(close(t_975(60), 2.0003, 2e-4), "{}", t_975(60));
        assert!(close(t_975(120), 1.9799, 2e-4), "{}", t_975(120));
        assert!(close(t_975(1_000_000), 1.96, 1e-3));
        assert!(t_975(31) < t_975(30) && t_975(31) > t_975(32));
        assert!(t_975(0).is_nan());
    }

    #[test]
    fn stats_give_mean_min_max_and_the_t_interval() {
        let s = stats(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(s.mean, 3.0);
        assert_eq!((s.min, s.max), (1.0, 5.0));
        // s = sqrt(2.5), n = 5, t(4) = 2.776: 2.776 · 1.5811 / 2.2361 = 1.9629.
        assert!(close(s.ci95, 2.776 * 2.5f64.sqrt() / 5f64.sqrt(), 1e-12));
        assert!(close(s.ci95, 1.9629, 1e-4));
        let two = stats(&[0.4, 0.6]);
        // s = 0.1414, n = 2, t(1) = 12.706: half-width 12.706 · 0.1 = 1.2706.
        assert!(close(two.mean, 0.5, 1e-12) && close(two.ci95, 1.2706, 1e-9));
        let one = stats(&[7.5]);
        assert_eq!(one, Stats { mean: 7.5, ci95: 0.0, min: 7.5, max: 7.5 });
        let flat = stats(&[2.0; 50]);
        assert_eq!((flat.mean, flat.ci95), (2.0, 0.0));
        assert!(stats(&[]).mean.is_nan());
    }
}
