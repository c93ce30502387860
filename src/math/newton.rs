//! A damped Newton method for the small, smooth, convex duals of this crate.
//!
//! Positive multipliers (η, ξ, β) are optimised as `u = log x`, so they stay positive without a
//! bounded solver (argmin has no bounded L-BFGS). A log-coordinate that reaches
//! its box is reported in [`NewtonOutcome::at_bound`], not hidden; why the solve ended is
//! [`NewtonOutcome::stop`].
//!
//! Each iteration has three passes: a Levenberg–Marquardt damped Newton direction
//! ([`damped_direction`]), a jump of a variable walking to zero to the bottom of its box
//! ([`jump_to_floor`]), and a backtracking line search ([`backtrack`]).
//!
//! An objective may be evaluated in two stages ([`Staged`], [`minimize_staged`]): the start
//! and each full step in one go, every shorter trial of the line search by its value first,
//! with the gradient and Hessian only where the solver keeps the point (or needs the gradient
//! to decide). The iterates are those of one-stage evaluation, bit for bit; a rejected short
//! trial costs only its value. On the Gaussian Task's option duals, whose options own a narrow
//! slice of the batch, about two thirds of the evaluations were rejected trials; on the
//! learners bench's batch almost every full step is kept, so it takes the one-stage path.
//!
//! The tolerances below are our choices, each for the reason given; they are fixed (not
//! options) because the published results depend on them bit for bit.

use nalgebra::{DMatrix, DVector};

#[path = "newton_staged.rs"]
mod staged;
pub use staged::Staged;
use staged::{Evaluator, OneStage};

/// How many e-folds a positive variable falls between two tries of the bottom of its box:
/// our choice, because it bounds the extra evaluations of a slow walk to zero to one per 7
/// iterations while reaching the box from `x ≈ 1` within a few tries.
const JUMP_EVERY: f64 = 7.0;
/// A log-coordinate within this of its box counts as at the box: the clamp puts it exactly
/// there, so the slack only absorbs the rounding of `ln` at the start.
const BOX_SLACK: f64 = 1e-12;
/// Floor of the Hessian's diagonal scale, so that an all-zero Hessian still damps.
const DIAGONAL_SCALE_FLOOR: f64 = 1e-300;
/// Dampings tried for a factorisable `H + λI` before the iteration gives up: with ×10 each, 30
/// tries span 30 orders of magnitude above [`FIRST_DAMPING`], far past any Hessian of ours.
const DAMPING_TRIES: usize = 30;
/// Growth of λ between the factorisation tries.
const DAMPING_GROWTH: f64 = 10.0;
/// The first non-zero λ, relative to the diagonal scale (at least 1): about where `H + λI` of a
/// semidefinite `H` becomes factorisable in double precision.
const FIRST_DAMPING: f64 = 1e-12;
/// A Newton decrement `−gᵀd` below this times `1 + |f|` is four orders of magnitude below f's
/// rounding: no step can be verified any more, so the solve has converged.
const DECREMENT_TOLERANCE: f64 = 1e-20;
/// A jump to the floor is tried only for a log-coordinate whose Newton step is below this: a
/// step near −1 (one e-fold per iteration) is the signature of f nearly linear in x near 0.
const JUMP_STEP: f64 = -0.5;
/// Backtracking halvings at most: 2⁻⁶⁰ ≈ 1e-18, below [`STEP_RESOLUTION`] for unit steps.
const BACKTRACKS: usize = 60;
/// Backtracking shrink factor.
const BACKTRACK_FACTOR: f64 = 0.5;
/// The line search stops once a step is below this relative to the largest coordinate (at least
/// 1): about 5 ulps, beyond what `u` can resolve.
const STEP_RESOLUTION: f64 = 1e-15;
/// Armijo's sufficient-decrease constant (the customary value, Nocedal & Wright §3.1).
const ARMIJO: f64 = 1e-4;
/// Below this step length any decrease of f is accepted: the Armijo line through the slope is
/// then within f's rounding of the current value.
const SMALL_STEP: f64 = 1e-3;
/// Two values of f within this times `1 + |f|` are the same up to rounding (about 500 ulps of
/// a dual with a large constant part): then a step that shrinks the gradient is accepted.
const VALUE_NOISE: f64 = 1e-13;
/// A step that changes f by less than this times `1 + |f|` (an ulp) made no progress.
const STALL_TOLERANCE: f64 = 1e-16;
/// λ shrinks by this after a full Newton step (the model is good: trust it more).
const DAMPING_RELIEF: f64 = 0.1;
/// λ grows by this after a failed line search.
const DAMPING_PENALTY: f64 = 100.0;
/// The first λ after a failed line search, relative to the diagonal scale (at least 1).
const FIRST_PENALTY_DAMPING: f64 = 1e-8;
/// With λ above this times the diagonal scale (at least 1) the step is a gradient step
/// shorter than any the line search can resolve: the line search has failed.
const MAX_DAMPING: f64 = 1e12;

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
    /// 200 iterations (our choice: the duals converge in under 60, the cap only ends a
    /// runaway), gradient 1e-10 (our choice: a KL bound met to 1e-10), log-box ±40 (our choice:
    /// e⁴⁰ ≈ 2e17 spans the multipliers of normalised rewards with room to spare).
    fn default() -> Self {
        Self {
            max_iterations: 200,
            gradient_tolerance: 1e-10,
            log_bounds: (-40.0, 40.0),
            stop_at_upper_bound: false,
        }
    }
}

/// Why [`minimize`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum StopReason {
    /// The free gradient is below [`NewtonOptions::gradient_tolerance`].
    GradientTolerance,
    /// The Newton decrement is below f's rounding: no further step can be verified.
    DecrementBelowRounding,
    /// A step left f unchanged with the free gradient below the square root of the tolerance.
    Stalled,
    /// No damping made `H + λI` factorisable with a finite direction.
    NoDirection,
    /// The damped Newton direction does not descend (`gᵀd ≥ 0`).
    NotDescent,
    /// No step along ever stronger damped directions decreased f.
    LineSearchFailed,
    /// A positive variable reached the top of its box, with [`NewtonOptions::stop_at_upper_bound`].
    UpperBound,
    /// [`NewtonOptions::max_iterations`] were used.
    IterationCap,
}

impl StopReason {
    /// Whether the solve converged (the first three reasons).
    #[must_use]
    pub fn is_converged(self) -> bool {
        matches!(
            self,
            Self::GradientTolerance | Self::DecrementBelowRounding | Self::Stalled
        )
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::GradientTolerance => "converged (gradient below tolerance)",
            Self::DecrementBelowRounding => "converged (Newton decrement below rounding)",
            Self::Stalled => "stalled near the optimum",
            Self::NoDirection => "no damping gave a finite Newton direction",
            Self::NotDescent => "the Newton direction does not descend",
            Self::LineSearchFailed => "the line search found no decrease",
            Self::UpperBound => "a multiplier reached the top of its box",
            Self::IterationCap => "iteration cap reached",
        })
    }
}

/// [`minimize`] was started where the objective is not finite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotFiniteAtStart;

impl std::fmt::Display for NotFiniteAtStart {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("the objective is not finite at the starting point")
    }
}

impl std::error::Error for NotFiniteAtStart {}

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
    /// Evaluations of the objective's value, the start included: each costs a pass over the
    /// dual's atoms, so this, not the iterations, is the solve's cost.
    pub evaluations: usize,
    /// Of those, the evaluations whose gradient and Hessian the solver asked for: the start,
    /// the full steps, the points it kept and the trials whose acceptance needed the gradient.
    /// [`minimize_staged`] computes the moments only there; [`minimize`]'s objective computes
    /// them at every evaluation.
    pub derivative_evaluations: usize,
    /// Why the solve ended.
    pub stop: StopReason,
    /// Per variable: whether a positive variable ended at its log-box.
    pub at_bound: Vec<bool>,
}

impl NewtonOutcome {
    /// Whether the tolerance was met ([`StopReason::is_converged`]).
    #[must_use]
    pub fn converged(&self) -> bool {
        self.stop.is_converged()
    }
}

/// Value, gradient and Hessian at one point.
type Evaluation = (f64, DVector<f64>, DMatrix<f64>);

/// A point in the solver's coordinates with its [`Evaluation`].
type Point = (Vec<f64>, f64, DVector<f64>, DMatrix<f64>);

/// Which variables are in log-coordinates, and their box.
struct Coordinates<'a> {
    positive: &'a [bool],
    lo: f64,
    hi: f64,
}

impl Coordinates<'_> {
    fn to_natural(&self, u: &[f64]) -> Vec<f64> {
        u.iter()
            .zip(self.positive)
            .map(|(u, p)| if *p { u.exp() } else { *u })
            .collect()
    }

    fn at_floor(&self, u: &[f64], i: usize) -> bool {
        u[i] <= self.lo + BOX_SLACK
    }

    fn at_ceiling(&self, u: &[f64], i: usize) -> bool {
        u[i] >= self.hi - BOX_SLACK
    }

    fn at_box(&self, u: &[f64], i: usize) -> bool {
        self.positive[i] && (self.at_floor(u, i) || self.at_ceiling(u, i))
    }

    /// The largest gradient entry that still matters: a variable pinned at its box with the
    /// gradient pushing outwards is done.
    fn free_norm(&self, u: &[f64], g: &DVector<f64>) -> f64 {
        (0..u.len())
            .filter(|&i| {
                !(self.at_box(u, i)
                    && ((self.at_floor(u, i) && g[i] > 0.0)
                        || (self.at_ceiling(u, i) && g[i] < 0.0)))
            })
            .map(|i| {
                // A positive variable below 1 is judged by its natural gradient, so that one
                // heading for zero is not declared converged just because u-steps got small.
                if self.positive[i] {
                    g[i].abs() / u[i].exp().min(1.0)
                } else {
                    g[i].abs()
                }
            })
            .fold(0.0, f64::max)
    }
}

/// Minimises a smooth convex function given value, gradient and Hessian in natural coordinates.
///
/// `positive[i]` marks variables optimised in log-coordinates. `objective` returns `None` where
/// the function is not finite; the line search then backs off. `x0` must be a point where the
/// objective is finite (positive entries > 0); otherwise the result is [`NotFiniteAtStart`].
pub fn minimize<F>(
    objective: F,
    x0: &[f64],
    positive: &[bool],
    options: NewtonOptions,
) -> Result<NewtonOutcome, NotFiniteAtStart>
where
    F: FnMut(&[f64]) -> Option<Evaluation>,
{
    minimize_staged(OneStage(objective), x0, positive, options)
}

/// [`minimize`] for an objective evaluated in two stages: the same iterates, bit for bit, with
/// the gradient and Hessian computed only at the points kept and at the trials whose
/// acceptance needs the gradient.
pub fn minimize_staged<S: Staged>(
    objective: S,
    x0: &[f64],
    positive: &[bool],
    options: NewtonOptions,
) -> Result<NewtonOutcome, NotFiniteAtStart> {
    let n = x0.len();
    let (lo, hi) = options.log_bounds;
    let coords = Coordinates { positive, lo, hi };
    let mut evaluator = Evaluator {
        objective,
        coords: &coords,
        evaluations: 0,
        derivative_evaluations: 0,
    };
    let mut u: Vec<f64> = x0
        .iter()
        .zip(positive)
        .map(|(x, p)| if *p { x.ln().clamp(lo, hi) } else { *x })
        .collect();
    let (mut f, mut g, mut h) = evaluator.full(&u).ok_or(NotFiniteAtStart)?;
    let mut damping = 0.0_f64;
    // Per positive variable: the log-coordinate below which the next jump to the box is tried.
    let mut jump_below = vec![-JUMP_EVERY; n];
    let mut iterations = 0;
    let stop = loop {
        if iterations >= options.max_iterations {
            break StopReason::IterationCap;
        }
        if coords.free_norm(&u, &g) <= options.gradient_tolerance {
            break StopReason::GradientTolerance;
        }
        iterations += 1;
        let diag_scale = (0..n)
            .map(|i| h[(i, i)].abs())
            .fold(DIAGONAL_SCALE_FLOOR, f64::max);
        let Some(d) = damped_direction(&h, &g, diag_scale, &mut damping) else {
            break StopReason::NoDirection;
        };
        let slope = g.dot(&d);
        if slope >= 0.0 {
            break StopReason::NotDescent;
        }
        // Newton decrement small enough: the predicted decrease is four orders of magnitude
        // below f's rounding, so no step can be verified any more (a variable settling near
        // zero, where x·∂f/∂x is below that rounding, would otherwise stall to the cap).
        if -slope < DECREMENT_TOLERANCE * (1.0 + f.abs()) {
            break StopReason::DecrementBelowRounding;
        }
        let current = Current {
            u: &u,
            f,
            g: &g,
            d: &d,
            slope,
        };
        let mut accepted =
            jump_to_floor(&current, &mut jump_below, &mut evaluator).map(|step| (step, 1.0));
        if accepted.is_none() {
            accepted = backtrack(&current, &mut evaluator);
        }
        match accepted {
            Some(((trial, ft, gt, ht), t)) => {
                let stalled = (f - ft).abs() <= STALL_TOLERANCE * (1.0 + f.abs());
                u = trial;
                f = ft;
                g = gt;
                h = ht;
                damping = if t == 1.0 {
                    damping * DAMPING_RELIEF
                } else {
                    damping
                };
                if options.stop_at_upper_bound
                    && (0..n).any(|i| positive[i] && coords.at_ceiling(&u, i))
                {
                    break StopReason::UpperBound;
                }
                if stalled && coords.free_norm(&u, &g) <= options.gradient_tolerance.sqrt() {
                    break StopReason::Stalled;
                }
            }
            None => {
                if damping > MAX_DAMPING * diag_scale.max(1.0) {
                    break StopReason::LineSearchFailed;
                }
                damping =
                    (damping * DAMPING_PENALTY).max(FIRST_PENALTY_DAMPING * diag_scale.max(1.0));
            }
        }
    };
    let gradient_norm = coords.free_norm(&u, &g);
    let at_bound = (0..n).map(|i| coords.at_box(&u, i)).collect();
    Ok(NewtonOutcome {
        x: coords.to_natural(&u),
        value: f,
        gradient_norm,
        iterations,
        evaluations: evaluator.evaluations,
        derivative_evaluations: evaluator.derivative_evaluations,
        stop,
        at_bound,
    })
}

/// The iterate a step is taken from, and the step's direction and slope `gᵀd`.
struct Current<'a> {
    u: &'a [f64],
    f: f64,
    g: &'a DVector<f64>,
    d: &'a DVector<f64>,
    slope: f64,
}

/// The Levenberg–Marquardt damped Newton direction `−(H + λI)⁻¹ g`, raising λ (kept across
/// iterations) until `H + λI` factorises and the direction is finite.
fn damped_direction(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    diag_scale: f64,
    damping: &mut f64,
) -> Option<DVector<f64>> {
    let n = g.len();
    for _ in 0..DAMPING_TRIES {
        let mut hd = h.clone();
        for i in 0..n {
            hd[(i, i)] += *damping;
        }
        if let Some(chol) = hd.cholesky() {
            let d = chol.solve(&(-g));
            if d.iter().all(|v| v.is_finite()) {
                return Some(d);
            }
        }
        *damping = (*damping * DAMPING_GROWTH).max(FIRST_DAMPING * diag_scale.max(1.0));
    }
    None
}

/// A positive variable walking to zero where f is nearly linear in it: its log-coordinate
/// Newton step is about −1, one e-fold per iteration, and once x·∂f/∂x is below f's rounding
/// the line search can no longer resolve the steps. Try the bottom of the box: it is taken only
/// if f is no larger there and the gradient still points out of the box, i.e. the minimiser is
/// at x = 0 (f is convex in the natural coordinates).
fn jump_to_floor(
    current: &Current<'_>,
    jump_below: &mut [f64],
    evaluator: &mut Evaluator<'_, impl Staged>,
) -> Option<Point> {
    let coords = evaluator.coords;
    let Current { u, f, g, d, .. } = *current;
    for i in 0..u.len() {
        if !(coords.positive[i]
            && u[i] < jump_below[i]
            && u[i] > coords.lo
            && d[i] < JUMP_STEP
            && g[i] > 0.0)
        {
            continue;
        }
        jump_below[i] = u[i] - JUMP_EVERY;
        let mut trial = u.to_vec();
        trial[i] = coords.lo;
        if let Some((ft, stage)) = evaluator.value(&trial) {
            if ft <= f {
                if let Some((gt, ht)) = evaluator.derivatives(&trial, stage) {
                    if gt[i] > 0.0 {
                        return Some((trial, ft, gt, ht));
                    }
                }
            }
        }
    }
    None
}

/// Backtracks from the full step until a step is accepted or below what u can resolve.
/// Returns the accepted point and its step length.
fn backtrack(
    current: &Current<'_>,
    evaluator: &mut Evaluator<'_, impl Staged>,
) -> Option<(Point, f64)> {
    let coords = evaluator.coords;
    let Current {
        u, f, g, d, slope, ..
    } = *current;
    let longest = d.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    let scale = u.iter().fold(1.0_f64, |a, v| a.max(v.abs()));
    let mut t = 1.0;
    for _ in 0..BACKTRACKS {
        if t * longest < STEP_RESOLUTION * scale {
            break;
        }
        let trial: Vec<f64> = (0..u.len())
            .map(|i| {
                let v = u[i] + t * d[i];
                if coords.positive[i] {
                    v.clamp(coords.lo, coords.hi)
                } else {
                    v
                }
            })
            .collect();
        // Near the optimum of a dual with a large constant part, f stops resolving the
        // progress: then a step that shrinks the gradient is accepted as well. Only that test
        // needs the trial's gradient before the trial is kept.
        let accepts = |ft: f64, gt: Option<&DVector<f64>>| {
            let within_noise = (ft - f).abs() <= VALUE_NOISE * (1.0 + f.abs());
            if ft <= f + ARMIJO * t * slope || (ft < f && t < SMALL_STEP) {
                Some(true)
            } else if within_noise {
                gt.map(|gt| coords.free_norm(&trial, gt) < coords.free_norm(u, g))
            } else {
                Some(false)
            }
        };
        if t == 1.0 {
            // The full step is usually kept: evaluate it in one go.
            if let Some((ft, gt, ht)) = evaluator.full(&trial) {
                if accepts(ft, Some(&gt)) == Some(true) {
                    return Some(((trial, ft, gt, ht), t));
                }
            }
        } else if let Some((ft, stage)) = evaluator.value(&trial) {
            let verdict = accepts(ft, None);
            if verdict != Some(false) {
                if let Some((gt, ht)) = evaluator.derivatives(&trial, stage) {
                    if verdict == Some(true) || accepts(ft, Some(&gt)) == Some(true) {
                        return Some(((trial, ft, gt, ht), t));
                    }
                }
            }
        }
        t *= BACKTRACK_FACTOR;
    }
    None
}

#[cfg(test)]
#[path = "newton_tests.rs"]
mod tests;
