//! The state of the non-EM option step (thesis §4.2) for one option j, in O(N) per alternation.
//!
//! What the alternation converges to (derived again; docs/non-em.md): ∂L/∂p̂ = 0 gives
//! `ζ = −ξ p(a,s,o)/(p̂ p(a,s))`, which is −ξ once p̂ = p(a,s,o)/p(a,s). Then the ζ part of the
//! option's reward offset, `Σ_o ζ p̂ − ζ_j = −ξ Σ_o p̂ + ξ`, is 0, and what is left,
//! `q(o_j) ξ log p̂(o_j|s,a)` with p̂ the new weights' own responsibilities, is the stationarity
//! condition of REPS under the entropy bound on the *new* responsibilities,
//! `κ ≥ −Σ_o ∫ p(a,s,o) log(p(a,s,o)/p(a,s))`. By Gibbs' inequality EM's bound (the
//! cross-entropy with the old q(o|s,a)) implies that one, so the exact non-EM step is the looser,
//! greedier step (identical when ξ = 0). The cross-entropy at p̂ = p̂(p₀) is the tangent of that
//! concave entropy at p₀, so alternating "solve with p̂ fixed, p̂ ← the new responsibilities"
//! with ζ = 0 ([`ZetaStep::Frozen`](super::ZetaStep::Frozen)) converges to it:
//! `LHiRepsVariant::NonEmExact`. The default procedure (ζ line search over t ∈ [0, 1] from
//! ζ = 0, at most 10 alternations) stops between EM and that point.
//!
//! Option j's step changes only option j's mass p(a,s|o_j)q(o_j); every other option keeps its
//! old q(o|s,a). So, per sample i, the responsibilities after any alternation are
//! `log p̂ᵢₒ = log q(o|sᵢ,aᵢ) − λᵢ` for every o ≠ j, with one normaliser λᵢ, and `log p̂ᵢⱼ` on
//! its own. The ζ update keeps the same structure: ζ* = −ξ p/p̂ has the same ratio
//! `exp(λᵢ(old) − λᵢ(new))` for every o ≠ j, so ζᵢₒ is one value per sample for all o ≠ j. The
//! N × K matrices of a direct implementation reduce to four vectors; every sum over o ≠ j is a
//! per-sample constant computed once per option ([`OptionContext`]).
//!
//! (The floor `LOG_PROBABILITY_FLOOR` on log p̂ᵢₒ, o ≠ j, can only bind where q(o|s,a) is
//! exactly 0 in f64: λᵢ ≤ log(N + 1), so L − λ < −10⁴ needs L < −10⁴ + 8. Such entries carry
//! no mass in any sum, so the structure is exact.)

use std::cell::OnceCell;

use super::PreparedBatch;
use crate::math::{exp_in_place, simd};
use crate::policy::LOG_PROBABILITY_FLOOR;

/// p/p̂ in ζ* is capped at exp(50): a floored p̂ ≈ 0 must not turn ζ into infinity.
const MAX_LOG_RATIO: f64 = 50.0;

/// The per-sample sums over the other options, computed once per option.
pub(crate) struct OptionContext<'a> {
    pub prepared: &'a PreparedBatch,
    pub j: usize,
    /// q(o_j).
    pub prior: f64,
    /// log q(o_j) + log N: turns the normalised log-weights into log p(a,s|o_j)q(o_j)·N.
    shift: f64,
    /// The sums that only the non-EM alternations read, computed on their first use: EM's
    /// step never needs them, and their K − 1 exponentials per sample were 9 % of an
    /// LHiREPS-EM update's instructions.
    others: OnceCell<Others>,
    /// Σ_{o≠j} q(o|sᵢ,aᵢ).
    others_mass: Vec<f64>,
    /// Σᵢ Σ_{o≠j} q(o|sᵢ,aᵢ) log q(o|sᵢ,aᵢ).
    others_entropy_term: f64,
}

/// Per sample, over the options o ≠ j.
struct Others {
    /// LSE_{o≠j} log q(o|sᵢ,aᵢ).
    lse: Vec<f64>,
    /// max_{o≠j} log q(o|sᵢ,aᵢ).
    max: Vec<f64>,
}

impl<'a> OptionContext<'a> {
    pub(crate) fn new(prepared: &'a PreparedBatch, j: usize) -> Self {
        let (n, k) = (prepared.n, prepared.k);
        let log = prepared.log_responsibilities.as_slice();
        let q = prepared.responsibilities.as_slice();
        let mut others_mass = vec![0.0; n];
        let mut others_entropy_term = 0.0;
        for o in (0..k).filter(|&o| o != j) {
            let (lo, qo) = (&log[o * n..(o + 1) * n], &q[o * n..(o + 1) * n]);
            for (s, q) in others_mass.iter_mut().zip(qo) {
                *s += q;
            }
            others_entropy_term += simd::dot(qo, lo);
        }
        let log_prior = prepared.log_prior(j);
        Self {
            prepared,
            j,
            prior: log_prior.exp(),
            shift: log_prior + (n as f64).ln(),
            others: OnceCell::new(),
            others_mass,
            others_entropy_term,
        }
    }

    fn others(&self) -> &Others {
        self.others.get_or_init(|| {
            let (n, k, j) = (self.prepared.n, self.prepared.k, self.j);
            let log = self.prepared.log_responsibilities.as_slice();
            let mut max = vec![f64::NEG_INFINITY; n];
            for o in (0..k).filter(|&o| o != j) {
                for (m, l) in max.iter_mut().zip(&log[o * n..(o + 1) * n]) {
                    *m = m.max(*l);
                }
            }
            let lse = simd::dispatch(
                #[inline(always)]
                || {
                    let mut total = vec![0.0; n];
                    let mut shifted = Vec::with_capacity(n);
                    for o in (0..k).filter(|&o| o != j) {
                        shifted.clear();
                        shifted
                            .extend(log[o * n..(o + 1) * n].iter().zip(&max).map(|(l, m)| l - m));
                        exp_in_place(&mut shifted);
                        for (t, s) in total.iter_mut().zip(&shifted) {
                            *t += s;
                        }
                    }
                    max.iter()
                        .zip(&total)
                        .map(|(m, t)| if m.is_finite() { m + t.ln() } else { *m })
                        .collect()
                },
            );
            Others { lse, max }
        })
    }

    /// The responsibilities after option j's step, from its normalised log-weights.
    pub(crate) fn hat_from_log_weights(&self, log_weights: &[f64]) -> Hat {
        // Collected from exact-size iterators, not zero-filled first and then written: two
        // zeroed buffers per call were 3 % of a non-EM run's instructions.
        let normaliser: Vec<f64> = log_weights
            .iter()
            .zip(&self.others().lse)
            .map(|(l, o)| log_add_exp(l + self.shift, *o))
            .collect();
        let own_log = log_weights
            .iter()
            .zip(&normaliser)
            .map(|(l, lse)| (l + self.shift - lse).max(LOG_PROBABILITY_FLOOR))
            .collect();
        Hat::new(own_log, normaliser)
    }

    /// The EM responsibilities p̂ = q(o|s,a).
    pub(crate) fn initial_hat(&self) -> Hat {
        let own = self
            .prepared
            .log_responsibilities
            .column(self.j)
            .as_slice()
            .to_vec();
        Hat::new(own, vec![0.0; self.prepared.n])
    }

    /// `Σᵢ Σ_{o≠j} q(o|sᵢ,aᵢ) log p̂ᵢₒ`: the constant of ξ that the other options contribute.
    pub(crate) fn others_log_hat(&self, hat: &Hat) -> f64 {
        self.others_entropy_term - simd::dot(&self.others_mass, &hat.normaliser)
    }
}

/// `log(eᵃ + eᵇ)` as `hi + ln_1p(exp(lo − hi))`, without the two libm calls where they cannot
/// change the sum's bits.
///
/// With `|hi| ≥ 2ᵏ` (k from hi's exponent field), `lo − hi < (k − 56) ln 2` makes
/// `ln_1p(exp(lo − hi))` below 2ᵏ⁻⁵⁵ even with both calls' rounding, under half the gap from
/// hi to either neighbour, so `hi + it` rounds to hi. A zero or subnormal hi has k = −1023: the
/// bound (below −748) is then past exp's underflow to exactly 0, and `hi + 0.0` is what the
/// full expression gives. On peaked responsibilities about half the exponentials underflowed,
/// each through libm's slow underflow path.
fn log_add_exp(a: f64, b: f64) -> f64 {
    let (hi, lo) = if a > b { (a, b) } else { (b, a) };
    if lo == f64::NEG_INFINITY {
        return hi;
    }
    let gap = lo - hi;
    let exponent = ((hi.to_bits() >> 52) & 0x7ff) as i32 - 1023;
    if gap < f64::from(exponent - 56) * std::f64::consts::LN_2 {
        return hi + 0.0;
    }
    hi + gap.exp().ln_1p()
}

/// p̂(o|s,a) of one alternation: option j's entry and the shared normaliser of the others.
#[derive(Clone)]
pub(crate) struct Hat {
    /// log p̂ᵢⱼ.
    pub own_log: Vec<f64>,
    /// λᵢ: log p̂ᵢₒ = log q(o|sᵢ,aᵢ) − λᵢ for o ≠ j.
    normaliser: Vec<f64>,
    /// The probabilities, computed on first use (the EM step reads only the logs).
    probabilities: OnceCell<HatProbabilities>,
}

/// p̂ of one alternation as probabilities.
#[derive(Clone)]
pub(crate) struct HatProbabilities {
    /// p̂ᵢⱼ.
    pub own: Vec<f64>,
    /// Σ_{o≠j} p̂ᵢₒ.
    pub others: Vec<f64>,
    /// max_{o≠j} p̂ᵢₒ (for the change between alternations).
    others_max: Vec<f64>,
}

impl Hat {
    fn new(own_log: Vec<f64>, normaliser: Vec<f64>) -> Self {
        Self {
            own_log,
            normaliser,
            probabilities: OnceCell::new(),
        }
    }

    /// p̂ as probabilities, for `context` (the option's context this p̂ was made with).
    pub(crate) fn probabilities(&self, context: &OptionContext<'_>) -> &HatProbabilities {
        self.probabilities.get_or_init(|| {
            let others_of = context.others();
            let mut own = self.own_log.clone();
            let mut others: Vec<f64> = others_of
                .lse
                .iter()
                .zip(&self.normaliser)
                .map(|(o, l)| o - l)
                .collect();
            let mut others_max: Vec<f64> = others_of
                .max
                .iter()
                .zip(&self.normaliser)
                .map(|(o, l)| (o - l).max(LOG_PROBABILITY_FLOOR))
                .collect();
            simd::dispatch(
                #[inline(always)]
                || {
                    exp_in_place(&mut own);
                    exp_in_place(&mut others);
                    exp_in_place(&mut others_max);
                },
            );
            HatProbabilities {
                own,
                others,
                others_max,
            }
        })
    }

    /// The largest change of any p̂ᵢₒ from `previous` (both made with `context`).
    pub(crate) fn change_from(&self, previous: &Hat, context: &OptionContext<'_>) -> f64 {
        let (now, before) = (self.probabilities(context), previous.probabilities(context));
        simd::max_abs_difference(&now.own, &before.own).max(simd::max_abs_difference(
            &now.others_max,
            &before.others_max,
        ))
    }
}

/// ζ of one alternation: ζᵢⱼ and the one value ζᵢₒ shared by every o ≠ j.
#[derive(Clone)]
pub(crate) struct Zeta {
    pub own: Vec<f64>,
    pub others: Vec<f64>,
}

impl Zeta {
    /// `Σ_o ζᵢₒ p̂ᵢₒ − ζᵢⱼ` per sample: the reward offset ζ adds to option j's samples (÷ q(o_j)).
    pub(crate) fn reward_offset(&self, hat: &Hat, context: &OptionContext<'_>) -> Vec<f64> {
        let hat = hat.probabilities(context);
        self.own
            .iter()
            .zip(&self.others)
            .zip(hat.own.iter().zip(&hat.others))
            .map(|((z_own, z_other), (p_own, p_other))| z_other * p_other + z_own * p_own - z_own)
            .collect()
    }
}

/// The exact minimiser over t ∈ [0, 1] of the (convex) dual along ζ + t·d at fixed (η, θ, ξ):
/// `G(t) = η LSE(eᵢ + t sᵢ/η) + t c`, by Newton's method safeguarded with bisection
/// (G'' = Var_w(s)/η ≥ 0).
pub(crate) fn line_search(exponent: &[f64], slope: &[f64], eta: f64, constant_slope: f64) -> f64 {
    let mut w = Vec::with_capacity(exponent.len());
    // (G'(t), G''(t)).
    let mut derivatives = |t: f64| -> (f64, f64) {
        simd::dispatch(
            #[inline(always)]
            || {
                w.clear();
                w.extend(exponent.iter().zip(slope).map(|(e, s)| e + t * s / eta));
                let max = simd::max(&w);
                w.iter_mut().for_each(|w| *w -= max);
                exp_in_place(&mut w);
                let sum = simd::sum(&w);
                let mean = simd::dot(&w, slope) / sum;
                let second = simd::weighted_dot(&w, slope, slope) / sum;
                (mean + constant_slope, (second - mean * mean).max(0.0) / eta)
            },
        )
    };
    let (d0, _) = derivatives(0.0);
    if d0 >= 0.0 {
        return 0.0;
    }
    let (d1, _) = derivatives(1.0);
    if d1 <= 0.0 {
        return 1.0;
    }
    let (mut lo, mut hi, mut t) = (0.0, 1.0, 0.5);
    for _ in 0..60 {
        let (d, dd) = derivatives(t);
        if d.abs() < 1e-13 {
            break;
        }
        if d < 0.0 {
            lo = t;
        } else {
            hi = t;
        }
        let newton = if dd > 0.0 { t - d / dd } else { f64::NAN };
        t = if newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if hi - lo < 1e-14 {
            break;
        }
    }
    t
}

/// One ζ and p̂ update from a solved dual with exponents `exponent` (mᵢ + cᵢ/η at the
/// solution) and log-weights `log_weights`: ζ ← ζ + t(ζ* − ζ) with the exact line search (or
/// t = 1 without `line_search`), then p̂ ← p(a,s,o)/p(a,s) at the new ζ. Returns (ζ, p̂,
/// largest change of p̂).
pub(crate) fn zeta_and_hat_update(
    context: &OptionContext<'_>,
    exponent: &[f64],
    log_weights: &[f64],
    (eta, xi): (f64, f64),
    hat: &Hat,
    zeta: Option<&Zeta>,
    line_search_t: bool,
) -> (Zeta, Hat, f64) {
    let n = context.prepared.n;
    let fresh = context.hat_from_log_weights(log_weights);
    // The first alternation starts from ζ = 0 (allocated only then).
    let zero;
    let (old_own, old_others) = match zeta {
        Some(z) => (&z.own[..], &z.others[..]),
        None => {
            zero = vec![0.0; n];
            (&zero[..], &zero[..])
        }
    };
    // ζ* = −ξ p/p̂ and the direction d = ζ* − ζ, for option j and (shared) for the others.
    let direction = |ratio_log: &mut Vec<f64>, old: &[f64]| {
        ratio_log.iter_mut().for_each(|r| *r = r.min(MAX_LOG_RATIO));
        simd::dispatch(
            #[inline(always)]
            || exp_in_place(ratio_log),
        );
        for (d, z) in ratio_log.iter_mut().zip(old) {
            *d = -xi * *d - z;
        }
    };
    let mut own: Vec<f64> = fresh
        .own_log
        .iter()
        .zip(&hat.own_log)
        .map(|(f, h)| f - h)
        .collect();
    direction(&mut own, old_own);
    let mut others: Vec<f64> = hat
        .normaliser
        .iter()
        .zip(&fresh.normaliser)
        .map(|(h, f)| h - f)
        .collect();
    direction(&mut others, old_others);
    // Σ_o dᵢₒ p̂ᵢₒ per sample.
    let p = hat.probabilities(context);
    let weighted: Vec<f64> = own
        .iter()
        .zip(&others)
        .zip(p.own.iter().zip(&p.others))
        .map(|((d_own, d_other), (p_own, p_other))| d_own * p_own + d_other * p_other)
        .collect();
    let slope: Vec<f64> = weighted
        .iter()
        .zip(&own)
        .map(|(w, d)| context.prior * (w - d))
        .collect();
    // Σᵢ Σ_{o≠j} q(o|sᵢ,aᵢ) (Σ_o' dᵢₒ' p̂ᵢₒ' − dᵢₒ).
    let constant_slope: f64 = context
        .others_mass
        .iter()
        .zip(weighted.iter().zip(&others))
        .map(|(q, (w, d))| q * (w - d))
        .sum();
    let t = if line_search_t {
        line_search(exponent, &slope, eta, constant_slope / n as f64)
    } else {
        1.0
    };
    let new_zeta = Zeta {
        own: old_own.iter().zip(&own).map(|(z, d)| z + t * d).collect(),
        others: old_others
            .iter()
            .zip(&others)
            .map(|(z, d)| z + t * d)
            .collect(),
    };
    // Along the line the exponent is eᵢ + t sᵢ/η, so the new log-weights need no rebuilt dual.
    let mut moved: Vec<f64> = exponent
        .iter()
        .zip(&slope)
        .map(|(e, s)| e + t * s / eta)
        .collect();
    let lse = crate::math::log_sum_exp(&moved);
    moved.iter_mut().for_each(|l| *l -= lse);
    let new_hat = context.hat_from_log_weights(&moved);
    let change = new_hat.change_from(hat, context);
    (new_zeta, new_hat, change)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learner::test_support::prepared;
    use crate::math::{log_normalise_rows, log_sum_exp};

    #[test]
    fn the_structured_responsibilities_equal_the_full_normalisation() {
        let p = prepared(4, 50, 5);
        for j in 0..4 {
            let context = OptionContext::new(&p, j);
            let log_weights: Vec<f64> = (0..p.n).map(|i| -(i as f64) * 0.37 - 4.0).collect();
            let hat = context.hat_from_log_weights(&log_weights);
            let mut full = p.log_responsibilities.clone();
            let shift = p.log_prior(j) + (p.n as f64).ln();
            for i in 0..p.n {
                full[(i, j)] = log_weights[i] + shift;
            }
            log_normalise_rows(&mut full, LOG_PROBABILITY_FLOOR);
            let probability = full.map(f64::exp);
            for i in 0..p.n {
                assert!((hat.own_log[i] - full[(i, j)]).abs() < 1e-12);
                let others: f64 = (0..4)
                    .filter(|&o| o != j)
                    .map(|o| probability[(i, o)])
                    .sum();
                assert!((hat.probabilities(&context).others[i] - others).abs() < 1e-12);
                for o in (0..4).filter(|&o| o != j) {
                    let implied = p.log_responsibilities[(i, o)] - hat.normaliser[i];
                    assert!((implied - full[(i, o)]).abs() < 1e-12);
                }
            }
            // The ξ constant of the others, against its definition.
            let direct: f64 = (0..p.n)
                .map(|i| {
                    (0..4)
                        .filter(|&o| o != j)
                        .map(|o| p.responsibilities[(i, o)] * full[(i, o)])
                        .sum::<f64>()
                })
                .sum();
            assert!((context.others_log_hat(&hat) - direct).abs() < 1e-9);
        }
    }

    #[test]
    fn log_add_exp_has_the_bits_of_the_full_expression() {
        let full = |a: f64, b: f64| {
            let (hi, lo) = if a > b { (a, b) } else { (b, a) };
            if lo == f64::NEG_INFINITY {
                hi
            } else {
                hi + (lo - hi).exp().ln_1p()
            }
        };
        let mut values = vec![0.0, -0.0, 1e-310, -1e-310, f64::NEG_INFINITY, f64::INFINITY];
        // Every magnitude from 1e-300 to 1e3, both signs, and gaps around each threshold.
        let mut x = 1e-300_f64;
        while x < 1e3 {
            values.extend([x, -x, x * 1.37, -x * 1.37]);
            x *= 7.3;
        }
        for &hi in &values {
            for gap in (0..4000).map(|i| -f64::from(i) * 0.25) {
                for b in [hi + gap, hi + gap * (1.0 + 1e-9), hi + gap - 1e-12] {
                    let (fast, slow) = (log_add_exp(hi, b), full(hi, b));
                    assert!(
                        fast.to_bits() == slow.to_bits() || (fast.is_nan() && slow.is_nan()),
                        "log_add_exp({hi:e}, {b:e}) = {fast:e}, full {slow:e}"
                    );
                    assert_eq!(log_add_exp(b, hi).to_bits(), full(b, hi).to_bits());
                }
            }
        }
    }

    #[test]
    fn zeta_line_search_is_exact() {
        // G(t) = η LSE(e + t s/η) + t c is convex; the returned t zeroes G' inside (0, 1).
        let exponent = [0.0, -0.5, 0.3, -1.0];
        let slope = [1.0, -2.0, 0.5, 3.0];
        let (eta, c) = (0.7, -1.0);
        let t = line_search(&exponent, &slope, eta, c);
        let g = |t: f64| {
            let y: Vec<f64> = exponent
                .iter()
                .zip(&slope)
                .map(|(e, s)| e + t * s / eta)
                .collect();
            eta * log_sum_exp(&y) + t * c
        };
        assert!(t > 0.0 && t < 1.0, "{t}");
        for dt in [-1e-3, 1e-3] {
            assert!(g(t + dt) >= g(t) - 1e-12);
        }
    }
}
