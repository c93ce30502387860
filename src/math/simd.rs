//! Small dense kernels written so that the compiler vectorises them, and a run-time switch to
//! AVX2 for the hot loops.
//!
//! Reductions keep sixteen partial sums in a fixed order, so that the adds do not wait on each
//! other: `dot`, `weighted_dot` and `sum` as four four-lane values (AVX2 registers where the
//! CPU has AVX2), the others as arrays left to the vectoriser.
//! `dispatch` runs a closure compiled for AVX2 when the CPU has it; no fused multiply-add is
//! enabled, so both paths give the same bits (tested).

use crate::math::lanes::{dispatch_lanes, Lanes4, WithLanes};

/// Runs `f`, compiled for AVX2 where the CPU supports it. Hot loops inside `f` (inlined into
/// it) then use 256-bit vectors; results are identical either way.
#[inline(always)]
pub(crate) fn dispatch<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: `run_avx2` only requires AVX2, which the CPU was just found to have.
            #[allow(unsafe_code)]
            return unsafe { run_avx2(f) };
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
#[target_feature(enable = "avx2")]
unsafe fn run_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

const LANES: usize = 16;

/// The sixteen entries of a chunk as four [`Lanes4`] values, value q from entries 4q..4q + 4.
#[inline(always)]
fn load16<V: Lanes4>(chunk: &[f64]) -> [V; 4] {
    std::array::from_fn(|q| V::from_slice(&chunk[4 * q..]))
}

/// Four [`Lanes4`] values as the sixteen partial sums, lane `4q + l` from value q's lane l.
#[inline(always)]
fn store16<V: Lanes4>(acc: [V; 4]) -> [f64; LANES] {
    let parts = acc.map(V::to_array);
    std::array::from_fn(|l| parts[l / 4][l % 4])
}

// The reductions' sixteen partial sums as four `Lanes4` values: left to the vectoriser, the
// sixteen-entry arrays were compiled to 128-bit operations (half an AVX2 register). Each
// partial sum runs the array loop's IEEE operations in its order, so the bits are the same.

/// The partial sums of `Σ aᵢ bᵢ` over whole chunks of sixteen.
struct Dot<'a>(&'a [f64], &'a [f64]);

impl WithLanes for Dot<'_> {
    type Output = [f64; LANES];
    #[inline(always)]
    fn run<V: Lanes4>(self) -> [f64; LANES] {
        let mut acc = [V::splat(0.0); 4];
        for (x, y) in self.0.chunks_exact(LANES).zip(self.1.chunks_exact(LANES)) {
            let (x, y) = (load16::<V>(x), load16::<V>(y));
            for q in 0..4 {
                acc[q] = acc[q] + x[q] * y[q];
            }
        }
        store16(acc)
    }
}

/// The partial sums of `Σ wᵢ aᵢ bᵢ` over whole chunks of sixteen.
struct WeightedDot<'a>(&'a [f64], &'a [f64], &'a [f64]);

impl WithLanes for WeightedDot<'_> {
    type Output = [f64; LANES];
    #[inline(always)]
    fn run<V: Lanes4>(self) -> [f64; LANES] {
        let mut acc = [V::splat(0.0); 4];
        for ((w, x), y) in self
            .0
            .chunks_exact(LANES)
            .zip(self.1.chunks_exact(LANES))
            .zip(self.2.chunks_exact(LANES))
        {
            let (w, x, y) = (load16::<V>(w), load16::<V>(x), load16::<V>(y));
            for q in 0..4 {
                acc[q] = acc[q] + w[q] * x[q] * y[q];
            }
        }
        store16(acc)
    }
}

/// The partial sums of `Σ aᵢ` over whole chunks of sixteen.
struct Sum<'a>(&'a [f64]);

impl WithLanes for Sum<'_> {
    type Output = [f64; LANES];
    #[inline(always)]
    fn run<V: Lanes4>(self) -> [f64; LANES] {
        let mut acc = [V::splat(0.0); 4];
        for x in self.0.chunks_exact(LANES) {
            let x = load16::<V>(x);
            for q in 0..4 {
                acc[q] = acc[q] + x[q];
            }
        }
        store16(acc)
    }
}

/// Pairwise sum of the partial sums (a fixed order).
#[inline(always)]
fn fold_lanes(acc: [f64; LANES]) -> f64 {
    let mut half = [0.0; LANES / 2];
    for l in 0..LANES / 2 {
        half[l] = acc[l] + acc[l + LANES / 2];
    }
    let mut quarter = [0.0; LANES / 4];
    for l in 0..LANES / 4 {
        quarter[l] = half[l] + half[l + LANES / 4];
    }
    (quarter[0] + quarter[2]) + (quarter[1] + quarter[3])
}

/// `Σ aᵢ bᵢ` with sixteen partial sums.
///
/// # Panics
/// When the slices differ in length (a silent truncation would hide the caller's bug).
#[inline(always)]
#[must_use]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "simd::dot: slices of different lengths");
    let n = a.len();
    let acc = dispatch_lanes(Dot(a, b));
    let tail = n - n % LANES;
    let mut rest = 0.0;
    for i in tail..n {
        rest += a[i] * b[i];
    }
    fold_lanes(acc) + rest
}

/// `Σ wᵢ aᵢ bᵢ` with sixteen partial sums.
///
/// # Panics
/// When the slices differ in length.
#[inline(always)]
#[must_use]
pub fn weighted_dot(w: &[f64], a: &[f64], b: &[f64]) -> f64 {
    assert!(
        w.len() == a.len() && a.len() == b.len(),
        "simd::weighted_dot: slices of different lengths"
    );
    let n = w.len();
    let acc = dispatch_lanes(WeightedDot(w, a, b));
    let tail = n - n % LANES;
    let mut rest = 0.0;
    for i in tail..n {
        rest += w[i] * a[i] * b[i];
    }
    fold_lanes(acc) + rest
}

/// `Σ aᵢ` with sixteen partial sums.
#[inline(always)]
#[must_use]
pub fn sum(a: &[f64]) -> f64 {
    let acc = dispatch_lanes(Sum(a));
    let rest: f64 = a[a.len() - a.len() % LANES..].iter().sum();
    fold_lanes(acc) + rest
}

/// The largest entry (`-inf` for an empty slice; NaN entries are ignored), with sixteen lanes.
#[inline(always)]
#[must_use]
pub fn max(a: &[f64]) -> f64 {
    let mut acc = [f64::NEG_INFINITY; LANES];
    for x in a.chunks_exact(LANES) {
        for l in 0..LANES {
            acc[l] = acc[l].max(x[l]);
        }
    }
    let rest = a[a.len() - a.len() % LANES..]
        .iter()
        .fold(f64::NEG_INFINITY, |m, v| m.max(*v));
    acc.iter().fold(rest, |m, v| m.max(*v))
}

/// `maxᵢ |aᵢ − bᵢ|` (0 for empty slices), with sixteen lanes.
///
/// # Panics
/// When the slices differ in length.
#[inline(always)]
#[must_use]
pub fn max_abs_difference(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(
        a.len(),
        b.len(),
        "simd::max_abs_difference: slices of different lengths"
    );
    let n = a.len();
    let mut acc = [0.0_f64; LANES];
    for (x, y) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for l in 0..LANES {
            acc[l] = acc[l].max((x[l] - y[l]).abs());
        }
    }
    let tail = n - n % LANES;
    let rest = (tail..n).fold(0.0_f64, |m, i| m.max((a[i] - b[i]).abs()));
    acc.iter().fold(rest, |m, v| m.max(*v))
}

/// Whether every entry is finite (no NaN, no ±∞): `x·0` is 0 exactly for finite x and NaN
/// otherwise, so one vectorised sum answers it.
#[inline(always)]
#[must_use]
pub fn all_finite(a: &[f64]) -> bool {
    let mut acc = [0.0; LANES];
    for x in a.chunks_exact(LANES) {
        for l in 0..LANES {
            acc[l] += x[l] * 0.0;
        }
    }
    let rest: f64 = a[a.len() - a.len() % LANES..].iter().map(|x| x * 0.0).sum();
    fold_lanes(acc) + rest == 0.0
}

/// `y ← y + α x`.
///
/// # Panics
/// When the slices differ in length.
#[inline(always)]
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    assert_eq!(x.len(), y.len(), "simd::axpy: slices of different lengths");
    for (y, x) in y.iter_mut().zip(x) {
        *y += alpha * x;
    }
}

#[cfg(test)]
mod tests {
    #[test]
    #[should_panic(expected = "different lengths")]
    fn dot_refuses_slices_of_different_lengths() {
        let _ = super::dot(&[1.0, 2.0], &[1.0]);
    }

    #[test]
    #[should_panic(expected = "different lengths")]
    fn weighted_dot_refuses_slices_of_different_lengths() {
        let _ = super::weighted_dot(&[1.0], &[1.0, 2.0], &[1.0, 2.0]);
    }

    #[test]
    #[should_panic(expected = "different lengths")]
    fn axpy_refuses_slices_of_different_lengths() {
        super::axpy(1.0, &[1.0], &mut [1.0, 2.0]);
    }

    use super::*;

    #[test]
    fn kernels_match_naive_sums() {
        for n in [0, 1, 3, 4, 5, 17, 40] {
            let a: Vec<f64> = (0..n).map(|i| i as f64 * 0.5 - 1.0).collect();
            let b: Vec<f64> = (0..n).map(|i| 2.0 - i as f64 * 0.25).collect();
            let w: Vec<f64> = (0..n).map(|i| 1.0 + i as f64).collect();
            let naive: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert!((dot(&a, &b) - naive).abs() < 1e-12);
            let naive: f64 = (0..n).map(|i| w[i] * a[i] * b[i]).sum();
            assert!((weighted_dot(&w, &a, &b) - naive).abs() < 1e-12);
            assert!((sum(&a) - a.iter().sum::<f64>()).abs() < 1e-12);
            let naive = a.iter().fold(f64::NEG_INFINITY, |m, v| m.max(*v));
            assert_eq!(max(&a), naive);
            let naive = a
                .iter()
                .zip(&b)
                .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()));
            assert_eq!(max_abs_difference(&a, &b), naive);
            let mut y = b.clone();
            axpy(2.0, &a, &mut y);
            assert!(y
                .iter()
                .zip(&a)
                .zip(&b)
                .all(|((y, a), b)| *y == b + 2.0 * a));
        }
    }

    #[test]
    fn reductions_have_the_same_bits_on_every_lane_implementation() {
        use crate::math::lanes::Array4;
        let v = |seed: f64| -> Vec<f64> {
            (0..1003)
                .map(|i| ((i as f64 + seed) * 0.618_033_988_75).fract() * 2.0 - 1.0)
                .collect()
        };
        let (w, a, b) = (v(0.1), v(0.2), v(0.3));
        let bits = |x: [f64; LANES]| x.map(f64::to_bits);
        assert_eq!(
            bits(dispatch_lanes(Dot(&a, &b))),
            bits(Dot(&a, &b).run::<Array4>())
        );
        assert_eq!(
            bits(dispatch_lanes(WeightedDot(&w, &a, &b))),
            bits(WeightedDot(&w, &a, &b).run::<Array4>())
        );
        assert_eq!(bits(dispatch_lanes(Sum(&a))), bits(Sum(&a).run::<Array4>()));
        // The array lanes are the sixteen-entry loop the reductions were written as.
        let mut acc = [0.0; LANES];
        for ((w, x), y) in w
            .chunks_exact(LANES)
            .zip(a.chunks_exact(LANES))
            .zip(b.chunks_exact(LANES))
        {
            for l in 0..LANES {
                acc[l] += w[l] * x[l] * y[l];
            }
        }
        assert_eq!(bits(acc), bits(WeightedDot(&w, &a, &b).run::<Array4>()));
    }

    #[test]
    fn finite_check_finds_every_kind_of_bad_value() {
        let mut v = vec![1e308; 37];
        assert!(all_finite(&v) && all_finite(&[]));
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for at in [0, 15, 16, 36] {
                v[at] = bad;
                assert!(!all_finite(&v), "{bad} at {at}");
                v[at] = -1e308;
            }
        }
    }

    #[test]
    fn dispatch_gives_the_baseline_bits() {
        let v: Vec<f64> = (0..1001).map(|i| (i as f64 - 500.0) * 0.731).collect();
        let baseline: Vec<u64> = v.iter().map(|x| super::super::exp(*x).to_bits()).collect();
        let dispatched: Vec<u64> = dispatch(
            #[inline(always)]
            || {
                let mut w = v.clone();
                super::super::exp_in_place(&mut w);
                w.iter().map(|x| x.to_bits()).collect()
            },
        );
        assert_eq!(dispatched, baseline);
        let d = dispatch(
            #[inline(always)]
            || dot(&v, &v),
        );
        assert_eq!(d.to_bits(), dot(&v, &v).to_bits());
    }
}
