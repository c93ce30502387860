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

// Child modules, so that they see the problem's private layout; their files sit beside this one.
#[path = "dual_build.rs"]
mod build;
#[path = "dual_groups.rs"]
mod groups;
#[path = "dual_small_groups.rs"]
mod small_groups;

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
    /// For many groups of one small size (the exact gating dual), the atoms' data transposed
    /// once at construction, so that evaluations run across groups without transposing.
    small_groups: Option<small_groups::Transposed>,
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

/// The first stage of an evaluation ([`DualProblem::evaluate_value`]): the dual's value at one
/// point and what its gradient and Hessian there need from the value's pass over the atoms
/// ([`DualProblem::finish`]): the weights' exponentials and their sums. Crate-internal, so that
/// a stage can only be finished by the problem that made it.
#[derive(Debug, Clone)]
pub(crate) struct DualValue {
    value: f64,
    eta: f64,
    v: Vec<f64>,
    stage: Stage,
}

#[derive(Debug, Clone)]
enum Stage {
    /// The small-groups path computes every term in one pass: the whole evaluation.
    Done {
        gradient: DVector<f64>,
        hessian: DMatrix<f64>,
    },
    /// The group-by-group path's weights, for its moments.
    Groups(groups::GroupsValue),
}

impl DualValue {
    /// g(η, v).
    #[must_use]
    pub(crate) fn value(&self) -> f64 {
        self.value
    }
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
        let m = self.multipliers().min(v.len());
        if m == 0 {
            return self.reward.clone();
        }
        // The first column's term in the same pass as the copy (`r + v₀ J₀`, the arithmetic of
        // `axpy` on a copy of r): for the gating's 10,000 atoms the copy alone was 7 % of an
        // LHiREPS-EM update.
        let mut out = Vec::with_capacity(self.reward.len());
        out.extend(
            self.reward
                .iter()
                .zip(self.column(0))
                .map(|(r, j)| r + v[0] * j),
        );
        for (a, va) in v.iter().enumerate().take(m).skip(1) {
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
        let variance = match &self.small_groups {
            Some(transposed) if transposed.sums_are_sequential() => simd::dispatch(
                #[inline(always)]
                || self.small_groups_variance(transposed, v),
            ),
            _ => self.weighted_variance(v),
        };
        let eta = variance.sqrt() / (2.0 * self.epsilon).sqrt();
        if eta.is_finite() && eta > 0.0 {
            eta.clamp(1e-12, 1e12)
        } else {
            1.0
        }
    }

    /// `Σ_g π_g Var_g(c)`, the variance of [`DualProblem::initial_eta`], group by group.
    fn weighted_variance(&self, v: &[f64]) -> f64 {
        let offsets = self.offsets(v);
        let mut variance = 0.0;
        let mut buffer = Vec::new(); // one allocation for every group
        for g in &self.groups {
            let base = &self.base[g.start..g.end];
            let top = base.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if top == f64::NEG_INFINITY {
                continue;
            }
            buffer.clear();
            buffer.extend(base.iter().map(|m| super::exp(m - top)));
            let mass = &buffer[..];
            let c = &offsets[g.start..g.end];
            let total = simd::sum(mass);
            let mean = simd::dot(mass, c) / total;
            let spread: f64 = mass
                .iter()
                .zip(c)
                .map(|(w, x)| w * (x - mean) * (x - mean))
                .sum();
            variance += g.weight * spread / total;
        }
        variance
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
        let mut value = self.fixed_value(eta, v);
        let (mut gradient, mut hessian) = self.fixed_derivatives(v);
        if let Some(transposed) = &self.small_groups {
            self.accumulate_small_groups(
                eta,
                transposed,
                v,
                &mut value,
                &mut gradient,
                &mut hessian,
            )?;
        } else {
            self.accumulate_groups(eta, v, &mut value, &mut gradient, &mut hessian)?;
        }
        symmetrise(&mut hessian);
        value.is_finite().then_some(DualEvaluation {
            value,
            gradient,
            hessian,
        })
    }

    /// The value stage of [`DualProblem::evaluate`]: g at (η, v), with what
    /// [`DualProblem::finish`] needs for ∇g and ∇²g. `None` when the value is not finite. The
    /// two stages give the bits of `evaluate` (tested); a line search that rejects the point
    /// has paid only for the value (the exponentials, not the moments).
    #[must_use]
    pub(crate) fn evaluate_value(&self, eta: f64, v: &[f64]) -> Option<DualValue> {
        simd::dispatch(
            #[inline(always)]
            || self.value_inner(eta, v),
        )
    }

    /// The evaluation at the point of `value` ([`DualProblem::evaluate_value`] of this
    /// problem).
    #[must_use]
    pub(crate) fn finish(&self, value: DualValue) -> DualEvaluation {
        simd::dispatch(
            #[inline(always)]
            || self.finish_inner(value),
        )
    }

    #[inline(always)]
    fn value_inner(&self, eta: f64, v: &[f64]) -> Option<DualValue> {
        let m = self.multipliers();
        if self.small_groups.is_some() {
            let e = self.evaluate_inner(eta, v)?;
            return Some(DualValue {
                value: e.value,
                eta,
                v: v[..m].to_vec(),
                stage: Stage::Done {
                    gradient: e.gradient,
                    hessian: e.hessian,
                },
            });
        }
        let mut value = self.fixed_value(eta, v);
        let stage = Stage::Groups(self.group_values(eta, v, &mut value)?);
        value.is_finite().then(|| DualValue {
            value,
            eta,
            v: v[..m].to_vec(),
            stage,
        })
    }

    #[inline(always)]
    fn finish_inner(&self, value: DualValue) -> DualEvaluation {
        let DualValue {
            value,
            eta,
            v,
            stage,
        } = value;
        let (gradient, hessian) = match stage {
            Stage::Done { gradient, hessian } => (gradient, hessian),
            Stage::Groups(groups) => {
                let (mut gradient, mut hessian) = self.fixed_derivatives(&v);
                self.group_derivatives(eta, groups, &mut gradient, &mut hessian);
                symmetrise(&mut hessian);
                (gradient, hessian)
            }
        };
        DualEvaluation {
            value,
            gradient,
            hessian,
        }
    }

    /// The terms outside the groups: `ηε + bᵀv + ½ vᵀ diag(ρ) v`.
    // An index loop: the formula's shape, over three slices of one length.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn fixed_value(&self, eta: f64, v: &[f64]) -> f64 {
        let mut value = eta * self.epsilon;
        for i in 0..self.multipliers() {
            value += self.linear[i] * v[i] + 0.5 * self.ridge[i] * v[i] * v[i];
        }
        value
    }

    /// The gradient and Hessian of the terms outside the groups: ηε, bᵀv and the ridge.
    #[inline(always)]
    fn fixed_derivatives(&self, v: &[f64]) -> (DVector<f64>, DMatrix<f64>) {
        let m = self.multipliers();
        let mut gradient = DVector::zeros(m + 1);
        let mut hessian = DMatrix::zeros(m + 1, m + 1);
        gradient[0] = self.epsilon;
        for i in 0..m {
            gradient[i + 1] = self.linear[i] + self.ridge[i] * v[i];
            hessian[(i + 1, i + 1)] = self.ridge[i];
        }
        (gradient, hessian)
    }
}

/// Copies the upper triangle onto the lower one.
#[inline(always)]
fn symmetrise(hessian: &mut DMatrix<f64>) {
    let dim = hessian.nrows();
    for a in 0..dim {
        for b in 0..a {
            hessian[(a, b)] = hessian[(b, a)];
        }
    }
}

#[cfg(test)]
#[path = "dual_tests.rs"]
mod tests;
