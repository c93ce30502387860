//! The batch of `benches/learners.rs`: a K-option policy with 15-D actions on a 1-D context and
//! 1000 samples of a three-target reward (the reaching task's shapes).

use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use versatile::learner::Batch;
use versatile::policy::{Features, LinearGaussian, MixedOptions};

pub const ACTIONS: usize = 15;
pub const SAMPLES: usize = 1000;

/// A K-option policy on a 1-D context and a batch of 1000 samples with a multi-modal reward.
pub fn setup(k: usize) -> (MixedOptions, Batch) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let options = (0..k)
        .map(|_| {
            let bias = DVector::from_fn(ACTIONS, |_, _| rng.random_range(-1.0..1.0));
            LinearGaussian::new(
                bias,
                DMatrix::zeros(ACTIONS, 1),
                DMatrix::from_diagonal_element(ACTIONS, ACTIONS, 0.5),
            )
            .unwrap()
        })
        .collect();
    let policy = MixedOptions::new(Features::Linear, Features::Quadratic, options, 1).unwrap();
    let targets: Vec<DVector<f64>> = (0..3)
        .map(|_| DVector::from_fn(ACTIONS, |_, _| rng.random_range(-1.0..1.0)))
        .collect();
    let mut batch = Batch {
        contexts: DMatrix::zeros(SAMPLES, 1),
        actions: DMatrix::zeros(SAMPLES, ACTIONS),
        ..Batch::default()
    };
    for i in 0..SAMPLES {
        let s: f64 = rng.random_range(-0.5..0.5);
        let (o, a) = policy.sample(&[s], &mut rng);
        let reward = targets
            .iter()
            .map(|t| -(&a - t).norm_squared() - s * a[0])
            .fold(f64::NEG_INFINITY, f64::max);
        batch.contexts[(i, 0)] = s;
        batch.actions.row_mut(i).copy_from(&a.transpose());
        batch.rewards.push(reward);
        batch.options.push(o);
    }
    (policy, batch)
}
