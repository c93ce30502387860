//! A damped Newton method for the small, smooth, convex duals of this crate.
//!
//! Positive multipliers (η, ξ, β) are optimised as `u = log x`, so they stay positive without a
//! bounded solver (argmin has no bounded L-BFGS). A log-coordinate that reaches
//! its box is reported in [`NewtonOutcome::at_bound`], not hidden.

use nalgebra::{DMatrix, DVector};

/// How many e-folds a positive variable falls between two tries of the bottom of its box.
const JUMP_EVERY: f64 = 7.0;

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewtonOptions {
    /// Iteration cap.
    pub max_iterations: usize,
    /// Converged when the largest gradient entry (natural coordinates, free directions) is below this.
    pub gradient_tolerance: f64,
    /// Box for log-coordinates: a positive variable stays in `[exp(lo), exp(hi)]`.
    pub log_bounds: (f64, f64),
    /// Stop, unconverged, as soon as a positive variable reaches the top of its box: for a
    /// caller that rejects such a solution anyway (a multiplier running to infinity means its
    /// constraint cannot be met), the iterations that would settle the others are wasted.
    pub stop_at_upper_bound: bool,
}

impl Default for NewtonOptions {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            gradient_tolerance: 1e-10,
            log_bounds: (-40.0, 40.0),
            stop_at_upper_bound: false,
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
    // Per positive variable: the log-coordinate below which the next jump to the box is tried.
    let mut jump_below = vec![-JUMP_EVERY; n];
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
        // Newton decrement small enough: the predicted decrease is four orders of magnitude
        // below f's rounding, so no step can be verified any more (a variable settling near
        // zero, where x·∂f/∂x is below that rounding, would otherwise stall to the cap).
        if -slope < 1e-20 * (1.0 + f.abs()) {
            converged = true;
            break;
        }
        let mut t = 1.0;
        let mut accepted = None;
        // A positive variable walking to zero where f is nearly linear in it: its log-coordinate
        // Newton step is about −1, one e-fold per iteration, and once x·∂f/∂x is below f's
        // rounding the line search can no longer resolve the steps. Try the bottom of the box:
        // it is taken only if f is no larger there and the gradient still points out of the
        // box, i.e. the minimiser is at x = 0 (f is convex in the natural coordinates).
        for i in 0..n {
            if !(positive[i] && u[i] < jump_below[i] && u[i] > lo && d[i] < -0.5 && g[i] > 0.0) {
                continue;
            }
            jump_below[i] = u[i] - JUMP_EVERY;
            let mut trial = u.clone();
            trial[i] = lo;
            if let Some((ft, gt, ht)) = eval_u(&trial) {
                if ft <= f && gt[i] > 0.0 {
                    accepted = Some((trial, ft, gt, ht));
                    break;
                }
            }
        }
        // Backtrack until the step is below what u can resolve.
        let longest = d.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let scale = u.iter().fold(1.0_f64, |a, v| a.max(v.abs()));
        for _ in 0..60 {
            if accepted.is_some() || t * longest < 1e-15 * scale {
                break;
            }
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
                if options.stop_at_upper_bound && (0..n).any(|i| positive[i] && u[i] >= hi - 1e-12)
                {
                    break;
                }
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

    /// f = c + s·x with s > 0 and x > 0: the minimiser is x = 0. Newton in log x steps one
    /// e-fold per iteration; the jump to the bottom of the box ends the walk.
    #[test]
    fn a_minimiser_at_zero_is_reached_without_walking_there() {
        let out = minimize(
            |x| {
                Some((
                    0.7 + 1e-3 * x[0],
                    DVector::from_vec(vec![1e-3]),
                    DMatrix::zeros(1, 1),
                ))
            },
            &[1.0],
            &[true],
            NewtonOptions::default(),
        )
        .unwrap();
        assert!(out.converged && out.at_bound[0]);
        assert!(out.iterations <= 10, "{} iterations", out.iterations);
    }

    /// f = 0.7 + s (x − x* ln x), convex with its minimiser at x* = 1e-13: near it f varies by
    /// about s·x* ≈ 1e-16, below its own rounding, so the line search cannot verify the last
    /// steps. The bottom of the box is no answer (the gradient there points inwards): the solve
    /// must still end within 1 % of x* (the decrement stops it once f cannot see the rest), off
    /// the box, well before the iteration cap.
    #[test]
    fn a_minimiser_below_the_resolution_of_f_is_found() {
        let (target, s) = (1e-13, 1e-3);
        let out = minimize(
            |x| {
                Some((
                    0.7 + s * (x[0] - target * x[0].ln()),
                    DVector::from_vec(vec![s * (1.0 - target / x[0])]),
                    DMatrix::from_element(1, 1, s * target / (x[0] * x[0])),
                ))
            },
            &[1.0],
            &[true],
            NewtonOptions::default(),
        )
        .unwrap();
        assert!(out.converged, "{out:?}");
        assert!(out.iterations <= 60, "{} iterations", out.iterations);
        assert!((out.x[0] / target - 1.0).abs() < 1e-2, "{:?}", out.x);
        assert!(!out.at_bound[0]);
    }

    /// f = −x₀ for x₀ > 0 is unbounded below: with `stop_at_upper_bound` the solve ends as soon
    /// as x₀ reaches its box, unconverged and marked at the bound.
    #[test]
    fn stops_at_the_upper_bound_when_asked() {
        // x₁ alone would settle at 2.
        let objective = |x: &[f64]| {
            Some((
                -x[0] + (x[1] - 2.0).powi(2),
                DVector::from_vec(vec![-1.0, 2.0 * (x[1] - 2.0)]),
                DMatrix::from_diagonal(&DVector::from_vec(vec![0.0, 2.0])),
            ))
        };
        let options = NewtonOptions {
            stop_at_upper_bound: true,
            ..NewtonOptions::default()
        };
        let out = minimize(objective, &[1.0, 1.0], &[true, false], options).unwrap();
        assert!(!out.converged && out.at_bound[0]);
        assert!(out.iterations < NewtonOptions::default().max_iterations);
    }
}
