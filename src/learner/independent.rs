//! K independent REPS runs sharing one episode budget: the naive baseline for diversity.
//!
//! The policy holds K options under a uniform gating that never changes, so the run loop draws
//! each sample's option uniformly and the K runs share the iteration's N episodes (about N/K
//! each: the counts are multinomial, not exactly equal). Option o is updated by episodic
//! contextual REPS ([`Reps`], thesis §2.2) on the samples it generated and on nothing else: its
//! own baseline V(s), its own η, its own KL bound ε. So K options trained for I iterations with N
//! samples each cost exactly the episodes of one LHiREPS or HiREPS run of the same shape, and
//! differ from K separate REPS runs of N/K samples only in that multinomial split.
//!
//! An option that drew fewer samples than a REPS update on ε needs (ε < log n) keeps its
//! parameters for that iteration, with a warning.

use super::{
    policy_kl, Batch, Learner, PreparedBatch, Reps, RepsConfig, RunShape, Update, UpdateReport,
};
use crate::policy::MixedOptions;
use crate::{Error, Result};

/// The K-independent-REPS learner (label `reps-independent`).
#[derive(Debug, Clone, Copy)]
pub struct IndependentReps {
    config: RepsConfig,
}

impl IndependentReps {
    /// Independent REPS runs, one per option, each with `config`.
    #[must_use]
    pub fn new(config: RepsConfig) -> Self {
        Self { config }
    }

    /// Option `o`'s samples as a one-option batch, and the one-option policy they came from.
    fn sub_problem(
        policy: &MixedOptions,
        batch: &Batch,
        o: usize,
    ) -> Result<(MixedOptions, Batch)> {
        let rows: Vec<usize> = (0..batch.len())
            .filter(|&i| batch.options[i] == o)
            .collect();
        let single = MixedOptions::new(
            policy.option_features(),
            policy.gating_features(),
            vec![policy.options()[o].clone()],
            batch.contexts.ncols(),
        )?;
        let sub = Batch {
            contexts: batch.contexts.select_rows(&rows),
            actions: batch.actions.select_rows(&rows),
            rewards: rows.iter().map(|&i| batch.rewards[i]).collect(),
            options: vec![0; rows.len()],
            behaviours: batch.behaviours.as_ref().map(|b| b.select_rows(&rows)),
        };
        Ok((single, sub))
    }
}

impl Learner for IndependentReps {
    fn name(&self) -> &'static str {
        "reps-independent"
    }

    /// Each run's bound must be feasible on its share N/K of the smallest batch.
    fn check(&self, shape: &RunShape) -> Result<()> {
        self.config.validate()?;
        let share = shape.samples / shape.options.max(1);
        let limit = (share as f64).ln();
        if share < 2 || self.config.epsilon >= limit {
            return Err(Error::invalid(
                "epsilon",
                self.config.epsilon,
                format!(
                    "each of the {} REPS runs sees about {share} new samples per iteration: its KL bound must be below log {share} = {limit:.4}",
                    shape.options
                ),
            ));
        }
        Ok(())
    }

    fn update(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update> {
        self.config.validate()?;
        batch.validate(policy)?;
        let mut new = policy.clone();
        let mut report = UpdateReport {
            kappa: f64::NAN,
            ..UpdateReport::default()
        };
        let mut kl_sum = 0.0;
        let mut updated = 0usize;
        for o in 0..policy.len() {
            let (single, sub) = Self::sub_problem(policy, batch, o)?;
            let n = sub.len();
            if n < 2 || self.config.epsilon >= (n as f64).ln() {
                report.warnings.push(format!(
                    "option {o} drew {n} samples, too few for a REPS step with ε = {}: kept unchanged",
                    self.config.epsilon
                ));
                report.options.push(super::OptionReport {
                    dead: true,
                    effective_samples: n,
                    ..super::OptionReport::default()
                });
                report.dead_options += 1;
                continue;
            }
            let step = Reps::new(self.config).update(&single, &sub)?;
            new.set_option(o, step.policy.options()[0].clone())?;
            kl_sum += step.report.kl_weights;
            updated += 1;
            report.dead_options += step.report.dead_options;
            report
                .at_bound
                .extend(step.report.at_bound.iter().map(|b| format!("{b}[{o}]")));
            report.warnings.extend(
                step.report
                    .warnings
                    .iter()
                    .map(|w| format!("option {o}: {w}")),
            );
            report.options.extend(step.report.options);
        }
        report.kl_weights = if updated > 0 {
            kl_sum / updated as f64
        } else {
            0.0
        };
        let prepared = PreparedBatch::new(policy, batch)?;
        report.kl_policy = policy_kl(&new, policy, &prepared);
        Ok(Update {
            policy: new,
            report,
        })
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, DVector};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::policy::{Features, LinearGaussian};

    /// Mean and covariance, bit for bit.
    fn parts(o: &LinearGaussian) -> (Vec<f64>, Vec<f64>) {
        (
            o.bias().as_slice().to_vec(),
            o.covariance().as_slice().to_vec(),
        )
    }

    fn policy(k: usize) -> MixedOptions {
        let options = (0..k)
            .map(|o| {
                LinearGaussian::new(
                    DVector::from_element(1, o as f64),
                    DMatrix::zeros(1, 0),
                    DMatrix::from_element(1, 1, 1.0),
                )
                .unwrap()
            })
            .collect();
        MixedOptions::new(Features::None, Features::Bias, options, 1).unwrap()
    }

    fn batch(policy: &MixedOptions, n: usize, seed: u64) -> Batch {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut b = Batch {
            contexts: DMatrix::zeros(n, 1),
            actions: DMatrix::zeros(n, 1),
            rewards: Vec::new(),
            options: Vec::new(),
            behaviours: None,
        };
        for i in 0..n {
            let (o, a) = policy.sample(&[0.0], &mut rng);
            b.actions[(i, 0)] = a[0];
            b.rewards.push(-(a[0] - 3.0).powi(2));
            b.options.push(o);
        }
        b
    }

    /// Each option's step is exactly REPS on its own samples, and the gating never moves.
    #[test]
    fn each_option_is_reps_on_its_own_samples() {
        let p = policy(3);
        let b = batch(&p, 300, 7);
        let config = RepsConfig::default();
        let step = IndependentReps::new(config).update(&p, &b).unwrap();
        for o in 0..3 {
            let (single, sub) = IndependentReps::sub_problem(&p, &b, o).unwrap();
            assert!(sub.len() > 50, "option {o} drew {}", sub.len());
            let alone = Reps::new(config).update(&single, &sub).unwrap();
            assert_eq!(
                parts(&step.policy.options()[o]),
                parts(&alone.policy.options()[0]),
                "option {o}"
            );
            assert_ne!(
                parts(&step.policy.options()[o]),
                parts(&p.options()[o]),
                "option {o} moved"
            );
        }
        assert_eq!(step.policy.gating().parameters(), p.gating().parameters());
        assert_eq!(step.report.options.len(), 3);
    }

    /// An option without enough samples keeps its parameters and says so.
    #[test]
    fn an_option_with_too_few_samples_is_kept() {
        let p = policy(2);
        let mut b = batch(&p, 40, 3);
        b.options.iter_mut().for_each(|o| *o = 0);
        b.options[0] = 1;
        let step = IndependentReps::new(RepsConfig::default())
            .update(&p, &b)
            .unwrap();
        assert_eq!(parts(&step.policy.options()[1]), parts(&p.options()[1]));
        assert_eq!(step.report.dead_options, 1);
        assert!(
            step.report.warnings[0].contains("option 1 drew 1 samples"),
            "{:?}",
            step.report.warnings
        );
    }

    /// The run-shape check uses each run's share of the batch.
    #[test]
    fn the_bound_must_be_feasible_on_each_share() {
        let learner = IndependentReps::new(RepsConfig::default());
        assert!(learner.check(&RunShape::new(10, 500)).is_ok());
        let err = learner.check(&RunShape::new(10, 15)).unwrap_err();
        assert!(err.to_string().contains("log 1"), "{err}");
    }
}
