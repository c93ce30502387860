//! The exact non-EM option step (`lhireps-exact`) against an independent solve of the problem it
//! claims to solve: for option j, over the sample weights p(i) = p(aᵢ|o_j),
//!
//! ```text
//! max Σᵢ pᵢ Rᵢ  s.t.  Σᵢ pᵢ = 1,  KL(p ‖ q_j) ≤ ε,  H_new(p) ≤ κ,
//! H_new(p) = −Σᵢ Σ_o P(i,o) log(P(i,o)/P(i)),  P(i,j) = q(o_j) pᵢ,  P(i,o) = q(o|i)/N (o ≠ j),
//! ```
//!
//! the entropy bound on the *new* responsibilities. The reference is written from that
//! statement alone (no code of the crate): on small batches (N = 7–9, K = 2–3) the KKT
//! conditions pᵢ ∝ q_j(i) exp(Rᵢ/η) p̂ᵢⱼ(p)^β, β = ξ q(o_j)/η, are solved by bisection over β
//! (H_new = κ) around a bisection over log η (KL = ε), with the normaliser by safeguarded Newton
//! and each self-consistent pᵢ by safeguarded Newton in log space inside a bracket known in closed
//! form; a random search over 50,000 weight vectors per option checks that no feasible point does
//! better. Tolerances: weights to 1e-6, expected reward to 1e-8 (the crate's dual stops at a
//! gradient of about 1e-10). The whole test takes about 3 s in release.

#![allow(clippy::needless_range_loop)] // index loops mirror the formulas

use nalgebra::{DMatrix, DVector};
use versatile::learner::{Batch, LHiReps, LHiRepsConfig, LHiRepsVariant, PreparedBatch};
use versatile::policy::{Features, LinearGaussian, MixedOptions};

const EPSILON: f64 = 0.5;

/// A small Gaussian-Task-like case: 1-D actions, no context, uniform gating.
struct Case {
    means: Vec<f64>,
    variances: Vec<f64>,
    actions: Vec<f64>,
    rewards: Vec<f64>,
}

impl Case {
    fn policy(&self) -> MixedOptions {
        let options = self
            .means
            .iter()
            .zip(&self.variances)
            .map(|(m, v)| LinearGaussian::isotropic(DVector::from_element(1, *m), *v, 0).unwrap())
            .collect();
        MixedOptions::new(Features::None, Features::Bias, options, 0).unwrap()
    }

    fn batch(&self) -> Batch {
        let n = self.actions.len();
        Batch {
            contexts: DMatrix::zeros(n, 0),
            actions: DMatrix::from_column_slice(n, 1, &self.actions),
            rewards: self.rewards.clone(),
            options: (0..n).map(|i| i % self.means.len()).collect(),
            behaviours: None,
        }
    }

    /// q(o|i) from the Gaussian densities and the uniform gating, written out.
    fn responsibilities(&self) -> Vec<Vec<f64>> {
        self.actions
            .iter()
            .map(|a| {
                let dens: Vec<f64> = self
                    .means
                    .iter()
                    .zip(&self.variances)
                    .map(|(m, v)| {
                        (-(a - m).powi(2) / (2.0 * v)).exp()
                            / (2.0 * std::f64::consts::PI * v).sqrt()
                    })
                    .collect();
                let total: f64 = dens.iter().sum();
                dens.iter().map(|d| d / total).collect()
            })
            .collect()
    }
}

/// Option j's problem, from q(o|i) alone.
struct Problem {
    /// q_j(i) = q(o_j|i) / Σ q(o_j|·).
    prior_weights: Vec<f64>,
    /// q(o_j) = mean of q(o_j|i).
    qj: f64,
    /// Σ_{o≠j} q(o|i) / N.
    others: Vec<f64>,
    /// Σ_{o≠j} q(o|i) log q(o|i) / N (for H_new: log P(i,o) = log q(o|i) − log N).
    others_entropy: Vec<f64>,
    rewards: Vec<f64>,
    kappa: f64,
    n: f64,
}

impl Problem {
    fn new(case: &Case, q: &[Vec<f64>], j: usize) -> Self {
        let n = q.len() as f64;
        let total: f64 = q.iter().map(|r| r[j]).sum();
        let kappa = -q
            .iter()
            .flat_map(|r| r.iter().map(|x| if *x > 0.0 { x * x.ln() } else { 0.0 }))
            .sum::<f64>()
            / n;
        Self {
            prior_weights: q.iter().map(|r| r[j] / total).collect(),
            qj: total / n,
            others: q
                .iter()
                .map(|r| {
                    r.iter()
                        .enumerate()
                        .filter(|(o, _)| *o != j)
                        .map(|(_, x)| x)
                        .sum::<f64>()
                        / n
                })
                .collect(),
            others_entropy: q
                .iter()
                .map(|r| {
                    r.iter()
                        .enumerate()
                        .filter(|(o, x)| *o != j && **x > 0.0)
                        .map(|(_, x)| x * x.ln())
                        .sum::<f64>()
                        / n
                })
                .collect(),
            rewards: case.rewards.clone(),
            kappa,
            n,
        }
    }

    fn kl(&self, p: &[f64]) -> f64 {
        p.iter()
            .zip(&self.prior_weights)
            .filter(|(p, _)| **p > 0.0)
            .map(|(p, q)| p * (p / q).ln())
            .sum()
    }

    /// H_new(p) = −Σᵢ [Σ_{o≠j} P(i,o) log(P(i,o)/P(i)) + P(i,j) log(P(i,j)/P(i))].
    fn entropy(&self, p: &[f64]) -> f64 {
        let mut h = 0.0;
        for i in 0..p.len() {
            let own = self.qj * p[i];
            let total = own + self.others[i];
            // Σ_{o≠j} P log P with P = q/N: (1/N) Σ q log q − (log N) Σ_{o≠j} q/N.
            let others_log = self.others_entropy[i] - self.n.ln() * self.others[i];
            h -= others_log - self.others[i] * total.ln();
            if own > 0.0 {
                h -= own * (own / total).ln();
            }
        }
        h
    }

    fn reward(&self, p: &[f64]) -> f64 {
        p.iter().zip(&self.rewards).map(|(p, r)| p * r).sum()
    }

    /// log p̂ᵢⱼ at log pᵢ = x, in log space: exp(x) underflows for the small η the bisection
    /// tries, and log(0) there would send the root's bracket search off to −∞.
    fn log_responsibility(&self, i: usize, x: f64) -> f64 {
        let own = self.qj.ln() + x;
        let other = self.others[i].ln();
        let top = own.max(other);
        own - (top + ((own - top).exp() + (other - top).exp()).ln())
    }

    /// The self-consistent pᵢ = A p̂ᵢ(pᵢ)^β with log A = `log_a`: the root of
    /// h(x) = x − log A − β log p̂ᵢ(x), x = log pᵢ. h' = 1 − β(1 − p̂) > 0 for β < 1 (one root),
    /// h(log A) = −β log p̂ ≥ 0 and h(log A − s) < 0 for s = 1 + β|log p̂(log A)|/(1 − β)
    /// (log p̂ falls by at most s on the way), so the bracket is known; safeguarded Newton.
    /// Returns x and h'(x) (dx/d log A = 1/h'(x)).
    fn sample_weight(&self, i: usize, log_a: f64, beta: f64) -> (f64, f64) {
        if beta == 0.0 {
            return (log_a, 1.0);
        }
        let h = |x: f64| {
            let log_hat = self.log_responsibility(i, x);
            (
                x - log_a - beta * log_hat,
                1.0 - beta * (1.0 - log_hat.exp()),
            )
        };
        let (mut lo, mut hi) = (log_a - 1.0 - h(log_a).0 / (1.0 - beta), log_a);
        debug_assert!(h(lo).0 <= 0.0);
        let mut x = hi;
        for _ in 0..200 {
            let (v, d) = h(x);
            if v == 0.0 {
                break;
            }
            if v > 0.0 {
                hi = x;
            } else {
                lo = x;
            }
            let newton = x - v / d;
            let next = if newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            let done = (next - x).abs() < 1e-14 * (1.0 + x.abs()) || hi - lo < 1e-13;
            x = next;
            if done {
                break;
            }
        }
        (x, h(x).1)
    }

    /// The normalised weights of the KKT conditions at (η, β).
    fn weights(&self, eta: f64, beta: f64) -> Vec<f64> {
        let base: Vec<f64> = self
            .prior_weights
            .iter()
            .zip(&self.rewards)
            .map(|(q, r)| q.ln() + r / eta)
            .collect();
        let top = base.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        // The normaliser c with Σᵢ pᵢ(c) = 1: g(c) = log Σᵢ pᵢ(c) rises with c, and
        // g'(c) = Σᵢ (pᵢ/Σp) / h'ᵢ; Newton inside the bracket [−50, 50], bisection as fallback.
        let at = |c: f64| -> (f64, f64, Vec<f64>) {
            let roots: Vec<(f64, f64)> = (0..base.len())
                .map(|i| self.sample_weight(i, base[i] - top + c, beta))
                .collect();
            let high = roots.iter().map(|r| r.0).fold(f64::NEG_INFINITY, f64::max);
            let p: Vec<f64> = roots.iter().map(|r| (r.0 - high).exp()).collect();
            let s: f64 = p.iter().sum();
            let slope = roots.iter().zip(&p).map(|(r, p)| p / s / r.1).sum();
            (high + s.ln(), slope, p.iter().map(|x| x / s).collect())
        };
        let (mut lo, mut hi) = (-50.0, 50.0);
        let mut c = 0.0;
        for _ in 0..100 {
            let (g, slope, p) = at(c);
            if g.abs() < 1e-14 {
                return p;
            }
            if g > 0.0 {
                hi = c;
            } else {
                lo = c;
            }
            let newton = c - g / slope;
            c = if newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
        }
        at(c).2
    }

    /// η with KL = ε at β (KL falls as η grows), by bisection on log η.
    fn eta_for(&self, beta: f64) -> f64 {
        let (mut lo, mut hi) = ((1e-6f64).ln(), (1e6f64).ln());
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if self.kl(&self.weights(mid.exp(), beta)) > EPSILON {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        (0.5 * (lo + hi)).exp()
    }

    /// The reference solution and its β.
    fn solve(&self) -> (Vec<f64>, f64) {
        let at = |beta: f64| self.weights(self.eta_for(beta), beta);
        let free = at(0.0);
        if self.entropy(&free) <= self.kappa {
            return (free, 0.0);
        }
        let (mut lo, mut hi) = (0.0, 0.999);
        assert!(
            self.entropy(&at(hi)) < self.kappa,
            "the case needs β ≥ 1: choose another"
        );
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if self.entropy(&at(mid)) > self.kappa {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let beta = 0.5 * (lo + hi);
        (at(beta), beta)
    }
}

/// xorshift64*: a few random numbers without the crate's sampling code.
struct Random(u64);

impl Random {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        (-2.0 * self.uniform().ln()).sqrt() * (2.0 * std::f64::consts::PI * self.uniform()).cos()
    }
}

fn cases() -> Vec<Case> {
    vec![
        Case {
            means: vec![-1.0, 1.0],
            variances: vec![1.0, 0.6],
            actions: vec![-2.1, -1.3, -0.4, 0.1, 0.5, 0.9, 1.6, 2.4],
            rewards: vec![0.2, 0.9, 0.4, 0.1, 0.7, 1.3, 0.8, 0.3],
        },
        Case {
            means: vec![-1.5, 0.0, 1.5],
            variances: vec![0.5, 0.5, 0.8],
            actions: vec![-2.0, -1.4, -0.7, -0.1, 0.3, 0.8, 1.2, 1.9, 2.6],
            rewards: vec![1.0, 0.4, 0.3, 0.9, 0.2, 0.1, 1.4, 0.6, 0.0],
        },
        Case {
            means: vec![0.0, 0.4, 3.0],
            variances: vec![1.5, 0.3, 1.0],
            actions: vec![-1.2, -0.3, 0.2, 0.5, 1.1, 2.5, 3.4],
            rewards: vec![-0.5, 0.3, 1.1, 0.2, -0.1, 0.6, 0.9],
        },
        // The best rewards where the two options overlap: moving weight there raises the
        // responsibilities' entropy, so the bound binds for both.
        Case {
            means: vec![-1.0, 1.0],
            variances: vec![0.5, 0.5],
            actions: vec![-1.9, -1.2, -0.6, -0.2, 0.1, 0.4, 0.9, 1.5],
            rewards: vec![0.0, 0.3, 0.8, 0.4, 0.5, 0.9, 0.3, 0.0],
        },
    ]
}

#[test]
fn the_exact_step_solves_reps_under_the_entropy_bound_on_the_new_responsibilities() {
    let exact = LHiReps::new(LHiRepsConfig {
        variant: LHiRepsVariant::NonEmExact,
        ..LHiRepsConfig::default()
    });
    let em = LHiReps::new(LHiRepsConfig {
        variant: LHiRepsVariant::Em,
        ..LHiRepsConfig::default()
    });
    let mut active = 0;
    for (c, case) in cases().iter().enumerate() {
        let prepared = PreparedBatch::new(&case.policy(), &case.batch()).unwrap();
        let (weights, reports, _) = exact.option_weights(&prepared).unwrap();
        let (em_weights, _, _) = em.option_weights(&prepared).unwrap();
        let q = case.responsibilities();
        for j in 0..case.means.len() {
            let problem = Problem::new(case, &q, j);
            assert!((problem.kappa - prepared.observed_entropy).abs() < 1e-12);
            let (reference, beta) = problem.solve();
            active += usize::from(beta > 0.0);
            let ours: Vec<f64> = weights.column(j).iter().copied().collect();
            let report = &reports[j];
            assert_eq!(report.kappa_raises, 0, "case {c} option {j}");
            assert!(!report.non_em_failed, "case {c} option {j}");
            assert!(
                report.non_em_residual < 1e-8,
                "case {c} option {j}: {report:?}"
            );
            let gap = ours
                .iter()
                .zip(&reference)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                gap < 1e-6,
                "case {c} option {j} (β {beta}): weights differ by {gap}\nours {ours:?}\nreference {reference:?}"
            );
            let best = problem.reward(&reference);
            assert!(
                (problem.reward(&ours) - best).abs() < 1e-8,
                "case {c} option {j}"
            );
            assert!(problem.kl(&ours) <= EPSILON + 1e-7);
            assert!(problem.entropy(&ours) <= problem.kappa + 1e-7);

            // EM's bound (on the cross-entropy with the old q(o|s,a)) implies this one (Gibbs'
            // inequality): its step is feasible here, so it can do no better.
            let em_step: Vec<f64> = em_weights.column(j).iter().copied().collect();
            assert!(
                problem.entropy(&em_step) <= problem.kappa + 1e-7,
                "case {c} option {j}"
            );
            assert!(
                problem.reward(&em_step) <= best + 1e-8,
                "case {c} option {j}"
            );

            // Brute force: no random feasible weight vector beats the reference.
            let mut random = Random(0x9E37_79B9_7F4A_7C15 ^ (c * 31 + j) as u64);
            let mut feasible = 0;
            for _ in 0..50_000 {
                let spread = 1.5 * random.uniform();
                let raw: Vec<f64> = problem
                    .prior_weights
                    .iter()
                    .map(|q| q * (spread * random.normal()).exp())
                    .collect();
                let s: f64 = raw.iter().sum();
                let p: Vec<f64> = raw.iter().map(|x| x / s).collect();
                if problem.kl(&p) <= EPSILON && problem.entropy(&p) <= problem.kappa {
                    feasible += 1;
                    assert!(
                        problem.reward(&p) <= best + 1e-9,
                        "case {c} option {j}: a feasible point beats the reference"
                    );
                }
            }
            assert!(feasible > 500, "case {c} option {j}: {feasible} feasible");
        }
    }
    // The entropy bound must bind somewhere, or the test checks plain REPS only.
    assert!(
        active >= 3,
        "the entropy bound was active in {active} option problems"
    );
}
