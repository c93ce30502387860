//! One learner's update on the batch of `benches/learners.rs`, repeated: for instruction counts
//! under callgrind, which are repeatable on a loaded machine where wall times are not.
//!
//! ```text
//! cargo build --release --example update_cost
//! RAYON_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file=/tmp/cg.%p target/release/examples/update_cost lhireps-plus 3
//! ```
//!
//! One worker thread (`RAYON_NUM_THREADS=1`), because callgrind counts the instructions of a
//! worker that spins while it waits for work; the update's results do not depend on it.
//!
//! The per-update count is the difference of two runs (`UPDATES` = 3 and 1) over 2, which
//! removes the batch's construction. Arguments: `LABEL [UPDATES] [--behaviours]` (default 1
//! update; `--behaviours` gives every sample a 4-value behaviour descriptor, its first four
//! action coordinates, so that LHiREPS-plus's behaviour tests run as on the reaching task).

use std::hint::black_box;

use versatile::learner::{Algorithm, Learner};

#[path = "../benches/support/update_batch.rs"]
mod update_batch;

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> versatile::Result<()> {
    let mut args = std::env::args().skip(1);
    let label = args.next().unwrap_or_else(|| "lhireps-plus".into());
    let updates = args
        .next()
        .map_or(Ok(1), |t| t.parse::<usize>())
        .map_err(|e| versatile::Error::invalid("UPDATES", e, "a number of updates"))?;
    let learner = Algorithm::from_label(&label)?;
    // REPS learns one option; the others are measured on the benchmark's ten.
    let options = if label == "reps" { 1 } else { 10 };
    let (policy, mut batch) = update_batch::setup(options);
    if args.next().as_deref() == Some("--behaviours") {
        let actions = &batch.actions;
        batch.behaviours = Some(nalgebra::DMatrix::from_fn(actions.nrows(), 4, |i, j| {
            actions[(i, j)]
        }));
    }
    for _ in 0..updates {
        black_box(learner.update(black_box(&policy), black_box(&batch))?);
    }
    Ok(())
}
