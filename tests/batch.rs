//! Batched simulation gives every lane the bits of one arm alone: the built-in batches
//! ([`make_batch`]: rapier's many-arms world, the analytic lanes) and the reaching task's batch
//! evaluation against one-arm stepping, on healthy and damaged arms, with limits, gravity,
//! substeps, a diverging lane and idle lanes.

use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use versatile::robot::{
    damage_urdf, make_batch, make_simulator, ArmBatch, Backend, Damage, JointReference,
    PlanarChain, SimConfig, SimulatorFactory,
};
use versatile::task::reach::Obstacle;
use versatile::task::{ReachTask, ReachTaskConfig, Task};

// Only the move's shape: the lanes' ends are their own.
#[allow(dead_code)]
#[path = "../benches/support/min_jerk.rs"]
mod min_jerk;

const STEPS: usize = 100;

fn manifest(rel: &str) -> String {
    format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn arm() -> PlanarChain {
    PlanarChain::from_urdf_file(manifest("robots/planar_3link.urdf")).unwrap()
}

fn damaged(damages: &[Damage]) -> PlanarChain {
    let text = std::fs::read_to_string(manifest("robots/planar_3link.urdf")).unwrap();
    damage_urdf(&text, "planar_3link.urdf", damages)
        .unwrap()
        .chain
}

/// Lane `lane`'s reference: a minimum-jerk move of its own size (lanes ≥ 3 push joint 2
/// against its ±3.1 rad limit), absurd from `nan_at` on.
fn reference(lane: usize, nan_at: Option<usize>, backend: Backend) -> Vec<[[f64; 3]; 3]> {
    let size = 0.3 + 0.9 * lane as f64;
    let to = [std::f64::consts::PI - size, size, -0.5 * size];
    let from = [std::f64::consts::PI, 0.0, 0.0];
    (0..STEPS)
        .map(|k| {
            let mut r = min_jerk::minimum_jerk(from, to, k as f64 / STEPS as f64);
            if nan_at.is_some_and(|n| k >= n) {
                // Rapier keeps a NaN motor target finite, an unbounded 1e300 N·m is not; the
                // analytic backend bounds the speed but not a NaN.
                match backend {
                    Backend::Rapier => r[2][1] = 1e36,
                    Backend::Analytic => r[0][1] = f64::NAN,
                }
            }
            r
        })
        .collect()
}

/// What one arm does at each step: (q, q̇, τ) bits, or the error message of the step it failed.
type Trace = Vec<Result<Vec<u64>, String>>;

fn bits(q: &[f64], qd: &[f64], tau: &[f64]) -> Vec<u64> {
    q.iter().chain(qd).chain(tau).map(|x| x.to_bits()).collect()
}

fn start(lane: usize) -> [f64; 3] {
    [std::f64::consts::PI - 0.05 * lane as f64, 0.0, 0.0]
}

fn alone(chain: &PlanarChain, config: &SimConfig, refs: &[[[f64; 3]; 3]], q0: [f64; 3]) -> Trace {
    let mut sim = make_simulator(chain, config).unwrap();
    sim.reset(&q0, &[0.0; 3]).unwrap();
    let mut trace = Vec::new();
    for r in refs {
        match sim.step_tracking(&JointReference::new(&r[0], &r[1], &r[2])) {
            Ok(()) => trace.push(Ok(bits(sim.q(), sim.qd(), sim.applied_torque()))),
            Err(e) => {
                trace.push(Err(e.to_string()));
                break;
            }
        }
    }
    trace
}

fn batched(
    batch: &mut dyn ArmBatch,
    refs: &[Vec<[[f64; 3]; 3]>],
    starts: &[[f64; 3]],
) -> Vec<Trace> {
    let q0: Vec<&[f64]> = starts.iter().map(|q| q.as_slice()).collect();
    let qd0 = vec![[0.0; 3].as_slice(); starts.len()];
    batch.reset(&q0, &qd0).unwrap();
    let mut traces = vec![Trace::new(); starts.len()];
    let mut failed: Vec<Option<versatile::Error>> = (0..starts.len()).map(|_| None).collect();
    for k in 0..STEPS {
        let references: Vec<JointReference<'_>> = refs
            .iter()
            .map(|r| JointReference::new(&r[k][0], &r[k][1], &r[k][2]))
            .collect();
        let before: Vec<bool> = failed.iter().map(Option::is_some).collect();
        batch.step_tracking(&references, &mut failed).unwrap();
        for l in 0..starts.len() {
            if before[l] {
                continue;
            }
            traces[l].push(match &failed[l] {
                Some(e) => Err(e.to_string()),
                None => Ok(bits(batch.q(l), batch.qd(l), batch.applied_torque(l))),
            });
        }
    }
    traces
}

/// Lane by lane, a batch of `lanes` (started: `started`, lane `nan_lane` diverging at step 40)
/// equals the one-arm runs; run twice so that the reset is checked too.
fn check(
    chain: &PlanarChain,
    config: SimConfig,
    lanes: usize,
    started: usize,
    nan_lane: Option<usize>,
) {
    // Unbounded torques, so that the diverging lane does diverge.
    let config = config
        .with_lanes(lanes)
        .with_effort_limits(nan_lane.is_none() && config.enforce_effort_limits);
    let mut batch = make_batch(chain, &config).unwrap();
    assert_eq!(batch.lanes(), lanes);
    let refs: Vec<_> = (0..started)
        .map(|l| reference(l, (Some(l) == nan_lane).then_some(40), config.backend))
        .collect();
    let starts: Vec<[f64; 3]> = (0..started).map(start).collect();
    for round in 0..2 {
        let traces = batched(batch.as_mut(), &refs, &starts);
        for l in 0..started {
            let single = alone(chain, &config, &refs[l], starts[l]);
            assert_eq!(traces[l].len(), single.len(), "lane {l}, round {round}");
            for (k, (b, s)) in traces[l].iter().zip(&single).enumerate() {
                assert_eq!(b, s, "{:?} lane {l} step {k} round {round}", config.backend);
            }
            if Some(l) == nan_lane {
                // Rapier saturates instead (|q| ~ 1e17 rad, measured): an absurd lane then.
                let last = single.last().unwrap();
                assert!(
                    last.is_err() || config.backend == Backend::Rapier,
                    "{last:?}"
                );
            } else {
                assert!(single.iter().all(Result::is_ok));
            }
        }
    }
}

const BACKENDS: [Backend; 2] = [Backend::Rapier, Backend::Analytic];

#[test]
fn every_lane_is_the_one_arm_run_on_both_backends() {
    for backend in BACKENDS {
        check(
            &arm(),
            SimConfig::default().with_backend(backend),
            6,
            6,
            None,
        );
    }
}

#[test]
fn a_diverging_lane_fails_alone_and_idle_lanes_change_nothing() {
    for backend in BACKENDS {
        check(
            &arm(),
            SimConfig::default().with_backend(backend),
            7,
            5,
            Some(2),
        );
    }
}

#[test]
fn a_damaged_arm_with_a_locked_joint_batches_bit_for_bit() {
    let chain = damaged(&[Damage::Lock {
        joint: "joint2".into(),
        angle: 0.4,
    }]);
    for backend in BACKENDS {
        check(
            &chain,
            SimConfig::default().with_backend(backend),
            4,
            4,
            Some(3),
        );
    }
}

#[test]
fn gravity_substeps_and_effort_limits_batch_bit_for_bit() {
    let chain = damaged(&[Damage::Weaken {
        joint: "joint1".into(),
        factor: 0.002,
    }]);
    for backend in BACKENDS {
        let config = SimConfig::default()
            .with_backend(backend)
            .with_gravity([0.0, -9.81, 0.0])
            .with_substeps(if backend == Backend::Rapier { 3 } else { 1 });
        check(&chain, config, 5, 5, None);
        check(&arm(), config.with_position_limits(false), 3, 3, None);
    }
}

#[test]
fn bad_batch_shapes_are_errors() {
    let chain = arm();
    for backend in BACKENDS {
        let config = SimConfig::default().with_backend(backend).with_lanes(2);
        let mut batch = make_batch(&chain, &config).unwrap();
        let q = [0.0; 3];
        assert!(
            batch.reset(&[&q, &q, &q], &[&q, &q, &q]).is_err(),
            "more starts than lanes"
        );
        assert!(batch.reset(&[&q[..2]], &[&q]).is_err(), "short start");
        batch.reset(&[&q], &[&q]).unwrap();
        let r = JointReference::new(&q, &q, &q);
        let mut mask = vec![None, None];
        assert!(
            batch.step_tracking(&[r, r], &mut mask).is_err(),
            "one lane started"
        );
        let mut mask = vec![None];
        batch.step_tracking(&[r], &mut mask).unwrap();
        assert!(mask[0].is_none());
        for lanes in [0, versatile::robot::MAX_LANES + 1] {
            assert!(make_batch(&chain, &config.with_lanes(lanes)).is_err());
            assert!(config.with_lanes(lanes).validate().is_err());
        }
    }
}

/// The reaching task's batch evaluation is episode by episode the one-at-a-time evaluation,
/// with obstacles, with an episode that fails (a non-finite context) and one that diverges.
#[test]
fn reach_batches_are_the_one_at_a_time_evaluations() {
    for backend in BACKENDS {
        let task = ReachTask::new(ReachTaskConfig {
            obstacles: vec![Obstacle::Circle {
                center: [0.0, 1.5],
                radius: 0.2,
            }],
            sim: SimConfig::default().with_backend(backend).with_lanes(4),
            ..ReachTaskConfig::default()
        })
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let policy = task.initial_policy(1, &mut rng).unwrap();
        let mut contexts = Vec::new();
        let mut actions = Vec::new();
        for i in 0..11 {
            let s = task.sample_context(&mut rng);
            let (_, mut a) = policy.sample(s.as_slice(), &mut rng);
            if i == 5 {
                a *= 1e6; // an absurd action
            }
            contexts.push(if i == 3 {
                DVector::from_element(1, f64::NAN)
            } else {
                s
            });
            actions.push(a);
        }
        let mut worker = task.worker().unwrap();
        let together = task.evaluate_batch(&mut worker, &contexts, &actions);
        let mut worker = task.worker().unwrap();
        for (i, (s, a)) in contexts.iter().zip(&actions).enumerate() {
            let one = task.evaluate(&mut worker, s, a);
            match (&together[i], &one) {
                (Ok(x), Ok(y)) => assert_eq!(x, y, "{backend} episode {i}"),
                (Err(x), Err(y)) => assert_eq!(x.to_string(), y.to_string()),
                (x, y) => panic!("{backend} episode {i}: batch {x:?}, alone {y:?}"),
            }
        }
        assert!(together[3].is_err());
        assert!(together.iter().filter(|r| r.is_ok()).count() >= 9);
        // A user factory gets the one-arm loop, with the same results.
        let user = ReachTask::with_simulator(
            task.config().clone(),
            SimulatorFactory::new("mine", versatile::robot::make_simulator),
        )
        .unwrap();
        let mut worker = user.worker().unwrap();
        let looped = user.evaluate_batch(&mut worker, &contexts, &actions);
        for (x, y) in looped.iter().zip(&together) {
            assert_eq!(x.as_ref().ok(), y.as_ref().ok());
        }
    }
}

/// The analytic lanes are compiled per number of joints: the 2- and 5-link arms, with gravity,
/// batch bit for bit too (one lane pushed into its position limits).
#[test]
fn other_chain_lengths_batch_bit_for_bit() {
    for file in ["robots/planar_2link.urdf", "robots/planar_5link.urdf"] {
        let chain = PlanarChain::from_urdf_file(manifest(file)).unwrap();
        let n = chain.dof();
        let config = SimConfig::default()
            .with_backend(Backend::Analytic)
            .with_gravity([0.0, -9.81, 0.0])
            .with_lanes(6);
        let starts: Vec<Vec<f64>> = (0..5)
            .map(|l| (0..n).map(|i| 0.2 * i as f64 - 0.05 * l as f64).collect())
            .collect();
        // Lane l moves every joint by 0.4 (l + 1) rad along a minimum-jerk profile.
        let reference = |l: usize, k: usize| -> [Vec<f64>; 3] {
            let s = k as f64 / STEPS as f64;
            let p = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            let v = 30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4);
            let a = 60.0 * s - 180.0 * s.powi(2) + 120.0 * s.powi(3);
            let d = 0.4 * (l + 1) as f64;
            [
                starts[l].iter().map(|q| q + d * p).collect(),
                vec![d * v; n],
                vec![d * a; n],
            ]
        };
        let refs: Vec<Vec<[Vec<f64>; 3]>> = (0..starts.len())
            .map(|l| (0..STEPS).map(|k| reference(l, k)).collect())
            .collect();
        let mut batch = make_batch(&chain, &config).unwrap();
        let q0: Vec<&[f64]> = starts.iter().map(Vec::as_slice).collect();
        let zeros = vec![0.0; n];
        batch.reset(&q0, &vec![zeros.as_slice(); q0.len()]).unwrap();
        let mut failed: Vec<Option<versatile::Error>> = (0..q0.len()).map(|_| None).collect();
        let mut sims: Vec<_> = starts
            .iter()
            .map(|q| {
                let mut sim = make_simulator(&chain, &config).unwrap();
                sim.reset(q, &zeros).unwrap();
                sim
            })
            .collect();
        for k in 0..STEPS {
            let references: Vec<JointReference<'_>> = refs
                .iter()
                .map(|r| JointReference::new(&r[k][0], &r[k][1], &r[k][2]))
                .collect();
            batch.step_tracking(&references, &mut failed).unwrap();
            for (l, sim) in sims.iter_mut().enumerate() {
                sim.step_tracking(&references[l]).unwrap();
                assert!(failed[l].is_none(), "{file} lane {l} step {k}");
                assert_eq!(
                    bits(batch.q(l), batch.qd(l), batch.applied_torque(l)),
                    bits(sim.q(), sim.qd(), sim.applied_torque()),
                    "{file} lane {l} step {k}"
                );
            }
        }
    }
}

#[test]
fn a_user_factory_batch_is_a_loop_of_its_simulators() {
    let factory = SimulatorFactory::new("mine", make_simulator);
    let config = SimConfig::default().with_backend(Backend::Analytic);
    assert_eq!(factory.build_batch(&arm(), &config).unwrap().lanes(), 1);
    let batch = factory.build_batch(&arm(), &config.with_lanes(3)).unwrap();
    assert_eq!((batch.lanes(), batch.name()), (3, "analytic"));
}
