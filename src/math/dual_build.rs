//! The checked constructors of [`DualProblem`] and its one checked change ([`DualProblem::add_to_linear`]):
//! every evaluation relies on what they check.

use super::{DualProblem, Group};
use crate::{Error, Result};

fn check_length(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(Error::length(what, expected, got))
    }
}

fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    // Branch-free and vectorised: this runs on every dual a learner builds.
    if crate::math::simd::all_finite(values) {
        Ok(())
    } else {
        Err(Error::NonFinite { what })
    }
}

impl DualProblem {
    /// A problem over `atoms` atoms in one group normalised by the atom count (a sample mean).
    /// `design` holds J row by row (`atoms × linear.len()`, row-major), as builders produce it.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] when `reward` or `design` do not fit `base` and `linear`;
    /// otherwise as [`DualProblem::single_group_columns`].
    pub fn single_group(
        epsilon: f64,
        linear: Vec<f64>,
        base: Vec<f64>,
        reward: Vec<f64>,
        design: Vec<f64>,
    ) -> Result<Self> {
        let n = base.len();
        let m = linear.len();
        check_length("dual design (atoms × multipliers)", n * m, design.len())?;
        let mut columns = vec![0.0; n * m];
        for (k, row) in design.chunks_exact(m.max(1)).enumerate().take(n) {
            for (a, v) in row.iter().enumerate().take(m) {
                columns[a * n + k] = *v;
            }
        }
        Self::single_group_columns(epsilon, linear, base, reward, columns)
    }

    /// The same problem with J given column by column (`columns[a·atoms + k]`), as the hot
    /// builders produce it. No ridge; one group of weight 1 normalised by the atom count.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] when `reward` does not have one entry per atom or `columns` is
    /// not `atoms × multipliers`; [`Error::InvalidParameter`] for an ε that is not positive
    /// and finite; [`Error::NonFinite`] for a NaN or infinite reward, design entry or constant
    /// term, or a base mass that is NaN or `+inf`.
    pub fn single_group_columns(
        epsilon: f64,
        linear: Vec<f64>,
        base: Vec<f64>,
        reward: Vec<f64>,
        columns: Vec<f64>,
    ) -> Result<Self> {
        let n = base.len();
        let m = linear.len();
        check_length("dual reward (one per atom)", n, reward.len())?;
        check_length("dual design (atoms × multipliers)", n * m, columns.len())?;
        if !(epsilon.is_finite() && epsilon > 0.0) {
            return Err(Error::invalid(
                "epsilon",
                epsilon,
                "a KL bound must be positive and finite",
            ));
        }
        check_finite("dual constant terms `linear`", &linear)?;
        check_finite("dual `reward`", &reward)?;
        check_finite("dual design `J`", &columns)?;
        // An atom without mass is `-inf`; NaN or `+inf` would poison every log-sum-exp.
        if base.iter().any(|b| b.is_nan() || *b == f64::INFINITY) {
            return Err(Error::NonFinite {
                what: "dual log base mass (NaN or +inf)",
            });
        }
        Ok(Self {
            epsilon,
            ridge: vec![0.0; m],
            linear,
            base,
            reward,
            columns,
            groups: vec![Group {
                start: 0,
                end: n,
                weight: 1.0,
                log_norm: (n as f64).ln(),
            }],
            small_groups: None,
        })
    }

    /// The problem with a ridge `ρ` on each multiplier.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] unless there is one ridge per multiplier;
    /// [`Error::InvalidParameter`] for a ridge that is negative or not finite.
    pub fn with_ridge(mut self, ridge: Vec<f64>) -> Result<Self> {
        check_length(
            "dual ridge (one per multiplier)",
            self.multipliers(),
            ridge.len(),
        )?;
        if let Some(r) = ridge.iter().find(|r| !(r.is_finite() && **r >= 0.0)) {
            return Err(Error::invalid(
                "baseline_ridge",
                r,
                "a ridge must be finite and non-negative",
            ));
        }
        self.ridge = ridge;
        Ok(self)
    }

    /// The problem with its atoms normalised in `groups` instead of one group.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] unless the groups partition the atoms in order (the first
    /// starts at 0, each starts where the previous ends, the last ends at the atom count);
    /// [`Error::NonFinite`] for a weight or log-normaliser that is not finite;
    /// [`Error::InvalidParameter`] for a negative weight.
    pub fn with_groups(mut self, groups: Vec<Group>) -> Result<Self> {
        let mut next = 0;
        for (g, group) in groups.iter().enumerate() {
            if group.start != next || group.end < group.start {
                return Err(Error::ShapeMismatch {
                    what: "dual groups (a partition of the atoms, in order)",
                    expected: format!("group {g} to start at atom {next}"),
                    found: format!("atoms {}..{}", group.start, group.end),
                });
            }
            if !(group.weight.is_finite() && group.log_norm.is_finite()) {
                return Err(Error::NonFinite {
                    what: "dual group weight or log-normaliser",
                });
            }
            if group.weight < 0.0 {
                return Err(Error::invalid(
                    "group weight",
                    group.weight,
                    "a group's weight π_g must be non-negative",
                ));
            }
            next = group.end;
        }
        check_length("dual groups (atoms covered)", self.atoms(), next)?;
        self.groups = groups;
        self.small_groups = self.transposed_small_groups();
        Ok(self)
    }

    /// Adds `delta` to the constant term of multiplier `index` (κ raised for an entropy bound).
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for an index past the multipliers; [`Error::NonFinite`] when the
    /// term would not be finite.
    pub fn add_to_linear(&mut self, index: usize, delta: f64) -> Result<()> {
        let m = self.multipliers();
        let Some(term) = self.linear.get_mut(index) else {
            return Err(Error::ShapeMismatch {
                what: "dual multiplier index",
                expected: format!("below {m}"),
                found: index.to_string(),
            });
        };
        let raised = *term + delta;
        if !raised.is_finite() {
            return Err(Error::NonFinite {
                what: "dual constant terms `linear`",
            });
        }
        *term = raised;
        Ok(())
    }
}
