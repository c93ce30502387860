//! Solving a [`DualProblem`] with some multipliers held fixed (the active-set step for ξ and β).

use nalgebra::{DMatrix, DVector};

use crate::math::{minimize, DualProblem, NewtonOptions, NewtonOutcome};
use crate::{DualFailure, Error, Result};

/// A solve that stalled with every gradient entry below this is used: ∂g/∂η = ε − KL, so the
/// realised KL is then within 1e-4 of its bound and the feature constraints within 1e-4.
pub(crate) const ACCEPTABLE_GRADIENT: f64 = 1e-4;

/// Minimises `problem` over the variables marked `free` (η is index 0; the rest follow the
/// problem's multipliers), starting from `start` (fixed entries keep their value). `positive`
/// marks variables optimised in log-coordinates. Returns the minimiser, the solver's outcome
/// and the full gradient there (fixed directions included: the active-set checks read ∂g/∂ξ),
/// taken from the solver's last evaluation when that was at the minimiser.
pub(crate) fn solve_dual(
    problem: &DualProblem,
    start: &[f64],
    free: &[bool],
    positive: &[bool],
    name: &str,
) -> Result<(Vec<f64>, NewtonOutcome, Vec<f64>)> {
    solve_dual_with(
        problem,
        start,
        free,
        positive,
        name,
        NewtonOptions::default(),
    )
}

/// [`solve_dual`] with explicit solver options.
pub(crate) fn solve_dual_with(
    problem: &DualProblem,
    start: &[f64],
    free: &[bool],
    positive: &[bool],
    name: &str,
    options: NewtonOptions,
) -> Result<(Vec<f64>, NewtonOutcome, Vec<f64>)> {
    let idx: Vec<usize> = (0..start.len()).filter(|&i| free[i]).collect();
    let mut full = start.to_vec();
    let x0: Vec<f64> = idx.iter().map(|&i| start[i]).collect();
    let pos: Vec<bool> = idx.iter().map(|&i| positive[i]).collect();
    let mut last: Option<(Vec<f64>, Vec<f64>)> = None;
    let outcome = minimize(
        |x| {
            let mut point = start.to_vec();
            for (k, &i) in idx.iter().enumerate() {
                point[i] = x[k];
            }
            let e = problem.evaluate(point[0], &point[1..])?;
            let g = DVector::from_iterator(idx.len(), idx.iter().map(|&i| e.gradient[i]));
            let h = DMatrix::from_fn(idx.len(), idx.len(), |a, b| e.hessian[(idx[a], idx[b])]);
            last = Some((point, e.gradient.iter().copied().collect()));
            Some((e.value, g, h))
        },
        &x0,
        &pos,
        options,
    )
    .map_err(|_| Error::DualFailed {
        dual: name.to_string(),
        reason: DualFailure::NotFiniteAtStart,
    })?;
    for (k, &i) in idx.iter().enumerate() {
        full[i] = outcome.x[k];
    }
    let gradient = match last {
        Some((point, gradient)) if point == full => gradient,
        _ => problem.evaluate(full[0], &full[1..]).map_or_else(
            || vec![f64::NAN; full.len()],
            |e| e.gradient.iter().copied().collect(),
        ),
    };
    Ok((full, outcome, gradient))
}

/// Errors unless `outcome` converged or stalled with every gradient entry below
/// [`ACCEPTABLE_GRADIENT`]; the error carries the solver's stop reason.
pub(crate) fn check_converged(outcome: &NewtonOutcome, name: &str) -> Result<()> {
    if !outcome.converged() && outcome.gradient_norm > ACCEPTABLE_GRADIENT {
        return Err(Error::DualFailed {
            dual: name.to_string(),
            reason: DualFailure::unconverged(outcome),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A solve capped before it converges is a `DualFailed` that says the cap stopped it.
    #[test]
    fn an_unconverged_solve_reports_why_it_stopped() {
        // One atom per reward, no multiplier besides η: g(η) = ηε + η log mean exp(r/η).
        let problem =
            DualProblem::single_group(0.1, vec![], vec![0.0; 3], vec![0.0, 1.0, 5.0], vec![])
                .unwrap();
        let options = NewtonOptions {
            max_iterations: 1,
            ..NewtonOptions::default()
        };
        let (_, outcome, _) =
            solve_dual_with(&problem, &[1e3], &[true], &[true], "reps", options).unwrap();
        let err = check_converged(&outcome, "reps").unwrap_err();
        match &err {
            Error::DualFailed {
                dual,
                reason:
                    DualFailure::Unconverged {
                        stop, iterations, ..
                    },
            } => {
                assert_eq!(dual, "reps");
                assert_eq!(
                    (*stop, *iterations),
                    (crate::math::StopReason::IterationCap, 1)
                );
            }
            other => panic!("{other:?}"),
        }
        assert!(err.to_string().contains("iteration cap"), "{err}");
    }

    #[test]
    fn a_dual_not_finite_at_the_start_is_a_typed_failure() {
        // At η = e⁻⁴⁰ (the bottom of the box) a reward of 1e300 overflows exp(r/η).
        let problem =
            DualProblem::single_group(0.1, vec![], vec![0.0; 2], vec![0.0, 1e300], vec![]).unwrap();
        let err = solve_dual(&problem, &[0.0], &[true], &[true], "reps").unwrap_err();
        assert!(
            matches!(
                err,
                Error::DualFailed {
                    reason: DualFailure::NotFiniteAtStart,
                    ..
                }
            ),
            "{err:?}"
        );
    }
}
