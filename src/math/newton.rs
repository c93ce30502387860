//! A damped Newton method for the small, smooth, convex duals of this crate.
//!
//! Positive multipliers (η, ξ, β) are optimised as `u = log x`, so they stay positive without a
//! bounded solver (argmin has no bounded L-BFGS; see FACTS.md). A log-coordinate that reaches
//! its box is reported in [`NewtonOutcome::at_bound`], not hidden.

use nalgebra::{DMatrix, DVector};

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewtonOptions {
    /// Iteration cap.
    pub max_iterations: usize,
    /// Converged when the largest gradient entry (natural coordinates, free directions) is below this.
    pub gradient_tolerance: f64,
    /// Box for log-coordinates: a positive variable stays in `[exp(lo), exp(hi)]`.
    pub log_bounds: (f64, f64),
}

impl Default for NewtonOptions {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            gradient_tolerance: 1e-10,
            log_bounds: (-40.0, 40.0),
        }
    }
}

/// The result of [`minimize`].
#[derive(Debug, Clone, PartialEq)]
pub struct NewtonOutcome {
    /// The minimiser in natural coordinates.
    pub x: Vec<f64>,
    /// The objective there.
    pub value: f64,
    /// Largest gradient entry (log-coordinates scaled by their variable) at the end.
    pub gradient_norm: f64,
    /// Newton iterations used.
    pub iterations: usize,
    /// Whether the tolerance was met.
    pub converged: bool,
    /// Per variable: whether a positive variable ended at its log-box.
    pub at_bound: Vec<bool>,
}

/// Minimises a smooth convex function given value, gradient and Hessian in natural coordinates.
///
/// `positive[i]` marks variables optimised in log-coordinates. `objective` returns `None` where
/// the function is not finite; the line search then backs off. `x0` must be a point where the
/// objective is finite (positive entries > 0).
pub fn minimize<F>(
    mut objective: F,
    x0: &[f64],
    positive: &[bool],
    options: NewtonOptions,
) -> Option<NewtonOutcome>
where
    F: FnMut(&[f64]) -> Option<(f64, DVector<f64>, DMatrix<f64>)>,
{
    let n = x0.len();
    let (lo, hi) = options.log_bounds;
    let to_natural = |u: &[f64]| -> Vec<f64> {
        u.iter()
            .zip(positive)
            .map(|(u, p)| if *p { u.exp() } else { *u })
            .collect()
    };
    // Value, gradient and Hessian in the solver's coordinates u.
    let mut eval_u = |u: &[f64]| -> Option<(f64, DVector<f64>, DMatrix<f64>)> {
        let x = to_natural(u);
        let (f, g, h) = objective(&x)?;
        if !f.is_finite() || g.iter().any(|v| !v.is_finite()) || h.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let scale = DVector::from_iterator(n, (0..n).map(|i| if positive[i] { x[i] } else { 1.0 }));
        let gu = g.component_mul(&scale);
        let mut hu = h;
        for i in 0..n {
            for j in 0..n {
                hu[(i, j)] *= scale[i] * scale[j];
            }
            if positive[i] {
                hu[(i, i)] += gu[i];
            }
        }
        Some((f, gu, hu))
    };
    let mut u: Vec<f64> = x0
        .iter()
        .zip(positive)
        .map(|(x, p)| if *p { x.ln().clamp(lo, hi) } else { *x })
        .collect();
    let (mut f, mut g, mut h) = eval_u(&u)?;
    let mut damping = 0.0_f64;
    let mut iterations = 0;
    let mut converged = false;
    let at_box = |u: &[f64], i: usize| positive[i] && (u[i] <= lo + 1e-12 || u[i] >= hi - 1e-12);
    // Gradient entries that still matter: a variable pinned at its box with the gradient pushing
    // outwards is done.
    let free_norm = |u: &[f64], g: &DVector<f64>| -> f64 {
        (0..n)
            .filter(|&i| {
                !(at_box(u, i)
                    && ((u[i] <= lo + 1e-12 && g[i] > 0.0) || (u[i] >= hi - 1e-12 && g[i] < 0.0)))
            })
            .map(|i| {
                // A positive variable below 1 is judged by its natural gradient, so that one
                // heading for zero is not declared converged just because u-steps got small.
                if positive[i] {
                    g[i].abs() / u[i].exp().min(1.0)
                } else {
                    g[i].abs()
                }
            })
            .fold(0.0, f64::max)
    };
    while iterations < options.max_iterations {
        if free_norm(&u, &g) <= options.gradient_tolerance {
            converged = true;
            break;
        }
        iterations += 1;
        // Levenberg–Marquardt damped Newton direction.
        let diag_scale = (0..n).map(|i| h[(i, i)].abs()).fold(1e-300, f64::max);
        let mut direction = None;
        for _ in 0..30 {
            let mut hd = h.clone();
            for i in 0..n {
                hd[(i, i)] += damping;
            }
            if let Some(chol) = hd.cholesky() {
                let d = chol.solve(&(-&g));
                if d.iter().all(|v| v.is_finite()) {
                    direction = Some(d);
                    break;
                }
            }
            damping = (damping * 10.0).max(1e-12 * diag_scale.max(1.0));
        }
        let Some(d) = direction else { break };
        let slope = g.dot(&d);
        if slope >= 0.0 {
            break;
        }
        // Newton decrement small enough: converged to machine precision.
        if -slope < 1e-24 * (1.0 + f.abs()) {
            converged = true;
            break;
        }
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..60 {
            let trial: Vec<f64> = (0..n)
                .map(|i| {
                    let v = u[i] + t * d[i];
                    if positive[i] {
                        v.clamp(lo, hi)
                    } else {
                        v
                    }
                })
                .collect();
            if let Some((ft, gt, ht)) = eval_u(&trial) {
                // Near the optimum of a dual with a large constant part, f stops resolving the
                // progress: then a step that shrinks the gradient is accepted as well.
                let within_noise = (ft - f).abs() <= 1e-13 * (1.0 + f.abs());
                let armijo = ft <= f + 1e-4 * t * slope;
                if armijo
                    || (ft < f && t < 1e-3)
                    || (within_noise && free_norm(&trial, &gt) < free_norm(&u, &g))
                {
                    accepted = Some((trial, ft, gt, ht));
                    break;
                }
            }
            t *= 0.5;
        }
        match accepted {
            Some((trial, ft, gt, ht)) => {
                let stalled = (f - ft).abs() <= 1e-16 * (1.0 + f.abs());
                u = trial;
                f = ft;
                g = gt;
                h = ht;
                damping = if t == 1.0 { damping * 0.1 } else { damping };
                if stalled && free_norm(&u, &g) <= options.gradient_tolerance.sqrt() {
                    converged = true;
                    break;
                }
            }
            None => {
                if damping > 1e12 * diag_scale.max(1.0) {
                    break;
                }
                damping = (damping * 100.0).max(1e-8 * diag_scale.max(1.0));
            }
        }
    }
    let gradient_norm = free_norm(&u, &g);
    let at_bound = (0..n).map(|i| at_box(&u, i)).collect();
    Some(NewtonOutcome {
        x: to_natural(&u),
        value: f,
        gradient_norm,
        iterations,
        converged,
        at_bound,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_a_quadratic_with_a_positive_variable() {
        // f = (x − 2)² + (y + 1)² with x > 0.
        let out = minimize(
            |x| {
                let f = (x[0] - 2.0).powi(2) + (x[1] + 1.0).powi(2);
                let g = DVector::from_vec(vec![2.0 * (x[0] - 2.0), 2.0 * (x[1] + 1.0)]);
                let h = DMatrix::from_diagonal(&DVector::from_vec(vec![2.0, 2.0]));
                Some((f, g, h))
            },
            &[0.1, 5.0],
            &[true, false],
            NewtonOptions::default(),
        )
        .unwrap();
        assert!(out.converged);
        assert!((out.x[0] - 2.0).abs() < 1e-9 && (out.x[1] + 1.0).abs() < 1e-9);
        assert!(!out.at_bound[0]);
    }

    #[test]
    fn reports_a_positive_variable_pinned_at_its_bound() {
        // f = x for x > 0: the minimum is at the lower box.
        let out = minimize(
            |x| Some((x[0], DVector::from_vec(vec![1.0]), DMatrix::zeros(1, 1))),
            &[1.0],
            &[true],
            NewtonOptions::default(),
        )
        .unwrap();
        assert!(out.at_bound[0]);
        assert!(out.x[0] < 1e-15);
    }
}
