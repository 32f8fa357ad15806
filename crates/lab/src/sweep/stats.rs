//! Paired comparison of two configurations over the same seeds: median, worst, how many seeds
//! each side wins and the exact two-sided sign test.

use serde::Serialize;

/// The median of `v` (the mean of the middle two for an even count); NaN when empty.
pub fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| !x.is_nan()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

/// The exact two-sided sign test's p-value for `a` wins against `b` (ties left out): the
/// probability, with each seed a fair coin between the sides, of a split at least as uneven,
/// `min(1, 2 · P(X ≤ min(a, b)))` for X ~ Binomial(a + b, ½). 1 when there is no untied seed.
pub fn sign_test(a: usize, b: usize) -> f64 {
    let n = a + b;
    let k = a.min(b);
    // Σ C(n, i) / 2ⁿ for i = 0..=k, each term from the last (C(n, i+1) = C(n, i)·(n−i)/(i+1))
    // and kept in f64 from 2⁻ⁿ up: exact to rounding for any n a sweep runs (2⁻¹⁰⁷⁴ is the
    // smallest subnormal, so n ≤ 1000 stays representable).
    let mut term = 0.5f64.powi(n as i32);
    let mut tail = term;
    for i in 0..k {
        term *= (n - i) as f64 / (i + 1) as f64;
        tail += term;
    }
    (2.0 * tail).min(1.0)
}

/// One metric over the paired seeds: lower is better.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Paired {
    pub metric: String,
    pub unit: String,
    /// Seeds with a value on both sides.
    pub seeds: usize,
    pub a_median: f64,
    pub a_worst: f64,
    pub b_median: f64,
    pub b_worst: f64,
    /// The median over the seeds of B − A: the typical change one seed sees.
    pub median_change: f64,
    /// Seeds where A is lower than B, B lower than A, and equal.
    pub a_wins: usize,
    pub b_wins: usize,
    pub ties: usize,
    /// The exact two-sided sign test on the wins.
    pub p: f64,
}

/// Compare `pairs` (A, B) of one metric, seed by seed; a pair with a NaN on either side
/// (a run that failed, or a metric it lacks) is left out.
pub fn paired(metric: &str, unit: &str, pairs: &[(f64, f64)]) -> Paired {
    let both: Vec<(f64, f64)> = pairs
        .iter()
        .copied()
        .filter(|(a, b)| !a.is_nan() && !b.is_nan())
        .collect();
    let a: Vec<f64> = both.iter().map(|p| p.0).collect();
    let b: Vec<f64> = both.iter().map(|p| p.1).collect();
    let a_wins = both.iter().filter(|(x, y)| x < y).count();
    let b_wins = both.iter().filter(|(x, y)| y < x).count();
    let worst = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
    Paired {
        metric: metric.into(),
        unit: unit.into(),
        seeds: both.len(),
        a_median: median(&a),
        a_worst: worst(&a),
        b_median: median(&b),
        b_worst: worst(&b),
        median_change: median(&both.iter().map(|(x, y)| y - x).collect::<Vec<_>>()),
        a_wins,
        b_wins,
        ties: both.len() - a_wins - b_wins,
        p: sign_test(a_wins, b_wins),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_test_matches_hand_calculations() {
        // n = 10, 1 against 9: 2·(C(10,0) + C(10,1))/2¹⁰ = 2·11/1024.
        assert!((sign_test(1, 9) - 22.0 / 1024.0).abs() < 1e-15);
        assert_eq!(sign_test(9, 1), sign_test(1, 9), "two-sided: symmetric");
        // n = 20, 5 against 15: 2·(1 + 20 + 190 + 1140 + 4845 + 15504)/2²⁰ = 2·21700/1048576.
        assert!((sign_test(5, 15) - 43_400.0 / 1_048_576.0).abs() < 1e-15);
        // n = 6, 0 against 6: 2/64.
        assert!((sign_test(0, 6) - 2.0 / 64.0).abs() < 1e-15);
        // An even split, or nothing untied, is no evidence.
        assert_eq!(sign_test(5, 5), 1.0);
        assert_eq!(sign_test(0, 0), 1.0);
        // Large n: the tail sums to 1 over every k (the binomial's total), so an even split
        // of 1000 is capped at 1, and one win in 1000 is 2·1001/2¹⁰⁰⁰ > 0.
        assert_eq!(sign_test(500, 500), 1.0);
        let tiny = sign_test(1, 999);
        assert!(tiny > 0.0 && tiny < 1e-290, "{tiny}");
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn paired_counts_wins_ties_and_leaves_failed_runs_out() {
        let p = paired(
            "path",
            "cm",
            &[
                (1.0, 2.0),
                (3.0, 2.0),
                (2.0, 2.0),
                (1.0, 5.0),
                (f64::NAN, 1.0),
            ],
        );
        assert_eq!((p.seeds, p.a_wins, p.b_wins, p.ties), (4, 2, 1, 1));
        assert_eq!((p.a_worst, p.b_worst), (3.0, 5.0));
        assert_eq!((p.a_median, p.b_median), (1.5, 2.0));
        // B − A per seed: 1, −1, 0, 4; the median of the middle two (0, 1).
        assert_eq!(p.median_change, 0.5);
        // 2 against 1: 2·(1 + 3)/8 = 1, capped.
        assert_eq!(p.p, 1.0);
    }
}
