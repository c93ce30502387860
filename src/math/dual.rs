//! The dual function shared by every learner of the REPS family.
//!
//! All of REPS, HiREPS, the LHiREPS option step and the LHiREPS gating step minimise a dual of
//! the form (derived again from the thesis, §2.2, §2.3, A.2 and A.5):
//!
//! ```text
//! g(η, v) = η ε + bᵀv + ½ vᵀ diag(ρ) v + η Σ_g π_g [ LSE_{k∈g}( m_k + c_k(v)/η ) − log n_g ],
//! c_k(v) = r_k + J_k v,
//! ```
//!
//! over *atoms* k (samples, or sample–option pairs) partitioned into groups g (one group for
//! the sampled duals; one group per state for the exact gating dual). `m_k` is the log of the
//! atom's base mass under the old distribution, `r_k` its (normalised) reward, `J_k` the row
//! that turns the remaining multipliers `v` (θ, ξ, β …) into a reward offset, and `b` the
//! multipliers' constant terms (φ̂, κ, −α …). The dual is jointly convex in (η, v) for η > 0:
//! each group term is the perspective of a log-sum-exp of an affine map.
//!
//! The solution's weights are `w_k ∝ exp(m_k + c_k/η)` within each group, and
//! `∂g/∂η = ε − Σ_g π_g KL(w_g ‖ base_g)`, so a converged, active KL bound is met exactly.

use nalgebra::{DMatrix, DVector};

use super::simd;
use crate::{Error, Result};

fn check_length(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(Error::length(what, expected, got))
    }
}

fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::NonFinite { what })
    }
}

/// A dual of the family above, with its data laid out for fast evaluation.
///
/// Built only through checked constructors ([`DualProblem::single_group`],
/// [`DualProblem::single_group_columns`], then [`DualProblem::with_ridge`] and
/// [`DualProblem::with_groups`]), so that every evaluation can rely on: lengths that agree,
/// finite rewards, design and constant terms, base masses that are finite or `-inf`, ε > 0,
/// ridges ≥ 0 and groups that partition the atoms.
#[derive(Debug, Clone)]
pub struct DualProblem {
    /// The KL bound ε.
    epsilon: f64,
    /// `b`: the constant coefficient of each multiplier in `v`.
    linear: Vec<f64>,
    /// `ρ`: a ridge on each multiplier (0 for none); regularises a baseline θ.
    ridge: Vec<f64>,
    /// `m_k`: log base mass per atom (`-inf` for an atom without mass).
    base: Vec<f64>,
    /// `r_k`: reward per atom (finite).
    reward: Vec<f64>,
    /// `J`, column-major: multiplier a's coefficients for every atom are
    /// `columns[a·atoms .. (a+1)·atoms]` (finite), so that every pass runs down contiguous memory.
    columns: Vec<f64>,
    /// Groups as `(start, end, weight π_g, log n_g)` over contiguous atom ranges.
    groups: Vec<Group>,
}

/// A contiguous range of atoms normalised together.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Group {
    /// First atom.
    pub start: usize,
    /// One past the last atom.
    pub end: usize,
    /// π_g, the group's weight in the dual.
    pub weight: f64,
    /// log n_g: the log-normaliser of the base masses (log N for a sample mean).
    pub log_norm: f64,
}

/// Value and derivatives of the dual at one point, in the natural coordinates (η, v).
#[derive(Debug, Clone)]
pub struct DualEvaluation {
    /// g(η, v).
    pub value: f64,
    /// ∇g, η first.
    pub gradient: DVector<f64>,
    /// ∇²g, η first.
    pub hessian: DMatrix<f64>,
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

    /// The KL bound ε.
    #[must_use]
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }

    /// `b`, the multipliers' constant terms.
    #[must_use]
    pub fn linear(&self) -> &[f64] {
        &self.linear
    }

    /// `ρ`, the multipliers' ridges.
    #[must_use]
    pub fn ridge(&self) -> &[f64] {
        &self.ridge
    }

    /// `m_k`, the log base mass per atom.
    #[must_use]
    pub fn base(&self) -> &[f64] {
        &self.base
    }

    /// `r_k`, the reward per atom.
    #[must_use]
    pub fn reward(&self) -> &[f64] {
        &self.reward
    }

    /// The groups, in atom order.
    #[must_use]
    pub fn groups(&self) -> &[Group] {
        &self.groups
    }

    /// Number of multipliers besides η.
    #[must_use]
    pub fn multipliers(&self) -> usize {
        self.linear.len()
    }

    /// Number of atoms.
    #[must_use]
    pub fn atoms(&self) -> usize {
        self.base.len()
    }

    /// J's entry for atom `k` and multiplier `a`.
    #[must_use]
    pub fn design(&self, k: usize, a: usize) -> f64 {
        self.columns[a * self.atoms() + k]
    }

    fn column(&self, a: usize) -> &[f64] {
        let n = self.atoms();
        &self.columns[a * n..(a + 1) * n]
    }

    /// The reward offsets `c_k = r_k + J_k v` of every atom.
    #[inline(always)]
    #[must_use]
    pub fn offsets(&self, v: &[f64]) -> Vec<f64> {
        let mut out = self.reward.clone();
        for (a, va) in v.iter().enumerate().take(self.multipliers()) {
            simd::axpy(*va, self.column(a), &mut out);
        }
        out
    }

    /// A starting η for a solve at multipliers `v`: `σ / √(2ε)`, the η at which tilting a
    /// Gaussian reward distribution by `exp(c/η)` realises KL = ε, with σ² the base-weighted
    /// variance of the offsets `c = r + J v` (each group's, averaged with the weights π_g).
    /// 1 when the offsets do not vary. An option that owns a narrow slice of the rewards has an
    /// η far below 1: starting there saves the Newton solver its unit steps in log η.
    #[must_use]
    pub fn initial_eta(&self, v: &[f64]) -> f64 {
        let offsets = self.offsets(v);
        let mut variance = 0.0;
        for g in &self.groups {
            let base = &self.base[g.start..g.end];
            let top = base.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if top == f64::NEG_INFINITY {
                continue;
            }
            let mass: Vec<f64> = base.iter().map(|m| super::exp(m - top)).collect();
            let c = &offsets[g.start..g.end];
            let total = simd::sum(&mass);
            let mean = simd::dot(&mass, c) / total;
            let spread: f64 = mass
                .iter()
                .zip(c)
                .map(|(w, x)| w * (x - mean) * (x - mean))
                .sum();
            variance += g.weight * spread / total;
        }
        let eta = variance.sqrt() / (2.0 * self.epsilon).sqrt();
        if eta.is_finite() && eta > 0.0 {
            eta.clamp(1e-12, 1e12)
        } else {
            1.0
        }
    }

    /// The normalised weights `w_k` at (η, v), each group summing to one (or to zero when the
    /// group has no mass).
    #[must_use]
    pub fn weights(&self, eta: f64, v: &[f64]) -> Vec<f64> {
        simd::dispatch(
            #[inline(always)]
            || {
                let mut w = self.log_weights_inner(eta, v);
                super::exp_in_place(&mut w);
                w
            },
        )
    }

    /// `log w_k`, finite wherever the base mass is (even where `w_k` underflows to 0).
    #[must_use]
    pub fn log_weights(&self, eta: f64, v: &[f64]) -> Vec<f64> {
        simd::dispatch(
            #[inline(always)]
            || self.log_weights_inner(eta, v),
        )
    }

    #[inline(always)]
    fn log_weights_inner(&self, eta: f64, v: &[f64]) -> Vec<f64> {
        let mut w = self.offsets(v);
        for (wk, mk) in w.iter_mut().zip(&self.base) {
            *wk = mk + *wk / eta;
        }
        for g in &self.groups {
            let lse = super::log_sum_exp(&w[g.start..g.end]);
            w[g.start..g.end].iter_mut().for_each(|l| *l -= lse);
        }
        w
    }

    /// `Σ_g π_g KL(w_g ‖ base_g)`: the KL that weights `w` realise against the base masses.
    #[must_use]
    pub fn realised_kl(&self, weights: &[f64]) -> f64 {
        self.groups
            .iter()
            .map(|g| {
                let kl: f64 = (g.start..g.end)
                    .filter(|&k| weights[k] > 0.0)
                    .map(|k| weights[k] * (weights[k].ln() - self.base[k] + g.log_norm))
                    .sum();
                g.weight * kl
            })
            .sum()
    }

    /// Evaluates g, ∇g and ∇²g at (η, v). `None` when the value is not finite.
    #[must_use]
    pub fn evaluate(&self, eta: f64, v: &[f64]) -> Option<DualEvaluation> {
        simd::dispatch(
            #[inline(always)]
            || self.evaluate_inner(eta, v),
        )
    }

    #[inline(always)]
    fn evaluate_inner(&self, eta: f64, v: &[f64]) -> Option<DualEvaluation> {
        let m = self.multipliers();
        let dim = m + 1;
        let mut value = eta * self.epsilon;
        let mut gradient = DVector::zeros(dim);
        let mut hessian = DMatrix::zeros(dim, dim);
        gradient[0] = self.epsilon;
        for i in 0..m {
            value += self.linear[i] * v[i] + 0.5 * self.ridge[i] * v[i] * v[i];
            gradient[i + 1] = self.linear[i] + self.ridge[i] * v[i];
            hessian[(i + 1, i + 1)] = self.ridge[i];
        }
        let offsets = self.offsets(v);
        if let Some(k) = self.uniform_small_groups() {
            self.accumulate_small_groups(
                eta,
                k,
                &offsets,
                &mut value,
                &mut gradient,
                &mut hessian,
            )?;
        } else {
            self.accumulate_groups(eta, &offsets, &mut value, &mut gradient, &mut hessian)?;
        }
        for a in 0..dim {
            for b in 0..a {
                hessian[(a, b)] = hessian[(b, a)];
            }
        }
        value.is_finite().then_some(DualEvaluation {
            value,
            gradient,
            hessian,
        })
    }

    /// Adds every group's term to the value, gradient and (upper) Hessian, group by group.
    #[inline(always)]
    fn accumulate_groups(
        &self,
        eta: f64,
        offsets: &[f64],
        value: &mut f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) -> Option<()> {
        let m = self.multipliers();
        // Per group, offsets are taken relative to the atom with the largest exponent and the
        // moments are centred (two passes): near convergence η is often 1e-7 of the reward
        // scale, and raw second moments would cancel to zero. Every pass runs down contiguous
        // memory with independent partial sums, so it vectorises.
        let longest = self
            .groups
            .iter()
            .map(|g| g.end - g.start)
            .max()
            .unwrap_or(0);
        let mut weight = vec![0.0; longest];
        // Scratch of the general passes (more than four multipliers) only.
        let general = if m > 4 { longest } else { 0 };
        let mut gap = vec![0.0; general];
        let mut weighted_gap = vec![0.0; general];
        let mut centred = vec![0.0; general * m];
        let mut mean_j = vec![0.0; m];
        let mut cov_cj = vec![0.0; m];
        let mut cov_jj = vec![0.0; m * m];
        for g in &self.groups {
            let len = g.end - g.start;
            let base = &self.base[g.start..g.end];
            let group_offsets = &offsets[g.start..g.end];
            let w = &mut weight[..len];
            for ((w, b), c) in w.iter_mut().zip(base).zip(group_offsets) {
                *w = b + c / eta;
            }
            // The largest exponent by a vectorised maximum, then its first position (a
            // compare-and-select scan would be one long dependency chain).
            let top_value = simd::max(w);
            if top_value == f64::NEG_INFINITY {
                continue; // a group without mass contributes nothing
            }
            if !top_value.is_finite() {
                return None;
            }
            let top = w.iter().position(|e| *e == top_value).unwrap_or(0);
            let reference = group_offsets[top];
            let columns = |a: usize| &self.column(a)[g.start..g.end];
            let moments = GroupMoments {
                mean_j: &mut mean_j,
                cov_cj: &mut cov_cj,
                cov_jj: &mut cov_jj,
            };
            // Up to four multipliers (every learner here) take one fused kernel; more take the
            // general passes.
            let (total, mean_d, var_c) = match m {
                0 => fused_moments::<0>(w, top_value, group_offsets, reference, [], moments),
                1 => fused_moments(
                    w,
                    top_value,
                    group_offsets,
                    reference,
                    [columns(0)],
                    moments,
                ),
                2 => fused_moments(
                    w,
                    top_value,
                    group_offsets,
                    reference,
                    [columns(0), columns(1)],
                    moments,
                ),
                3 => fused_moments(
                    w,
                    top_value,
                    group_offsets,
                    reference,
                    [columns(0), columns(1), columns(2)],
                    moments,
                ),
                4 => fused_moments(
                    w,
                    top_value,
                    group_offsets,
                    reference,
                    [columns(0), columns(1), columns(2), columns(3)],
                    moments,
                ),
                _ => {
                    w.iter_mut().for_each(|e| *e -= top_value);
                    super::exp_in_place(w);
                    let total = simd::sum(w);
                    w.iter_mut().for_each(|x| *x /= total);
                    let w = &weight[..len];
                    let d = &mut gap[..len];
                    for (d, c) in d.iter_mut().zip(group_offsets) {
                        *d = c - reference;
                    }
                    let mean_d = simd::dot(w, d);
                    for (a, mj) in mean_j.iter_mut().enumerate() {
                        *mj = simd::dot(w, columns(a));
                    }
                    d.iter_mut().for_each(|d| *d -= mean_d);
                    let d = &gap[..len];
                    let wd = &mut weighted_gap[..len];
                    for ((x, w), d) in wd.iter_mut().zip(w).zip(d) {
                        *x = w * d;
                    }
                    let wd = &weighted_gap[..len];
                    let var_c = simd::dot(wd, d);
                    for (a, mj) in mean_j.iter().enumerate() {
                        for (x, j) in centred[a * len..(a + 1) * len].iter_mut().zip(columns(a)) {
                            *x = j - mj;
                        }
                    }
                    for a in 0..m {
                        let ca = &centred[a * len..(a + 1) * len];
                        cov_cj[a] = simd::dot(wd, ca);
                        for b in a..m {
                            let cb = &centred[b * len..(b + 1) * len];
                            cov_jj[a * m + b] = simd::weighted_dot(w, ca, cb);
                        }
                    }
                    (total, mean_d, var_c)
                }
            };
            // LSE_k(m_k + (c_k − c_ref)/η) = m_top + log Σ.
            let lse = base[top] + total.ln();
            if !lse.is_finite() {
                return None;
            }
            let pi = g.weight;
            // η·LSE(m + c/η) = c_ref + η·LSE(m + (c − c_ref)/η).
            *value += pi * (reference + eta * (lse - g.log_norm));
            gradient[0] += pi * (lse - g.log_norm - mean_d / eta);
            hessian[(0, 0)] += pi * var_c / (eta * eta * eta);
            for a in 0..m {
                gradient[a + 1] += pi * mean_j[a];
                hessian[(0, a + 1)] -= pi * cov_cj[a] / (eta * eta);
                for b in a..m {
                    hessian[(a + 1, b + 1)] += pi * cov_jj[a * m + b] / eta;
                }
            }
        }
        Some(())
    }
}

impl DualProblem {
    /// `Some(K)` when the atoms are many consecutive groups of one small size K (the exact
    /// gating dual: one group of K options per state). Those are evaluated across groups.
    fn uniform_small_groups(&self) -> Option<usize> {
        let first = self.groups.first()?;
        let k = first.end - first.start;
        let uniform = self.groups.len() >= 16
            && (1..=64).contains(&k)
            && self.groups.len() * k == self.atoms()
            && self
                .groups
                .iter()
                .enumerate()
                .all(|(i, g)| g.start == i * k && g.end == g.start + k);
        uniform.then_some(k)
    }

    /// The groups' terms for uniform small groups, vectorised across groups: every array is
    /// transposed to K rows of one entry per group, so each step is a pass over all groups.
    /// Same maths as the per-group path (reference atom, centred moments), tested against it.
    #[inline(always)]
    fn accumulate_small_groups(
        &self,
        eta: f64,
        k: usize,
        offsets: &[f64],
        value: &mut f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) -> Option<()> {
        let groups = self.groups.len();
        let m = self.multipliers();
        let transpose = |x: &[f64]| -> Vec<f64> {
            let mut t = vec![0.0; x.len()];
            for (g, row) in x.chunks_exact(k).enumerate() {
                for (o, v) in row.iter().enumerate() {
                    t[o * groups + g] = *v;
                }
            }
            t
        };
        let row = |o: usize| o * groups..(o + 1) * groups;
        let c = transpose(offsets);
        let b = transpose(&self.base);
        let j: Vec<Vec<f64>> = (0..m).map(|a| transpose(self.column(a))).collect();
        let mut w: Vec<f64> = b.iter().zip(&c).map(|(b, c)| b + c / eta).collect();
        let mut top = vec![f64::NEG_INFINITY; groups];
        for o in 0..k {
            for (t, e) in top.iter_mut().zip(&w[row(o)]) {
                *t = t.max(*e);
            }
        }
        if top.iter().any(|t| t.is_nan() || *t == f64::INFINITY) {
            return None;
        }
        // The first atom at the maximum gives the reference offset and its base mass.
        let mut reference = vec![0.0; groups];
        let mut top_base = vec![0.0; groups];
        for o in (0..k).rev() {
            let r = row(o);
            for (((rf, tb), t), (e, (cc, bb))) in reference
                .iter_mut()
                .zip(top_base.iter_mut())
                .zip(&top)
                .zip(w[r.clone()].iter().zip(c[r.clone()].iter().zip(&b[r])))
            {
                if *e == *t {
                    *rf = *cc;
                    *tb = *bb;
                }
            }
        }
        // A group without mass (top = −∞) gets weights 0 and is skipped below.
        let shift: Vec<f64> = top
            .iter()
            .map(|t| if t.is_finite() { *t } else { 0.0 })
            .collect();
        for o in 0..k {
            let r = row(o);
            for (e, s) in w[r].iter_mut().zip(&shift) {
                *e -= s;
            }
        }
        super::exp_in_place(&mut w);
        let mut total = vec![0.0; groups];
        let mut mean_d = vec![0.0; groups];
        let mut mean_j = vec![vec![0.0; groups]; m];
        for o in 0..k {
            let r = row(o);
            for (((t, md), wv), (cc, rf)) in total
                .iter_mut()
                .zip(mean_d.iter_mut())
                .zip(&w[r.clone()])
                .zip(c[r.clone()].iter().zip(&reference))
            {
                *t += wv;
                *md += wv * (cc - rf);
            }
            for (mj, ja) in mean_j.iter_mut().zip(&j) {
                for ((x, wv), jv) in mj.iter_mut().zip(&w[r.clone()]).zip(&ja[r.clone()]) {
                    *x += wv * jv;
                }
            }
        }
        let inverse: Vec<f64> = total
            .iter()
            .map(|t| if *t > 0.0 { 1.0 / t } else { 0.0 })
            .collect();
        for (md, inv) in mean_d.iter_mut().zip(&inverse) {
            *md *= inv;
        }
        for mj in &mut mean_j {
            for (x, inv) in mj.iter_mut().zip(&inverse) {
                *x *= inv;
            }
        }
        let mut var = vec![0.0; groups];
        let mut cross = vec![vec![0.0; groups]; m];
        let mut second = vec![vec![0.0; groups]; m * m];
        let mut dc = vec![0.0; groups];
        let mut centred = vec![vec![0.0; groups]; m];
        for o in 0..k {
            let r = row(o);
            let wo = &w[r.clone()];
            for (((d, cc), rf), md) in dc
                .iter_mut()
                .zip(&c[r.clone()])
                .zip(&reference)
                .zip(&mean_d)
            {
                *d = cc - rf - md;
            }
            for ((x, wv), d) in var.iter_mut().zip(wo).zip(&dc) {
                *x += wv * d * d;
            }
            for a in 0..m {
                for ((x, jv), mj) in centred[a].iter_mut().zip(&j[a][r.clone()]).zip(&mean_j[a]) {
                    *x = jv - mj;
                }
                for (((x, wv), d), ca) in cross[a].iter_mut().zip(wo).zip(&dc).zip(&centred[a]) {
                    *x += wv * d * ca;
                }
            }
            for a in 0..m {
                for bb in a..m {
                    let (ca, cb) = (&centred[a], &centred[bb]);
                    for (((x, wv), p), q) in second[a * m + bb].iter_mut().zip(wo).zip(ca).zip(cb) {
                        *x += wv * p * q;
                    }
                }
            }
        }
        for (g, group) in self.groups.iter().enumerate() {
            if total[g] <= 0.0 {
                continue; // no mass: nothing to contribute
            }
            let inv = inverse[g];
            let lse = top_base[g] + total[g].ln();
            if !lse.is_finite() {
                return None;
            }
            let pi = group.weight;
            *value += pi * (reference[g] + eta * (lse - group.log_norm));
            gradient[0] += pi * (lse - group.log_norm - mean_d[g] / eta);
            hessian[(0, 0)] += pi * var[g] * inv / (eta * eta * eta);
            for a in 0..m {
                gradient[a + 1] += pi * mean_j[a][g];
                hessian[(0, a + 1)] -= pi * cross[a][g] * inv / (eta * eta);
                for bb in a..m {
                    hessian[(a + 1, bb + 1)] += pi * second[a * m + bb][g] * inv / eta;
                }
            }
        }
        Some(())
    }
}

/// Where a group's first moments and centred second moments go (normalised by the weights).
struct GroupMoments<'a> {
    mean_j: &'a mut [f64],
    cov_cj: &'a mut [f64],
    /// Upper triangle, row-major m × m.
    cov_jj: &'a mut [f64],
}

/// One group's weights and moments in two fused passes, for M multipliers.
///
/// On entry `weight` holds the exponents eₖ; on exit the unnormalised weights
/// wₖ = exp(eₖ − e_top). Returns (Σw, mean of c − c_ref, variance of c). Blocks of four atoms
/// with four partial sums per moment keep the adds independent, so the compiler packs them
/// into vectors.
// Index loops over lanes and multipliers are the shape the vectoriser handles.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn fused_moments<const M: usize>(
    weight: &mut [f64],
    top_value: f64,
    offsets: &[f64],
    reference: f64,
    columns: [&[f64]; M],
    out: GroupMoments<'_>,
) -> (f64, f64, f64) {
    const W: usize = 4;
    let len = weight.len();
    let offsets = &offsets[..len];
    let columns: [&[f64]; M] = std::array::from_fn(|a| &columns[a][..len]);
    weight.iter_mut().for_each(|e| *e -= top_value);
    super::exp_in_place(weight);
    let weight = &*weight;
    let blocks = len / W;
    let tail = blocks * W;
    let mut s0 = [0.0; W];
    let mut s1 = [0.0; W];
    let mut sj = [[0.0; W]; M];
    for b in 0..blocks {
        let w: &[f64; W] = weight[b * W..b * W + W].try_into().expect("block");
        let c: &[f64; W] = offsets[b * W..b * W + W].try_into().expect("block");
        for l in 0..W {
            s0[l] += w[l];
            s1[l] += w[l] * (c[l] - reference);
        }
        for a in 0..M {
            let j: &[f64; W] = columns[a][b * W..b * W + W].try_into().expect("block");
            for l in 0..W {
                sj[a][l] += w[l] * j[l];
            }
        }
    }
    for k in tail..len {
        s0[0] += weight[k];
        s1[0] += weight[k] * (offsets[k] - reference);
        for a in 0..M {
            sj[a][0] += weight[k] * columns[a][k];
        }
    }
    let lanes = |x: [f64; W]| (x[0] + x[1]) + (x[2] + x[3]);
    let total = lanes(s0);
    let mean_d = lanes(s1) / total;
    let mut mean_j = [0.0; M];
    for a in 0..M {
        mean_j[a] = lanes(sj[a]) / total;
        out.mean_j[a] = mean_j[a];
    }
    let mut var = [0.0; W];
    let mut cross = [[0.0; W]; M];
    let mut second = [[[0.0; W]; M]; M];
    for b in 0..blocks {
        let w: &[f64; W] = weight[b * W..b * W + W].try_into().expect("block");
        let c: &[f64; W] = offsets[b * W..b * W + W].try_into().expect("block");
        let mut wd = [0.0; W];
        for l in 0..W {
            let dc = c[l] - reference - mean_d;
            wd[l] = w[l] * dc;
            var[l] += wd[l] * dc;
        }
        let mut cj = [[0.0; W]; M];
        for a in 0..M {
            let j: &[f64; W] = columns[a][b * W..b * W + W].try_into().expect("block");
            for l in 0..W {
                cj[a][l] = j[l] - mean_j[a];
                cross[a][l] += wd[l] * cj[a][l];
            }
        }
        for a in 0..M {
            for bb in a..M {
                for l in 0..W {
                    second[a][bb][l] += w[l] * cj[a][l] * cj[bb][l];
                }
            }
        }
    }
    for k in tail..len {
        let w = weight[k];
        let dc = offsets[k] - reference - mean_d;
        var[0] += w * dc * dc;
        let cj: [f64; M] = std::array::from_fn(|a| columns[a][k] - mean_j[a]);
        for a in 0..M {
            cross[a][0] += w * dc * cj[a];
            for bb in a..M {
                second[a][bb][0] += w * cj[a] * cj[bb];
            }
        }
    }
    for a in 0..M {
        out.cov_cj[a] = lanes(cross[a]) / total;
        for b in a..M {
            out.cov_jj[a * M + b] = lanes(second[a][b]) / total;
        }
    }
    (total, mean_d, lanes(var) / total)
}

#[cfg(test)]
#[path = "dual_tests.rs"]
mod tests;
