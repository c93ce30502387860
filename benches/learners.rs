//! One learner update on 1000 samples: REPS with 15-D actions and 3 baseline features (the
//! reaching task's shapes), HiREPS, LHiREPS (EM, non-EM) and LHiREPS-plus with 10 options (its
//! update without a memory: the birth–death step on this one batch).
//!
//! `cargo bench --bench learners`. Reference: a numpy/scipy contextual REPS, 0.84 ms per update on a machine like this one.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use versatile::learner::{Algorithm, Learner};

// Measure with the allocator of the binaries (see app/src/main.rs).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

// The update's input, shared with `examples/update_cost.rs` (instruction counts under callgrind).
#[path = "support/update_batch.rs"]
mod update_batch;
use update_batch::setup;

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
