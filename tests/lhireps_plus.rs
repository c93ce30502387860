//! LHiREPS-plus: the birth–death step's invariants (bounds met on every step, re-initialised
//! options included; K options in, K out; finite positive probabilities; same seed, same bits),
//! its reduction to REPS at K = 1, and its settings.

use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use versatile::learner::{
    Algorithm, Batch, LHiRepsPlus, LHiRepsPlusConfig, Learner, LearnerMemory, RepsConfig,
};
use versatile::policy::{Features, LinearGaussian, MixedOptions};
use versatile::task::{GaussianTask, GaussianTaskConfig, Task};
use versatile::Error;

#[path = "support/plus_invariants.rs"]
mod plus_invariants;

fn task() -> GaussianTask {
    GaussianTask::new(GaussianTaskConfig {
        initial_std: 0.5,
        ..GaussianTaskConfig::default()
    })
    .unwrap()
}

/// `n` samples of the Gaussian Task from `policy`.
fn batch(task: &GaussianTask, policy: &MixedOptions, n: usize, rng: &mut ChaCha8Rng) -> Batch {
    plus_invariants::batch_of(policy, n, rng, |a| task.reward(a))
}

/// Iterations of LHiREPS-plus on the Gaussian Task (K = 10) with every step's invariants
/// checked; returns the final policy and how many options were re-initialised.
fn train(seed: u64, iterations: usize) -> (MixedOptions, usize) {
    let task = task();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut policy = task.initial_policy(10, &mut rng).unwrap();
    let config = LHiRepsPlusConfig::default();
    let learner = LHiRepsPlus::new(config);
    let mut memory = LearnerMemory::default();
    let mut respawns = 0;
    for iteration in 0..iterations {
        let b = batch(&task, &policy, 300, &mut rng);
        let update = learner
            .update_with_memory(&policy, &b, &mut memory)
            .unwrap();
        respawns +=
            plus_invariants::check_step(&update, &config, 10, &[1.0], iteration, "re-initialised");
        // The Gaussian Task's rewards are positive: no ratio of costs, no dominated option.
        assert!(
            update
                .report
                .warnings
                .iter()
                .all(|w| !w.contains("dominated")),
            "{:?}",
            update.report.warnings
        );
        let new = &update.policy;
        assert!(new
            .options()
            .iter()
            .all(|o| o.bias()[0].is_finite() && o.covariance()[(0, 0)] > 0.0));
        policy = update.policy;
    }
    (policy, respawns)
}

#[test]
fn every_step_meets_its_bounds_and_keeps_k_options() {
    let (_, respawns) = train(3, 15);
    // The invariants were checked on re-initialised options too.
    assert!(respawns > 0, "no option was re-initialised");
}

#[test]
fn the_same_seed_gives_the_same_bits() {
    let a = serde_json::to_string(&train(5, 8).0).unwrap();
    let b = serde_json::to_string(&train(5, 8).0).unwrap();
    assert_eq!(a, b);
    assert_ne!(a, serde_json::to_string(&train(6, 8).0).unwrap());
}

/// Two options on one mode: the worse is re-initialised, at the initial covariance, with the
/// gating share 1/K, away from the kept ones.
#[test]
fn a_redundant_option_is_reinitialised_where_no_option_is() {
    let task = task();
    let option = |m: f64| LinearGaussian::isotropic(DVector::from_element(1, m), 0.25, 0).unwrap();
    let policy = MixedOptions::new(
        Features::None,
        Features::Bias,
        vec![option(1.5), option(1.6), option(-4.5)],
        0,
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut b = batch(&task, &policy, 300, &mut rng);
    // A sample at the unheld mode 7.5, as an earlier option's exploration would have drawn.
    b.actions[(0, 0)] = 7.5;
    b.rewards[0] = task.reward(7.5);
    let update = LHiRepsPlus::new(LHiRepsPlusConfig::default())
        .update(&policy, &b)
        .unwrap();
    let reborn = plus_invariants::warnings_with(&update.report.warnings, "re-initialised");
    assert_eq!(reborn.len(), 1, "{:?}", update.report.warnings);
    assert!(reborn[0].contains("redundant with option"), "{}", reborn[0]);
    let o = if reborn[0].starts_with("option 0") {
        0
    } else {
        1
    };
    let born = &update.policy.options()[o];
    assert!((born.bias()[0] - 7.5).abs() < 1e-12, "{}", born.bias()[0]);
    assert!((born.covariance()[(0, 0)] - 0.25).abs() < 1e-12);
    let share = update.policy.gating().log_probabilities(&[1.0])[o].exp();
    assert!((share - 1.0 / 3.0).abs() < 1e-9, "{share}");
}

#[test]
fn one_option_is_reps() {
    let task = task();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let policy = task.initial_policy(1, &mut rng).unwrap();
    let b = batch(&task, &policy, 300, &mut rng);
    let reps = Algorithm::Reps(RepsConfig::default())
        .update(&policy, &b)
        .unwrap();
    let plus = Algorithm::from_label("lhireps-plus")
        .unwrap()
        .update_with_memory(&policy, &b, &mut LearnerMemory::default())
        .unwrap();
    let (a, c) = (&reps.policy.options()[0], &plus.policy.options()[0]);
    assert!((a.bias() - c.bias()).amax() < 1e-7);
    assert!((a.covariance() - c.covariance()).amax() < 1e-7);
}

#[test]
fn settings_are_validated_and_defaulted() {
    let algo: Algorithm = serde_json::from_str(r#"{"algo": "lhireps-plus"}"#).unwrap();
    assert_eq!(algo, Algorithm::LhirepsPlus(LHiRepsPlusConfig::default()));
    assert_eq!(algo.label(), "lhireps-plus");
    let with = |set: fn(&mut LHiRepsPlusConfig)| {
        let mut c = LHiRepsPlusConfig::default();
        set(&mut c);
        c
    };
    for (name, config) in [
        (
            "redundancy_threshold",
            with(|c| c.redundancy_threshold = f64::NAN),
        ),
        ("explained_radius", with(|c| c.explained_radius = 0.0)),
        ("respawn_std", with(|c| c.respawn_std = Some(-1.0))),
        ("archive_size", with(|c| c.archive_size = 0)),
        ("dominated_ratio", with(|c| c.dominated_ratio = Some(1.0))),
        (
            "dominated_ratio",
            with(|c| c.dominated_ratio = Some(f64::INFINITY)),
        ),
        ("dominated_updates", with(|c| c.dominated_updates = 0)),
        (
            "dominated_respawn_scale",
            with(|c| c.dominated_respawn_scale = 0.0),
        ),
    ] {
        match Algorithm::LhirepsPlus(config).validate() {
            Err(Error::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
            other => panic!("{name}: {other:?}"),
        }
    }
}

/// `n` samples of a one-bowl cost, reward −(a² + 1) + `shift`, from `policy`, the first one
/// replaced by a = 4, which no option explains.
fn cost_batch(policy: &MixedOptions, n: usize, shift: f64, rng: &mut ChaCha8Rng) -> Batch {
    let cost = move |a: f64| shift - (a * a + 1.0);
    let mut b = plus_invariants::batch_of(policy, n, rng, cost);
    b.actions[(0, 0)] = 4.0;
    b.rewards[0] = cost(4.0);
    b
}

/// An option whose mean cost stays more than `dominated_ratio` times the best option's is
/// re-initialised after `dominated_updates` updates, at the best unexplained sample, with the
/// respawn covariance scaled by `dominated_respawn_scale`²; with rewards above 0 there are no
/// costs and the test never fires.
#[test]
fn a_dominated_option_is_reinitialised_after_its_updates_and_only_on_costs() {
    let option = |m: f64| LinearGaussian::isotropic(DVector::from_element(1, m), 0.25, 0).unwrap();
    let start = MixedOptions::new(
        Features::None,
        Features::Bias,
        vec![option(0.0), option(10.0)],
        0,
    )
    .unwrap();
    let config = LHiRepsPlusConfig {
        dominated_updates: 3,
        ..LHiRepsPlusConfig::default()
    };
    let learner = LHiRepsPlus::new(config);
    for shift in [0.0, 200.0] {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut memory = LearnerMemory::default();
        let mut policy = start.clone();
        for iteration in 0..3 {
            let b = cost_batch(&policy, 400, shift, &mut rng);
            let update = learner
                .update_with_memory(&policy, &b, &mut memory)
                .unwrap();
            plus_invariants::check_step(&update, &config, 2, &[1.0], iteration, "re-initialised");
            let reborn = plus_invariants::warnings_with(&update.report.warnings, "re-initialised");
            if shift > 0.0 || iteration < 2 {
                assert!(
                    reborn.is_empty(),
                    "shift {shift}, update {iteration}: {reborn:?}"
                );
            } else {
                assert_eq!(reborn.len(), 1, "{:?}", update.report.warnings);
                assert!(
                    reborn[0].starts_with("option 1 re-initialised: dominated: mean cost")
                        && reborn[0].contains("for 3 updates"),
                    "{}",
                    reborn[0]
                );
                // At the best sample option 0 does not explain (beyond 4 floored standard
                // deviations): a tail sample of option 0's or the one at 4, not where it was.
                let born = &update.policy.options()[1];
                let kept = &update.policy.options()[0];
                let gap = born.bias()[0] - kept.bias()[0];
                let floored = kept.covariance()[(0, 0)].max(0.25);
                assert!(gap * gap > 16.0 * floored, "{gap}");
                assert!(born.bias()[0] <= 4.0, "{}", born.bias()[0]);
                // 0.25 · 0.1²
                assert!((born.covariance()[(0, 0)] - 0.0025).abs() < 1e-15);
            }
            policy = update.policy;
        }
    }
}

/// Two options dominated in the same update: the second is placed where the first one's
/// restart, floored like every kept option, does not explain, so the two do not restart on the
/// same spot.
#[test]
fn two_dominated_options_restart_apart() {
    let option = |m: f64| LinearGaussian::isotropic(DVector::from_element(1, m), 0.25, 0).unwrap();
    let policy = MixedOptions::new(
        Features::None,
        Features::Bias,
        vec![option(0.0), option(10.0), option(-10.0)],
        0,
    )
    .unwrap();
    let config = LHiRepsPlusConfig {
        dominated_updates: 1,
        ..LHiRepsPlusConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut b = cost_batch(&policy, 400, 0.0, &mut rng);
    // Unexplained samples close together (and one far away), better than the dominated means.
    for (i, a) in [4.0, 4.3, -4.5].into_iter().enumerate() {
        b.actions[(i, 0)] = a;
        b.rewards[i] = -(a * a + 1.0);
    }
    let update = LHiRepsPlus::new(config).update(&policy, &b).unwrap();
    let reborn = plus_invariants::warnings_with(&update.report.warnings, "dominated");
    assert_eq!(reborn.len(), 2, "{:?}", update.report.warnings);
    let (first, second) = (
        update.policy.options()[1].bias()[0],
        update.policy.options()[2].bias()[0],
    );
    // Beyond 4 standard deviations of the floor (0.5): not within the first restart's reach.
    assert!((first - second).abs() > 2.0, "{first} and {second}");
}
