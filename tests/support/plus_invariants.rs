//! The invariants every LHiREPS-plus step must keep, shared by the Gaussian and the reaching
//! tests: K options in and out, each live option's realised KL within ε_o, the gating's KL within
//! its bound, and a gating that gives every option a positive, finite probability; and the
//! one-dimensional batches both sets of tests draw.

use nalgebra::DMatrix;
use rand_chacha::ChaCha8Rng;
use versatile::learner::{Batch, LHiRepsPlusConfig, Update};
use versatile::policy::MixedOptions;

/// `n` samples of a one-dimensional `reward` from `policy` (no contexts, no behaviours).
pub fn batch_of(
    policy: &MixedOptions,
    n: usize,
    rng: &mut ChaCha8Rng,
    reward: impl Fn(f64) -> f64,
) -> Batch {
    let mut b = Batch {
        contexts: DMatrix::zeros(n, 0),
        actions: DMatrix::zeros(n, 1),
        rewards: Vec::new(),
        options: Vec::new(),
        behaviours: None,
    };
    for i in 0..n {
        let (o, a) = policy.sample(&[], rng);
        b.actions[(i, 0)] = a[0];
        b.rewards.push(reward(a[0]));
        b.options.push(o);
    }
    b
}

/// Checks `update` (a step on a policy of `options` options; the gating evaluated at the context
/// features `gating_features`) and returns how many of its warnings contain `counted`.
pub fn check_step(
    update: &Update,
    config: &LHiRepsPlusConfig,
    options: usize,
    gating_features: &[f64],
    iteration: usize,
    counted: &str,
) -> usize {
    let new = &update.policy;
    assert_eq!(
        new.len(),
        options,
        "iteration {iteration}: K options in, K out"
    );
    assert_eq!(update.report.options.len(), options);
    let epsilon = config.lhireps.option_epsilon;
    for (o, r) in update.report.options.iter().enumerate() {
        assert!(
            r.dead || r.kl_weights <= epsilon * (1.0 + 1e-3),
            "iteration {iteration} option {o}: realised KL {} above ε",
            r.kl_weights
        );
    }
    let gating = update.report.gating.as_ref().unwrap();
    assert!(gating.kl <= config.lhireps.gating_epsilon * (1.0 + 1e-3) + 1e-9);
    let probabilities: Vec<f64> = new
        .gating()
        .log_probabilities(gating_features)
        .iter()
        .map(|l| l.exp())
        .collect();
    assert!(
        probabilities.iter().all(|p| p.is_finite() && *p > 0.0),
        "iteration {iteration}: {probabilities:?}"
    );
    update
        .report
        .warnings
        .iter()
        .filter(|w| w.contains(counted))
        .count()
}

/// The warnings that contain `what` (e.g. "re-initialised", "left as it is").
pub fn warnings_with<'a>(warnings: &'a [String], what: &str) -> Vec<&'a String> {
    warnings.iter().filter(|w| w.contains(what)).collect()
}
