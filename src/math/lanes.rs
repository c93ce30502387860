//! Four f64 lanes as one value, for code that runs the same scalar arithmetic on four
//! independent inputs: [`Lanes4`] is implemented by an AVX register (chosen at run time when
//! the CPU has AVX2, through [`dispatch_lanes`]) and by a plain array (every other CPU).
//!
//! Every operation is the IEEE operation of each lane (add, subtract, multiply, divide, floor,
//! compare, select, sign changes), with no fused multiply-add, so a lane computes exactly the
//! bits the same scalar expression computes, on either implementation (tested). The operators
//! take the place of the scalar ones one for one; the order of operations is the caller's.

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

/// Four f64 lanes with lane-wise IEEE arithmetic (see the module documentation).
pub(crate) trait Lanes4:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// A lane-wise condition.
    type Mask: Copy
        + BitAnd<Output = Self::Mask>
        + BitOr<Output = Self::Mask>
        + Not<Output = Self::Mask>;
    /// `x` in every lane.
    fn splat(x: f64) -> Self;
    /// Lane `l` from `a[l]`.
    fn from_array(a: [f64; 4]) -> Self;
    /// The lanes as an array.
    fn to_array(self) -> [f64; 4];
    /// Lane `l` from `x[l]`: the first four entries of `x`.
    ///
    /// # Panics
    /// When `x` has fewer than four entries.
    #[inline(always)]
    fn from_slice(x: &[f64]) -> Self {
        Self::from_array(x[..4].try_into().expect("four lanes"))
    }
    /// `|x|` (the sign bit cleared, as `f64::abs`).
    fn abs(self) -> Self;
    /// `⌊x⌋`, as `f64::floor`.
    fn floor(self) -> Self;
    /// `self < other`, false where either is NaN.
    fn lt(self, other: Self) -> Self::Mask;
    /// `self > other`, false where either is NaN.
    fn gt(self, other: Self) -> Self::Mask;
    /// `self == other`, false where either is NaN.
    fn eq(self, other: Self) -> Self::Mask;
    /// `a` where `mask`, else `b`.
    fn select(mask: Self::Mask, a: Self, b: Self) -> Self;
    /// Which lanes hold the mask.
    fn mask_to_array(mask: Self::Mask) -> [bool; 4];

    /// `f64::clamp(self, min, max)` lane by lane (for `min ≤ max`): NaN stays NaN.
    #[inline(always)]
    fn clamp(self, min: Self, max: Self) -> Self {
        let x = Self::select(self.lt(min), min, self);
        Self::select(x.gt(max), max, x)
    }

    /// `f64::max(self, 0.0)` for a `self` that is not −0: NaN gives 0.
    #[inline(always)]
    fn max_zero(self) -> Self {
        let zero = Self::splat(0.0);
        Self::select(self.gt(zero), self, zero)
    }

    /// Whether each lane is finite (not NaN, not ±∞).
    #[inline(always)]
    fn is_finite(self) -> Self::Mask {
        self.abs().lt(Self::splat(f64::INFINITY))
    }
}

/// Code generic over the lanes, run by [`dispatch_lanes`] on the best implementation.
pub(crate) trait WithLanes {
    /// What the code returns.
    type Output;
    /// Runs the code on lanes `V`; inline it (`#[inline(always)]`) so that it is compiled for the
    /// implementation's instruction set.
    fn run<V: Lanes4>(self) -> Self::Output;
}

/// Runs `f` on AVX registers where the CPU has AVX2, else on arrays; the results are the same.
#[inline(always)]
pub(crate) fn dispatch_lanes<F: WithLanes>(f: F) -> F::Output {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: `run_avx2` only requires AVX2, which the CPU was just found to have.
            #[allow(unsafe_code)]
            return unsafe { avx::run_avx2(f) };
        }
    }
    f.run::<Array4>()
}

/// The portable lanes: an array, each operation a loop over the lanes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Array4([f64; 4]);

macro_rules! array_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl $trait for Array4 {
            type Output = Self;
            #[inline(always)]
            fn $method(self, o: Self) -> Self {
                Array4([
                    self.0[0] $op o.0[0],
                    self.0[1] $op o.0[1],
                    self.0[2] $op o.0[2],
                    self.0[3] $op o.0[3],
                ])
            }
        }
    };
}
array_op!(Add, add, +);
array_op!(Sub, sub, -);
array_op!(Mul, mul, *);
array_op!(Div, div, /);

impl Neg for Array4 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Array4(self.0.map(|x| -x))
    }
}

/// The portable lanes' condition.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Mask4([bool; 4]);

impl BitAnd for Mask4 {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        Mask4(std::array::from_fn(|l| self.0[l] & o.0[l]))
    }
}

impl BitOr for Mask4 {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        Mask4(std::array::from_fn(|l| self.0[l] | o.0[l]))
    }
}

impl Not for Mask4 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        Mask4(self.0.map(|m| !m))
    }
}

impl Lanes4 for Array4 {
    type Mask = Mask4;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Array4([x; 4])
    }
    #[inline(always)]
    fn from_array(a: [f64; 4]) -> Self {
        Array4(a)
    }
    #[inline(always)]
    fn to_array(self) -> [f64; 4] {
        self.0
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Array4(self.0.map(f64::abs))
    }
    #[inline(always)]
    fn floor(self) -> Self {
        Array4(self.0.map(f64::floor))
    }
    #[inline(always)]
    fn lt(self, o: Self) -> Mask4 {
        Mask4(std::array::from_fn(|l| self.0[l] < o.0[l]))
    }
    #[inline(always)]
    fn gt(self, o: Self) -> Mask4 {
        Mask4(std::array::from_fn(|l| self.0[l] > o.0[l]))
    }
    #[inline(always)]
    fn eq(self, o: Self) -> Mask4 {
        Mask4(std::array::from_fn(|l| self.0[l] == o.0[l]))
    }
    #[inline(always)]
    fn select(mask: Mask4, a: Self, b: Self) -> Self {
        Array4(std::array::from_fn(
            |l| if mask.0[l] { a.0[l] } else { b.0[l] },
        ))
    }
    #[inline(always)]
    fn mask_to_array(mask: Mask4) -> [bool; 4] {
        mask.0
    }
}

/// The AVX lanes. Only [`dispatch_lanes`] names the type, after it found AVX2: every
/// intrinsic below runs on a CPU that has it.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx {
    use super::{Lanes4, WithLanes};
    use std::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_and_pd, _mm256_andnot_pd, _mm256_blendv_pd, _mm256_cmp_pd,
        _mm256_div_pd, _mm256_loadu_pd, _mm256_movemask_pd, _mm256_mul_pd, _mm256_or_pd,
        _mm256_round_pd, _mm256_set1_pd, _mm256_storeu_pd, _mm256_sub_pd, _mm256_xor_pd,
        _CMP_EQ_OQ, _CMP_GT_OQ, _CMP_LT_OQ, _MM_FROUND_NO_EXC, _MM_FROUND_TO_NEG_INF,
    };
    use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

    /// Runs `f` on AVX lanes, compiled for AVX2.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn run_avx2<F: WithLanes>(f: F) -> F::Output {
        f.run::<Avx4>()
    }

    /// Four f64 lanes in one AVX register.
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct Avx4(__m256d);

    /// An AVX condition: all bits set in the lanes that hold it.
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct AvxMask(__m256d);

    // SAFETY (every `unsafe` block below): the CPU has AVX2, see the type's documentation.
    macro_rules! avx_op {
        ($trait:ident, $method:ident, $intrinsic:ident, $ty:ident) => {
            impl $trait for $ty {
                type Output = Self;
                #[inline(always)]
                fn $method(self, o: Self) -> Self {
                    $ty(unsafe { $intrinsic(self.0, o.0) })
                }
            }
        };
    }
    avx_op!(Add, add, _mm256_add_pd, Avx4);
    avx_op!(Sub, sub, _mm256_sub_pd, Avx4);
    avx_op!(Mul, mul, _mm256_mul_pd, Avx4);
    avx_op!(Div, div, _mm256_div_pd, Avx4);
    avx_op!(BitAnd, bitand, _mm256_and_pd, AvxMask);
    avx_op!(BitOr, bitor, _mm256_or_pd, AvxMask);

    impl Neg for Avx4 {
        type Output = Self;
        #[inline(always)]
        fn neg(self) -> Self {
            // The sign bit flipped, as scalar negation does (not 0 − x, which loses −0).
            Avx4(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
        }
    }

    impl Not for AvxMask {
        type Output = Self;
        #[inline(always)]
        fn not(self) -> Self {
            let ones = f64::from_bits(u64::MAX);
            AvxMask(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(ones)) })
        }
    }

    impl Lanes4 for Avx4 {
        type Mask = AvxMask;
        #[inline(always)]
        fn splat(x: f64) -> Self {
            Avx4(unsafe { _mm256_set1_pd(x) })
        }
        #[inline(always)]
        fn from_array(a: [f64; 4]) -> Self {
            Avx4(unsafe { _mm256_loadu_pd(a.as_ptr()) })
        }
        #[inline(always)]
        fn to_array(self) -> [f64; 4] {
            let mut out = [0.0; 4];
            unsafe { _mm256_storeu_pd(out.as_mut_ptr(), self.0) };
            out
        }
        #[inline(always)]
        fn abs(self) -> Self {
            Avx4(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) })
        }
        #[inline(always)]
        fn floor(self) -> Self {
            Avx4(unsafe {
                _mm256_round_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(self.0)
            })
        }
        #[inline(always)]
        fn lt(self, o: Self) -> AvxMask {
            AvxMask(unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, o.0) })
        }
        #[inline(always)]
        fn gt(self, o: Self) -> AvxMask {
            AvxMask(unsafe { _mm256_cmp_pd::<_CMP_GT_OQ>(self.0, o.0) })
        }
        #[inline(always)]
        fn eq(self, o: Self) -> AvxMask {
            AvxMask(unsafe { _mm256_cmp_pd::<_CMP_EQ_OQ>(self.0, o.0) })
        }
        #[inline(always)]
        fn select(mask: AvxMask, a: Self, b: Self) -> Self {
            Avx4(unsafe { _mm256_blendv_pd(b.0, a.0, mask.0) })
        }
        #[inline(always)]
        fn mask_to_array(mask: AvxMask) -> [bool; 4] {
            let bits = unsafe { _mm256_movemask_pd(mask.0) };
            [bits & 1 != 0, bits & 2 != 0, bits & 4 != 0, bits & 8 != 0]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const VALUES: [[f64; 4]; 3] = [
        [0.0, -0.0, 1.5, -2.25],
        [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e-310],
        [3.7, -3.7, 1e300, -1e-300],
    ];

    /// Every operation on every pair of `VALUES`, as bits.
    struct AllOps;

    impl WithLanes for AllOps {
        type Output = Vec<u64>;
        #[inline(always)]
        fn run<V: Lanes4>(self) -> Vec<u64> {
            let mut out = Vec::new();
            for a in &VALUES {
                for b in &VALUES {
                    let (x, y) = (V::from_array(*a), V::from_array(*b));
                    let m = x.lt(y) | (x.eq(y) & !x.gt(y));
                    let two = V::splat(2.0);
                    let values = [
                        x + y,
                        x - y,
                        x * y,
                        x / y,
                        -x,
                        x.abs(),
                        x.floor(),
                        V::select(m, x, y),
                        x.clamp(-two, two),
                        x.max_zero(),
                    ];
                    for v in values {
                        out.extend(v.to_array().map(f64::to_bits));
                    }
                    out.extend(V::mask_to_array(x.is_finite()).map(u64::from));
                }
            }
            out
        }
    }

    #[test]
    fn both_implementations_give_the_scalar_bits() {
        let mut scalar = Vec::new();
        let ops: [&dyn Fn(f64, f64) -> f64; 10] = [
            &|x, y| x + y,
            &|x, y| x - y,
            &|x, y| x * y,
            &|x, y| x / y,
            &|x, _| -x,
            &|x, _| x.abs(),
            &|x, _| x.floor(),
            &|x, y| if x <= y { x } else { y },
            &|x, _| x.clamp(-2.0, 2.0),
            // f64::max may give either zero for −0; max_zero gives +0 there.
            &|x, _| if x == 0.0 { 0.0 } else { x.max(0.0) },
        ];
        for a in &VALUES {
            for b in &VALUES {
                for f in ops {
                    scalar.extend((0..4).map(|l| f(a[l], b[l]).to_bits()));
                }
                scalar.extend(a.map(|x| u64::from(x.is_finite())));
            }
        }
        let arrays = AllOps.run::<Array4>();
        assert_eq!(dispatch_lanes(AllOps), arrays);
        for (k, (s, v)) in scalar.iter().zip(&arrays).enumerate() {
            assert_eq!(s, v, "entry {k}");
        }
        assert_eq!(scalar.len(), arrays.len());
    }
}
