//! LHiREPS-plus with behaviour descriptors in the batch (docs/lhireps-plus.md, "Behaviour"):
//! redundancy and "explained" judged by what options do rather than by their weights; on the
//! reaching task the step's invariants (bounds met, K options in, K out, same seed same bits)
//! and its reduction to REPS at K = 1.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use versatile::learner::{
    Algorithm, Batch, LHiRepsPlus, LHiRepsPlusConfig, Learner, LearnerMemory, RepsConfig,
};
use versatile::policy::{Features, LinearGaussian, MixedOptions};
use versatile::robot::{Backend, SimConfig};
use versatile::task::{GaussianTask, GaussianTaskConfig, ReachTask, ReachTaskConfig, Task};

#[path = "support/plus_invariants.rs"]
mod plus_invariants;

fn gaussian() -> GaussianTask {
    GaussianTask::new(GaussianTaskConfig {
        initial_std: 0.5,
        ..GaussianTaskConfig::default()
    })
    .unwrap()
}

/// Behaviour (a + 1.5)²: the options at 1.5 and −4.5 do the same, far apart in weights.
fn folded(a: f64) -> f64 {
    (a + 1.5).powi(2)
}

/// Behaviour: which side of 3.5 the action lies (the options at 1.5 and −4.5 do the same, the
/// one at 4.5 all but always the other, and no sample does anything else).
fn side(a: f64) -> f64 {
    if a < 3.5 {
        1.0
    } else {
        2.0
    }
}

/// Two options 6 apart in weight space (12 floored standard deviations) that do the same, and
/// a third elsewhere, with the behaviours `behaviour`; `extra` adds a sample at 7.5.
fn two_alike(behaviour: fn(f64) -> f64, extra: bool) -> (MixedOptions, Batch) {
    let task = gaussian();
    let option = |m: f64| LinearGaussian::isotropic(DVector::from_element(1, m), 0.25, 0).unwrap();
    let policy = MixedOptions::new(
        Features::None,
        Features::Bias,
        vec![option(1.5), option(-4.5), option(4.5)],
        0,
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let n = 300;
    let mut b = plus_invariants::batch_of(&policy, n, &mut rng, |a| task.reward(a));
    if extra {
        b.actions[(0, 0)] = 7.5;
        b.rewards[0] = task.reward(7.5);
    }
    b.behaviours = Some(DMatrix::from_fn(n, 1, |i, _| behaviour(b.actions[(i, 0)])));
    (policy, b)
}

#[test]
fn options_that_do_the_same_are_redundant_however_far_apart_their_weights() {
    let (policy, b) = two_alike(folded, true);
    let learner = LHiRepsPlus::new(LHiRepsPlusConfig::default());
    // By weights, nothing is redundant.
    let by_weights = learner
        .update(
            &policy,
            &Batch {
                behaviours: None,
                ..b.clone()
            },
        )
        .unwrap();
    assert!(
        plus_invariants::warnings_with(&by_weights.report.warnings, "re-initialised").is_empty(),
        "{:?}",
        by_weights.report.warnings
    );
    // By behaviour, the worse of the two is, and goes to the sample at 7.5, whose behaviour
    // (81) no kept option shows.
    let update = learner.update(&policy, &b).unwrap();
    let reborn = plus_invariants::warnings_with(&update.report.warnings, "re-initialised");
    assert_eq!(reborn.len(), 1, "{:?}", update.report.warnings);
    assert!(
        reborn[0].contains("behaviour symmetric KL"),
        "{}",
        reborn[0]
    );
    assert!(
        reborn[0].contains("best unexplained sample"),
        "{}",
        reborn[0]
    );
    let o = if reborn[0].starts_with("option 0") {
        0
    } else {
        1
    };
    assert!(
        reborn[0].starts_with(&format!("option {o} ")),
        "{}",
        reborn[0]
    );
    let born = &update.policy.options()[o];
    assert!((born.bias()[0] - 7.5).abs() < 1e-12, "{}", born.bias()[0]);
    assert!((born.covariance()[(0, 0)] - 0.25).abs() < 1e-12);
}

/// Judged by behaviour, a surplus option with nowhere unexplained to go is left as the LHiREPS
/// step made it (no uniform draw): the update is LHiREPS-EM's.
#[test]
fn with_nothing_unexplained_a_redundant_option_stays() {
    let (policy, b) = two_alike(side, true);
    let plus = LHiRepsPlus::new(LHiRepsPlusConfig::default())
        .update(&policy, &b)
        .unwrap();
    assert!(
        plus_invariants::warnings_with(&plus.report.warnings, "re-initialised").is_empty(),
        "{:?}",
        plus.report.warnings
    );
    let left = plus_invariants::warnings_with(&plus.report.warnings, "left as it is");
    assert_eq!(left.len(), 1, "{:?}", plus.report.warnings);
    assert!(left[0].contains("behaviour symmetric KL"), "{}", left[0]);
    let em = Algorithm::from_label("lhireps-em")
        .unwrap()
        .update(&policy, &b)
        .unwrap();
    assert_eq!(
        serde_json::to_string(&plus.policy).unwrap(),
        serde_json::to_string(&em.policy).unwrap()
    );
}

fn reach() -> ReachTask {
    ReachTask::new(ReachTaskConfig {
        sim: SimConfig::default().with_backend(Backend::Analytic),
        ..ReachTaskConfig::default()
    })
    .unwrap()
}

/// `n` episodes of `policy` on the reaching task, with their behaviours.
fn reach_batch(
    task: &ReachTask,
    worker: &mut <ReachTask as Task>::Worker,
    policy: &MixedOptions,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> Batch {
    let mut contexts = Vec::with_capacity(n);
    let mut actions = Vec::with_capacity(n);
    let mut options = Vec::with_capacity(n);
    for _ in 0..n {
        let s = task.sample_context(rng);
        let (o, a) = policy.sample(s.as_slice(), rng);
        contexts.push(s);
        actions.push(a);
        options.push(o);
    }
    let evaluations: Vec<_> = task
        .evaluate_batch(worker, &contexts, &actions)
        .into_iter()
        .map(Result::unwrap)
        .collect();
    let width = evaluations[0].behaviour.as_ref().unwrap().len();
    Batch {
        contexts: DMatrix::from_fn(n, 1, |i, _| contexts[i][0]),
        actions: DMatrix::from_fn(n, task.action_dim(), |i, j| actions[i][j]),
        rewards: evaluations.iter().map(|e| e.reward).collect(),
        options,
        behaviours: Some(DMatrix::from_fn(n, width, |i, j| {
            evaluations[i].behaviour.as_ref().unwrap()[j]
        })),
    }
}

/// Iterations of LHiREPS-plus on the reaching task with every step's invariants checked;
/// returns the final policy and the re-initialisations judged by behaviour.
fn train_reach(options: usize, seed: u64, iterations: usize) -> (MixedOptions, usize) {
    let task = reach();
    let mut worker = task.worker().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut policy = task.initial_policy(options, &mut rng).unwrap();
    let config = LHiRepsPlusConfig::default();
    let learner = LHiRepsPlus::new(config);
    let mut memory = LearnerMemory::default();
    let mut by_behaviour = 0;
    for iteration in 0..iterations {
        let b = reach_batch(&task, &mut worker, &policy, 200, &mut rng);
        let update = learner
            .update_with_memory(&policy, &b, &mut memory)
            .unwrap();
        let features = update.policy.gating_features().of(&[0.0]);
        by_behaviour += plus_invariants::check_step(
            &update,
            &config,
            options,
            &features,
            iteration,
            "behaviour symmetric KL",
        );
        policy = update.policy;
    }
    (policy, by_behaviour)
}

#[test]
fn on_reaching_every_step_meets_its_bounds_and_keeps_k_options() {
    let (policy, by_behaviour) = train_reach(5, 7, 12);
    // The invariants were checked on options re-initialised by behaviour too.
    assert!(
        by_behaviour > 0,
        "no option was judged redundant by behaviour"
    );
    assert!(policy.options().iter().all(|o| o
        .bias()
        .iter()
        .chain(o.covariance().iter())
        .all(|v| v.is_finite())));
}

#[test]
fn on_reaching_the_same_seed_gives_the_same_bits() {
    let a = serde_json::to_string(&train_reach(5, 9, 6).0).unwrap();
    assert_eq!(a, serde_json::to_string(&train_reach(5, 9, 6).0).unwrap());
    assert_ne!(a, serde_json::to_string(&train_reach(5, 10, 6).0).unwrap());
}

#[test]
fn one_option_with_behaviours_is_reps() {
    let task = reach();
    let mut worker = task.worker().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let policy = task.initial_policy(1, &mut rng).unwrap();
    let b = reach_batch(&task, &mut worker, &policy, 300, &mut rng);
    let reps = Algorithm::Reps(RepsConfig::default())
        .update(&policy, &b)
        .unwrap();
    let plus = Algorithm::from_label("lhireps-plus")
        .unwrap()
        .update_with_memory(&policy, &b, &mut LearnerMemory::default())
        .unwrap();
    let (a, c) = (&reps.policy.options()[0], &plus.policy.options()[0]);
    let scale = a.bias().amax().max(1.0);
    assert!((a.bias() - c.bias()).amax() < 1e-7 * scale);
    assert!((a.covariance() - c.covariance()).amax() < 1e-7 * a.covariance().amax());
}

/// Two surplus options and an archive of two: near copies of the best unexplained episode
/// (behaviours 81, 81.3, 81.7) and a worse one that does something else (behaviour 120). The
/// diverse archive keeps the best copy and the other episode, so the second surplus option goes
/// there; the plain archive keeps two copies, and once the first option is reborn at them it
/// explains both, so the second stays.
#[test]
fn a_diverse_archive_keeps_a_place_that_near_copies_would_crowd_out() {
    let task = gaussian();
    let option = |m: f64| LinearGaussian::isotropic(DVector::from_element(1, m), 0.25, 0).unwrap();
    let policy = MixedOptions::new(
        Features::None,
        Features::Bias,
        vec![option(1.5), option(-4.5), option(4.5), option(1.5)],
        0,
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let n = 3000;
    let mut b = plus_invariants::batch_of(&policy, n, &mut rng, |a| task.reward(a));
    let mut behaviours = DMatrix::from_fn(n, 1, |i, _| folded(b.actions[(i, 0)]));
    let top = b.rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // (action, behaviour, reward above the batch's best)
    let special = [
        (7.5, 81.0, 1.0),
        (7.51, 81.3, 0.99),
        (7.52, 81.7, 0.98),
        (7.6, 120.0, 0.5),
    ];
    for (i, (a, beh, above)) in special.into_iter().enumerate() {
        b.actions[(i, 0)] = a;
        behaviours[(i, 0)] = beh;
        b.rewards[i] = top + above;
    }
    b.behaviours = Some(behaviours);
    let births = |diverse_archive: bool| {
        let update = LHiRepsPlus::new(LHiRepsPlusConfig {
            archive_size: 2,
            diverse_archive,
            ..LHiRepsPlusConfig::default()
        })
        .update(&policy, &b)
        .unwrap();
        let reborn: Vec<f64> =
            plus_invariants::warnings_with(&update.report.warnings, "re-initialised")
                .iter()
                .map(|w| {
                    let o: usize = w["option ".len()..]
                        .split(' ')
                        .next()
                        .unwrap()
                        .parse()
                        .unwrap();
                    update.policy.options()[o].bias()[0]
                })
                .collect();
        let left = plus_invariants::warnings_with(&update.report.warnings, "left as it is").len();
        (reborn, left, update.report.warnings)
    };
    let (reborn, left, warnings) = births(true);
    assert_eq!(reborn, vec![7.5, 7.6], "{warnings:?}");
    assert_eq!(left, 0, "{warnings:?}");
    let (reborn, left, warnings) = births(false);
    assert_eq!(reborn, vec![7.5], "{warnings:?}");
    assert_eq!(left, 1, "{warnings:?}");
}
