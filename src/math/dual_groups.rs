//! The dual's group terms evaluated group by group: the general path (any group sizes), with
//! one fused kernel per multiplier count up to four.

use nalgebra::{DMatrix, DVector};

use super::DualProblem;
use crate::math::lanes::{dispatch_lanes, Lanes4, WithLanes};
use crate::math::{exp_in_place, simd};

impl DualProblem {
    /// Adds every group's term to the value, gradient and (upper) Hessian, group by group.
    #[inline(always)]
    pub(super) fn accumulate_groups(
        &self,
        eta: f64,
        offsets: &[f64],
        value: &mut f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) -> Option<()> {
        let m = self.multipliers();
        // Per group, offsets are taken relative to the atom with the largest exponent and the
        // moments are centred (two passes): near convergence η is often 1e-7 of the reward
        // scale, and raw second moments would cancel to zero. Every pass runs down contiguous
        // memory with independent partial sums, so it vectorises.
        let longest = self
            .groups
            .iter()
            .map(|g| g.end - g.start)
            .max()
            .unwrap_or(0);
        // Refilled group by group (never zero-filled: a zeroed buffer of the gating's 10,000
        // atoms at every evaluation was 6 % of an LHiREPS-EM update).
        let mut weight = Vec::with_capacity(longest);
        // Scratch of the general passes (more than four multipliers) only.
        let general = if m > 4 { longest } else { 0 };
        let mut gap = vec![0.0; general];
        let mut weighted_gap = vec![0.0; general];
        let mut centred = vec![0.0; general * m];
        let mut mean_j = vec![0.0; m];
        let mut cov_cj = vec![0.0; m];
        let mut cov_jj = vec![0.0; m * m];
        for g in &self.groups {
            let len = g.end - g.start;
            let base = &self.base[g.start..g.end];
            let group_offsets = &offsets[g.start..g.end];
            weight.clear();
            weight.extend(base.iter().zip(group_offsets).map(|(b, c)| b + c / eta));
            let w = &mut weight[..];
            // The largest exponent by a vectorised maximum, then its first position (a
            // compare-and-select scan would be one long dependency chain).
            let top_value = simd::max(w);
            if top_value == f64::NEG_INFINITY {
                continue; // a group without mass contributes nothing
            }
            if !top_value.is_finite() {
                return None;
            }
            let top = w.iter().position(|e| *e == top_value).unwrap_or(0);
            let reference = group_offsets[top];
            let columns = |a: usize| &self.column(a)[g.start..g.end];
            let moments = GroupMoments {
                mean_j: &mut mean_j,
                cov_cj: &mut cov_cj,
                cov_jj: &mut cov_jj,
            };
            // Up to four multipliers (every learner here) take one fused kernel; more take the
            // general passes.
            let (total, mean_d, var_c) = match m {
                0 => fused_moments::<0>(w, top_value, group_offsets, reference, [], moments),
                1 => fused_moments(
                    w,
                    top_value,
                    group_offsets,
                    reference,
                    [columns(0)],
                    moments,
                ),
                2 => fused_moments(
                    w,
                    top_value,
                    group_offsets,
                    reference,
                    [columns(0), columns(1)],
                    moments,
                ),
                3 => fused_moments(
                    w,
                    top_value,
                    group_offsets,
                    reference,
                    [columns(0), columns(1), columns(2)],
                    moments,
                ),
                4 => fused_moments(
                    w,
                    top_value,
                    group_offsets,
                    reference,
                    [columns(0), columns(1), columns(2), columns(3)],
                    moments,
                ),
                _ => {
                    w.iter_mut().for_each(|e| *e -= top_value);
                    exp_in_place(w);
                    let total = simd::sum(w);
                    w.iter_mut().for_each(|x| *x /= total);
                    let w = &weight[..len];
                    let d = &mut gap[..len];
                    for (d, c) in d.iter_mut().zip(group_offsets) {
                        *d = c - reference;
                    }
                    let mean_d = simd::dot(w, d);
                    for (a, mj) in mean_j.iter_mut().enumerate() {
                        *mj = simd::dot(w, columns(a));
                    }
                    d.iter_mut().for_each(|d| *d -= mean_d);
                    let d = &gap[..len];
                    let wd = &mut weighted_gap[..len];
                    for ((x, w), d) in wd.iter_mut().zip(w).zip(d) {
                        *x = w * d;
                    }
                    let wd = &weighted_gap[..len];
                    let var_c = simd::dot(wd, d);
                    for (a, mj) in mean_j.iter().enumerate() {
                        for (x, j) in centred[a * len..(a + 1) * len].iter_mut().zip(columns(a)) {
                            *x = j - mj;
                        }
                    }
                    for a in 0..m {
                        let ca = &centred[a * len..(a + 1) * len];
                        cov_cj[a] = simd::dot(wd, ca);
                        for b in a..m {
                            let cb = &centred[b * len..(b + 1) * len];
                            cov_jj[a * m + b] = simd::weighted_dot(w, ca, cb);
                        }
                    }
                    (total, mean_d, var_c)
                }
            };
            // LSE_k(m_k + (c_k − c_ref)/η) = m_top + log Σ.
            let lse = base[top] + total.ln();
            if !lse.is_finite() {
                return None;
            }
            let pi = g.weight;
            // η·LSE(m + c/η) = c_ref + η·LSE(m + (c − c_ref)/η).
            *value += pi * (reference + eta * (lse - g.log_norm));
            gradient[0] += pi * (lse - g.log_norm - mean_d / eta);
            hessian[(0, 0)] += pi * var_c / (eta * eta * eta);
            for a in 0..m {
                gradient[a + 1] += pi * mean_j[a];
                hessian[(0, a + 1)] -= pi * cov_cj[a] / (eta * eta);
                for b in a..m {
                    hessian[(a + 1, b + 1)] += pi * cov_jj[a * m + b] / eta;
                }
            }
        }
        Some(())
    }
}

/// Where a group's first moments and centred second moments go (normalised by the weights).
struct GroupMoments<'a> {
    mean_j: &'a mut [f64],
    cov_cj: &'a mut [f64],
    /// Upper triangle, row-major m × m.
    cov_jj: &'a mut [f64],
}

/// One group's weights and moments in two fused passes, for M multipliers.
///
/// On entry `weight` holds the exponents eₖ; on exit the unnormalised weights
/// wₖ = exp(eₖ − e_top). Returns (Σw, mean of c − c_ref, variance of c). Blocks of four atoms
/// with four partial sums per moment keep the adds independent; the partial sums are
/// [`Lanes4`] values, so each block is one vector operation per moment (left to the
/// vectoriser, the M = 3 kernel of HiREPS's dual ran lane by lane: four scalar operations per
/// moment and block). Every lane runs the scalar expression's IEEE operations in its order, so
/// the bits are those of the array loop.
#[inline(always)]
fn fused_moments<const M: usize>(
    weight: &mut [f64],
    top_value: f64,
    offsets: &[f64],
    reference: f64,
    columns: [&[f64]; M],
    out: GroupMoments<'_>,
) -> (f64, f64, f64) {
    let len = weight.len();
    weight.iter_mut().for_each(|e| *e -= top_value);
    exp_in_place(weight);
    dispatch_lanes(FusedMoments::<M> {
        weight,
        offsets: &offsets[..len],
        reference,
        columns: std::array::from_fn(|a| &columns[a][..len]),
        out,
    })
}

/// The two passes of [`fused_moments`] after the exponentials, generic over the lanes.
struct FusedMoments<'a, const M: usize> {
    weight: &'a [f64],
    offsets: &'a [f64],
    reference: f64,
    columns: [&'a [f64]; M],
    out: GroupMoments<'a>,
}

/// Lanes `4b..4b + 4` of `x`.
#[inline(always)]
fn block<V: Lanes4>(x: &[f64], b: usize) -> V {
    V::from_slice(&x[b * W..])
}

/// Atoms per block: the lanes of [`Lanes4`].
const W: usize = 4;

impl<const M: usize> WithLanes for FusedMoments<'_, M> {
    type Output = (f64, f64, f64);

    // Index loops over multipliers are the shape of the moments' formulas.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn run<V: Lanes4>(self) -> (f64, f64, f64) {
        let Self {
            weight,
            offsets,
            reference,
            columns,
            out,
        } = self;
        let len = weight.len();
        let blocks = len / W;
        let tail = blocks * W;
        let zero = V::splat(0.0);
        let reference_lanes = V::splat(reference);
        let (mut s0, mut s1, mut sj) = (zero, zero, [zero; M]);
        for b in 0..blocks {
            let (w, c) = (block::<V>(weight, b), block::<V>(offsets, b));
            s0 = s0 + w;
            s1 = s1 + w * (c - reference_lanes);
            for a in 0..M {
                sj[a] = sj[a] + w * block::<V>(columns[a], b);
            }
        }
        let (mut s0, mut s1) = (s0.to_array(), s1.to_array());
        let mut sj = sj.map(V::to_array);
        for k in tail..len {
            s0[0] += weight[k];
            s1[0] += weight[k] * (offsets[k] - reference);
            for a in 0..M {
                sj[a][0] += weight[k] * columns[a][k];
            }
        }
        let lanes = |x: [f64; W]| (x[0] + x[1]) + (x[2] + x[3]);
        let total = lanes(s0);
        let mean_d = lanes(s1) / total;
        let mut mean_j = [0.0; M];
        for a in 0..M {
            mean_j[a] = lanes(sj[a]) / total;
            out.mean_j[a] = mean_j[a];
        }
        let mean_d_lanes = V::splat(mean_d);
        let mean_j_lanes = mean_j.map(V::splat);
        let (mut var, mut cross, mut second) = (zero, [zero; M], [[zero; M]; M]);
        for b in 0..blocks {
            let (w, c) = (block::<V>(weight, b), block::<V>(offsets, b));
            let dc = c - reference_lanes - mean_d_lanes;
            let wd = w * dc;
            var = var + wd * dc;
            let cj: [V; M] = std::array::from_fn(|a| block::<V>(columns[a], b) - mean_j_lanes[a]);
            for a in 0..M {
                cross[a] = cross[a] + wd * cj[a];
            }
            for a in 0..M {
                for bb in a..M {
                    second[a][bb] = second[a][bb] + w * cj[a] * cj[bb];
                }
            }
        }
        let mut var = var.to_array();
        let mut cross = cross.map(V::to_array);
        let mut second = second.map(|row| row.map(V::to_array));
        for k in tail..len {
            let w = weight[k];
            let dc = offsets[k] - reference - mean_d;
            var[0] += w * dc * dc;
            let cj: [f64; M] = std::array::from_fn(|a| columns[a][k] - mean_j[a]);
            for a in 0..M {
                cross[a][0] += w * dc * cj[a];
                for bb in a..M {
                    second[a][bb][0] += w * cj[a] * cj[bb];
                }
            }
        }
        for a in 0..M {
            out.cov_cj[a] = lanes(cross[a]) / total;
            for b in a..M {
                out.cov_jj[a * M + b] = lanes(second[a][b]) / total;
            }
        }
        (total, mean_d, lanes(var) / total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::lanes::Array4;

    /// The moments of `len` atoms with M columns, on the lanes `dispatch_lanes` picks and on
    /// arrays: the two must agree bit for bit (the AVX path is the array loop's arithmetic).
    fn both<const M: usize>(len: usize) -> [Vec<u64>; 2] {
        let values = |seed: f64| -> Vec<f64> {
            (0..len)
                .map(|i| ((i as f64 + seed) * 0.618_033_988_75).fract() * 3.0 - 1.5)
                .collect()
        };
        let weight: Vec<f64> = values(0.1).iter().map(|e| e.exp()).collect();
        let offsets = values(0.2);
        let data: Vec<Vec<f64>> = (0..M).map(|a| values(0.3 + a as f64)).collect();
        let run = |avx: bool| {
            let (mut mean_j, mut cov_cj, mut cov_jj) =
                (vec![0.0; M], vec![0.0; M], vec![0.0; M * M]);
            let moments = FusedMoments::<M> {
                weight: &weight,
                offsets: &offsets,
                reference: offsets[0],
                columns: std::array::from_fn(|a| &data[a][..]),
                out: GroupMoments {
                    mean_j: &mut mean_j,
                    cov_cj: &mut cov_cj,
                    cov_jj: &mut cov_jj,
                },
            };
            let (total, mean_d, var) = if avx {
                dispatch_lanes(moments)
            } else {
                moments.run::<Array4>()
            };
            [total, mean_d, var]
                .into_iter()
                .chain(mean_j)
                .chain(cov_cj)
                .chain(cov_jj)
                .map(f64::to_bits)
                .collect::<Vec<u64>>()
        };
        [run(true), run(false)]
    }

    #[test]
    fn fused_moments_have_the_same_bits_on_every_lane_implementation() {
        for len in [1, 3, 4, 10, 37, 1000] {
            let check = |[a, b]: [Vec<u64>; 2]| assert_eq!(a, b, "{len} atoms");
            check(both::<0>(len));
            check(both::<1>(len));
            check(both::<2>(len));
            check(both::<3>(len));
            check(both::<4>(len));
        }
    }
}
