//! The dual's group terms for many groups of one small size (the exact gating dual: one group
//! of K options per state), vectorised across groups instead of within each.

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

impl DualProblem {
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
        let k = transposed.k;
        let row = |o: usize| o * groups..(o + 1) * groups;
        // The offsets c = r + J v, entry by entry as `offsets` computes them (the first term
        // written with the reward, not added to a copy of it), in the transposed order.
        let mut terms = v.iter().zip(&transposed.columns);
        let mut c: Vec<f64> = match terms.next() {
            Some((va, column)) => transposed
                .reward
                .iter()
                .zip(column)
                .map(|(r, x)| r + va * x)
                .collect(),
            None => transposed.reward.clone(),
        };
        for (va, column) in terms {
            simd::axpy(*va, column, &mut c);
        }
        let b = &transposed.base;
        let j = &transposed.columns;
        let mut w: Vec<f64> = b.iter().zip(&c).map(|(b, c)| b + c / eta).collect();
        let mut top = vec![f64::NEG_INFINITY; groups];
        for o in 0..k {
            for (t, e) in top.iter_mut().zip(&w[row(o)]) {
                *t = t.max(*e);
            }
        }
        if top.iter().any(|t| t.is_nan() || *t == f64::INFINITY) {
            return None;
        }
        // The first atom at the maximum gives the reference offset and its base mass.
        let mut reference = vec![0.0; groups];
        let mut top_base = vec![0.0; groups];
        for o in (0..k).rev() {
            let r = row(o);
            for (((rf, tb), t), (e, (cc, bb))) in reference
                .iter_mut()
                .zip(top_base.iter_mut())
                .zip(&top)
                .zip(w[r.clone()].iter().zip(c[r.clone()].iter().zip(&b[r])))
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
            let r = row(o);
            for (e, s) in w[r].iter_mut().zip(&shift) {
                *e -= s;
            }
        }
        exp_in_place(&mut w);
        let mut total = vec![0.0; groups];
        let mut mean_d = vec![0.0; groups];
        let mut mean_j = vec![vec![0.0; groups]; m];
        for o in 0..k {
            let r = row(o);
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
                for ((x, wv), jv) in mj.iter_mut().zip(&w[r.clone()]).zip(&ja[r.clone()]) {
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
        let mut var = vec![0.0; groups];
        let mut cross = vec![vec![0.0; groups]; m];
        let mut second = vec![vec![0.0; groups]; m * m];
        let mut dc = vec![0.0; groups];
        let mut centred = vec![vec![0.0; groups]; m];
        for o in 0..k {
            let r = row(o);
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
                for ((x, jv), mj) in centred[a].iter_mut().zip(&j[a][r.clone()]).zip(&mean_j[a]) {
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
        for (g, group) in self.groups.iter().enumerate() {
            if total[g] <= 0.0 {
                continue; // no mass: nothing to contribute
            }
            let inv = inverse[g];
            let lse = top_base[g] + total[g].ln();
            if !lse.is_finite() {
                return None;
            }
            let pi = group.weight;
            *value += pi * (reference[g] + eta * (lse - group.log_norm));
            gradient[0] += pi * (lse - group.log_norm - mean_d[g] / eta);
            hessian[(0, 0)] += pi * var[g] * inv / (eta * eta * eta);
            for a in 0..m {
                gradient[a + 1] += pi * mean_j[a][g];
                hessian[(0, a + 1)] -= pi * cross[a][g] * inv / (eta * eta);
                for bb in a..m {
                    hessian[(a + 1, bb + 1)] += pi * second[a * m + bb][g] * inv / eta;
                }
            }
        }
        Some(())
    }
}
