//! The LHiREPS gating step (thesis §4.4, appendix A.5): a KL bound ε and an expected-entropy
//! lower bound α, with the closed-form direct update θ̄_o ← (η θ̄_o + θ_o)/(η + β).
//!
//! Two duals, both derived again from A.5 (τ = η + β):
//! - **exact** (default): the expectation over states is the batch's states and the sum over
//!   options is exact, `g = τ mean_s log Σ_o q(o|s)^{η/τ} exp(R_so/τ) + ηε − αβ`;
//! - **sampled** (the thesis's A.5 approximation): one (s, o) pair per sample,
//!   `g = τ log mean_i q(oᵢ|sᵢ)^{−β/τ} exp(R_{sᵢoᵢ}/τ) + ηε − αβ`.
//!
//! Both are instances of [`DualProblem`] in (τ, β). Measured (tests/learners.rs, `sampled_gating_dual_misses_the_bounds_the_exact_one_meets`):
//! the exact form meets KL = ε and H = α to solver precision; the sampled form misses both
//! (it optimises a Monte-Carlo estimate of a sum it could compute exactly), so exact is the
//! default.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::math::{minimize, DualProblem, Group, NewtonOptions, NewtonOutcome, NotFiniteAtStart};
use crate::policy::SoftmaxGating;
use crate::{DualFailure, Error, Result};

/// Which gating dual to minimise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GatingDual {
    /// The per-state form that sums exactly over the K options (default).
    Exact,
    /// The thesis's sampled form (A.5).
    Sampled,
}

/// What the gating step did.
#[derive(Debug, Clone, Serialize)]
pub struct GatingReport {
    /// η (in reward units).
    pub eta: f64,
    /// β (in reward units); 0 when the entropy bound was inactive.
    pub beta: f64,
    /// E_s KL(π_new(·|s) ‖ q(·|s)) over the batch's states.
    pub kl: f64,
    /// E_s H[π_new(·|s)] over the batch's states.
    pub entropy: f64,
    /// The entropy bound α.
    pub alpha: f64,
    /// The entropy bound was active (β > 0).
    pub beta_active: bool,
    /// η ended at its box.
    pub eta_at_bound: bool,
    /// The dual could not be solved (β ran away): the gating was kept unchanged.
    pub kept_old_gating: bool,
    /// Which dual was used.
    pub dual: GatingDual,
}

/// The data and bounds of one gating step.
#[derive(Debug, Clone, Copy)]
pub struct GatingProblem<'a> {
    /// θ_o (K × d₂) of the option rewards R_so = θ_oᵀφ₂(s), on standardised rewards.
    pub option_reward: &'a DMatrix<f64>,
    /// φ₂(sᵢ), N × d₂.
    pub features: &'a DMatrix<f64>,
    /// log q(o|sᵢ), N × K.
    pub log_gating: &'a DMatrix<f64>,
    /// The option that generated each sample (used by the sampled dual).
    pub sampled_options: &'a [usize],
    /// The KL bound ε.
    pub epsilon: f64,
    /// The expected-entropy lower bound α.
    pub alpha: f64,
    /// Which dual.
    pub dual: GatingDual,
}

/// R_so = θ_oᵀφ₂(s) for every state and option (N × K), each entry summed over the features
/// in their order, as `Iterator::sum` does (from −0.0).
fn option_rewards(option_reward: &DMatrix<f64>, features: &DMatrix<f64>) -> DMatrix<f64> {
    let (n, k, d) = (features.nrows(), option_reward.nrows(), features.ncols());
    let mut rewards = DMatrix::from_element(n, k, -0.0);
    for o in 0..k {
        let column = &mut rewards.as_mut_slice()[o * n..(o + 1) * n];
        for c in 0..d {
            let theta = option_reward[(o, c)];
            for (r, f) in column.iter_mut().zip(features.column(c).iter()) {
                *r += theta * f;
            }
        }
    }
    rewards
}

/// The states with identical φ₂(s), in order of first appearance: (a representative state,
/// how many states share its features).
fn distinct_states(features: &DMatrix<f64>) -> Vec<(usize, usize)> {
    let (n, d) = features.shape();
    let mut bits = vec![0_u64; n * d]; // row-major, so that a state's key is one slice
    for c in 0..d {
        for (i, v) in features.column(c).iter().enumerate() {
            bits[i * d + c] = v.to_bits();
        }
    }
    let key = |i: usize| &bits[i * d..(i + 1) * d];
    let mut index: std::collections::HashMap<&[u64], usize, BitsHasher> =
        std::collections::HashMap::with_capacity_and_hasher(n, BitsHasher);
    let mut representatives: Vec<(usize, usize)> = Vec::new();
    for i in 0..n {
        match index.entry(key(i)) {
            std::collections::hash_map::Entry::Occupied(g) => representatives[*g.get()].1 += 1,
            std::collections::hash_map::Entry::Vacant(slot) => {
                slot.insert(representatives.len());
                representatives.push((i, 1));
            }
        }
    }
    representatives
}

/// A multiply–rotate hash of feature bits: the keys are not chosen by an adversary, and
/// SipHash's cost showed in the gating step's profile.
#[derive(Clone, Copy, Default)]
struct BitsHasher;

impl std::hash::BuildHasher for BitsHasher {
    type Hasher = BitsHash;
    fn build_hasher(&self) -> BitsHash {
        BitsHash(0)
    }
}

struct BitsHash(u64);

impl std::hash::Hasher for BitsHash {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0_u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(word));
        }
    }
    fn write_u64(&mut self, word: u64) {
        self.0 = (self.0.rotate_left(5) ^ word).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
    fn write_usize(&mut self, word: usize) {
        self.write_u64(word as u64);
    }
}

/// Builds the dual in (τ, β): `g = τε − (ε + α)β + Σ_g π_g τ LSE(m + (R − β log q)/τ)`, with
/// `rewards` the [`option_rewards`] of the step.
fn build(problem: &GatingProblem<'_>, rewards_so: &DMatrix<f64>) -> Result<DualProblem> {
    let GatingProblem {
        features,
        log_gating,
        sampled_options,
        epsilon,
        alpha,
        dual,
        ..
    } = *problem;
    let (n, k) = (log_gating.nrows(), log_gating.ncols());
    let reward = |i: usize, o: usize| -> f64 { rewards_so[(i, o)] };
    match dual {
        GatingDual::Exact => {
            // States with identical φ₂(s) share one group (weight = their share of the batch):
            // on a context-free task the whole batch is a single group.
            let representatives = distinct_states(features);
            let groups_n = representatives.len();
            let mut base = Vec::with_capacity(groups_n * k);
            let mut rewards = Vec::with_capacity(groups_n * k);
            let mut design = Vec::with_capacity(groups_n * k);
            let mut groups = Vec::with_capacity(groups_n);
            for (g, &(i, count)) in representatives.iter().enumerate() {
                for o in 0..k {
                    let lq = log_gating[(i, o)];
                    base.push(lq);
                    rewards.push(reward(i, o));
                    design.push(-lq);
                }
                groups.push(Group {
                    start: g * k,
                    end: (g + 1) * k,
                    weight: count as f64 / n as f64,
                    log_norm: 0.0,
                });
            }
            DualProblem::single_group(epsilon, vec![-(epsilon + alpha)], base, rewards, design)?
                .with_groups(groups)
        }
        GatingDual::Sampled => {
            let rewards = (0..n).map(|i| reward(i, sampled_options[i])).collect();
            let design = (0..n)
                .map(|i| -log_gating[(i, sampled_options[i])])
                .collect();
            DualProblem::single_group(
                epsilon,
                vec![-(epsilon + alpha)],
                vec![0.0; n],
                rewards,
                design,
            )
        }
    }
}

/// Solves the dual in (η, β) > 0 through τ = η + β; `beta_free = false` holds β at 0.
fn solve(
    problem: &DualProblem,
    eta0: f64,
    beta0: f64,
    beta_free: bool,
) -> std::result::Result<NewtonOutcome, NotFiniteAtStart> {
    let objective = |x: &[f64]| {
        let (eta, beta) = (x[0], if beta_free { x[1] } else { 0.0 });
        let e = problem.evaluate(eta + beta, &[beta])?;
        // Chain rule from (τ, β) to (η, β): τ_η = 1, τ_β = 1.
        let (gt, gb) = (e.gradient[0], e.gradient[1]);
        let (htt, htb, hbb) = (e.hessian[(0, 0)], e.hessian[(0, 1)], e.hessian[(1, 1)]);
        if beta_free {
            let g = DVector::from_vec(vec![gt, gt + gb]);
            let h =
                DMatrix::from_row_slice(2, 2, &[htt, htt + htb, htt + htb, htt + 2.0 * htb + hbb]);
            Some((e.value, g, h))
        } else {
            Some((
                e.value,
                DVector::from_element(1, gt),
                DMatrix::from_element(1, 1, htt),
            ))
        }
    };
    if beta_free {
        minimize(
            objective,
            &[eta0, beta0],
            &[true, true],
            NewtonOptions::default(),
        )
    } else {
        minimize(objective, &[eta0], &[true], NewtonOptions::default())
    }
}

/// β with η = 0: the dual at τ = β, `v = β`, with the chain rule τ_β = 1.
fn solve_beta_only(problem: &DualProblem) -> Option<f64> {
    let out = minimize(
        |x: &[f64]| {
            let e = problem.evaluate(x[0], &[x[0]])?;
            let (gt, gb) = (e.gradient[0], e.gradient[1]);
            let h = e.hessian[(0, 0)] + 2.0 * e.hessian[(0, 1)] + e.hessian[(1, 1)];
            Some((
                e.value,
                DVector::from_element(1, gt + gb),
                DMatrix::from_element(1, 1, h),
            ))
        },
        &[1.0],
        &[true],
        NewtonOptions::default(),
    )
    .ok()?;
    (out.converged() && !out.at_bound[0]).then_some(out.x[0])
}

/// The gating after the direct update, and its expected KL to `old` and expected entropy.
fn directly_updated(
    old: &SoftmaxGating,
    option_reward: &DMatrix<f64>,
    features: &DMatrix<f64>,
    log_gating: &DMatrix<f64>,
    eta: f64,
    beta: f64,
) -> (SoftmaxGating, f64, f64) {
    let parameters = (old.parameters() * eta + option_reward) / (eta + beta);
    let new = SoftmaxGating::from_parameters_unchecked(parameters);
    let n = features.nrows();
    let log_p = new.log_probabilities_batch(features);
    let mut p = log_p.clone();
    crate::math::simd::dispatch(
        #[inline(always)]
        || crate::math::exp_in_place(p.as_mut_slice()),
    );
    // Floored logs are finite, so a p = 0 term vanishes without a special case.
    let (p, log_p, log_q) = (p.as_slice(), log_p.as_slice(), log_gating.as_slice());
    let cross = crate::math::simd::dot(p, log_q);
    let own = crate::math::simd::dot(p, log_p);
    (new, (own - cross) / n as f64, -own / n as f64)
}

/// Errors when no gating over `options` options can have an expected entropy of `alpha`.
pub(crate) fn check_alpha(alpha: f64, options: usize) -> Result<()> {
    let limit = (options as f64).ln();
    if options > 1 && alpha >= limit {
        return Err(Error::InfeasibleBound {
            name: "alpha",
            value: alpha,
            reason: format!(
                "the expected entropy of {options} options cannot reach log K = {limit:.4}"
            ),
        });
    }
    Ok(())
}

/// The gating update from `old` for `step`; `reward_scale` converts η, β to reward units.
pub fn gating_update(
    old: &SoftmaxGating,
    step: &GatingProblem<'_>,
    reward_scale: f64,
) -> Result<(SoftmaxGating, GatingReport)> {
    let GatingProblem {
        option_reward,
        features,
        log_gating,
        epsilon,
        alpha,
        dual,
        ..
    } = *step;
    let k = old.options();
    check_alpha(alpha, k)?;
    let mut report = GatingReport {
        eta: f64::NAN,
        beta: 0.0,
        kl: 0.0,
        entropy: f64::NAN,
        alpha,
        beta_active: false,
        eta_at_bound: false,
        kept_old_gating: false,
        dual,
    };
    // When no state distinguishes the options there is nothing to learn: keep q.
    let rewards_so = option_rewards(option_reward, features);
    // Each state's largest minus smallest option reward, column by column (max and min are
    // exact, so the order does not matter; NaN is skipped as `f64::max` skips it).
    let n = rewards_so.nrows();
    let mut row_max = vec![f64::NEG_INFINITY; n];
    let mut row_min = vec![f64::INFINITY; n];
    for column in rewards_so.as_slice().chunks_exact(n.max(1)) {
        for ((hi, lo), r) in row_max.iter_mut().zip(row_min.iter_mut()).zip(column) {
            *hi = hi.max(*r);
            *lo = lo.min(*r);
        }
    }
    let spread = row_max
        .iter()
        .zip(&row_min)
        .map(|(hi, lo)| hi - lo)
        .fold(0.0, f64::max);
    if spread.is_nan() || spread <= 1e-9 {
        let unchanged = DMatrix::zeros(option_reward.nrows(), option_reward.ncols());
        let (_, _, h) = directly_updated(old, &unchanged, features, log_gating, 1.0, 0.0);
        report.entropy = h;
        report.kept_old_gating = true;
        return Ok((old.clone(), report));
    }
    let problem = build(step, &rewards_so)?;
    // η starts where tilting the option rewards' spread realises KL = ε (with β = 0, τ = η and
    // the offsets are the option rewards): a start near the optimum saves the unit steps in
    // log η from 1.
    let first = solve(&problem, problem.initial_eta(&[0.0]), 0.0, false).map_err(|_| {
        Error::DualFailed {
            dual: "gating".into(),
            reason: DualFailure::NotFiniteAtStart,
        }
    })?;
    let eta = first.x[0];
    let (gating, kl, h) = directly_updated(old, option_reward, features, log_gating, eta, 0.0);
    if h >= alpha - 1e-9 {
        report.eta = eta * reward_scale;
        report.kl = kl;
        report.entropy = h;
        report.eta_at_bound = first.at_bound[0];
        return Ok((gating, report));
    }
    // The entropy bound is active. If the KL bound is not (η = 0: π ∝ exp(R_so/β), whatever
    // q was), β alone decides; check that first, since η → 0 is a slow walk in log-coordinates.
    // Each candidate: (η, β, η at its floor, the update there when already made).
    let beta_only = solve_beta_only(&problem).and_then(|beta| {
        let (gating, kl, h) = directly_updated(old, option_reward, features, log_gating, 0.0, beta);
        (kl <= epsilon).then_some((0.0, beta, true, Some((gating, kl, h))))
    });
    let solution = beta_only.or_else(|| match solve(&problem, eta, 0.1 * eta, true) {
        Ok(out) if out.converged() && !out.at_bound[1] => {
            Some((out.x[0], out.x[1], out.at_bound[0], None))
        }
        _ => None,
    });
    match solution {
        Some((eta, beta, eta_zero, updated)) => {
            let (gating, kl, h) = updated.unwrap_or_else(|| {
                directly_updated(old, option_reward, features, log_gating, eta, beta)
            });
            report.eta = eta * reward_scale;
            report.beta = beta * reward_scale;
            report.kl = kl;
            report.entropy = h;
            report.beta_active = true;
            report.eta_at_bound = eta_zero;
            Ok((gating, report))
        }
        None => {
            // A runaway β (α unreachable within the KL ball): keep the old gating and say so.
            let unchanged = DMatrix::zeros(option_reward.nrows(), option_reward.ncols());
            let (_, _, h) = directly_updated(old, &unchanged, features, log_gating, 1.0, 0.0);
            report.entropy = h;
            report.kept_old_gating = true;
            Ok((old.clone(), report))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learner::test_support::prepared;
    use crate::learner::PreparedBatch;

    fn rewards() -> DMatrix<f64> {
        DMatrix::from_fn(3, 3, |o, c| (o as f64 - 1.0) * (1.0 + c as f64) * 0.7)
    }

    /// The thesis's duals written out directly, in (η, β).
    fn direct(
        p: &PreparedBatch,
        theta: &DMatrix<f64>,
        eta: f64,
        beta: f64,
        alpha: f64,
        dual: GatingDual,
    ) -> f64 {
        let tau = eta + beta;
        let r = |i: usize, o: usize| -> f64 {
            (0..3)
                .map(|c| theta[(o, c)] * p.gating_features[(i, c)])
                .sum()
        };
        let n = p.n as f64;
        let body = match dual {
            GatingDual::Exact => {
                (0..p.n)
                    .map(|i| {
                        (0..p.k)
                            .map(|o| {
                                (p.log_gating[(i, o)] * eta / tau).exp() * (r(i, o) / tau).exp()
                            })
                            .sum::<f64>()
                            .ln()
                    })
                    .sum::<f64>()
                    / n
            }
            GatingDual::Sampled => {
                let opts: Vec<usize> = (0..p.n).map(|i| i % p.k).collect();
                ((0..p.n)
                    .map(|i| {
                        (-beta / tau * p.log_gating[(i, opts[i])]).exp()
                            * (r(i, opts[i]) / tau).exp()
                    })
                    .sum::<f64>()
                    / n)
                    .ln()
            }
        };
        tau * body + eta * 0.5 - alpha * beta
    }

    /// The dual of a step on `p` with option rewards `theta`, ε = 0.5 and entropy bound `alpha`.
    fn built(
        p: &PreparedBatch,
        theta: &DMatrix<f64>,
        options: &[usize],
        alpha: f64,
        dual: GatingDual,
    ) -> DualProblem {
        let step = GatingProblem {
            option_reward: theta,
            features: &p.gating_features,
            log_gating: &p.log_gating,
            sampled_options: options,
            epsilon: 0.5,
            alpha,
            dual,
        };
        build(&step, &option_rewards(theta, &p.gating_features)).unwrap()
    }

    /// The option rewards and the distinct states are what the per-state formulas give, to the
    /// bit (zero products and −0.0 included).
    #[test]
    fn option_rewards_and_distinct_states_match_the_per_state_formulas() {
        let features = DMatrix::from_row_slice(
            5,
            3,
            &[
                1.0, -0.5, 0.25, 1.0, 0.0, -0.0, 1.0, -0.5, 0.25, 1.0, 2.0, 4.0, 1.0, 0.0, 0.0,
            ],
        );
        let theta =
            DMatrix::from_row_slice(3, 3, &[0.3, -1.1, 0.7, 0.0, 0.0, 0.0, -0.0, 2.0, 1e-3]);
        let rewards = option_rewards(&theta, &features);
        for i in 0..5 {
            for o in 0..3 {
                let direct: f64 = theta
                    .row(o)
                    .iter()
                    .zip(features.row(i).iter())
                    .map(|(t, f)| t * f)
                    .sum();
                assert_eq!(rewards[(i, o)].to_bits(), direct.to_bits(), "({i}, {o})");
            }
        }
        // Rows 0 and 2 are equal; row 1 (with −0.0) and row 4 (with 0.0) differ in their bits.
        assert_eq!(
            distinct_states(&features),
            vec![(0, 2), (1, 1), (3, 1), (4, 1)]
        );
    }

    /// The η solve (β = 0) started at [`DualProblem::initial_eta`] reaches the optimum of the
    /// start at η = 1, in fewer evaluations on these batches.
    #[test]
    fn the_eta_solve_reaches_the_same_optimum_from_the_spread_start() {
        let (mut new_evaluations, mut old_evaluations) = (0, 0);
        for (k, n, seed) in [(3, 150, 4), (5, 300, 9), (8, 400, 2)] {
            let p = prepared(k, n, seed);
            let theta = DMatrix::from_fn(k, 3, |o, c| ((o * 3 + c) as f64 * 0.77).sin());
            let options: Vec<usize> = (0..p.n).map(|i| i % p.k).collect();
            let problem = built(&p, &theta, &options, 0.0, GatingDual::Exact);
            let new = solve(&problem, problem.initial_eta(&[0.0]), 0.0, false).unwrap();
            let old = solve(&problem, 1.0, 0.0, false).unwrap();
            assert!(new.converged() && old.converged());
            assert!(
                (new.x[0] - old.x[0]).abs() <= 1e-6 * old.x[0],
                "{new:?} vs {old:?}"
            );
            assert!((new.value - old.value).abs() <= 1e-8 * old.value.abs().max(1.0));
            new_evaluations += new.evaluations;
            old_evaluations += old.evaluations;
        }
        assert!(
            new_evaluations < old_evaluations,
            "{new_evaluations} vs {old_evaluations}"
        );
    }

    #[test]
    fn both_duals_match_the_thesis_and_their_derivatives() {
        let p = prepared(3, 150, 4);
        let theta = rewards();
        let options: Vec<usize> = (0..p.n).map(|i| i % p.k).collect();
        for dual in [GatingDual::Exact, GatingDual::Sampled] {
            let problem = built(&p, &theta, &options, 0.6, dual);
            for (eta, beta) in [(0.7, 0.3), (2.0, 0.05)] {
                let value = problem.evaluate(eta + beta, &[beta]).unwrap().value;
                let expected = direct(&p, &theta, eta, beta, 0.6, dual);
                assert!(
                    (value - expected).abs() < 1e-10,
                    "{dual:?}: {value} vs {expected}"
                );
                crate::learner::test_support::check_derivatives(&problem, &[eta + beta, beta]);
            }
        }
    }
}
