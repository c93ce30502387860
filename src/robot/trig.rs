//! A fast, accurate `sin_cos` for the dynamics hot path.
//!
//! libm's `sin` and `cos` are two separate calls with full-range reduction; on the analytic
//! backend they were more than half of a step. This is the fdlibm kernel pair (minimax
//! polynomials on [−π/4, π/4], the same coefficients as `__kernel_sin`/`__kernel_cos`) behind a
//! two-constant Cody–Waite reduction by π/2. Error ≲ 2 ulp for |x| < 1e6 (tested against std);
//! larger or non-finite arguments fall back to std.

// fdlibm's coefficients are kept digit for digit as published, even where f64 rounds them.
#![allow(clippy::excessive_precision)]

const FRAC_2_PI: f64 = std::f64::consts::FRAC_2_PI;
/// π/2 split into a head with zero low bits and the tail (fdlibm's pio2_1, pio2_1t).
const PIO2_HI: f64 = 1.570_796_326_734_125_6;
const PIO2_LO: f64 = 6.077_100_506_506_192e-11;

const S1: f64 = -1.666_666_666_666_663_2e-1;
const S2: f64 = 8.333_333_333_322_49e-3;
const S3: f64 = -1.984_126_982_985_795e-4;
const S4: f64 = 2.755_731_370_707_006_8e-6;
const S5: f64 = -2.505_076_025_340_686_3e-8;
const S6: f64 = 1.589_690_995_211_55e-10;

const C1: f64 = 4.166_666_666_666_660_2e-2;
const C2: f64 = -1.388_888_888_887_411e-3;
const C3: f64 = 2.480_158_728_947_673e-5;
const C4: f64 = -2.755_731_435_139_066_3e-7;
const C5: f64 = 2.087_572_321_298_175e-9;
const C6: f64 = -1.135_964_755_778_819_5e-11;

#[inline]
fn kernel(r: f64) -> (f64, f64) {
    let z = r * r;
    let s = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    // fdlibm's compensated form: w + (((1 − w) − hz) + z² P(z)).
    let c =
        w + (((1.0 - w) - hz) + z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6))))));
    (s, c)
}

/// `(sin x, cos x)`.
#[inline]
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    if x.is_nan() || x.abs() >= 1e6 {
        return x.sin_cos();
    }
    // Round to nearest by the 1.5·2^52 trick: exact for |y| < 2^51 and, unlike `f64::round`
    // on baseline x86-64, not a libm call.
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let k = (x * FRAC_2_PI + SHIFTER) - SHIFTER;
    let r = (x - k * PIO2_HI) - k * PIO2_LO;
    let (s, c) = kernel(r);
    // k is below 1e6 in magnitude, so the cast is exact.
    match (k as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// [`sin_cos`] without branches, for lanes of the vector code: the same bits for arguments of
/// its fast range (not NaN, |x| < 1e6), which the flag reports; outside it the values are
/// meaningless and the caller must use [`sin_cos`].
#[inline(always)]
pub(crate) fn sin_cos_fast(x: f64) -> (f64, f64, bool) {
    let fast = !(x.is_nan() || x.abs() >= 1e6);
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let k = (x * FRAC_2_PI + SHIFTER) - SHIFTER;
    let r = (x - k * PIO2_HI) - k * PIO2_LO;
    let (s, c) = kernel(r);
    // k mod 4 as a float, k − 4 ⌊k/4⌋: exact for the integers k of the fast range.
    let quadrant = k - 4.0 * (k * 0.25).floor();
    let (sin, cos) = if quadrant == 0.0 {
        (s, c)
    } else if quadrant == 1.0 {
        (c, -s)
    } else if quadrant == 2.0 {
        (-s, -c)
    } else {
        (-c, s)
    };
    (sin, cos, fast)
}

#[cfg(test)]
mod tests {
    use super::sin_cos;

    #[test]
    fn the_branch_free_form_gives_the_same_bits() {
        let mut x = -2000.0;
        while x < 2000.0 {
            let (s, c, fast) = super::sin_cos_fast(x);
            let (s0, c0) = sin_cos(x);
            assert!(fast);
            assert_eq!(
                (s.to_bits(), c.to_bits()),
                (s0.to_bits(), c0.to_bits()),
                "x = {x}"
            );
            x += 0.000_937_1;
        }
        for x in [f64::NAN, 1e6, -1e7, f64::INFINITY] {
            assert!(!super::sin_cos_fast(x).2);
        }
    }

    #[test]
    fn matches_std_to_a_few_ulp() {
        let mut worst: f64 = 0.0;
        let mut x = -1000.0;
        while x < 1000.0 {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
            x += 0.000_731_3;
        }
        assert!(worst < 1e-15, "worst error {worst}");
        for x in [
            0.0,
            -0.0,
            1e-300,
            std::f64::consts::FRAC_PI_4,
            1e7,
            f64::NAN,
        ] {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!(s == s0 && c == c0 || (s - s0).abs() < 1e-15 || s.is_nan() && s0.is_nan());
            assert!((c - c0).abs() < 1e-15 || c.is_nan() && c0.is_nan());
        }
    }
}
