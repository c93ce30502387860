//! 100-step PD + feedforward episodes of the 3-link arm per second, for both backends, one arm
//! at a time and batched ([`ArmBatch`], the batch size in the name: `rapier-batch-32` steps 32
//! arms in one rapier world), beside a raw rapier2d loop of one arm with the crate's settings
//! (`raw-rapier-single-arm`, the ceiling of the one-arm backend) and the same raw loop with 16
//! and 64 arms in one world (`raw-rapier-16-arms`: what batching gains without the crate), and
//! the share of a rapier episode spent inside `PhysicsPipeline::step`.
//!
//! Targets (one core, our choice from reference implementations measured on a machine like this
//! one): rapier ≥ 2,500 episodes/s, analytic ≥ 50,000 episodes/s; the analytic dynamics alone
//! against a hand-written analytic planar simulator's 85,000 episodes/s.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use versatile::robot::{
    make_batch, make_simulator, ArmBatch, ArmSimulator, Backend, ChainDynamics, JointReference,
    PlanarChain, RapierArm, SimConfig,
};

#[path = "support/min_jerk.rs"]
mod min_jerk;
#[path = "support/raw_rapier.rs"]
mod raw_rapier;

use min_jerk::{reference, DT};

// Measure with the allocator of the binaries (see app/src/main.rs).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn episode(sim: &mut dyn ArmSimulator, reference: &[[[f64; 3]; 3]]) -> f64 {
    sim.reset(&reference[0][0], &[0.0; 3]).expect("reset");
    for r in reference {
        sim.step_tracking(&JointReference::new(&r[0], &r[1], &r[2]))
            .expect("step");
    }
    sim.q()[0]
}

/// One episode of every lane of `batch`, all on the same reference.
fn batch_episode(batch: &mut dyn ArmBatch, reference: &[[[f64; 3]; 3]]) -> f64 {
    let lanes = batch.lanes();
    let q0 = vec![reference[0][0].as_slice(); lanes];
    let qd0 = vec![[0.0; 3].as_slice(); lanes];
    batch.reset(&q0, &qd0).expect("reset");
    let mut failed: Vec<Option<versatile::Error>> = (0..lanes).map(|_| None).collect();
    let mut refs = Vec::with_capacity(lanes);
    for r in reference {
        refs.clear();
        refs.resize(lanes, JointReference::new(&r[0], &r[1], &r[2]));
        batch.step_tracking(&refs, &mut failed).expect("step");
    }
    assert!(failed.iter().all(Option::is_none), "a lane failed");
    batch.q(lanes - 1)[0]
}

/// The batch sizes benchmarked.
const BATCH_SIZES: [usize; 4] = [8, 16, 32, 64];

fn chain() -> PlanarChain {
    PlanarChain::from_urdf_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/planar_3link.urdf"
    ))
    .expect("planar_3link.urdf")
}

fn episodes(c: &mut Criterion) {
    let chain = chain();
    let reference = reference();
    let mut group = c.benchmark_group("episode_100_steps");
    group
        .throughput(Throughput::Elements(1))
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .sample_size(20);
    for backend in [Backend::Rapier, Backend::Analytic] {
        let config = SimConfig::default().with_backend(backend);
        let mut sim = make_simulator(&chain, &config).expect("simulator");
        group.bench_function(backend.to_string(), |b| {
            b.iter(|| black_box(episode(sim.as_mut(), black_box(&reference))));
        });
    }
    let mut raw = raw_rapier::RawArm::with_arms(&chain, &reference, 1);
    group.bench_function("raw-rapier-single-arm", |b| {
        b.iter(|| black_box(raw.episode(black_box(&reference))));
    });
    for backend in [Backend::Rapier, Backend::Analytic] {
        for lanes in BATCH_SIZES {
            let config = SimConfig::default().with_backend(backend).with_lanes(lanes);
            let mut batch = make_batch(&chain, &config).expect("batch");
            group.throughput(Throughput::Elements(lanes as u64));
            group.bench_function(format!("{backend}-batch-{lanes}"), |b| {
                b.iter(|| black_box(batch_episode(batch.as_mut(), black_box(&reference))));
            });
        }
    }
    group.throughput(Throughput::Elements(1));
    // The analytic dynamics alone, as the reference "hand-written analytic planar dynamics" figure
    // (85,000 episodes/s) measures it: the reference's inverse-dynamics torques replayed open
    // loop through semi-implicit Euler, without the tracking controller (no feedforward pass per
    // step, no implicit PD solve, no limits).
    let mut dynamics = ChainDynamics::new(&chain);
    let gravity = chain.gravity_in_plane([0.0, 0.0, 0.0]);
    let torques: Vec<[f64; 3]> = reference
        .iter()
        .map(|r| {
            let mut tau = [0.0; 3];
            dynamics
                .inverse_dynamics(&r[0], &r[1], &r[2], gravity, &mut tau)
                .expect("inverse dynamics");
            tau
        })
        .collect();
    group.bench_function("analytic-dynamics-only", |b| {
        b.iter(|| {
            let (mut q, mut qd) = (reference[0][0], [0.0; 3]);
            for tau in black_box(&torques) {
                dynamics
                    .step_semi_implicit(&mut q, &mut qd, tau, gravity, DT)
                    .expect("step");
            }
            black_box(q[0])
        });
    });
    group.finish();
}

/// Wall time of rapier episodes split into `PhysicsPipeline::step` and everything else
/// (feedforward, motor and torque set-up, read-back, reset).
fn pipeline_overhead(_c: &mut Criterion) {
    let chain = chain();
    let reference = reference();
    let mut arm = RapierArm::new(&chain, &SimConfig::default()).expect("rapier");
    for _ in 0..200 {
        episode(&mut arm, &reference);
    }
    arm.set_profiling(true);
    let n = 2000;
    let start = Instant::now();
    for _ in 0..n {
        black_box(episode(&mut arm, &reference));
    }
    let total = start.elapsed();
    let inside = arm.pipeline_time();
    let per = |d: Duration| d.as_secs_f64() * 1e6 / n as f64;
    println!(
        "rapier episode: {:.1} µs total = {:.1} µs in PhysicsPipeline::step + {:.1} µs outside \
         ({:.0} % overhead), {:.0} episodes/s (profiled)",
        per(total),
        per(inside),
        per(total - inside),
        100.0 * (total - inside).as_secs_f64() / total.as_secs_f64(),
        n as f64 / total.as_secs_f64()
    );
}

/// CPU time (user + system) of the calling thread, from `/proc/thread-self/stat` (Linux; 10 ms
/// ticks). On a shared machine wall time understates per-core speed; CPU time does not.
fn thread_cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(Duration::from_millis(ticks * 10))
}

/// Episodes per CPU-second (one core), robust to other processes sharing the machine.
fn episodes_per_cpu_second(_c: &mut Criterion) {
    let chain = chain();
    let reference = reference();
    for backend in [Backend::Rapier, Backend::Analytic] {
        let mut sim =
            make_simulator(&chain, &SimConfig::default().with_backend(backend)).expect("simulator");
        let (Some(cpu0), wall0) = (thread_cpu_time(), Instant::now()) else {
            println!("no /proc/thread-self/stat: CPU-time figure skipped");
            return;
        };
        let mut n = 0u64;
        while wall0.elapsed() < Duration::from_secs(3) {
            for _ in 0..100 {
                black_box(episode(sim.as_mut(), &reference));
            }
            n += 100;
        }
        let cpu = thread_cpu_time().unwrap_or(cpu0) - cpu0;
        let wall = wall0.elapsed();
        println!(
            "{backend}: {n} episodes, {:.0} episodes per CPU-second, {:.0} per wall-second \
             (CPU share {:.0} %)",
            n as f64 / cpu.as_secs_f64(),
            n as f64 / wall.as_secs_f64(),
            100.0 * cpu.as_secs_f64() / wall.as_secs_f64()
        );
    }
}

/// Batched episodes per CPU-second (one core), beside the raw one-arm rapier loop's.
fn batched_episodes_per_cpu_second(_c: &mut Criterion) {
    let chain = chain();
    let reference = reference();
    let mut raw = raw_rapier::RawArm::with_arms(&chain, &reference, 1);
    let measure = |name: String, lanes: usize, run: &mut dyn FnMut() -> f64| {
        // One untimed second first: the first loop measured otherwise ran while the core was
        // still slow (the raw loop at half its later speed, measured).
        let warm = Instant::now();
        while warm.elapsed() < Duration::from_secs(1) {
            black_box(run());
        }
        let Some(cpu0) = thread_cpu_time() else {
            return;
        };
        let wall0 = Instant::now();
        let mut n = 0u64;
        while wall0.elapsed() < Duration::from_secs(3) {
            black_box(run());
            n += lanes as u64;
        }
        let cpu = thread_cpu_time().unwrap_or(cpu0) - cpu0;
        println!(
            "{name}: {n} episodes, {:.0} episodes per CPU-second",
            n as f64 / cpu.as_secs_f64()
        );
    };
    measure("raw-rapier-single-arm".into(), 1, &mut || {
        raw.episode(&reference)
    });
    // The same raw loop with N arms in one world: what batching gains without the crate.
    for lanes in [16, 64] {
        let mut arms = raw_rapier::RawArm::with_arms(&chain, &reference, lanes);
        measure(format!("raw-rapier-{lanes}-arms"), lanes, &mut || {
            arms.episode(&reference)
        });
    }
    for backend in [Backend::Rapier, Backend::Analytic] {
        for lanes in BATCH_SIZES {
            let config = SimConfig::default().with_backend(backend).with_lanes(lanes);
            let mut batch = make_batch(&chain, &config).expect("batch");
            measure(format!("{backend}-batch-{lanes}"), lanes, &mut || {
                batch_episode(batch.as_mut(), &reference)
            });
        }
    }
}

criterion_group!(
    benches,
    batched_episodes_per_cpu_second,
    episodes,
    pipeline_overhead,
    episodes_per_cpu_second
);
criterion_main!(benches);
