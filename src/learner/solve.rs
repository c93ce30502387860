//! Solving a [`DualProblem`] with some multipliers held fixed (the active-set step for ξ and β).

use nalgebra::{DMatrix, DVector};

use crate::math::{minimize, DualProblem, NewtonOptions, NewtonOutcome};
use crate::{Error, Result};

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
    .ok_or_else(|| Error::DualFailed {
        dual: name.to_string(),
        reason: "the dual is not finite at the starting point".into(),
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
