//! 100-step PD + feedforward episodes of the 3-link arm per second, for both backends, and the
//! share of a rapier episode spent inside `PhysicsPipeline::step`.
//!
//! Targets (FACTS.md, one core): rapier ≥ 2,500 episodes/s, analytic ≥ 50,000 episodes/s.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use versatile::robot::{
    make_simulator, ArmSimulator, Backend, JointReference, PlanarChain, RapierArm, SimConfig,
};

const STEPS: usize = 100;
const DT: f64 = 0.01;

/// A minimum-jerk reference from (π, 0, 0) to (π − 1, 1, −1) over 1 s, precomputed.
fn reference() -> Vec<[[f64; 3]; 3]> {
    let (from, to) = (
        [std::f64::consts::PI, 0.0, 0.0],
        [std::f64::consts::PI - 1.0, 1.0, -1.0],
    );
    (0..STEPS)
        .map(|k| {
            let s = k as f64 * DT;
            let p = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            let v = 30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4);
            let a = 60.0 * s - 180.0 * s.powi(2) + 120.0 * s.powi(3);
            let mut r = [[0.0; 3]; 3];
            for j in 0..3 {
                let d = to[j] - from[j];
                r[0][j] = from[j] + d * p;
                r[1][j] = d * v;
                r[2][j] = d * a;
            }
            r
        })
        .collect()
}

fn episode(sim: &mut dyn ArmSimulator, reference: &[[[f64; 3]; 3]]) -> f64 {
    sim.reset(&reference[0][0], &[0.0; 3]).expect("reset");
    for r in reference {
        sim.step_tracking(&JointReference::new(&r[0], &r[1], &r[2]))
            .expect("step");
    }
    sim.q()[0]
}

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

criterion_group!(benches, episodes, pipeline_overhead);
criterion_main!(benches);
