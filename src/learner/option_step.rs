//! The LHiREPS option step (thesis §4.2, appendix A.2–A.4), EM and non-EM.
//!
//! For option j, over p(a, s | o_j) with the other options held at their old distributions:
//! `max E[R]` s.t. `KL(p(a,s|o_j) ‖ q(a,s|o_j)) ≤ ε`, `κ ≥ −Σ_o q(o) E_{p(a,s|o)}[log p̂(o|s,a)]`,
//! feature matching with φ̂_j = E_{q(s|o_j)}[φ(s)], normalisation. Derived again:
//!
//! ```text
//! p(a,s|o_j) ∝ q(a,s|o_j) exp((R − θᵀφ + A_j)/η),
//! A_j = q(o_j) (ξ log p̂(o_j|s,a) + Σ_o ζ(a,s,o) p̂(o|s,a) − ζ(a,s,o_j)),
//! g = η log((1/N) Σᵢ q(o_j|i)/q(o_j) · exp((Rᵢ − θᵀφᵢ + A_j,i)/η)) + ηε + ξκ + θᵀφ̂_j
//!     + (1/N) Σᵢ Σ_{o≠j} q(o|i) (ξ log p̂ᵢₒ + Σ_k ζᵢₖ p̂ᵢₖ − ζᵢₒ).
//! ```
//!
//! The thesis's A.2 writes `η log p̂` in the last sum where the Lagrangian gives `ξ log p̂`.
//! EM: p̂ = p̃ = q(o|s,a) fixed and ζ = 0. Non-EM: alternate the dual in (η, θ, ξ), the ζ update
//! `ζ* = −ξ p(o|s,a)/p̂(o|s,a)` with an exact line search of the dual along ζ* − ζ (t ∈ [0, 1]),
//! and `p̂ ← p(a,s,o)/p(a,s)`. Exact non-EM: the same alternation with ζ = 0 until p̂ stops
//! moving (the KKT point, where ζ = −ξ and its terms cancel; see `non_em.rs`).

use serde::Serialize;

use super::non_em::{zeta_and_hat_update, Hat, OptionContext, Zeta};
use super::solve::{check_converged, solve_dual, solve_dual_with, DualSolution, FreedStart};
use super::{LHiRepsConfig, LHiRepsVariant, PreparedBatch, ZetaStep};
use crate::math::{log_sum_exp, simd, DualProblem, NewtonOptions};
use crate::{DualFailure, Error, Result};

/// What one option's dual did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct OptionReport {
    /// η (in reward units).
    pub eta: f64,
    /// ξ (in reward units); 0 when the entropy bound was inactive.
    pub xi: f64,
    /// The κ finally used (raised when the bound could not be met).
    pub kappa: f64,
    /// KL(p(a,s|o) ‖ q(a,s|o)) realised by the weights.
    pub kl_weights: f64,
    /// Samples with q(o|s,a) > 1e-10.
    pub effective_samples: usize,
    /// Whether the option had no sample mass and kept its parameters.
    pub dead: bool,
    /// η ended at its box.
    pub eta_at_bound: bool,
    /// The entropy bound was active (ξ > 0).
    pub xi_active: bool,
    /// How often κ was raised.
    pub kappa_raises: usize,
    /// Dual solves used (1 for EM; 1 + alternations for non-EM).
    pub inner_iterations: usize,
    /// A non-EM alternation's dual could not be solved: the last solved step was kept.
    pub non_em_failed: bool,
    /// Non-EM variants: the largest |p̂(o|s,a) − p(a,s,o)/p(a,s)| at the returned step, i.e. how
    /// far p̂ is from the responsibilities of the step's own weights (0 at the KKT point, where
    /// ζ = −ξ); 0 for EM.
    pub non_em_residual: f64,
}

/// One option's result: the weights p(aᵢ, sᵢ | o_j) (summing to one; all zero when dead).
pub(crate) struct OptionStep {
    pub weights: Vec<f64>,
    pub report: OptionReport,
}

/// Builds the dual of option j for p̂ and ζ (`None` = 0). Column by column, so the passes
/// vectorise; every sum over the other options comes from `context` in O(N).
fn build(
    context: &OptionContext<'_>,
    kappa: f64,
    epsilon: f64,
    ridge: f64,
    hat: &Hat,
    zeta: Option<&Zeta>,
) -> Result<DualProblem> {
    let prepared = context.prepared;
    let (n, j) = (prepared.n, context.j);
    let ln_qj = prepared.log_prior(j);
    let qj = context.prior;
    let db = prepared.baseline_features.ncols();
    let m = db + 1;
    let base: Vec<f64> = prepared
        .log_responsibilities
        .column(j)
        .as_slice()
        .iter()
        .map(|l| l - ln_qj)
        .collect();
    let mut reward = prepared.rewards.clone();
    if let Some(z) = zeta {
        // rᵢ + q(o_j) (Σ_o ζᵢₒ p̂ᵢₒ − ζᵢⱼ)
        simd::axpy(qj, &z.reward_offset(hat, context), &mut reward);
    }
    let mut columns = Vec::with_capacity(n * m);
    for c in 0..db {
        columns.extend(
            prepared
                .baseline_features
                .column(c)
                .as_slice()
                .iter()
                .map(|f| -f),
        );
    }
    columns.extend(hat.own_log.iter().map(|l| qj * l));
    let mut linear =
        prepared.weighted_baseline_mean(prepared.responsibilities.column(j).as_slice());
    linear.push(kappa + context.others_log_hat(hat) / n as f64);
    let mut ridges = vec![ridge; m];
    ridges[m - 1] = 0.0;
    DualProblem::single_group_columns(epsilon, linear, base, reward, columns)?.with_ridge(ridges)
}

struct Solved {
    x: Vec<f64>,
    eta_at_bound: bool,
    xi_active: bool,
    kappa_raises: usize,
    /// Dual evaluations of every solve this took (each a pass over the N atoms); read by the
    /// tests that compare the starts of the ξ solve.
    #[cfg_attr(not(test), allow(dead_code))]
    evaluations: usize,
}

/// Active set on ξ, and κ raised when the entropy bound cannot be met within the KL bound.
///
/// Each round first solves with ξ = 0 and keeps that solution when the entropy bound already
/// holds (ξ = 0 is then the exact multiplier); otherwise it solves with ξ > 0, started by one
/// Newton step from the ξ = 0 solution ([`FreedStart::Newton`]). When ξ runs to its box or the
/// solver stalls, κ is raised by 10 % (at least 0.01) and the round repeats (thesis §4.2).
fn solve(
    problem: &mut DualProblem,
    start: &[f64],
    kappa: &mut f64,
    retries: usize,
    name: &str,
) -> Result<Solved> {
    solve_from(problem, start, kappa, retries, name, FreedStart::Newton)
}

/// [`solve`] with the start of the ξ solve chosen by `freed_start`.
fn solve_from(
    problem: &mut DualProblem,
    start: &[f64],
    kappa: &mut f64,
    retries: usize,
    name: &str,
    freed_start: FreedStart,
) -> Result<Solved> {
    let m = problem.multipliers();
    let mut positive = vec![false; m + 1];
    positive[0] = true;
    positive[m] = true;
    let mut free = vec![true; m + 1];
    free[m] = false;
    // Warm start from an active bound (the non-EM alternations): try ξ > 0 first. A solution
    // with ξ strictly inside its box satisfies the KKT conditions, so the ξ = 0 solve is skipped.
    let mut evaluations = 0;
    if start[m] > 0.0 {
        let warm = solve_with_xi(problem, start, &positive, name)?;
        evaluations += warm.outcome.evaluations;
        if warm.outcome.converged() && !warm.outcome.at_bound[m] {
            return Ok(Solved {
                eta_at_bound: warm.outcome.at_bound[0],
                x: warm.x,
                xi_active: true,
                kappa_raises: 0,
                evaluations,
            });
        }
    }
    let mut first = start.to_vec();
    first[m] = 0.0;
    for raises in 0..=retries {
        let held = solve_dual(problem, &first, &free, &positive, name)?;
        evaluations += held.outcome.evaluations;
        let grad_xi = held.gradient(m);
        if grad_xi >= -1e-9 * (1.0 + kappa.abs()) {
            check_converged(&held.outcome, name)?;
            return Ok(Solved {
                eta_at_bound: held.outcome.at_bound[0],
                x: held.x,
                xi_active: false,
                kappa_raises: raises,
                evaluations,
            });
        }
        let with_xi = if start[m] > 0.0 {
            let mut x = held.x.clone();
            x[m] = start[m];
            x
        } else {
            freed_start.point(&held, m)
        };
        let freed = solve_with_xi(problem, &with_xi, &positive, name)?;
        evaluations += freed.outcome.evaluations;
        if freed.outcome.converged() && !freed.outcome.at_bound[m] {
            return Ok(Solved {
                eta_at_bound: freed.outcome.at_bound[0],
                x: freed.x,
                xi_active: true,
                kappa_raises: raises,
                evaluations,
            });
        }
        // The bound cannot be met within the KL ball: raise κ and retry.
        let step = 0.1 * kappa.abs().max(1e-1);
        *kappa += step;
        problem.add_to_linear(m - 1, step)?; // ξ's constant term is the last one
        first = held.x;
    }
    Err(Error::DualFailed {
        dual: name.to_string(),
        reason: DualFailure::EntropyBoundUnreachable {
            raises: retries,
            kappa: *kappa,
        },
    })
}

/// The solve with ξ free. A ξ that reaches its box means the entropy bound cannot be met
/// within the KL bound: the caller then raises κ, so the solver stops there.
fn solve_with_xi(
    problem: &DualProblem,
    start: &[f64],
    positive: &[bool],
    name: &str,
) -> Result<DualSolution> {
    let options = NewtonOptions {
        stop_at_upper_bound: true,
        ..NewtonOptions::default()
    };
    solve_dual_with(
        problem,
        start,
        &vec![true; start.len()],
        positive,
        name,
        options,
    )
}

/// The dual's exponents mᵢ + cᵢ/η at `x` and the normalised log-weights they give.
fn exponent_and_log_weights(problem: &DualProblem, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let offsets = problem.offsets(&x[1..]);
    let exponent: Vec<f64> = problem
        .base()
        .iter()
        .zip(&offsets)
        .map(|(b, c)| b + c / x[0])
        .collect();
    let lse = log_sum_exp(&exponent);
    let log_weights = exponent.iter().map(|e| e - lse).collect();
    (exponent, log_weights)
}

/// Runs the option step for option `j`.
///
/// The first solve is the EM step (p̂ = q(o|s,a), ζ = 0). The non-EM variant then alternates
/// the ζ and p̂ updates with a new solve; an alternation whose dual cannot be solved ends the
/// loop with the last solved step (reported as a warning by the caller through
/// [`OptionReport::inner_iterations`] and `non_em_failed`).
pub(crate) fn option_step(
    prepared: &PreparedBatch,
    j: usize,
    config: &LHiRepsConfig,
    kappa: f64,
) -> Result<OptionStep> {
    let n = prepared.n;
    let effective = prepared.effective_samples(j);
    let mut report = OptionReport {
        effective_samples: effective,
        kappa,
        ..OptionReport::default()
    };
    if effective == 0 {
        report.dead = true;
        return Ok(OptionStep {
            weights: vec![0.0; n],
            report,
        });
    }
    if prepared.rewards_equal() {
        // Nothing to prefer: the option keeps its old distribution q(a,s|o_j) (η = ∞).
        let total: f64 = prepared.responsibilities.column(j).sum();
        report.eta = f64::INFINITY;
        report.inner_iterations = 0;
        return Ok(OptionStep {
            weights: prepared
                .responsibilities
                .column(j)
                .iter()
                .map(|q| q / total)
                .collect(),
            report,
        });
    }
    let name = format!("lhireps option {j}");
    let m = prepared.baseline_features.ncols() + 1;
    let mut kappa_used = kappa;
    let context = OptionContext::new(prepared, j);
    let mut hat = context.initial_hat();
    let mut zeta: Option<Zeta> = None;
    let mut problem = build(
        &context,
        kappa_used,
        config.option_epsilon,
        config.baseline_ridge,
        &hat,
        None,
    )?;
    let mut start = vec![0.0; m + 1];
    start[0] = problem.initial_eta(&start[1..]);
    let mut solved = solve(
        &mut problem,
        &start,
        &mut kappa_used,
        config.kappa_retries,
        &name,
    )?;
    let mut raises = solved.kappa_raises;
    let mut inner = 1;
    let alternation = match config.variant {
        LHiRepsVariant::Em => None,
        LHiRepsVariant::NonEm => Some((
            config.non_em_iterations,
            config.non_em_tolerance,
            config.non_em_zeta,
        )),
        LHiRepsVariant::NonEmExact => Some((
            config.exact_iterations,
            config.exact_tolerance,
            ZetaStep::Frozen,
        )),
    };
    if let Some((iterations, tolerance, zeta_step)) = alternation {
        for _ in 0..iterations {
            let x = &solved.x;
            let (exponent, log_weights) = exponent_and_log_weights(&problem, x);
            let (new_zeta, new_hat, change) = match zeta_step {
                ZetaStep::Frozen => {
                    let fresh = context.hat_from_log_weights(&log_weights);
                    let change = fresh.change_from(&hat, &context);
                    (None, fresh, change)
                }
                step => {
                    let (z, h, c) = zeta_and_hat_update(
                        &context,
                        &exponent,
                        &log_weights,
                        (x[0], x[m]),
                        &hat,
                        zeta.as_ref(),
                        step == ZetaStep::LineSearch,
                    );
                    (Some(z), h, c)
                }
            };
            let mut kappa_try = kappa_used;
            // A candidate that cannot be built (a non-finite term) fails like one that cannot
            // be solved: the last solved step is kept.
            let step = build(
                &context,
                kappa_try,
                config.option_epsilon,
                config.baseline_ridge,
                &new_hat,
                new_zeta.as_ref(),
            )
            .and_then(|mut candidate| {
                solve(
                    &mut candidate,
                    &solved.x,
                    &mut kappa_try,
                    config.kappa_retries,
                    &name,
                )
                .map(|next| (next, candidate))
            });
            match step {
                Ok((next, candidate)) => {
                    raises += next.kappa_raises;
                    solved = next;
                    problem = candidate;
                    kappa_used = kappa_try;
                    hat = new_hat;
                    zeta = new_zeta;
                    inner += 1;
                }
                Err(_) => {
                    report.non_em_failed = true;
                    break;
                }
            }
            if change < tolerance {
                break;
            }
        }
        let (_, log_weights) = exponent_and_log_weights(&problem, &solved.x);
        report.non_em_residual = context
            .hat_from_log_weights(&log_weights)
            .change_from(&hat, &context);
    }
    let x = &solved.x;
    let weights = problem.weights(x[0], &x[1..]);
    report.kl_weights = problem.realised_kl(&weights);
    report.eta = x[0] * prepared.reward_scale;
    report.xi = x[m] * prepared.reward_scale;
    report.kappa = kappa_used;
    report.eta_at_bound = solved.eta_at_bound;
    report.xi_active = solved.xi_active;
    report.kappa_raises = raises;
    report.inner_iterations = inner;
    Ok(OptionStep { weights, report })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learner::test_support::{check_derivatives, prepared};

    /// The EM option dual written out from appendix A.2 (p̂ = p̃ = q(o|s,a), ζ = 0).
    fn direct(p: &PreparedBatch, j: usize, kappa: f64, eta: f64, theta: &[f64], xi: f64) -> f64 {
        let q = &p.responsibilities;
        let qj: f64 = q.column(j).mean();
        let n = p.n as f64;
        let phi_hat = p.weighted_baseline_mean(&q.column(j).iter().copied().collect::<Vec<_>>());
        let baseline = |i: usize| -> f64 {
            p.baseline_features
                .row(i)
                .iter()
                .zip(theta)
                .map(|(f, t)| f * t)
                .sum()
        };
        let inner: f64 = (0..p.n)
            .map(|i| {
                q[(i, j)] / qj
                    * ((p.rewards[i] - baseline(i) + qj * xi * q[(i, j)].ln()) / eta).exp()
            })
            .sum::<f64>()
            / n;
        let others: f64 = (0..p.n)
            .map(|i| {
                (0..p.k)
                    .filter(|&o| o != j)
                    .map(|o| q[(i, o)] * q[(i, o)].ln())
                    .sum::<f64>()
            })
            .sum::<f64>()
            / n;
        let linear: f64 = theta.iter().zip(&phi_hat).map(|(t, f)| t * f).sum();
        eta * inner.ln() + 0.5 * eta + xi * kappa + linear + xi * others
    }

    #[test]
    fn em_dual_matches_appendix_a2_and_finite_differences() {
        let p = prepared(3, 200, 2);
        for j in 0..3 {
            let context = OptionContext::new(&p, j);
            let problem = build(&context, 0.8, 0.5, 0.0, &context.initial_hat(), None).unwrap();
            let x = [0.6, 0.3, -0.2, 0.4];
            let value = problem.evaluate(x[0], &x[1..]).unwrap().value;
            let expected = direct(&p, j, 0.8, x[0], &x[1..3], x[3]);
            assert!(
                (value - expected).abs() < 1e-10,
                "option {j}: {value} vs {expected}"
            );
            check_derivatives(&problem, &x);
        }
    }

    /// The Newton start of the ξ solve reaches the optimum the old start (ξ = η/10) reached,
    /// in fewer dual evaluations. Fixed batches of the unit tests' policy, κ = the batch's
    /// observed entropy (the default); tolerances: 1e-8 relative on the dual value, 1e-6 on
    /// the multipliers (relative, at least absolute), 1e-6 of the largest weight on the weights.
    #[test]
    fn the_newton_start_of_the_xi_solve_reaches_the_old_optimum() {
        let (mut active, mut new_evaluations, mut old_evaluations) = (0, 0, 0);
        for (k, n, seed) in [
            (3, 200, 2),
            (3, 400, 7),
            (5, 300, 11),
            (8, 500, 3),
            (2, 150, 5),
        ] {
            let p = prepared(k, n, seed);
            for j in 0..k {
                let context = OptionContext::new(&p, j);
                let solve_with = |freed_start| {
                    let mut problem = build(
                        &context,
                        p.observed_entropy,
                        0.5,
                        1e-9,
                        &context.initial_hat(),
                        None,
                    )
                    .unwrap();
                    let mut start = vec![0.0; problem.multipliers() + 1];
                    start[0] = problem.initial_eta(&start[1..]);
                    let mut kappa = p.observed_entropy;
                    let solved =
                        solve_from(&mut problem, &start, &mut kappa, 20, "test", freed_start)
                            .unwrap();
                    (solved, problem)
                };
                let (new, problem) = solve_with(FreedStart::Newton);
                let (old, _) = solve_with(FreedStart::Tenth);
                assert_eq!(
                    new.xi_active, old.xi_active,
                    "option {j} of {k}, seed {seed}"
                );
                assert_eq!(new.kappa_raises, old.kappa_raises);
                if !new.xi_active {
                    continue;
                }
                active += 1;
                new_evaluations += new.evaluations;
                old_evaluations += old.evaluations;
                let value = |x: &[f64]| problem.evaluate(x[0], &x[1..]).unwrap().value;
                let (a, b) = (value(&new.x), value(&old.x));
                assert!((a - b).abs() <= 1e-8 * a.abs().max(1.0), "dual {a} vs {b}");
                for (x, y) in new.x.iter().zip(&old.x) {
                    assert!(
                        (x - y).abs() <= 1e-6 * x.abs().max(1.0),
                        "{:?} vs {:?}",
                        new.x,
                        old.x
                    );
                }
                let (wa, wb) = (
                    problem.weights(new.x[0], &new.x[1..]),
                    problem.weights(old.x[0], &old.x[1..]),
                );
                let top = wa.iter().copied().fold(0.0, f64::max);
                for (x, y) in wa.iter().zip(&wb) {
                    assert!((x - y).abs() <= 1e-6 * top, "weights {x} vs {y}");
                }
            }
        }
        // The comparison means something only where ξ was freed.
        assert!(active >= 5, "ξ active in {active} option steps only");
        assert!(
            new_evaluations < old_evaluations,
            "{new_evaluations} evaluations with the Newton start, {old_evaluations} without"
        );
    }

    #[test]
    fn non_em_dual_derivatives_with_zeta() {
        let p = prepared(3, 120, 3);
        let context = OptionContext::new(&p, 1);
        let hat = context.hat_from_log_weights(&vec![-(p.n as f64).ln(); p.n]);
        let zeta = Zeta {
            own: (0..p.n).map(|i| ((i % 7) as f64 - 3.0) * 0.1).collect(),
            others: (0..p.n).map(|i| ((i % 5) as f64 - 2.0) * 0.2).collect(),
        };
        let problem = build(&context, 0.8, 0.5, 0.0, &hat, Some(&zeta)).unwrap();
        check_derivatives(&problem, &[0.9, 0.1, 0.2, 0.3]);
    }
}
