//! Objectives evaluated in two stages for the Newton solver: the value at every trial, the
//! gradient and Hessian where the solver asks for them (see the parent module's docs).

use nalgebra::{DMatrix, DVector};

use super::{Coordinates, Evaluation};

/// An objective evaluated in two stages, for [`minimize_staged`](super::minimize_staged): the
/// value, then, at the points the solver keeps, the gradient and Hessian from what the value's
/// pass left.
pub trait Staged {
    /// What the value's stage leaves for the derivatives' stage.
    type Value;
    /// The value at `x` (natural coordinates) and what its derivatives need; `None` where the
    /// function is not finite.
    fn value(&mut self, x: &[f64]) -> Option<(f64, Self::Value)>;
    /// The gradient and Hessian at the `x` of `value`'s call that returned `stage`.
    fn derivatives(&mut self, x: &[f64], stage: Self::Value) -> (DVector<f64>, DMatrix<f64>);

    /// Value, gradient and Hessian at `x` in one go, for the points the solver expects to
    /// keep; the bits of `value` then `derivatives`. `None` where the value is not finite.
    fn full(&mut self, x: &[f64]) -> Option<Evaluation> {
        let (f, stage) = self.value(x)?;
        let (g, h) = self.derivatives(x, stage);
        Some((f, g, h))
    }
}

/// A one-stage objective as a [`Staged`] one: everything at the value's stage.
pub(super) struct OneStage<F>(pub(super) F);

impl<F> Staged for OneStage<F>
where
    F: FnMut(&[f64]) -> Option<Evaluation>,
{
    type Value = (DVector<f64>, DMatrix<f64>);

    fn value(&mut self, x: &[f64]) -> Option<(f64, Self::Value)> {
        (self.0)(x).map(|(f, g, h)| (f, (g, h)))
    }

    fn derivatives(&mut self, _x: &[f64], stage: Self::Value) -> (DVector<f64>, DMatrix<f64>) {
        stage
    }

    fn full(&mut self, x: &[f64]) -> Option<Evaluation> {
        (self.0)(x)
    }
}

/// The objective in the solver's coordinates u, counting its evaluations.
pub(super) struct Evaluator<'a, S> {
    pub(super) objective: S,
    pub(super) coords: &'a Coordinates<'a>,
    pub(super) evaluations: usize,
    pub(super) derivative_evaluations: usize,
}

impl<S: Staged> Evaluator<'_, S> {
    /// The value at `u`; `None` where it is not finite.
    pub(super) fn value(&mut self, u: &[f64]) -> Option<(f64, S::Value)> {
        self.evaluations += 1;
        let (f, stage) = self.objective.value(&self.coords.to_natural(u))?;
        f.is_finite().then_some((f, stage))
    }

    /// The gradient and Hessian in u at `u`, from its value's `stage`; `None` where they are
    /// not finite.
    pub(super) fn derivatives(
        &mut self,
        u: &[f64],
        stage: S::Value,
    ) -> Option<(DVector<f64>, DMatrix<f64>)> {
        self.derivative_evaluations += 1;
        let x = self.coords.to_natural(u);
        let (g, h) = self.objective.derivatives(&x, stage);
        self.to_solver(&x, g, h)
    }

    /// Value, gradient and Hessian at `u` in one go; `None` where any is not finite.
    pub(super) fn full(&mut self, u: &[f64]) -> Option<(f64, DVector<f64>, DMatrix<f64>)> {
        self.evaluations += 1;
        self.derivative_evaluations += 1;
        let x = self.coords.to_natural(u);
        let (f, g, h) = self.objective.full(&x)?;
        if !f.is_finite() {
            return None;
        }
        let (g, h) = self.to_solver(&x, g, h)?;
        Some((f, g, h))
    }

    /// The gradient and Hessian at natural `x` in the solver's coordinates; `None` where they
    /// are not finite.
    fn to_solver(
        &self,
        x: &[f64],
        g: DVector<f64>,
        h: DMatrix<f64>,
    ) -> Option<(DVector<f64>, DMatrix<f64>)> {
        let positive = self.coords.positive;
        let n = x.len();
        if g.iter().any(|v| !v.is_finite()) || h.iter().any(|v| !v.is_finite()) {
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
        Some((gu, hu))
    }
}
