//! Runs a fixed number of batched 100-step episodes of the 3-link arm (the `episodes` bench's
//! reference), for instruction counts under `valgrind --tool=callgrind`:
//! `cargo run --release --example batch_profile -- analytic 32 200` (32 lanes, 200 batches;
//! 0 lanes: one arm at a time; `raw 0 200`: the bench's raw rapier2d loop of one arm, `raw 16
//! 200` of 16 arms in one world).

use std::hint::black_box;
use versatile::robot::{
    make_batch, make_simulator, Backend, JointReference, PlanarChain, SimConfig,
};

#[path = "../benches/support/min_jerk.rs"]
mod min_jerk;
#[path = "../benches/support/raw_rapier.rs"]
mod raw_rapier;

use min_jerk::reference;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let backend = match args.get(1).map(String::as_str) {
        Some("rapier") => Backend::Rapier,
        Some("reach") => {
            reach(&args);
            return;
        }
        Some("raw") => {
            raw(&args);
            return;
        }
        _ => Backend::Analytic,
    };
    let lanes: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(32);
    let batches: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(100);
    let chain = PlanarChain::from_urdf_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/planar_3link.urdf"
    ))
    .expect("urdf");
    let reference = reference();
    if lanes == 0 {
        let mut sim =
            make_simulator(&chain, &SimConfig::default().with_backend(backend)).expect("sim");
        let start = std::time::Instant::now();
        let mut sum = 0.0;
        for _ in 0..batches {
            sim.reset(&reference[0][0], &[0.0; 3]).expect("reset");
            for r in &reference {
                sim.step_tracking(&JointReference::new(&r[0], &r[1], &r[2]))
                    .expect("step");
            }
            sum += sim.q()[0];
        }
        let el = start.elapsed().as_secs_f64();
        println!(
            "{batches} one-arm episodes: {:.0} episodes/s (q = {sum})",
            batches as f64 / el
        );
        return;
    }
    let config = SimConfig::default().with_backend(backend).with_lanes(lanes);
    let mut batch = make_batch(&chain, &config).expect("batch");
    let q0 = vec![reference[0][0].as_slice(); lanes];
    let qd0 = vec![[0.0; 3].as_slice(); lanes];
    let mut failed: Vec<Option<versatile::Error>> = (0..lanes).map(|_| None).collect();
    let mut refs = Vec::with_capacity(lanes);
    let mut sum = 0.0;
    let start = std::time::Instant::now();
    for _ in 0..batches {
        batch.reset(&q0, &qd0).expect("reset");
        for r in &reference {
            refs.clear();
            refs.resize(lanes, JointReference::new(&r[0], &r[1], &r[2]));
            batch.step_tracking(&refs, &mut failed).expect("step");
        }
        sum += batch.q(lanes - 1)[0];
    }
    let el = start.elapsed().as_secs_f64();
    assert!(failed.iter().all(Option::is_none));
    black_box(sum);
    println!(
        "{} episodes in {:.3} s: {:.0} episodes/s (q = {sum})",
        batches * lanes,
        el,
        (batches * lanes) as f64 / el
    );
}

/// `raw 0 EPISODES`: the episodes bench's raw rapier2d loop of one arm, the reference the
/// rapier batch is measured against.
fn raw(args: &[String]) {
    let arms: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1).max(1);
    let episodes: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(100);
    let chain = PlanarChain::from_urdf_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/planar_3link.urdf"
    ))
    .expect("urdf");
    let reference = reference();
    let mut world = raw_rapier::RawArm::with_arms(&chain, &reference, arms);
    let start = std::time::Instant::now();
    let sum: f64 = (0..episodes).map(|_| world.episode(&reference)).sum();
    let el = start.elapsed().as_secs_f64();
    println!(
        "{episodes} raw rapier worlds of {arms} arms: {:.0} arm-episodes/s (q = {sum})",
        (episodes * arms) as f64 / el
    );
}

/// `reach LANES EPISODES`: the reaching task's batched evaluation on the analytic backend.
fn reach(args: &[String]) {
    use rand::SeedableRng;
    use versatile::task::{ReachTask, ReachTaskConfig, Task};
    let lanes: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(32);
    let episodes: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(256);
    let task = ReachTask::new(ReachTaskConfig {
        sim: SimConfig::default()
            .with_backend(Backend::Analytic)
            .with_lanes(lanes),
        ..ReachTaskConfig::default()
    })
    .expect("task");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let policy = task.initial_policy(1, &mut rng).expect("policy");
    let (mut contexts, mut actions) = (Vec::new(), Vec::new());
    for _ in 0..episodes {
        let s = task.sample_context(&mut rng);
        let (_, a) = policy.sample(s.as_slice(), &mut rng);
        contexts.push(s);
        actions.push(a);
    }
    let mut worker = task.worker().expect("worker");
    let start = std::time::Instant::now();
    let results = task.evaluate_batch(&mut worker, &contexts, &actions);
    let el = start.elapsed().as_secs_f64();
    let ok = results.iter().filter(|r| r.is_ok()).count();
    let sum: f64 = results.iter().flatten().map(|e| e.reward).sum();
    println!(
        "{episodes} reach episodes ({ok} ok): {:.0} episodes/s (reward sum {sum})",
        episodes as f64 / el
    );
}
