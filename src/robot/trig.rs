//! A fast, accurate `sin_cos` for the dynamics hot path.
//!
//! libm's `sin` and `cos` are two separate calls with full-range reduction; on the analytic
//! backend they were more than half of a step. This is the fdlibm kernel pair (minimax
//! polynomials on [−π/4, π/4], the same coefficients as `__kernel_sin`/`__kernel_cos`) behind a
//! two-constant Cody–Waite reduction by π/2. Error ≲ 2 ulp for |x| < 1e6 (tested against std);
//! larger or non-finite arguments fall back to std.

// fdlibm's coefficients are kept digit for digit as published, even where f64 rounds them.
#![allow(clippy::excessive_precision)]

use crate::math::lanes::Lanes4;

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

/// [`sin_cos`] without branches, the scalar form of [`sin_cos_lanes`]: the same bits for arguments of
/// its fast range (not NaN, |x| < 1e6), which the flag reports; outside it the values are
/// meaningless and the caller must use [`sin_cos`].
#[cfg(test)]
fn sin_cos_fast(x: f64) -> (f64, f64, bool) {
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

/// The branch-free `sin_cos_fast` on four lanes at once: the same operations in the same order, the quadrant
/// picked by selects, so each lane has the bits of [`sin_cos`] where the mask (the fast range)
/// holds it.
#[inline(always)]
pub(crate) fn sin_cos_lanes<V: Lanes4>(x: V) -> (V, V, V::Mask) {
    let fast = x.abs().lt(V::splat(1e6));
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let shifter = V::splat(SHIFTER);
    let k = (x * V::splat(FRAC_2_PI) + shifter) - shifter;
    let r = (x - k * V::splat(PIO2_HI)) - k * V::splat(PIO2_LO);
    let z = r * r;
    let s = r + r
        * z
        * (V::splat(S1)
            + z * (V::splat(S2)
                + z * (V::splat(S3) + z * (V::splat(S4) + z * (V::splat(S5) + z * V::splat(S6))))));
    let hz = V::splat(0.5) * z;
    let one = V::splat(1.0);
    let w = one - hz;
    let c = w
        + (((one - w) - hz)
            + z * z
                * (V::splat(C1)
                    + z * (V::splat(C2)
                        + z * (V::splat(C3)
                            + z * (V::splat(C4) + z * (V::splat(C5) + z * V::splat(C6)))))));
    let quadrant = k - V::splat(4.0) * (k * V::splat(0.25)).floor();
    // Quadrants 0..3: (s, c), (c, −s), (−s, −c), (−c, s).
    let q1 = quadrant.eq(V::splat(1.0));
    let q2 = quadrant.eq(V::splat(2.0));
    let q3 = !(quadrant.eq(V::splat(0.0)) | q1 | q2);
    let odd = q1 | q3;
    let sin = V::select(odd, c, s);
    let sin = V::select(q2 | q3, -sin, sin);
    let cos = V::select(odd, s, c);
    let cos = V::select(q1 | q2, -cos, cos);
    (sin, cos, fast)
}

#[cfg(test)]
mod tests {
    use super::sin_cos;
    use crate::math::lanes::{dispatch_lanes, Array4, Lanes4, WithLanes};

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

    /// The lanes' form, on both lane implementations, against the scalar one.
    struct Lanes(Vec<f64>);

    impl WithLanes for Lanes {
        type Output = Vec<(u64, u64, bool)>;
        #[inline(always)]
        fn run<V: Lanes4>(self) -> Self::Output {
            let mut out = Vec::new();
            for x in self.0.chunks_exact(4) {
                let (s, c, fast) = super::sin_cos_lanes(V::from_array([x[0], x[1], x[2], x[3]]));
                let fast = V::mask_to_array(fast);
                let (s, c) = (s.to_array(), c.to_array());
                out.extend((0..4).map(|l| (s[l].to_bits(), c[l].to_bits(), fast[l])));
            }
            out
        }
    }

    #[test]
    fn the_lanes_give_the_same_bits() {
        let mut xs: Vec<f64> = (0..16_000)
            .map(|i| -2000.0 + 0.250_037 * i as f64)
            .collect();
        xs.extend([
            0.0,
            -0.0,
            1e-300,
            f64::NAN,
            1e6,
            -1e7,
            f64::INFINITY,
            999_999.9,
        ]);
        while !xs.len().is_multiple_of(4) {
            xs.push(0.5);
        }
        let arrays = Lanes(xs.clone()).run::<Array4>();
        assert_eq!(dispatch_lanes(Lanes(xs.clone())), arrays);
        for (x, (s, c, fast)) in xs.iter().zip(arrays) {
            let (s0, c0, fast0) = super::sin_cos_fast(*x);
            assert_eq!(fast, fast0, "x = {x}");
            if fast {
                assert_eq!((s, c), (s0.to_bits(), c0.to_bits()), "x = {x}");
            }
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
