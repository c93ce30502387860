//! The verdict rules of the claims table: how a criterion's parts (a level reached, a mean
//! above another, a spread compared) become a [`Verdict`], with ties and differences within
//! noise counted as no support and spread criteria needing [`MIN_TRIALS_FOR_SPREAD`] trials.

use crate::figures::CellData;
use versatile::math::mean_std;

/// A claim's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Our numbers agree with the statement by its stated criterion.
    Reproduced,
    /// Part of the statement holds.
    Partly,
    /// Our numbers contradict the statement.
    NotReproduced,
    /// Every difference the statement is about is within noise (a tie in particular): no support
    /// either way.
    WithinNoise,
    /// The statement is about spreads or frequencies over trials and the run has fewer than
    /// [`MIN_TRIALS_FOR_SPREAD`] trials.
    TooFewTrials,
    /// The configurations it needs were not run (or are too short).
    NotRun,
}

impl Verdict {
    /// Every verdict, in the order the report tallies them.
    pub const ALL: [Self; 6] = [
        Self::Reproduced,
        Self::Partly,
        Self::NotReproduced,
        Self::WithinNoise,
        Self::TooFewTrials,
        Self::NotRun,
    ];

    /// The table cell.
    #[must_use]
    pub fn text(self) -> &'static str {
        match self {
            Self::Reproduced => "✅ reproduced",
            Self::Partly => "🟡 partly",
            Self::NotReproduced => "❌ not reproduced",
            Self::WithinNoise => "⚪ within noise",
            Self::TooFewTrials => "— not applicable (too few trials)",
            Self::NotRun => "— not run",
        }
    }

    /// All checks hold: reproduced; some hold: partly; none holds and one fails: not
    /// reproduced; every one within noise: within noise. One check that needs more trials makes
    /// the whole criterion inapplicable.
    pub(super) fn of(checks: &[Check]) -> Self {
        let count = |c: Check| checks.iter().filter(|x| **x == c).count();
        if checks.is_empty() {
            Self::NotRun
        } else if count(Check::TooFewTrials) > 0 {
            Self::TooFewTrials
        } else if count(Check::Holds) == checks.len() {
            Self::Reproduced
        } else if count(Check::Holds) > 0 {
            Self::Partly
        } else if count(Check::Fails) > 0 {
            Self::NotReproduced
        } else {
            Self::WithinNoise
        }
    }
}

/// Fewest trials for a criterion on the spread of a metric over trials (its std) or on how often
/// something happens across trials. Our choice, because the std of two values is half their
/// difference and a frequency over two trials is 0, ½ or 1: comparing such numbers is a coin
/// flip, and with one trial the std is 0 by construction.
pub const MIN_TRIALS_FOR_SPREAD: usize = 3;

/// The outcome of one part of a criterion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Check {
    Holds,
    Fails,
    /// A difference no larger than its standard error (a tie in particular).
    WithinNoise,
    /// A criterion on spreads or frequencies with fewer than [`MIN_TRIALS_FOR_SPREAD`] trials.
    TooFewTrials,
}

impl From<bool> for Check {
    fn from(holds: bool) -> Self {
        if holds {
            Self::Holds
        } else {
            Self::Fails
        }
    }
}

impl Check {
    /// Several parts that must all hold: one failure fails, else any noise is noise.
    pub(super) fn all(parts: &[Self]) -> Self {
        for worst in [Self::TooFewTrials, Self::Fails, Self::WithinNoise] {
            if parts.contains(&worst) {
                return worst;
            }
        }
        Self::Holds
    }
}

/// Mean and population std of a metric over `n` trials.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Stat {
    pub mean: f64,
    pub std: f64,
    pub n: usize,
}

impl Stat {
    pub(super) fn of(values: &[f64]) -> Self {
        let (mean, std) = mean_std(values);
        Self {
            mean,
            std,
            n: values.len(),
        }
    }

    /// Squared standard error of the mean: the sample variance (n − 1) over n. Zero with fewer
    /// than two trials, where the noise cannot be estimated.
    fn error2(self) -> f64 {
        if self.n < 2 {
            0.0
        } else {
            self.std * self.std / (self.n - 1) as f64
        }
    }
}

/// Whether `a`'s mean is above `b`'s by more than `margin` and by more than the standard error of
/// the difference √(s_a²/(n_a − 1) + s_b²/(n_b − 1)). Below `b` by more than that error fails;
/// anything in between (a tie in particular) is within noise. Our rule, because a difference
/// smaller than its standard error is what two seeds of the same code produce; it is not a
/// significance test (`versatile compare` runs those).
pub(super) fn above(a: Stat, b: Stat, margin: f64) -> Check {
    let d = a.mean - b.mean;
    if !d.is_finite() {
        return Check::Fails;
    }
    let noise = (a.error2() + b.error2()).sqrt();
    // Equal to the last bits is a tie even when no noise can be estimated (one trial).
    let tie = 1e-12 * a.mean.abs().max(b.mean.abs());
    if d > margin.max(noise).max(tie) {
        Check::Holds
    } else if d < -noise.max(tie) {
        Check::Fails
    } else {
        Check::WithinNoise
    }
}

/// [`Check::TooFewTrials`] unless every stat has [`MIN_TRIALS_FOR_SPREAD`] trials.
pub(super) fn enough_for_spread(stats: &[Stat]) -> Option<Check> {
    stats
        .iter()
        .any(|s| s.n < MIN_TRIALS_FOR_SPREAD)
        .then_some(Check::TooFewTrials)
}

/// `mean ± std`, or `—` when there is no value.
pub(crate) fn pm(s: Stat) -> String {
    let (m, s) = (s.mean, s.std);
    if !m.is_finite() {
        "—".into()
    } else if m.abs() >= 100.0 {
        format!("{m:.0} ± {s:.0}")
    } else {
        format!("{m:.3} ± {s:.3}")
    }
}

/// A final metric of `summary.json` (over the configuration's trials).
pub(crate) fn final_stat(c: &CellData, name: &str) -> Option<Stat> {
    c.summary.final_metrics.get(name).map(|s| Stat {
        mean: s.mean,
        std: s.std,
        n: c.summary.trials,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stat(mean: f64, std: f64, n: usize) -> Stat {
        Stat { mean, std, n }
    }

    #[test]
    fn above_needs_more_than_the_standard_error_and_a_tie_is_noise() {
        // Standard error of the difference: √(0.1²/4 + 0.1²/4) ≈ 0.071.
        assert_eq!(
            above(stat(0.6, 0.1, 5), stat(0.5, 0.1, 5), 0.0),
            Check::Holds
        );
        assert_eq!(
            above(stat(0.55, 0.1, 5), stat(0.5, 0.1, 5), 0.0),
            Check::WithinNoise
        );
        assert_eq!(
            above(stat(0.4, 0.1, 5), stat(0.5, 0.1, 5), 0.0),
            Check::Fails
        );
        // One trial each: no noise estimate, only an exact tie is within noise.
        assert_eq!(
            above(stat(0.17, 0.0, 1), stat(0.17, 0.0, 1), 0.0),
            Check::WithinNoise
        );
        assert_eq!(
            above(stat(0.171, 0.0, 1), stat(0.17, 0.0, 1), 0.0),
            Check::Holds
        );
        // A margin larger than the noise must be exceeded too.
        assert_eq!(
            above(stat(0.503, 0.0, 20), stat(0.5, 0.0, 20), 0.005),
            Check::WithinNoise
        );
        assert_eq!(
            above(stat(f64::NAN, 0.0, 0), stat(0.5, 0.0, 5), 0.0),
            Check::Fails
        );
    }

    #[test]
    fn verdicts_from_checks() {
        use Check::{Fails, Holds, TooFewTrials, WithinNoise};
        assert_eq!(Verdict::of(&[]), Verdict::NotRun);
        assert_eq!(Verdict::of(&[Holds, Holds]), Verdict::Reproduced);
        assert_eq!(Verdict::of(&[Holds, WithinNoise]), Verdict::Partly);
        assert_eq!(Verdict::of(&[Fails, WithinNoise]), Verdict::NotReproduced);
        assert_eq!(
            Verdict::of(&[WithinNoise, WithinNoise]),
            Verdict::WithinNoise
        );
        assert_eq!(Verdict::of(&[Holds, TooFewTrials]), Verdict::TooFewTrials);
        assert_eq!(Check::all(&[Holds, WithinNoise]), WithinNoise);
        assert_eq!(Check::all(&[WithinNoise, Fails]), Fails);
        assert_eq!(
            enough_for_spread(&[stat(0.0, 0.0, 3), stat(0.0, 0.0, 2)]),
            Some(TooFewTrials)
        );
        assert_eq!(enough_for_spread(&[stat(0.0, 0.0, 3)]), None);
    }
}
