//! Two-sample tests for comparing result sets (the simulator backends, two learners): Welch's
//! t-test and the Mann–Whitney U test, two-sided. Checked against scipy 1.x
//! (`ttest_ind(equal_var=False)`, `mannwhitneyu(method="asymptotic", use_continuity=True)`).
//! The statistics are computed here; the tail probabilities of the normal and Student's t
//! distributions come from statrs.

use statrs::distribution::{ContinuousCDF, Normal, StudentsT};
use versatile::math::mean_std;

/// A test's statistic and two-sided p-value.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TestResult {
    /// t (Welch) or U of the first sample (Mann–Whitney).
    pub statistic: f64,
    /// Two-sided p-value (NaN when a sample has fewer than two values).
    pub p: f64,
}

/// Welch's unequal-variance t-test of `a` against `b`.
#[must_use]
pub fn welch_t_test(a: &[f64], b: &[f64]) -> TestResult {
    let (na, nb) = (a.len() as f64, b.len() as f64);
    if a.len() < 2 || b.len() < 2 {
        return TestResult {
            statistic: f64::NAN,
            p: f64::NAN,
        };
    }
    let (ma, sa) = mean_std(a);
    let (mb, sb) = mean_std(b);
    // Sample variances (n − 1).
    let va = sa * sa * na / (na - 1.0) / na;
    let vb = sb * sb * nb / (nb - 1.0) / nb;
    let se2 = va + vb;
    if se2 == 0.0 {
        let equal = ma == mb;
        return TestResult {
            statistic: if equal { 0.0 } else { f64::INFINITY },
            p: if equal { 1.0 } else { 0.0 },
        };
    }
    let t = (ma - mb) / se2.sqrt();
    let df = se2 * se2 / (va * va / (na - 1.0) + vb * vb / (nb - 1.0));
    TestResult {
        statistic: t,
        p: student_t_two_sided_p(t, df),
    }
}

/// The Mann–Whitney U test of `a` against `b` (normal approximation with tie correction and
/// continuity correction). `statistic` is U of `a`.
#[must_use]
pub fn mann_whitney_u(a: &[f64], b: &[f64]) -> TestResult {
    let (na, nb) = (a.len(), b.len());
    if na == 0 || nb == 0 {
        return TestResult {
            statistic: f64::NAN,
            p: f64::NAN,
        };
    }
    let mut all: Vec<(f64, bool)> = a
        .iter()
        .map(|v| (*v, true))
        .chain(b.iter().map(|v| (*v, false)))
        .collect();
    all.sort_by(|x, y| x.0.total_cmp(&y.0));
    let n = all.len();
    let mut rank_sum_a = 0.0;
    let mut tie_term = 0.0;
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && all[j + 1].0 == all[i].0 {
            j += 1;
        }
        // Ranks i+1 … j+1 share their average.
        let rank = (i + j) as f64 / 2.0 + 1.0;
        let ties = (j - i + 1) as f64;
        tie_term += ties * ties * ties - ties;
        rank_sum_a += rank * all[i..=j].iter().filter(|x| x.1).count() as f64;
        i = j + 1;
    }
    let (fa, fb, fnn) = (na as f64, nb as f64, n as f64);
    let u = rank_sum_a - fa * (fa + 1.0) / 2.0;
    let mean = fa * fb / 2.0;
    let variance = fa * fb / 12.0 * ((fnn + 1.0) - tie_term / (fnn * (fnn - 1.0)));
    normal_approximation(u, mean, variance)
}

/// The Wilcoxon signed-rank test of paired samples (`a[i]` with `b[i]`, e.g. two learners on
/// the same trial seed), two-sided; the statistic is W⁺, the rank sum of the positive
/// differences a − b. Zero differences are dropped (Wilcoxon's convention). Without ties among
/// the |differences| and with at most [`EXACT_SIGNED_RANK_MAX`] pairs the p-value is exact (the
/// null distribution of W⁺ counted over the 2ⁿ sign patterns); otherwise it is the normal
/// approximation with the tie correction and a continuity correction of 0.5. NaN p when the
/// lengths differ or no pair is left; p = 1 when every difference is zero.
#[must_use]
pub fn wilcoxon_signed_rank(a: &[f64], b: &[f64]) -> TestResult {
    let nan = TestResult {
        statistic: f64::NAN,
        p: f64::NAN,
    };
    if a.len() != b.len() || a.is_empty() {
        return nan;
    }
    let mut diffs: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(x, y)| x - y)
        .filter(|d| *d != 0.0)
        .collect();
    if diffs.iter().any(|d| !d.is_finite()) {
        return nan;
    }
    if diffs.is_empty() {
        return TestResult {
            statistic: 0.0,
            p: 1.0,
        };
    }
    diffs.sort_by(|x, y| x.abs().total_cmp(&y.abs()));
    let n = diffs.len();
    let (mut w_plus, mut tie_term, mut tied) = (0.0, 0.0, false);
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && diffs[j + 1].abs() == diffs[i].abs() {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        let ties = (j - i + 1) as f64;
        tied |= j > i;
        tie_term += ties * ties * ties - ties;
        w_plus += rank * diffs[i..=j].iter().filter(|d| **d > 0.0).count() as f64;
        i = j + 1;
    }
    let fnn = n as f64;
    let mean = fnn * (fnn + 1.0) / 4.0;
    if !tied && n <= EXACT_SIGNED_RANK_MAX {
        // counts[s] = number of sign patterns with W⁺ = s (ranks 1..n, each in or out).
        let max = n * (n + 1) / 2;
        let mut counts = vec![0.0_f64; max + 1];
        counts[0] = 1.0;
        for r in 1..=n {
            for s in (r..=max).rev() {
                counts[s] += counts[s - r];
            }
        }
        let total = 2.0_f64.powi(n as i32);
        let w = w_plus as usize;
        let lower: f64 = counts[..=w.min(max - w)].iter().sum();
        return TestResult {
            statistic: w_plus,
            p: (2.0 * lower / total).min(1.0),
        };
    }
    let variance = fnn * (fnn + 1.0) * (2.0 * fnn + 1.0) / 24.0 - tie_term / 48.0;
    normal_approximation(w_plus, mean, variance)
}

/// Up to this many pairs without ties, [`wilcoxon_signed_rank`] counts the exact null
/// distribution (our choice: 2⁶⁰ patterns are still exact in f64 counts of at most C(60, 30)
/// ≈ 1.2e17, and 60 trials is more than any grid runs).
pub const EXACT_SIGNED_RANK_MAX: usize = 60;

/// Holm–Bonferroni adjusted p-values (same order as `p`; NaN entries stay NaN and do not count).
#[must_use]
pub fn holm_adjusted(p: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..p.len()).filter(|&i| p[i].is_finite()).collect();
    order.sort_by(|&x, &y| p[x].total_cmp(&p[y]));
    let m = order.len();
    let mut out = vec![f64::NAN; p.len()];
    let mut running = 0.0_f64;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * p[i]).min(1.0));
        out[i] = running;
    }
    out
}

/// The two-sided test of a rank statistic by its normal approximation with a continuity
/// correction of 0.5; p = 1 when the (tie-corrected) `variance` leaves no spread (every value
/// tied).
fn normal_approximation(statistic: f64, mean: f64, variance: f64) -> TestResult {
    if variance <= 0.0 {
        return TestResult { statistic, p: 1.0 };
    }
    let z = ((statistic - mean).abs() - 0.5).max(0.0) / variance.sqrt();
    TestResult {
        statistic,
        p: (2.0 * normal_upper_tail(z)).min(1.0),
    }
}

/// P(Z > z) for a standard normal Z.
fn normal_upper_tail(z: f64) -> f64 {
    Normal::standard().sf(z)
}

/// Two-sided p-value of Student's t with `df` degrees of freedom.
fn student_t_two_sided_p(t: f64, df: f64) -> f64 {
    if t.is_nan() || df.is_nan() {
        return f64::NAN;
    }
    match StudentsT::new(0.0, 1.0, df) {
        Ok(dist) => (2.0 * dist.sf(t.abs())).min(1.0),
        Err(_) => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: [f64; 6] = [1.0, 2.0, 3.5, 4.0, 5.5, 6.1];
    const B: [f64; 5] = [2.2, 4.1, 6.3, 8.0, 10.5];
    const TIED_A: [f64; 7] = [1.0, 2.0, 2.0, 3.0, 3.0, 3.0, 4.0];
    const TIED_B: [f64; 8] = [3.0, 3.0, 4.0, 4.0, 5.0, 5.0, 6.0, 6.0];

    #[test]
    fn welch_matches_scipy() {
        let r = welch_t_test(&A, &B);
        assert!((r.statistic - -1.529_386_420_735_912).abs() < 1e-12);
        assert!((r.p - 0.174_390_870_584_498_06).abs() < 1e-12, "{}", r.p);
        let r = welch_t_test(&TIED_A, &TIED_B);
        assert!((r.statistic - -3.438_258_515_821_872).abs() < 1e-12);
        assert!((r.p - 0.004_426_394_509_831_376).abs() < 1e-12, "{}", r.p);
    }

    #[test]
    fn mann_whitney_matches_scipy() {
        let r = mann_whitney_u(&A, &B);
        assert_eq!(r.statistic, 6.0);
        assert!((r.p - 0.120_690_800_527_445_56).abs() < 1e-10, "{}", r.p);
        let r = mann_whitney_u(&TIED_A, &TIED_B);
        assert_eq!(r.statistic, 6.0);
        assert!((r.p - 0.010_760_448_578_596_22).abs() < 1e-10, "{}", r.p);
    }

    #[test]
    fn identical_samples_are_not_different() {
        assert_eq!(welch_t_test(&[1.0, 1.0], &[1.0, 1.0]).p, 1.0);
        assert!(mann_whitney_u(&A, &A).p > 0.9);
        assert!(welch_t_test(&[1.0], &A).p.is_nan());
    }

    #[test]
    fn wilcoxon_signed_rank_counts_the_exact_null_distribution() {
        // Five positive differences: W⁺ = 15, the largest of 32 sign patterns.
        let r = wilcoxon_signed_rank(&[2.0, 3.0, 4.0, 5.0, 6.0], &[1.0; 5]);
        assert_eq!(r.statistic, 15.0);
        assert!((r.p - 2.0 / 32.0).abs() < 1e-15, "{}", r.p);
        // Six differences, the smallest negative: W⁺ = 20; W⁺ ≥ 20 in 2 of 64 patterns.
        let a = [0.9, 2.2, 3.3, 4.4, 5.5, 6.6];
        let r = wilcoxon_signed_rank(&a, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(r.statistic, 20.0);
        assert!((r.p - 4.0 / 64.0).abs() < 1e-15, "{}", r.p);
        // Symmetric in the two samples; zeros dropped; all-equal pairs say nothing.
        let back = wilcoxon_signed_rank(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &a);
        assert!((back.p - r.p).abs() < 1e-15);
        assert_eq!(wilcoxon_signed_rank(&A, &A).p, 1.0);
        assert!(wilcoxon_signed_rank(&A, &B).p.is_nan());
    }

    #[test]
    fn wilcoxon_signed_rank_with_ties_uses_the_corrected_normal() {
        // |d| = 1, 1, 2, 3: ranks 1.5, 1.5, 3, 4, all positive: W⁺ = 10, mean 5,
        // variance 4·5·9/24 − (8 − 2)/48 = 7.375.
        let r = wilcoxon_signed_rank(&[1.0, 1.0, 2.0, 3.0], &[0.0; 4]);
        assert_eq!(r.statistic, 10.0);
        let z: f64 = 4.5 / 7.375_f64.sqrt();
        assert!((r.p - 2.0 * normal_upper_tail(z)).abs() < 1e-15, "{}", r.p);
    }

    #[test]
    fn holm_keeps_order_and_caps_at_one() {
        let adjusted = holm_adjusted(&[0.01, 0.04, f64::NAN, 0.03, 0.5]);
        assert!((adjusted[0] - 0.04).abs() < 1e-15);
        assert!((adjusted[3] - 0.09).abs() < 1e-15);
        assert!((adjusted[1] - 0.09).abs() < 1e-15);
        assert!((adjusted[4] - 0.5).abs() < 1e-15);
        assert!(adjusted[2].is_nan());
    }
}
