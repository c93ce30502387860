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
    assert_eq!(out.stop, StopReason::GradientTolerance);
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
    assert!(out.converged() && out.at_bound[0]);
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
    // The last steps change f by less than an ulp, with the gradient near zero already.
    assert_eq!(out.stop, StopReason::Stalled, "{out:?}");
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
    assert!(!out.converged() && out.at_bound[0]);
    assert_eq!(out.stop, StopReason::UpperBound);
    assert!(out.iterations < NewtonOptions::default().max_iterations);
}

#[test]
fn a_start_where_the_objective_is_not_finite_is_an_error() {
    let out = minimize(|_| None, &[1.0], &[true], NewtonOptions::default());
    assert_eq!(out, Err(NotFiniteAtStart));
}

/// f = x⁴ from x = 10: Newton shrinks x by a third per step, so three iterations are not enough.
#[test]
fn an_exhausted_iteration_cap_is_reported() {
    let options = NewtonOptions {
        max_iterations: 3,
        ..NewtonOptions::default()
    };
    let out = minimize(
        |x| {
            Some((
                x[0].powi(4),
                DVector::from_element(1, 4.0 * x[0].powi(3)),
                DMatrix::from_element(1, 1, 12.0 * x[0].powi(2)),
            ))
        },
        &[10.0],
        &[false],
        options,
    )
    .unwrap();
    assert_eq!((out.stop, out.iterations), (StopReason::IterationCap, 3));
    assert!(!out.converged());
}

/// A Hessian whose off-diagonal dwarfs any damping the solver tries is never factorisable.
#[test]
fn no_factorisable_damping_is_reported() {
    let out = minimize(
        |_| {
            Some((
                0.0,
                DVector::from_vec(vec![1.0, 1.0]),
                DMatrix::from_row_slice(2, 2, &[0.0, 1e300, 1e300, 0.0]),
            ))
        },
        &[0.0, 0.0],
        &[false, false],
        NewtonOptions::default(),
    )
    .unwrap();
    assert_eq!((out.stop, out.iterations), (StopReason::NoDirection, 1));
}

/// A gradient that promises descent where f only rises (by more than its rounding, even for
/// the shortest step tried): every line search fails, the damping grows to its cap.
#[test]
fn a_line_search_that_never_decreases_is_reported() {
    let out = minimize(
        |x| {
            Some((
                1.0 + 10.0 * (x[0] - 1.0).abs(),
                DVector::from_element(1, 1.0),
                DMatrix::from_element(1, 1, 1.0),
            ))
        },
        &[1.0],
        &[false],
        NewtonOptions::default(),
    )
    .unwrap();
    assert_eq!(out.stop, StopReason::LineSearchFailed);
    assert_eq!(out.x, vec![1.0]);
    assert!(out.iterations < NewtonOptions::default().max_iterations);
}

/// f = 1e10 + (x − 1)² from x = 1 + 1e-6: the gradient 2e-6 is above the tolerance, but the
/// decrease a step promises (2e-12) is below f's rounding (about 1e-6 here).
#[test]
fn a_decrement_below_rounding_ends_the_solve() {
    let out = minimize(
        |x| {
            Some((
                1e10 + (x[0] - 1.0).powi(2),
                DVector::from_element(1, 2.0 * (x[0] - 1.0)),
                DMatrix::from_element(1, 1, 2.0),
            ))
        },
        &[1.0 + 1e-6],
        &[false],
        NewtonOptions::default(),
    )
    .unwrap();
    assert_eq!(
        (out.stop, out.iterations),
        (StopReason::DecrementBelowRounding, 1)
    );
    assert!(out.converged());
}
