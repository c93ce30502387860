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
//! and `p̂ ← p(a,s,o)/p(a,s)`.

use serde::Serialize;

use super::solve::solve_dual;
use super::{LHiRepsConfig, LHiRepsVariant, PreparedBatch};
use crate::math::{log_sum_exp, DualProblem};
use crate::policy::LOG_PROBABILITY_FLOOR;
use crate::{Error, Result};

/// p/p̂ in ζ* is capped at exp(50): a floored p̂ ≈ 0 must not turn ζ into infinity.
const MAX_LOG_RATIO: f64 = 50.0;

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
    /// Non-EM alternations used (1 for EM).
    pub inner_iterations: usize,
}

/// One option's result: the weights p(aᵢ, sᵢ | o_j) (summing to one; all zero when dead).
pub(crate) struct OptionStep {
    pub weights: Vec<f64>,
    pub report: OptionReport,
}

/// Builds the dual of option j for log p̂ (N × K, row-major) and ζ (same layout; `None` = 0).
fn build(
    prepared: &PreparedBatch,
    j: usize,
    kappa: f64,
    epsilon: f64,
    ridge: f64,
    log_hat: &[f64],
    zeta: Option<&[f64]>,
) -> DualProblem {
    let (n, k) = (prepared.n, prepared.k);
    let ln_qj = prepared.log_prior(j);
    let qj = ln_qj.exp();
    let db = prepared.baseline_features.ncols();
    let m = db + 1;
    let mut base = Vec::with_capacity(n);
    let mut reward = Vec::with_capacity(n);
    let mut design = Vec::with_capacity(n * m);
    let mut others_log = 0.0;
    let resp_j: Vec<f64> = prepared
        .responsibilities
        .column(j)
        .iter()
        .copied()
        .collect();
    for i in 0..n {
        base.push(prepared.log_responsibilities[(i, j)] - ln_qj);
        let row = &log_hat[i * k..(i + 1) * k];
        let zeta_offset = zeta.map_or(0.0, |z| {
            let z = &z[i * k..(i + 1) * k];
            z.iter().zip(row).map(|(z, l)| z * l.exp()).sum::<f64>()
        });
        let r = match zeta {
            Some(z) => prepared.rewards[i] + qj * (zeta_offset - z[i * k + j]),
            None => prepared.rewards[i],
        };
        reward.push(r);
        design.extend(prepared.baseline_features.row(i).iter().map(|f| -f));
        design.push(qj * row[j]);
        for o in (0..k).filter(|&o| o != j) {
            let q = prepared.responsibilities[(i, o)];
            others_log += q * row[o];
        }
    }
    let mut linear = prepared.weighted_baseline_mean(&resp_j);
    linear.push(kappa + others_log / n as f64);
    let mut problem = DualProblem::single_group(epsilon, linear, base, reward, design);
    problem.ridge = vec![ridge; m];
    problem.ridge[m - 1] = 0.0;
    problem
}

struct Solved {
    x: Vec<f64>,
    eta_at_bound: bool,
    xi_active: bool,
    kappa_raises: usize,
}

/// Active set on ξ, and κ raised when the entropy bound cannot be met within the KL bound.
///
/// Each round first solves with ξ = 0 and keeps that solution when the entropy bound already
/// holds (ξ = 0 is then the exact multiplier); otherwise it solves with ξ > 0. When ξ runs to
/// its box or the solver stalls, κ is raised by 10 % (at least 0.01) and the round repeats
/// (thesis §4.2).
fn solve(
    problem: &mut DualProblem,
    start: &[f64],
    kappa: &mut f64,
    retries: usize,
    name: &str,
) -> Result<Solved> {
    let m = problem.multipliers();
    let mut positive = vec![false; m + 1];
    positive[0] = true;
    positive[m] = true;
    let mut free = vec![true; m + 1];
    free[m] = false;
    let mut first = start.to_vec();
    first[m] = 0.0;
    for raises in 0..=retries {
        let (x, outcome) = solve_dual(problem, &first, &free, &positive, name)?;
        let grad_xi = problem
            .evaluate(x[0], &x[1..])
            .map_or(f64::NAN, |e| e.gradient[m]);
        if grad_xi >= -1e-9 * (1.0 + kappa.abs()) {
            check_converged(&outcome, name)?;
            return Ok(Solved {
                eta_at_bound: outcome.at_bound[0],
                x,
                xi_active: false,
                kappa_raises: raises,
            });
        }
        let mut with_xi = x.clone();
        with_xi[m] = if start[m] > 0.0 { start[m] } else { 0.1 * x[0] };
        let (x2, outcome) = solve_dual(problem, &with_xi, &vec![true; m + 1], &positive, name)?;
        if outcome.converged && !outcome.at_bound[m] {
            return Ok(Solved {
                eta_at_bound: outcome.at_bound[0],
                x: x2,
                xi_active: true,
                kappa_raises: raises,
            });
        }
        // The bound cannot be met within the KL ball: raise κ and retry.
        let step = 0.1 * kappa.abs().max(1e-1);
        *kappa += step;
        problem.linear[m - 1] += step; // ξ's constant term is the last one
        first = x;
    }
    Err(Error::DualFailed {
        dual: name.to_string(),
        reason: format!(
            "the entropy bound could not be met after raising κ {retries} times (κ = {kappa:.4})"
        ),
    })
}

fn check_converged(outcome: &crate::math::NewtonOutcome, name: &str) -> Result<()> {
    if !outcome.converged && outcome.gradient_norm > 1e-6 {
        return Err(Error::DualFailed {
            dual: name.to_string(),
            reason: format!(
                "gradient {:.3e} after {} iterations",
                outcome.gradient_norm, outcome.iterations
            ),
        });
    }
    Ok(())
}

/// log p(o|sᵢ,aᵢ) after the step: option j's new p(a,s|o_j)·q(o_j) against the others' old
/// mass, from the log-weights so that an underflowing weight keeps a finite responsibility.
fn new_log_responsibilities(
    prepared: &PreparedBatch,
    j: usize,
    log_weights: &[f64],
    out: &mut [f64],
) {
    let (n, k) = (prepared.n, prepared.k);
    let shift = prepared.log_prior(j) + (n as f64).ln();
    let mut row = vec![0.0; k];
    for i in 0..n {
        for o in 0..k {
            row[o] = if o == j {
                log_weights[i] + shift
            } else {
                prepared.log_responsibilities[(i, o)]
            };
        }
        let lse = log_sum_exp(&row);
        for o in 0..k {
            out[i * k + o] = (row[o] - lse).max(LOG_PROBABILITY_FLOOR);
        }
    }
}

/// The exact minimiser over t ∈ [0, 1] of the (convex) dual along ζ + t·d at fixed (η, θ, ξ).
fn line_search(exponent: &[f64], slope: &[f64], eta: f64, constant_slope: f64) -> f64 {
    let derivative = |t: f64| -> f64 {
        let y: Vec<f64> = exponent
            .iter()
            .zip(slope)
            .map(|(e, s)| e + t * s / eta)
            .collect();
        let lse = log_sum_exp(&y);
        y.iter()
            .zip(slope)
            .map(|(y, s)| (y - lse).exp() * s)
            .sum::<f64>()
            + constant_slope
    };
    if derivative(0.0) >= 0.0 {
        return 0.0;
    }
    if derivative(1.0) <= 0.0 {
        return 1.0;
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if derivative(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Runs the option step for option `j`.
pub(crate) fn option_step(
    prepared: &PreparedBatch,
    j: usize,
    config: &LHiRepsConfig,
    kappa: f64,
) -> Result<OptionStep> {
    let (n, k) = (prepared.n, prepared.k);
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
    let name = format!("lhireps option {j}");
    let epsilon = config.option_epsilon;
    let mut kappa = kappa;
    let mut log_hat: Vec<f64> = prepared
        .log_responsibilities
        .transpose()
        .iter()
        .copied()
        .collect();
    let m = prepared.baseline_features.ncols() + 1;
    let mut start = vec![0.0; m + 1];
    start[0] = 1.0;
    let mut zeta: Option<Vec<f64>> = None;
    let iterations = match config.variant {
        LHiRepsVariant::Em => 0,
        LHiRepsVariant::NonEm => config.non_em_iterations,
    };
    let mut raises = 0;
    let mut inner = 1;
    for _ in 0..iterations {
        let mut problem = build(
            prepared,
            j,
            kappa,
            epsilon,
            config.baseline_ridge,
            &log_hat,
            zeta.as_deref(),
        );
        let solved = solve(
            &mut problem,
            &start,
            &mut kappa,
            config.kappa_retries,
            &name,
        )?;
        raises += solved.kappa_raises;
        let x = solved.x;
        let (eta, xi) = (x[0], x[m]);
        let log_weights = problem.log_weights(eta, &x[1..]);
        let mut fresh = vec![0.0; n * k];
        new_log_responsibilities(prepared, j, &log_weights, &mut fresh);
        // ζ* = −ξ p/p̂ and the search direction d = ζ* − ζ.
        let old_zeta = zeta.clone().unwrap_or_else(|| vec![0.0; n * k]);
        let direction: Vec<f64> = (0..n * k)
            .map(|idx| -xi * (fresh[idx] - log_hat[idx]).min(MAX_LOG_RATIO).exp() - old_zeta[idx])
            .collect();
        let qj = prepared.log_prior(j).exp();
        let mut exponent = Vec::with_capacity(n);
        let mut slope = Vec::with_capacity(n);
        let mut constant_slope = 0.0;
        for i in 0..n {
            let row = &log_hat[i * k..(i + 1) * k];
            let d = &direction[i * k..(i + 1) * k];
            let weighted: f64 = d.iter().zip(row).map(|(d, l)| d * l.exp()).sum();
            let c = problem.reward[i]
                + problem.design[i * m..(i + 1) * m]
                    .iter()
                    .zip(&x[1..])
                    .map(|(a, b)| a * b)
                    .sum::<f64>();
            exponent.push(problem.base[i] + c / eta);
            slope.push(qj * (weighted - d[j]));
            for o in (0..k).filter(|&o| o != j) {
                constant_slope += prepared.responsibilities[(i, o)] * (weighted - d[o]);
            }
        }
        let t = line_search(&exponent, &slope, eta, constant_slope / n as f64);
        let new_zeta: Vec<f64> = old_zeta
            .iter()
            .zip(&direction)
            .map(|(z, d)| z + t * d)
            .collect();
        // p̂ ← p(a,s,o)/p(a,s) at the updated ζ.
        let rebuilt = build(
            prepared,
            j,
            kappa,
            epsilon,
            config.baseline_ridge,
            &log_hat,
            Some(&new_zeta),
        );
        let log_weights = rebuilt.log_weights(eta, &x[1..]);
        new_log_responsibilities(prepared, j, &log_weights, &mut fresh);
        let change = fresh
            .iter()
            .zip(&log_hat)
            .map(|(a, b)| (a.exp() - b.exp()).abs())
            .fold(0.0, f64::max);
        log_hat = fresh;
        zeta = Some(new_zeta);
        start = x;
        inner += 1;
        if change < 1e-6 {
            break;
        }
    }
    let mut problem = build(
        prepared,
        j,
        kappa,
        epsilon,
        config.baseline_ridge,
        &log_hat,
        zeta.as_deref(),
    );
    let solved = solve(
        &mut problem,
        &start,
        &mut kappa,
        config.kappa_retries,
        &name,
    )?;
    raises += solved.kappa_raises;
    let x = &solved.x;
    let weights = problem.weights(x[0], &x[1..]);
    report.kl_weights = problem.realised_kl(&weights);
    report.eta = x[0] * prepared.reward_scale;
    report.xi = x[m] * prepared.reward_scale;
    report.kappa = kappa;
    report.eta_at_bound = solved.eta_at_bound;
    report.xi_active = solved.xi_active;
    report.kappa_raises = raises;
    report.inner_iterations = inner;
    Ok(OptionStep { weights, report })
}
