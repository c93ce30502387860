//! The dual's group terms evaluated group by group: the general path (any group sizes), with
//! one fused kernel per multiplier count up to four.

use nalgebra::{DMatrix, DVector};

use super::{DualProblem, Group};
use crate::math::lanes::{dispatch_lanes, Lanes4, WithLanes};
use crate::math::{exp, simd};

/// What the value's pass leaves for the moments ([`DualProblem::group_derivatives`]).
#[derive(Debug, Clone)]
pub(super) struct GroupsValue {
    /// The offsets `c = r + J v`; `None` when there are no multipliers (they are the rewards).
    offsets: Option<Vec<f64>>,
    /// Per atom, `exp(e_k − e_top)` of its group (unnormalised weights); a group without mass
    /// keeps its exponents (`-inf`), unread.
    weights: Vec<f64>,
    /// Per group: `None` without mass, else its reference offset, Σw and log-sum-exp.
    groups: Vec<Option<GroupValue>>,
}

/// One group's part of the value's pass.
#[derive(Debug, Clone, Copy)]
struct GroupValue {
    /// `c_ref`, the offset of the atom with the largest exponent.
    reference: f64,
    /// Σw of the group.
    total: f64,
    /// `LSE_k(m_k + (c_k − c_ref)/η)`.
    lse: f64,
}

impl DualProblem {
    /// Adds every group's term to the value, gradient and (upper) Hessian, group by group: the
    /// one-stage evaluation, whose kernels sum the weights in the pass of their first moments.
    #[inline(always)]
    pub(super) fn accumulate_groups(
        &self,
        eta: f64,
        v: &[f64],
        value: &mut f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) -> Option<()> {
        let owned = self.owned_offsets(v);
        let offsets: &[f64] = owned.as_deref().unwrap_or(&self.reward);
        let mut scratch = Scratch::new(self);
        // Refilled group by group (never zero-filled: a zeroed buffer of the gating's 10,000
        // atoms at every evaluation was 6 % of an LHiREPS-EM update).
        let mut weight = Vec::with_capacity(scratch.longest);
        for g in &self.groups {
            weight.clear();
            let Some(top) = self.group_weights(g, eta, offsets, &mut weight)? else {
                continue; // a group without mass contributes nothing
            };
            let group_offsets = &offsets[g.start..g.end];
            let reference = group_offsets[top];
            let (total, mean_d, var_c) =
                self.moments(g, &mut weight, None, group_offsets, reference, &mut scratch);
            // η·LSE(m + c/η) = c_ref + η·LSE(m + (c − c_ref)/η).
            let lse = group_lse(self.base[g.start + top], total)?;
            *value += g.weight * (reference + eta * (lse - g.log_norm));
            scratch.add_derivatives(g, eta, lse, mean_d, var_c, gradient, hessian);
        }
        Some(())
    }

    /// The value stage of [`DualProblem::accumulate_groups`]: adds every group's term to the
    /// value and keeps the weights and their sums for [`DualProblem::group_derivatives`].
    #[inline(always)]
    pub(super) fn group_values(&self, eta: f64, v: &[f64], value: &mut f64) -> Option<GroupsValue> {
        let owned = self.owned_offsets(v);
        let offsets: &[f64] = owned.as_deref().unwrap_or(&self.reward);
        let mut weights = Vec::with_capacity(self.atoms());
        let mut groups = Vec::with_capacity(self.groups.len());
        for g in &self.groups {
            debug_assert_eq!(
                weights.len(),
                g.start,
                "groups partition the atoms in order"
            );
            let Some(top) = self.group_weights(g, eta, offsets, &mut weights)? else {
                groups.push(None); // a group without mass contributes nothing
                continue;
            };
            let reference = offsets[g.start + top];
            let w = &weights[g.start..g.end];
            // Σw in the order of the moments' kernels: four lanes for up to four multipliers
            // (every learner here), `simd::sum` for the general passes.
            let total = if self.multipliers() <= 4 {
                dispatch_lanes(LaneTotal { weight: w })
            } else {
                simd::sum(w)
            };
            let lse = group_lse(self.base[g.start + top], total)?;
            *value += g.weight * (reference + eta * (lse - g.log_norm));
            groups.push(Some(GroupValue {
                reference,
                total,
                lse,
            }));
        }
        Some(GroupsValue {
            offsets: owned,
            weights,
            groups,
        })
    }

    /// Adds every group's term to the gradient and (upper) Hessian from the weights of
    /// [`DualProblem::group_values`] at the same (η, v).
    #[inline(always)]
    pub(super) fn group_derivatives(
        &self,
        eta: f64,
        stage: GroupsValue,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) {
        let GroupsValue {
            offsets,
            mut weights,
            groups,
        } = stage;
        let offsets: &[f64] = offsets.as_deref().unwrap_or(&self.reward);
        let mut scratch = Scratch::new(self);
        for (g, group) in self.groups.iter().zip(groups) {
            let Some(GroupValue {
                reference,
                total,
                lse,
            }) = group
            else {
                continue;
            };
            let w = &mut weights[g.start..g.end];
            let group_offsets = &offsets[g.start..g.end];
            let (_, mean_d, var_c) =
                self.moments(g, w, Some(total), group_offsets, reference, &mut scratch);
            scratch.add_derivatives(g, eta, lse, mean_d, var_c, gradient, hessian);
        }
    }

    /// The offsets `c = r + J v`, or `None` without multipliers: they are then the rewards,
    /// read in place rather than copied.
    #[inline(always)]
    fn owned_offsets(&self, v: &[f64]) -> Option<Vec<f64>> {
        (self.multipliers() > 0).then(|| self.offsets(v))
    }

    /// Appends group g's unnormalised weights `exp(e_k − e_top)` to `weights` and returns the
    /// position of the atom with the largest exponent in the group; `Some(None)` for a group
    /// without mass, `None` when an exponent is not finite.
    #[inline(always)]
    fn group_weights(
        &self,
        g: &Group,
        eta: f64,
        offsets: &[f64],
        weights: &mut Vec<f64>,
    ) -> Option<Option<usize>> {
        // Per group, offsets are taken relative to the atom with the largest exponent and the
        // moments are centred (two passes): near convergence η is often 1e-7 of the reward
        // scale, and raw second moments would cancel to zero. Every pass runs down contiguous
        // memory with independent partial sums, so it vectorises.
        let first = weights.len();
        let base = &self.base[g.start..g.end];
        let group_offsets = &offsets[g.start..g.end];
        weights.extend(base.iter().zip(group_offsets).map(|(b, c)| b + c / eta));
        let w = &mut weights[first..];
        // The largest exponent by a vectorised maximum, then its first position (a
        // compare-and-select scan would be one long dependency chain).
        let top_value = simd::max(w);
        if top_value == f64::NEG_INFINITY {
            return Some(None);
        }
        if !top_value.is_finite() {
            return None;
        }
        let top = w.iter().position(|e| *e == top_value).unwrap_or(0);
        // The shift and the exponential in one pass (the same two operations per atom).
        w.iter_mut().for_each(|e| *e = exp(*e - top_value));
        Some(Some(top))
    }

    /// Group g's first and centred second moments from its unnormalised weights `w` (into
    /// `scratch`). Returns (Σw, mean of c − c_ref, variance of c). Up to four multipliers
    /// (every learner here) take one fused kernel, which sums Σw in its first pass (the value's
    /// stage sums it in the same order, so a `total` given has the same bits: summing it again
    /// is cheaper than the kernel without it, measured); more take the general passes, which
    /// normalise `w` by the `total` given or summed here.
    #[inline(always)]
    fn moments(
        &self,
        g: &Group,
        w: &mut [f64],
        total: Option<f64>,
        group_offsets: &[f64],
        reference: f64,
        scratch: &mut Scratch,
    ) -> (f64, f64, f64) {
        let m = self.multipliers();
        let len = g.end - g.start;
        let columns = |a: usize| &self.column(a)[g.start..g.end];
        let Scratch {
            gap,
            weighted_gap,
            centred,
            mean_j,
            cov_cj,
            cov_jj,
            ..
        } = scratch;
        let moments = GroupMoments {
            mean_j,
            cov_cj,
            cov_jj,
        };
        let offsets = group_offsets;
        let fused = match m {
            0 => fused_moments::<0>(w, offsets, reference, [], moments),
            1 => fused_moments(w, offsets, reference, [columns(0)], moments),
            2 => fused_moments(w, offsets, reference, [columns(0), columns(1)], moments),
            3 => fused_moments(
                w,
                offsets,
                reference,
                [columns(0), columns(1), columns(2)],
                moments,
            ),
            4 => fused_moments(
                w,
                offsets,
                reference,
                [columns(0), columns(1), columns(2), columns(3)],
                moments,
            ),
            _ => {
                let total = total.unwrap_or_else(|| simd::sum(w));
                w.iter_mut().for_each(|x| *x /= total);
                let w = &*w;
                let d = &mut gap[..len];
                for (d, c) in d.iter_mut().zip(offsets) {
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
                return (total, mean_d, var_c);
            }
        };
        debug_assert!(total.is_none_or(|t| t.to_bits() == fused.0.to_bits()));
        fused
    }
}

/// `LSE_k(m_k + (c_k − c_ref)/η) = m_top + log Σw`, from the base mass of the atom with the
/// largest exponent; `None` when not finite.
#[inline(always)]
fn group_lse(base_top: f64, total: f64) -> Option<f64> {
    let lse = base_top + total.ln();
    lse.is_finite().then_some(lse)
}

/// The moments' scratch and outputs, allocated once per evaluation.
struct Scratch {
    /// The largest group's size.
    longest: usize,
    /// Scratch of the general passes (more than four multipliers) only.
    gap: Vec<f64>,
    weighted_gap: Vec<f64>,
    centred: Vec<f64>,
    mean_j: Vec<f64>,
    cov_cj: Vec<f64>,
    /// Upper triangle, row-major m × m.
    cov_jj: Vec<f64>,
}

impl Scratch {
    #[inline(always)]
    fn new(problem: &DualProblem) -> Self {
        let m = problem.multipliers();
        let longest = problem
            .groups
            .iter()
            .map(|g| g.end - g.start)
            .max()
            .unwrap_or(0);
        let general = if m > 4 { longest } else { 0 };
        Self {
            longest,
            gap: vec![0.0; general],
            weighted_gap: vec![0.0; general],
            centred: vec![0.0; general * m],
            mean_j: vec![0.0; m],
            cov_cj: vec![0.0; m],
            cov_jj: vec![0.0; m * m],
        }
    }

    /// Adds group g's gradient and (upper) Hessian terms from its moments.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn add_derivatives(
        &self,
        g: &Group,
        eta: f64,
        lse: f64,
        mean_d: f64,
        var_c: f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) {
        let m = self.mean_j.len();
        let pi = g.weight;
        gradient[0] += pi * (lse - g.log_norm - mean_d / eta);
        hessian[(0, 0)] += pi * var_c / (eta * eta * eta);
        for a in 0..m {
            gradient[a + 1] += pi * self.mean_j[a];
            hessian[(0, a + 1)] -= pi * self.cov_cj[a] / (eta * eta);
            for b in a..m {
                hessian[(a + 1, b + 1)] += pi * self.cov_jj[a * m + b] / eta;
            }
        }
    }
}

/// Σw over one group in four lanes, blocks of four atoms first and the tail into lane 0: the
/// order in which the moments' kernels summed the weights in the same pass as their first
/// moments before the value had a stage of its own, so the total has those bits.
struct LaneTotal<'a> {
    weight: &'a [f64],
}

impl WithLanes for LaneTotal<'_> {
    type Output = f64;

    #[inline(always)]
    fn run<V: Lanes4>(self) -> f64 {
        let weight = self.weight;
        let blocks = weight.len() / W;
        let mut s0 = V::splat(0.0);
        for b in 0..blocks {
            s0 = s0 + block::<V>(weight, b);
        }
        let mut s0 = s0.to_array();
        for w in &weight[blocks * W..] {
            s0[0] += w;
        }
        (s0[0] + s0[1]) + (s0[2] + s0[3])
    }
}

/// Where a group's first moments and centred second moments go (normalised by the weights).
struct GroupMoments<'a> {
    mean_j: &'a mut [f64],
    cov_cj: &'a mut [f64],
    /// Upper triangle, row-major m × m.
    cov_jj: &'a mut [f64],
}

/// One group's moments in two fused passes, for M multipliers, from its unnormalised weights
/// wₖ = exp(eₖ − e_top).
///
/// Returns (Σw, mean of c − c_ref, variance of c). Blocks of four atoms
/// with four partial sums per moment keep the adds independent; the partial sums are
/// [`Lanes4`] values, so each block is one vector operation per moment (left to the
/// vectoriser, the M = 3 kernel of HiREPS's dual ran lane by lane: four scalar operations per
/// moment and block). Every lane runs the scalar expression's IEEE operations in its order, so
/// the bits are those of the array loop.
#[inline(always)]
fn fused_moments<const M: usize>(
    weight: &[f64],
    offsets: &[f64],
    reference: f64,
    columns: [&[f64]; M],
    out: GroupMoments<'_>,
) -> (f64, f64, f64) {
    let len = weight.len();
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
