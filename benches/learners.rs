//! One learner update on 1000 samples: REPS with 15-D actions and 3 baseline features (the
//! reaching task's shapes), HiREPS, LHiREPS (EM, non-EM) and LHiREPS-plus with 10 options (its
//! update without a memory: the birth–death step on this one batch).
//!
//! `cargo bench --bench learners`. Reference: a numpy/scipy contextual REPS, 0.84 ms per update on a machine like this one.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use versatile::learner::{Algorithm, Batch, Learner};
use versatile::policy::{Features, LinearGaussian, MixedOptions};

// Measure with the allocator of the binaries (see app/src/main.rs).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const ACTIONS: usize = 15;
const SAMPLES: usize = 1000;

/// A K-option policy on a 1-D context and a batch of 1000 samples with a multi-modal reward.
fn setup(k: usize) -> (MixedOptions, Batch) {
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

fn updates(c: &mut Criterion) {
    let (one, batch_one) = setup(1);
    let reps = Algorithm::from_label("reps").unwrap();
    c.bench_function("reps update, 1000 samples, 15-D, 3 features", |b| {
        b.iter(|| reps.update(black_box(&one), black_box(&batch_one)).unwrap())
    });
    let (ten, batch_ten) = setup(10);
    for label in ["hireps", "lhireps-em", "lhireps", "lhireps-plus"] {
        let learner = Algorithm::from_label(label).unwrap();
        c.bench_function(
            &format!("{label} update, 10 options, 1000 samples, 15-D"),
            |b| {
                b.iter(|| {
                    learner
                        .update(black_box(&ten), black_box(&batch_ten))
                        .unwrap()
                })
            },
        );
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(4));
    targets = updates
}
criterion_main!(benches);
