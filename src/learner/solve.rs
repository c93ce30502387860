//! Solving a [`DualProblem`] with some multipliers held fixed (the active-set step for ξ and β),
//! and the start of the solve that frees such a multiplier ([`newton_start`]).

use nalgebra::{DMatrix, DVector};

use crate::math::{
    minimize_staged, DualEvaluation, DualProblem, DualValue, NewtonOptions, NewtonOutcome, Staged,
};
use crate::{DualFailure, Error, Result};

/// A solve that stalled with every gradient entry below this is used: ∂g/∂η = ε − KL, so the
/// realised KL is then within 1e-4 of its bound and the feature constraints within 1e-4.
pub(crate) const ACCEPTABLE_GRADIENT: f64 = 1e-4;

/// A solve's minimiser, the solver's outcome, and the dual's full evaluation there (fixed
/// directions included: the active-set checks read ∂g/∂ξ, [`newton_start`] the Hessian).
#[derive(Debug)]
pub(crate) struct DualSolution {
    /// The minimiser, fixed entries included.
    pub x: Vec<f64>,
    /// What the solver did.
    pub outcome: NewtonOutcome,
    /// Value, gradient and Hessian at `x`; `None` when the dual is not finite there.
    pub at_minimum: Option<DualEvaluation>,
}

impl DualSolution {
    /// ∂g/∂x_index at the minimiser (NaN when the dual is not finite there).
    pub(crate) fn gradient(&self, index: usize) -> f64 {
        self.at_minimum
            .as_ref()
            .map_or(f64::NAN, |e| e.gradient[index])
    }
}

/// Minimises `problem` over the variables marked `free` (η is index 0; the rest follow the
/// problem's multipliers), starting from `start` (fixed entries keep their value). `positive`
/// marks variables optimised in log-coordinates. The evaluation at the minimiser is the
/// solver's last one when that was there (no extra pass over the atoms).
pub(crate) fn solve_dual(
    problem: &DualProblem,
    start: &[f64],
    free: &[bool],
    positive: &[bool],
    name: &str,
) -> Result<DualSolution> {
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
) -> Result<DualSolution> {
    let idx: Vec<usize> = (0..start.len()).filter(|&i| free[i]).collect();
    let mut full = start.to_vec();
    let x0: Vec<f64> = idx.iter().map(|&i| start[i]).collect();
    let pos: Vec<bool> = idx.iter().map(|&i| positive[i]).collect();
    let mut objective = FreeVariables {
        problem,
        start,
        idx: &idx,
        last: None,
    };
    let outcome =
        minimize_staged(&mut objective, &x0, &pos, options).map_err(|_| Error::DualFailed {
            dual: name.to_string(),
            reason: DualFailure::NotFiniteAtStart,
        })?;
    for (k, &i) in idx.iter().enumerate() {
        full[i] = outcome.x[k];
    }
    let at_minimum = match objective.last {
        Some((point, e)) if point == full => Some(e),
        _ => problem.evaluate(full[0], &full[1..]),
    };
    Ok(DualSolution {
        x: full,
        outcome,
        at_minimum,
    })
}

/// The dual over its free variables `idx` (the others held at `start`), in two stages: the
/// line search's rejected trials pay only for the value.
struct FreeVariables<'a> {
    problem: &'a DualProblem,
    start: &'a [f64],
    idx: &'a [usize],
    /// The last full evaluation and its point, fixed entries included.
    last: Option<(Vec<f64>, DualEvaluation)>,
}

impl FreeVariables<'_> {
    fn point(&self, x: &[f64]) -> Vec<f64> {
        let mut point = self.start.to_vec();
        for (k, &i) in self.idx.iter().enumerate() {
            point[i] = x[k];
        }
        point
    }
}

impl Staged for &mut FreeVariables<'_> {
    type Value = DualValue;

    fn value(&mut self, x: &[f64]) -> Option<(f64, DualValue)> {
        let point = self.point(x);
        let value = self.problem.evaluate_value(point[0], &point[1..])?;
        Some((value.value(), value))
    }

    fn derivatives(&mut self, x: &[f64], stage: DualValue) -> (DVector<f64>, DMatrix<f64>) {
        let e = self.problem.finish(stage);
        self.keep(self.point(x), e).1
    }

    fn full(&mut self, x: &[f64]) -> Option<(f64, DVector<f64>, DMatrix<f64>)> {
        let point = self.point(x);
        let e = self.problem.evaluate(point[0], &point[1..])?;
        let (value, (g, h)) = self.keep(point, e);
        Some((value, g, h))
    }
}

impl FreeVariables<'_> {
    /// Keeps the full evaluation `e` at `point` (fixed entries included) as the last one and
    /// returns its value and its gradient and Hessian over the free variables.
    fn keep(&mut self, point: Vec<f64>, e: DualEvaluation) -> (f64, (DVector<f64>, DMatrix<f64>)) {
        let idx = self.idx;
        let g = DVector::from_iterator(idx.len(), idx.iter().map(|&i| e.gradient[i]));
        let h = DMatrix::from_fn(idx.len(), idx.len(), |a, b| e.hessian[(idx[a], idx[b])]);
        let value = e.value;
        self.last = Some((point, e));
        (value, (g, h))
    }
}

/// Where the solve with multiplier `freed` free starts, from the solution `x` with it held at 0
/// (the active-set step for ξ): one Newton step of the whole dual from there,
/// `x − H⁻¹∇g`, with the value, gradient and Hessian `at_x` that the first solve ended with.
///
/// Its other entries of ∇g are zero to the solver's tolerance and ∂g/∂x_freed < 0 (that is
/// why the multiplier is freed), so the step predicts the freed multiplier
/// `−(H⁻¹)_ff ∂g/∂x_freed > 0` together with the change of η and θ it causes; the old start
/// (the multiplier at η/10, everything else unchanged) left the solver to find both. The step
/// is halved until η keeps at least half its value (a step that would shrink η further is
/// outside the region where the quadratic model is trusted) and the freed multiplier stays
/// positive. `None` when H is not positive definite or no such step exists: the caller then
/// falls back to the old start.
pub(crate) fn newton_start(x: &[f64], at_x: &DualEvaluation, freed: usize) -> Option<Vec<f64>> {
    let step = at_x.hessian.clone().cholesky()?.solve(&(-&at_x.gradient));
    if !step.iter().all(|v| v.is_finite()) || step[freed] <= 0.0 {
        return None;
    }
    let mut t = 1.0;
    for _ in 0..NEWTON_START_HALVINGS {
        let y: Vec<f64> = x.iter().zip(step.iter()).map(|(x, d)| x + t * d).collect();
        if y[0] >= 0.5 * x[0] && y[freed] > 0.0 {
            return Some(y);
        }
        t *= 0.5;
    }
    None
}

/// How the solve with a freed multiplier starts from the solution with it held at 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FreedStart {
    /// [`newton_start`], falling back to [`FreedStart::Tenth`] where it gives none.
    Newton,
    /// The multiplier at η/10, everything else unchanged: the start before [`newton_start`],
    /// kept so that tests can check both reach the same optimum.
    #[cfg(test)]
    Tenth,
}

impl FreedStart {
    /// The start for freeing multiplier `freed` (index in x, η being 0) after `held`.
    pub(crate) fn point(self, held: &DualSolution, freed: usize) -> Vec<f64> {
        let tenth = || {
            let mut x = held.x.clone();
            x[freed] = 0.1 * x[0];
            x
        };
        match self {
            Self::Newton => held
                .at_minimum
                .as_ref()
                .and_then(|e| newton_start(&held.x, e, freed))
                .unwrap_or_else(tenth),
            #[cfg(test)]
            Self::Tenth => tenth(),
        }
    }
}

/// Halvings of the Newton start's step before falling back: 2⁻¹⁰ of the step leaves η and the
/// freed multiplier where the old start would have put them anyway.
const NEWTON_START_HALVINGS: usize = 10;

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
    use crate::math::minimize;

    /// An option's dual late in training: most atoms carry a sliver of its mass and higher
    /// rewards, so the line search backtracks through their kinks (the Gaussian Task's case).
    fn narrow_option_dual() -> DualProblem {
        let n = 400;
        let f = |i: usize, a: f64| ((i as f64 * a).sin() * 1e4).fract().abs();
        let log_mass: Vec<f64> = (0..n)
            .map(|i| if i < 3 { 0.0 } else { -5.0 - 200.0 * f(i, 1.1) })
            .collect();
        // Base masses that average to one, as q(o|s,a)/q(o) do.
        let total: f64 = log_mass.iter().map(|l| l.exp()).sum();
        let base: Vec<f64> = log_mass
            .iter()
            .map(|l| l + (n as f64).ln() - total.ln())
            .collect();
        let reward: Vec<f64> = (0..n)
            .map(|i| {
                if i < 3 {
                    1e-3 * i as f64
                } else {
                    0.5 * f(i, 0.7)
                }
            })
            .collect();
        let design: Vec<f64> = log_mass.iter().map(|l| 0.01 * l).collect();
        DualProblem::single_group(1.5, vec![0.3], base, reward, design).unwrap()
    }

    /// The solve with its short trials evaluated value first takes the one-stage solve's
    /// iterates, bit for bit, and skips the moments of the trials it rejects.
    #[test]
    fn the_staged_solve_has_the_bits_of_the_one_stage_solve() {
        let problem = narrow_option_dual();
        let start = [problem.initial_eta(&[0.0]), 0.05];
        let positive = [true, true];
        let staged = solve_dual(&problem, &start, &[true, true], &positive, "option").unwrap();
        let one_stage = minimize(
            |x| {
                let e = problem.evaluate(x[0], &x[1..])?;
                Some((e.value, e.gradient, e.hessian))
            },
            &start,
            &positive,
            NewtonOptions::default(),
        )
        .unwrap();
        let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&staged.x), bits(&one_stage.x));
        assert_eq!(staged.outcome.value.to_bits(), one_stage.value.to_bits());
        assert_eq!(
            (
                staged.outcome.iterations,
                staged.outcome.evaluations,
                staged.outcome.stop
            ),
            (one_stage.iterations, one_stage.evaluations, one_stage.stop)
        );
        // The staged solve asked for the moments of no more points than the one-stage solve used,
        // and skipped them at the trials it rejected.
        assert_eq!(
            staged.outcome.derivative_evaluations,
            one_stage.derivative_evaluations
        );
        assert!(
            staged.outcome.derivative_evaluations < staged.outcome.evaluations,
            "{:?}",
            staged.outcome
        );
        // The evaluation kept at the minimiser is the dual's there.
        let at = problem.evaluate(staged.x[0], &staged.x[1..]).unwrap();
        assert_eq!(
            staged.at_minimum.unwrap().value.to_bits(),
            at.value.to_bits()
        );
    }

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
        let solution =
            solve_dual_with(&problem, &[1e3], &[true], &[true], "reps", options).unwrap();
        let err = check_converged(&solution.outcome, "reps").unwrap_err();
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

    /// f(x) = ½ (x − x*)ᵀ A (x − x*) + c: one Newton step from anywhere lands on x*.
    fn quadratic(x: &[f64], minimiser: &[f64], a: &DMatrix<f64>) -> DualEvaluation {
        let d = DVector::from_iterator(x.len(), x.iter().zip(minimiser).map(|(x, m)| x - m));
        DualEvaluation {
            value: 0.5 * d.dot(&(a * &d)) + 1.0,
            gradient: a * &d,
            hessian: a.clone(),
        }
    }

    #[test]
    fn the_newton_start_is_the_minimiser_of_a_quadratic() {
        let a = DMatrix::from_row_slice(3, 3, &[2.0, 0.3, -0.4, 0.3, 1.0, 0.2, -0.4, 0.2, 0.5]);
        let minimiser = [0.8, -0.3, 0.6];
        let x = [1.0, 0.2, 0.0];
        let start = newton_start(&x, &quadratic(&x, &minimiser, &a), 2).unwrap();
        for (s, m) in start.iter().zip(&minimiser) {
            assert!((s - m).abs() < 1e-12, "{start:?}");
        }
        // A step that would more than halve η is halved until it does not.
        let far = [0.1, -0.3, 0.6];
        let start = newton_start(&x, &quadratic(&x, &far, &a), 2).unwrap();
        assert!(
            start[0] >= 0.5 && start[0] < 1.0 && start[2] > 0.0,
            "{start:?}"
        );
    }

    #[test]
    fn no_newton_start_without_a_positive_definite_hessian_or_a_positive_multiplier() {
        let x = [1.0, 0.0];
        let indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(newton_start(&x, &quadratic(&x, &[1.0, 0.5], &indefinite), 1).is_none());
        // The minimiser has the freed multiplier below 0: it stays held at 0.
        let a = DMatrix::identity(2, 2);
        assert!(newton_start(&x, &quadratic(&x, &[1.0, -0.5], &a), 1).is_none());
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
