//! A branch-free `exp` for the duals' inner loops.
//!
//! Every dual evaluation takes one exponential per atom, and libm's `exp` is a scalar call that
//! the compiler cannot vectorise. This one is plain IEEE arithmetic on `f64` (Cody–Waite range
//! reduction, a degree-13 Taylor polynomial, the power of two built from the bits), so the
//! compiler turns a loop of it into SIMD code, and its results are the same bits on every
//! machine (no libm version, no fused multiply-add); inside [`super::simd::dispatch`] it runs on
//! AVX2 with the same results.
//!
//! Accuracy: within 2 ulp of the exact value (tested against `f64::exp`). Arguments below
//! [`EXP_UNDERFLOW`] give 0 (the exact value is below 1e-307), above [`EXP_OVERFLOW`] +∞; NaN
//! stays NaN.

/// Below this, [`exp`] returns 0.
pub const EXP_UNDERFLOW: f64 = -707.0;
/// Above this, [`exp`] returns +∞ (ln of the largest finite `f64`).
pub const EXP_OVERFLOW: f64 = 709.782_712_893_384;

const LOG2_E: f64 = std::f64::consts::LOG2_E;
/// ln 2 split so that `k · LN2_HI` is exact for |k| < 2²¹.
const LN2_HI: f64 = 0.693_147_180_369_123_8;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// 1.5 · 2⁵²: adding it rounds to an integer and leaves that integer in the low mantissa bits.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// 1/n! for n = 13 down to 2 (Horner order).
const TAYLOR: [f64; 12] = [
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    0.5,
];

/// `e^x` (see the module docs for accuracy and limits).
#[inline(always)]
#[must_use]
pub fn exp(x: f64) -> f64 {
    let clamped = x.clamp(EXP_UNDERFLOW, EXP_OVERFLOW);
    let shifted = clamped * LOG2_E + ROUND;
    let k = shifted - ROUND;
    // |r| ≤ ln2/2 (plus rounding).
    let r = (clamped - k * LN2_HI) - k * LN2_LO;
    let mut p = TAYLOR[0];
    for c in &TAYLOR[1..] {
        p = p * r + c;
    }
    let p = (p * r + 1.0) * r + 1.0;
    // 2^(k−1) from the integer k held in `shifted`'s low bits (k − 1 keeps k = 1024 finite);
    // k ≥ −1020 here, so the exponent field never underflows.
    let scale = f64::from_bits(shifted.to_bits().wrapping_add(1022) << 52);
    let value = p * scale * 2.0;
    let value = if x > EXP_OVERFLOW {
        f64::INFINITY
    } else {
        value
    };
    if x < EXP_UNDERFLOW {
        0.0
    } else {
        value
    }
}

/// Replaces every `v` by `e^v`.
#[inline(always)]
pub fn exp_in_place(values: &mut [f64]) {
    values.iter_mut().for_each(|v| *v = exp(*v));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f64, b: f64) -> f64 {
        (a - b).abs() / (b.abs() * f64::EPSILON)
    }

    #[test]
    fn within_two_ulp_of_libm() {
        let mut worst = 0.0_f64;
        let mut x = -706.9;
        while x < 709.7 {
            for dx in [0.0, 1e-3, 0.3466, 0.5, 0.7] {
                let v = x + dx;
                worst = worst.max(ulps(exp(v), v.exp()));
            }
            x += 0.731;
        }
        for v in [
            0.0,
            1e-300,
            -1e-300,
            1e-17,
            0.5 * std::f64::consts::LN_2,
            1.0,
            -1.0,
        ] {
            worst = worst.max(ulps(exp(v), v.exp()));
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn limits_and_special_values() {
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(-707.5), 0.0);
        assert_eq!(exp(f64::INFINITY), f64::INFINITY);
        assert_eq!(exp(710.0), f64::INFINITY);
        assert!(exp(EXP_OVERFLOW).is_finite());
        assert!(exp(f64::NAN).is_nan());
        assert!(exp(EXP_UNDERFLOW) > 0.0);
    }

    #[test]
    fn slice_form_matches_the_scalar_bits() {
        let mut v: Vec<f64> = (0..1003).map(|i| (i as f64 - 500.0) * 0.917).collect();
        let expected: Vec<u64> = v.iter().map(|x| exp(*x).to_bits()).collect();
        exp_in_place(&mut v);
        let got: Vec<u64> = v.iter().map(|x| x.to_bits()).collect();
        assert_eq!(got, expected);
    }
}
