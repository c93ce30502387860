//! Drawing many samples from a [`MixedOptions`] policy, sample by sample.
//!
//! A batch asks the gating's softmax once per sample. For a policy without contexts (or a
//! batch whose consecutive samples share a context) every one of those softmaxes is the same,
//! and computing it was a quarter of a draw (1,000 draws of 15-D actions, 10 options:
//! 1.46k of 5.5k instructions per draw, counted with callgrind). [`Sampler`] keeps the last
//! context's cumulative gating probabilities and computes them again only when the context's
//! bits change, so its draws are the ones [`MixedOptions::sample`] gives, bit for bit, from the
//! same random stream.

use nalgebra::DVector;
use rand::Rng;

use super::MixedOptions;

/// Draws options and actions from one policy, reusing the gating's probabilities while the
/// context stays the same (see the module documentation).
#[derive(Debug)]
pub struct Sampler<'a> {
    policy: &'a MixedOptions,
    /// The context the cumulative probabilities are for; `None` before the first draw.
    context: Option<Vec<f64>>,
    /// Σ_{o' ≤ o} π(o'|s), summed in option order as [`MixedOptions::sample`] sums them.
    cumulative: Vec<f64>,
    /// Scratch: the gating's log-probabilities, then the option features φ₁(s).
    log_probabilities: Vec<f64>,
    option_features: Vec<f64>,
}

impl<'a> Sampler<'a> {
    /// A sampler of `policy`.
    #[must_use]
    pub fn new(policy: &'a MixedOptions) -> Self {
        Self {
            policy,
            context: None,
            cumulative: Vec::with_capacity(policy.len()),
            log_probabilities: Vec::with_capacity(policy.len()),
            option_features: Vec::new(),
        }
    }

    /// Draws an option and an action for context `s`: the uniform for the option, then the
    /// option's standard normals, as [`MixedOptions::sample`].
    pub fn sample<R: Rng + ?Sized>(
        &mut self,
        context: &[f64],
        rng: &mut R,
    ) -> (usize, DVector<f64>) {
        let same = self
            .context
            .as_deref()
            .is_some_and(|c| same_bits(c, context));
        if !same {
            self.refresh(context);
        }
        let u: f64 = rand::RngExt::random(rng);
        let last = self.cumulative.len() - 1;
        let option = self
            .cumulative
            .iter()
            .position(|&acc| u < acc)
            .unwrap_or(last);
        let action = self.policy.options()[option].sample(&self.option_features, rng);
        (option, action)
    }

    fn refresh(&mut self, context: &[f64]) {
        let policy = self.policy;
        let gating_features = policy.gating_features().of(context);
        policy
            .gating()
            .log_probabilities_into(&gating_features, &mut self.log_probabilities);
        self.cumulative.clear();
        let mut acc = 0.0;
        for l in &self.log_probabilities {
            acc += l.exp();
            self.cumulative.push(acc);
        }
        self.option_features.clear();
        policy
            .option_features()
            .extend(context, &mut self.option_features);
        match &mut self.context {
            Some(c) => {
                c.clear();
                c.extend_from_slice(context);
            }
            None => self.context = Some(context.to_vec()),
        }
    }
}

/// Whether `a` and `b` hold the same values bit for bit (so that `-0.0` and `0.0`, whose
/// features may differ in the sign of a zero, are not taken for one another).
pub(super) fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{Features, LinearGaussian, SoftmaxGating};
    use nalgebra::DMatrix;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn policy(context_dim: usize) -> MixedOptions {
        let options = (0..4)
            .map(|o| {
                LinearGaussian::new(
                    DVector::from_fn(3, |i, _| (o * 3 + i) as f64 * 0.1),
                    DMatrix::from_fn(3, context_dim, |i, j| 0.05 * (i + j) as f64),
                    DMatrix::from_fn(3, 3, |i, j| if i == j { 0.5 } else { 0.1 }),
                )
                .unwrap()
            })
            .collect();
        let (option_features, gating_features) = if context_dim == 0 {
            (Features::None, Features::Bias)
        } else {
            (Features::Linear, Features::Quadratic)
        };
        let mut p =
            MixedOptions::new(option_features, gating_features, options, context_dim).unwrap();
        let d = gating_features.dim(context_dim);
        let theta = DMatrix::from_fn(4, d, |o, j| 0.3 * o as f64 - 0.2 * j as f64);
        p.set_gating(SoftmaxGating::from_parameters(theta).unwrap())
            .unwrap();
        p
    }

    /// The sampler's draws are `MixedOptions::sample`'s, bit for bit, for repeated and for
    /// changing contexts (including `0.0` after `-0.0`).
    #[test]
    fn draws_are_the_policys_own() {
        for (context_dim, contexts) in [
            (0, vec![vec![]; 50]),
            (
                2,
                (0..50)
                    .map(|i| match i % 5 {
                        0 | 1 => vec![0.5, -1.0],
                        2 => vec![-0.0, 0.25],
                        3 => vec![0.0, 0.25],
                        _ => vec![i as f64 * 0.01, 1.0],
                    })
                    .collect(),
            ),
        ] {
            let p = policy(context_dim);
            let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
            let mut sampler = Sampler::new(&p);
            for s in &contexts {
                let (oa, xa) = p.sample(s, &mut a);
                let (ob, xb) = sampler.sample(s, &mut b);
                assert_eq!(oa, ob);
                let bits = |x: &DVector<f64>| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&xa), bits(&xb));
            }
        }
    }
}
