//! The dual's group terms for many groups of one small size (the exact gating dual: one group
//! of K options per state), vectorised across groups instead of within each.
//!
//! On a rayon thread, many groups are split into two halves that run as two tasks: the gating
//! step runs beside the options' refits, and once those are done the second thread takes half
//! of each dual evaluation instead of waiting (measured in the learners bench, alternating with
//! the previous code on a busy 2-vCPU VM: LHiREPS-EM's update 0.91× the time in mean over four
//! runs, 2.30–2.56 ms against 2.41–2.75 ms). Every pass before the sums over groups is entry by
//! entry and those sums run in group order on one thread, so the bits are the same (tested).

use nalgebra::{DMatrix, DVector};

use super::DualProblem;
use crate::math::{exp_in_place, simd};

/// The atoms' data of K uniform small groups, transposed to K rows of one entry per group.
#[derive(Debug, Clone)]
pub(super) struct Transposed {
    /// The group size K.
    k: usize,
    /// `m_k`, transposed.
    base: Vec<f64>,
    /// `r_k`, transposed.
    reward: Vec<f64>,
    /// Each multiplier's column of J, transposed.
    columns: Vec<Vec<f64>>,
}

impl Transposed {
    /// Whether `simd::sum` and `simd::dot` over one group's K entries are plain sequential
    /// sums (fewer entries than their sixteen partial sums), as
    /// [`DualProblem::small_groups_variance`] computes them.
    pub(super) fn sums_are_sequential(&self) -> bool {
        self.k < 16
    }
}

impl DualProblem {
    /// The weighted variance of [`DualProblem::initial_eta`] across groups, in the bits of
    /// the group-by-group loop (which calls `simd::sum` and `simd::dot` on each group's K < 16
    /// entries: their sixteen partial sums are then zero and the entries are summed in order).
    #[inline(always)]
    pub(super) fn small_groups_variance(&self, transposed: &Transposed, v: &[f64]) -> f64 {
        let k = transposed.k;
        let groups = self.groups.len();
        let row = |o: usize| o * groups..(o + 1) * groups;
        let c = offsets_rows(transposed, v, 0..groups);
        let b = &transposed.base;
        let mut top = vec![f64::NEG_INFINITY; groups];
        for o in 0..k {
            for (t, x) in top.iter_mut().zip(&b[row(o)]) {
                *t = t.max(*x);
            }
        }
        // A group without mass is skipped below; its shift only keeps the exponentials finite.
        let shift: Vec<f64> = top
            .iter()
            .map(|t| if *t == f64::NEG_INFINITY { 0.0 } else { *t })
            .collect();
        let mut mass: Vec<f64> = Vec::with_capacity(k * groups);
        for o in 0..k {
            mass.extend(b[row(o)].iter().zip(&shift).map(|(m, t)| m - t));
        }
        exp_in_place(&mut mass);
        // Σ mass and Σ mass·c in entry order, from the first entry on: the group loop's sums
        // start from a zero and add their zero partial sums, which can change only the sign of
        // a zero sum, and neither the masses (≥ +0) nor (x − mean)² below can see that sign.
        let mut total = mass[row(0)].to_vec();
        let mut dot: Vec<f64> = mass[row(0)]
            .iter()
            .zip(&c[row(0)])
            .map(|(w, x)| w * x)
            .collect();
        for o in 1..k {
            for ((t, d), (w, x)) in total
                .iter_mut()
                .zip(dot.iter_mut())
                .zip(mass[row(o)].iter().zip(&c[row(o)]))
            {
                *t += w;
                *d += w * x;
            }
        }
        let mean: Vec<f64> = total.iter().zip(&dot).map(|(t, d)| d / t).collect();
        // w (x − mean)² is never −0 (w ≥ 0), so the spread's start does not matter either.
        let mut spread = vec![0.0; groups];
        for o in 0..k {
            for ((s, m), (w, x)) in spread
                .iter_mut()
                .zip(&mean)
                .zip(mass[row(o)].iter().zip(&c[row(o)]))
            {
                *s += w * (x - m) * (x - m);
            }
        }
        let mut variance = 0.0;
        for (g, group) in self.groups.iter().enumerate() {
            if top[g] == f64::NEG_INFINITY {
                continue;
            }
            variance += group.weight * spread[g] / total[g];
        }
        variance
    }

    /// `Some(K)` when the atoms are many consecutive groups of one small size K (the exact
    /// gating dual: one group of K options per state). Those are evaluated across groups.
    pub(super) fn uniform_small_groups(&self) -> Option<usize> {
        let first = self.groups.first()?;
        let k = first.end - first.start;
        let uniform = self.groups.len() >= 16
            && (1..=64).contains(&k)
            && self.groups.len() * k == self.atoms()
            && self
                .groups
                .iter()
                .enumerate()
                .all(|(i, g)| g.start == i * k && g.end == g.start + k);
        uniform.then_some(k)
    }

    /// The transposed data for uniform small groups (computed once, by `with_groups`).
    pub(super) fn transposed_small_groups(&self) -> Option<Transposed> {
        let k = self.uniform_small_groups()?;
        let groups = self.groups.len();
        let transpose = |x: &[f64]| -> Vec<f64> {
            let mut t = vec![0.0; x.len()];
            for (g, row) in x.chunks_exact(k).enumerate() {
                for (o, v) in row.iter().enumerate() {
                    t[o * groups + g] = *v;
                }
            }
            t
        };
        Some(Transposed {
            k,
            base: transpose(&self.base),
            reward: transpose(&self.reward),
            columns: (0..self.multipliers())
                .map(|a| transpose(self.column(a)))
                .collect(),
        })
    }

    /// The groups' terms for uniform small groups, vectorised across groups: every array is
    /// transposed to K rows of one entry per group, so each step is a pass over all groups.
    /// Same maths as the per-group path (reference atom, centred moments), tested against it.
    ///
    /// Every pass but the last is entry by entry across groups, so on many groups the two
    /// halves of the groups run as two tasks ([`GROUPS_PER_TASK`]); the sums over groups then
    /// run in group order on one thread, so the bits do not depend on the split.
    #[inline(always)]
    pub(super) fn accumulate_small_groups(
        &self,
        eta: f64,
        transposed: &Transposed,
        v: &[f64],
        value: &mut f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) -> Option<()> {
        let groups = self.groups.len();
        let m = self.multipliers();
        let halves = if groups >= 2 * GROUPS_PER_TASK && rayon::current_thread_index().is_some() {
            let middle = groups / 2;
            let (first, second) = rayon::join(
                || {
                    simd::dispatch(
                        #[inline(always)]
                        || group_terms(eta, transposed, v, 0..middle),
                    )
                },
                || {
                    simd::dispatch(
                        #[inline(always)]
                        || group_terms(eta, transposed, v, middle..groups),
                    )
                },
            );
            vec![first?, second?]
        } else {
            vec![group_terms(eta, transposed, v, 0..groups)?]
        };
        let mut start = 0;
        for terms in &halves {
            // Every array resliced to the range's length, so that indexing needs no checks.
            let len = terms.total.len();
            let own = &self.groups[start..start + len];
            start += len;
            let (total, inverse) = (&terms.total[..len], &terms.inverse[..len]);
            let (top_base, reference) = (&terms.top_base[..len], &terms.reference[..len]);
            let (mean_d, var) = (&terms.mean_d[..len], &terms.var[..len]);
            for (local, group) in own.iter().enumerate() {
                if total[local] <= 0.0 {
                    continue; // no mass: nothing to contribute
                }
                let inv = inverse[local];
                let lse = top_base[local] + total[local].ln();
                if !lse.is_finite() {
                    return None;
                }
                let pi = group.weight;
                *value += pi * (reference[local] + eta * (lse - group.log_norm));
                gradient[0] += pi * (lse - group.log_norm - mean_d[local] / eta);
                hessian[(0, 0)] += pi * var[local] * inv / (eta * eta * eta);
                for a in 0..m {
                    gradient[a + 1] += pi * terms.mean_j[a][local];
                    hessian[(0, a + 1)] -= pi * terms.cross[a][local] * inv / (eta * eta);
                    for bb in a..m {
                        hessian[(a + 1, bb + 1)] +=
                            pi * terms.second[a * m + bb][local] * inv / eta;
                    }
                }
            }
        }
        Some(())
    }
}

/// Below twice this many groups the small-groups terms run as one task (our choice, not tuned:
/// a whole evaluation of 1,000 states × 10 options is about 0.64 M instructions under
/// callgrind, so a half of at least 256 states is still some 0.16 M, far more than a hand-over).
const GROUPS_PER_TASK: usize = 256;

/// The per-group quantities of a range of groups (index 0 is the range's first group).
struct GroupTerms {
    /// The base log mass of each group's reference atom (the first at the maximum).
    top_base: Vec<f64>,
    /// The reference atom's offset.
    reference: Vec<f64>,
    /// Σ_k w_k relative to the reference atom.
    total: Vec<f64>,
    /// 1 / total (0 for a group without mass).
    inverse: Vec<f64>,
    /// The weighted mean offset relative to the reference.
    mean_d: Vec<f64>,
    /// The weighted mean of each multiplier's column.
    mean_j: Vec<Vec<f64>>,
    /// Σ_k w_k d_k² (unnormalised).
    var: Vec<f64>,
    /// Σ_k w_k d_k (J_ka − mean) per multiplier (unnormalised).
    cross: Vec<Vec<f64>>,
    /// Σ_k w_k (J_ka − mean_a)(J_kb − mean_b) for a ≤ b (unnormalised).
    second: Vec<Vec<f64>>,
}

/// The entry-by-entry passes of [`DualProblem::accumulate_small_groups`] over `range` of the
/// groups. `None` when a group's maximum is NaN or +∞.
#[inline(always)]
fn group_terms(
    eta: f64,
    transposed: &Transposed,
    v: &[f64],
    range: std::ops::Range<usize>,
) -> Option<GroupTerms> {
    let k = transposed.k;
    let groups = transposed.reward.len() / k.max(1);
    let m = transposed.columns.len();
    let n = range.len();
    // Row o of the transposed arrays, restricted to the range; and row o of this range's own.
    let full = |o: usize| o * groups + range.start..o * groups + range.end;
    let own = |o: usize| o * n..(o + 1) * n;
    let (b, j) = (&transposed.base, &transposed.columns);
    let c = offsets_rows(transposed, v, range.clone());
    let mut w: Vec<f64> = Vec::with_capacity(k * n);
    for o in 0..k {
        let row = &c[own(o)];
        w.extend(b[full(o)].iter().zip(row).map(|(b, c)| b + c / eta));
    }
    let mut top = vec![f64::NEG_INFINITY; n];
    for o in 0..k {
        for (t, e) in top.iter_mut().zip(&w[own(o)]) {
            *t = t.max(*e);
        }
    }
    if top.iter().any(|t| t.is_nan() || *t == f64::INFINITY) {
        return None;
    }
    // The first atom at the maximum gives the reference offset and its base mass.
    let mut reference = vec![0.0; n];
    let mut top_base = vec![0.0; n];
    for o in (0..k).rev() {
        let r = own(o);
        for (((rf, tb), t), (e, (cc, bb))) in reference
            .iter_mut()
            .zip(top_base.iter_mut())
            .zip(&top)
            .zip(w[r.clone()].iter().zip(c[r].iter().zip(&b[full(o)])))
        {
            if *e == *t {
                *rf = *cc;
                *tb = *bb;
            }
        }
    }
    // A group without mass (top = −∞) gets weights 0 and is skipped below.
    let shift: Vec<f64> = top
        .iter()
        .map(|t| if t.is_finite() { *t } else { 0.0 })
        .collect();
    for o in 0..k {
        for (e, s) in w[own(o)].iter_mut().zip(&shift) {
            *e -= s;
        }
    }
    exp_in_place(&mut w);
    let mut total = vec![0.0; n];
    let mut mean_d = vec![0.0; n];
    let mut mean_j = vec![vec![0.0; n]; m];
    for o in 0..k {
        let r = own(o);
        for (((t, md), wv), (cc, rf)) in total
            .iter_mut()
            .zip(mean_d.iter_mut())
            .zip(&w[r.clone()])
            .zip(c[r.clone()].iter().zip(&reference))
        {
            *t += wv;
            *md += wv * (cc - rf);
        }
        for (mj, ja) in mean_j.iter_mut().zip(j) {
            for ((x, wv), jv) in mj.iter_mut().zip(&w[r.clone()]).zip(&ja[full(o)]) {
                *x += wv * jv;
            }
        }
    }
    let inverse: Vec<f64> = total
        .iter()
        .map(|t| if *t > 0.0 { 1.0 / t } else { 0.0 })
        .collect();
    for (md, inv) in mean_d.iter_mut().zip(&inverse) {
        *md *= inv;
    }
    for mj in &mut mean_j {
        for (x, inv) in mj.iter_mut().zip(&inverse) {
            *x *= inv;
        }
    }
    let mut var = vec![0.0; n];
    let mut cross = vec![vec![0.0; n]; m];
    let mut second = vec![vec![0.0; n]; m * m];
    let mut dc = vec![0.0; n];
    let mut centred = vec![vec![0.0; n]; m];
    for o in 0..k {
        let r = own(o);
        let wo = &w[r.clone()];
        for (((d, cc), rf), md) in dc
            .iter_mut()
            .zip(&c[r.clone()])
            .zip(&reference)
            .zip(&mean_d)
        {
            *d = cc - rf - md;
        }
        for ((x, wv), d) in var.iter_mut().zip(wo).zip(&dc) {
            *x += wv * d * d;
        }
        for a in 0..m {
            for ((x, jv), mj) in centred[a].iter_mut().zip(&j[a][full(o)]).zip(&mean_j[a]) {
                *x = jv - mj;
            }
            for (((x, wv), d), ca) in cross[a].iter_mut().zip(wo).zip(&dc).zip(&centred[a]) {
                *x += wv * d * ca;
            }
        }
        for a in 0..m {
            for bb in a..m {
                let (ca, cb) = (&centred[a], &centred[bb]);
                for (((x, wv), p), q) in second[a * m + bb].iter_mut().zip(wo).zip(ca).zip(cb) {
                    *x += wv * p * q;
                }
            }
        }
    }
    Some(GroupTerms {
        top_base,
        reference,
        total,
        inverse,
        mean_d,
        mean_j,
        var,
        cross,
        second,
    })
}

/// The offsets c = r + J v of `range` of the groups, entry by entry as `offsets` computes them
/// (the first term written with the reward, not added to a copy of it): K rows of the range's
/// groups, row o at `o·len..(o + 1)·len`.
#[inline(always)]
fn offsets_rows(transposed: &Transposed, v: &[f64], range: std::ops::Range<usize>) -> Vec<f64> {
    let k = transposed.k;
    let groups = transposed.reward.len() / k.max(1);
    let n = range.len();
    let full = |o: usize| o * groups + range.start..o * groups + range.end;
    let j = &transposed.columns;
    let mut c: Vec<f64> = Vec::with_capacity(k * n);
    for o in 0..k {
        let reward = &transposed.reward[full(o)];
        match v.first() {
            Some(va) => c.extend(reward.iter().zip(&j[0][full(o)]).map(|(r, x)| r + va * x)),
            None => c.extend_from_slice(reward),
        }
        for (va, column) in v.iter().zip(j).skip(1) {
            simd::axpy(*va, &column[full(o)], &mut c[o * n..(o + 1) * n]);
        }
    }
    c
}
