//! Behaviour of the learners: bounds met, reductions, invariances, errors, determinism.

use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use versatile::learner::{
    gating_update, Algorithm, Batch, GatingDual, GatingProblem, HiReps, HiRepsConfig, LHiReps,
    LHiRepsConfig, LHiRepsVariant, Learner, PreparedBatch, Reps, RepsConfig,
};
use versatile::policy::{Features, LinearGaussian, MixedOptions, SoftmaxGating};
use versatile::Error;

/// A contextual 2-D problem: s ~ U(−0.5, 0.5), reward with two optima that move with s.
fn reward(s: f64, a: &DVector<f64>) -> f64 {
    let r1 = -((a[0] - 1.0 - s).powi(2) + (a[1] - 0.5).powi(2));
    let r2 = -((a[0] + 1.0).powi(2) + (a[1] + 0.5 - s).powi(2)) - 0.3;
    r1.max(r2)
}

fn policy(k: usize, rng: &mut ChaCha8Rng) -> MixedOptions {
    let options = (0..k)
        .map(|_| {
            let bias = DVector::from_fn(2, |_, _| rng.random_range(-2.0..2.0));
            let gain = DMatrix::from_fn(2, 1, |_, _| rng.random_range(-0.5..0.5));
            LinearGaussian::new(bias, gain, DMatrix::from_diagonal_element(2, 2, 0.8)).unwrap()
        })
        .collect();
    let mut p = MixedOptions::new(Features::Linear, Features::Quadratic, options, 1).unwrap();
    // A non-uniform, state-dependent gating, so that the gating step has something to move.
    let mut gating = p.gating().parameters().clone();
    for o in 0..k {
        gating[(o, 0)] = 0.3 * o as f64;
        gating[(o, 1)] = if o % 2 == 0 { 1.0 } else { -1.0 };
    }
    p.set_gating(SoftmaxGating::from_parameters(gating).unwrap())
        .unwrap();
    p
}

fn batch(policy: &MixedOptions, n: usize, rng: &mut ChaCha8Rng) -> Batch {
    let mut b = Batch {
        contexts: DMatrix::zeros(n, 1),
        actions: DMatrix::zeros(n, 2),
        rewards: Vec::new(),
        options: Vec::new(),
        behaviours: None,
    };
    for i in 0..n {
        let s: f64 = rng.random_range(-0.5..0.5);
        let (o, a) = policy.sample(&[s], rng);
        b.contexts[(i, 0)] = s;
        b.actions.row_mut(i).copy_from(&a.transpose());
        b.rewards.push(reward(s, &a));
        b.options.push(o);
    }
    b
}

fn setup(k: usize, seed: u64) -> (MixedOptions, Batch) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let p = policy(k, &mut rng);
    let b = batch(&p, 400, &mut rng);
    (p, b)
}

#[test]
fn reps_weights_realise_the_kl_bound() {
    let (p, b) = setup(1, 1);
    let prepared = PreparedBatch::new(&p, &b).unwrap();
    for epsilon in [0.1, 0.5, 1.0, 2.0] {
        let reps = Reps::new(RepsConfig {
            epsilon,
            ..RepsConfig::default()
        });
        let (w, _, at_bound) = reps.weights(&prepared).unwrap();
        let kl: f64 = w
            .iter()
            .filter(|w| **w > 0.0)
            .map(|w| w * (w * 400.0).ln())
            .sum();
        assert!(!at_bound);
        assert!((kl - epsilon).abs() < 1e-3, "ε = {epsilon}: KL = {kl}");
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}

#[test]
fn reps_baseline_matches_the_features() {
    // The feature constraint: Σ wᵢ φ(sᵢ) = φ̂ (the batch mean of the baseline features s, s²).
    let (p, b) = setup(1, 2);
    let prepared = PreparedBatch::new(&p, &b).unwrap();
    let (w, _, _) = Reps::new(RepsConfig::default()).weights(&prepared).unwrap();
    for c in 0..prepared.baseline_features.ncols() {
        let col = prepared.baseline_features.column(c);
        let weighted: f64 = col.iter().zip(&w).map(|(f, w)| f * w).sum();
        assert!(
            (weighted - col.mean()).abs() < 1e-6,
            "feature {c}: {weighted} vs {}",
            col.mean()
        );
    }
}

#[test]
fn hireps_weights_realise_the_kl_bound() {
    let (p, b) = setup(4, 3);
    let prepared = PreparedBatch::new(&p, &b).unwrap();
    let (w, x, _, _) = HiReps::new(HiRepsConfig::default())
        .weights(&prepared)
        .unwrap();
    let mut kl = 0.0;
    for i in 0..prepared.n {
        for o in 0..prepared.k {
            let wi = w[(i, o)];
            if wi > 0.0 {
                kl += wi * (wi * prepared.n as f64 / prepared.responsibilities[(i, o)]).ln();
            }
        }
    }
    assert!((kl - 0.5).abs() < 1e-3, "KL = {kl}, multipliers {x:?}");
    assert!((w.sum() - 1.0).abs() < 1e-12);
}

#[test]
fn hireps_entropy_bound_holds() {
    let (p, b) = setup(4, 4);
    let prepared = PreparedBatch::new(&p, &b).unwrap();
    // A bound below the observed entropy forces ξ > 0.
    let kappa = 0.5 * prepared.observed_entropy;
    let config = HiRepsConfig {
        kappa: Some(kappa),
        ..HiRepsConfig::default()
    };
    let (w, x, _, _) = HiReps::new(config).weights(&prepared).unwrap();
    let cross: f64 = (0..prepared.n)
        .flat_map(|i| (0..prepared.k).map(move |o| (i, o)))
        .map(|(i, o)| -w[(i, o)] * prepared.log_responsibilities[(i, o)])
        .sum();
    assert!(x.last().copied().unwrap() > 0.0, "ξ should be active");
    assert!(cross <= kappa + 1e-6, "−Σ p log p̃ = {cross} > κ = {kappa}");
    assert!(
        (cross - kappa).abs() < 1e-3,
        "active bound met with equality: {cross} vs {kappa}"
    );
}

#[test]
fn lhireps_option_weights_realise_their_kl_bound() {
    for variant in [LHiRepsVariant::Em, LHiRepsVariant::NonEm] {
        let (p, b) = setup(4, 5);
        let prepared = PreparedBatch::new(&p, &b).unwrap();
        let learner = LHiReps::new(LHiRepsConfig {
            variant,
            ..LHiRepsConfig::default()
        });
        let (_, reports, _) = learner.option_weights(&prepared).unwrap();
        for (j, r) in reports.iter().enumerate() {
            assert!(!r.dead);
            assert!(
                (r.kl_weights - 0.5).abs() < 1e-3,
                "{variant:?} option {j}: KL {}",
                r.kl_weights
            );
        }
    }
}

#[test]
fn single_option_lhireps_gives_the_reps_weights() {
    let (p, b) = setup(1, 6);
    let prepared = PreparedBatch::new(&p, &b).unwrap();
    let (reps_w, reps_x, _) = Reps::new(RepsConfig::default()).weights(&prepared).unwrap();
    for variant in [LHiRepsVariant::Em, LHiRepsVariant::NonEm] {
        let learner = LHiReps::new(LHiRepsConfig {
            variant,
            ..LHiRepsConfig::default()
        });
        let (w, reports, _) = learner.option_weights(&prepared).unwrap();
        let max_diff = w
            .column(0)
            .iter()
            .zip(&reps_w)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(max_diff < 1e-9, "{variant:?}: weights differ by {max_diff}");
        assert!((reports[0].eta / prepared.reward_scale - reps_x[0]).abs() < 1e-6 * reps_x[0]);
        assert!(
            !reports[0].xi_active,
            "with one option the entropy bound is void"
        );
    }
    // And the whole update: the same new option.
    let reps = Algorithm::Reps(RepsConfig::default())
        .update(&p, &b)
        .unwrap();
    let lhireps = Algorithm::Lhireps(LHiRepsConfig::default())
        .update(&p, &b)
        .unwrap();
    let (a, c) = (&reps.policy.options()[0], &lhireps.policy.options()[0]);
    assert!((a.bias() - c.bias()).amax() < 1e-7);
    assert!((a.covariance() - c.covariance()).amax() < 1e-7);
}

#[test]
fn gating_step_meets_kl_and_entropy_bounds() {
    let (p, b) = setup(5, 7);
    let prepared = PreparedBatch::new(&p, &b).unwrap();
    // Option rewards that favour option 0 strongly: the entropy bound must hold it back.
    let mut theta = DMatrix::zeros(5, 3);
    for o in 0..5 {
        theta[(o, 0)] = -3.0 * o as f64;
        theta[(o, 1)] = o as f64;
    }
    let h_old: f64 = (0..prepared.n)
        .map(|i| {
            -(0..5)
                .map(|o| prepared.log_gating[(i, o)].exp() * prepared.log_gating[(i, o)])
                .sum::<f64>()
        })
        .sum::<f64>()
        / prepared.n as f64;
    for alpha in [0.3 * h_old, 0.9 * h_old] {
        let step = GatingProblem {
            option_reward: &theta,
            features: &prepared.gating_features,
            log_gating: &prepared.log_gating,
            sampled_options: &b.options,
            epsilon: 0.5,
            alpha,
            dual: GatingDual::Exact,
        };
        let (_, report) = gating_update(p.gating(), &step, 1.0).unwrap();
        assert!(!report.kept_old_gating);
        assert!(
            report.entropy >= alpha - 1e-6,
            "H = {} < α = {alpha}",
            report.entropy
        );
        assert!(report.kl <= 0.5 + 1e-6, "KL = {}", report.kl);
        if report.beta_active {
            assert!((report.entropy - alpha).abs() < 1e-3);
        }
        if !report.eta_at_bound {
            assert!(
                (report.kl - 0.5).abs() < 1e-3,
                "active KL bound met: {}",
                report.kl
            );
        }
    }
}

#[test]
fn sampled_gating_dual_misses_the_bounds_the_exact_one_meets() {
    // Why `exact` is the default: on the same batch, the sampled dual's realised KL is off ε.
    let (p, b) = setup(5, 8);
    let prepared = PreparedBatch::new(&p, &b).unwrap();
    let mut theta = DMatrix::zeros(5, 3);
    for o in 0..5 {
        theta[(o, 0)] = -(o as f64);
    }
    let run = |dual| {
        let step = GatingProblem {
            option_reward: &theta,
            features: &prepared.gating_features,
            log_gating: &prepared.log_gating,
            sampled_options: &b.options,
            epsilon: 0.5,
            alpha: 0.1,
            dual,
        };
        gating_update(p.gating(), &step, 1.0).unwrap().1
    };
    let exact = run(GatingDual::Exact);
    let sampled = run(GatingDual::Sampled);
    assert!((exact.kl - 0.5).abs() < 1e-3, "exact KL {}", exact.kl);
    assert!((sampled.kl - 0.5).abs() > 1e-2, "sampled KL {}", sampled.kl);
}

#[test]
fn lhireps_update_keeps_the_gating_entropy_above_alpha() {
    let (p, b) = setup(6, 9);
    for variant in [LHiRepsVariant::Em, LHiRepsVariant::NonEm] {
        let config = LHiRepsConfig {
            variant,
            ..LHiRepsConfig::default()
        };
        let alpha = config.alpha_for(6);
        let update = LHiReps::new(config).update(&p, &b).unwrap();
        let g = update.report.gating.unwrap();
        assert!(
            g.entropy >= alpha - 1e-6,
            "{variant:?}: H = {} < α = {alpha}",
            g.entropy
        );
        assert!(g.kl <= 0.5 + 1e-6);
    }
}

#[test]
fn equal_rewards_give_uniform_weights() {
    let (p, mut b) = setup(1, 10);
    b.rewards.iter_mut().for_each(|r| *r = 3.25);
    let prepared = PreparedBatch::new(&p, &b).unwrap();
    let (w, _, _) = Reps::new(RepsConfig::default()).weights(&prepared).unwrap();
    assert!(w.iter().all(|w| (w - 1.0 / 400.0).abs() < 1e-12));
}

#[test]
fn weights_are_invariant_to_reward_scale_and_shift() {
    let (p, b) = setup(3, 11);
    let reference = {
        let prepared = PreparedBatch::new(&p, &b).unwrap();
        HiReps::new(HiRepsConfig::default())
            .weights(&prepared)
            .unwrap()
            .0
    };
    for scale in [1e-6, 1e-3, 1.0, 1e3, 1e6, 1e9] {
        for shift in [-1e6, 0.0, 1e6] {
            let mut scaled = b.clone();
            scaled
                .rewards
                .iter_mut()
                .for_each(|r| *r = *r * scale + shift);
            let prepared = PreparedBatch::new(&p, &scaled).unwrap();
            for w in [
                HiReps::new(HiRepsConfig::default())
                    .weights(&prepared)
                    .unwrap()
                    .0,
                LHiReps::new(LHiRepsConfig::default())
                    .option_weights(&prepared)
                    .unwrap()
                    .0,
            ] {
                assert!(w.iter().all(|v| v.is_finite()));
                if w.ncols() == reference.ncols() && (w.sum() - 1.0).abs() < 1e-9 {
                    // HiREPS weights: compare with the unscaled ones. The representable
                    // precision of a shifted reward limits the match.
                    let tol = if shift != 0.0 && scale < 1e-3 {
                        1e-2
                    } else {
                        1e-6
                    };
                    let diff = (&w - &reference).amax();
                    assert!(diff < tol, "scale {scale} shift {shift}: {diff}");
                }
            }
        }
    }
}

#[test]
fn non_finite_rewards_are_a_typed_error() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let (p, mut b) = setup(2, 12);
        b.rewards[17] = bad;
        for algo in ["hireps", "lhireps-em", "lhireps"] {
            let err = Algorithm::from_label(algo)
                .unwrap()
                .update(&p, &b)
                .unwrap_err();
            assert!(
                matches!(err, Error::NonFiniteReward { index: 17, .. }),
                "{algo}: {err}"
            );
        }
    }
}

/// Every learner and the one batch check it goes through.
fn every_learner_refuses(p: &MixedOptions, b: &Batch, what: &str, got: &str) {
    for algo in ["reps", "hireps", "lhireps-em", "lhireps"] {
        if algo == "reps" && p.len() != 1 {
            continue;
        }
        let err = Algorithm::from_label(algo)
            .unwrap()
            .update(p, b)
            .unwrap_err();
        assert!(
            matches!(&err, Error::ShapeMismatch { what: w, found: g, .. } if *w == what && g.contains(got)),
            "{algo}: {err}"
        );
    }
}

#[test]
fn a_batch_whose_contexts_do_not_fit_the_policy_is_a_typed_error() {
    for k in [1, 3] {
        let (p, b) = setup(k, 14);
        let mut wide = b.clone();
        wide.contexts = DMatrix::zeros(b.len(), 2);
        every_learner_refuses(&p, &wide, "batch contexts", "2 columns");
        let mut none = b.clone();
        none.contexts = DMatrix::zeros(b.len(), 0);
        every_learner_refuses(&p, &none, "batch contexts", "0 columns");
    }
}

#[test]
fn a_batch_whose_actions_do_not_fit_the_policy_is_a_typed_error() {
    for k in [1, 3] {
        let (p, b) = setup(k, 16);
        // The policy acts in 2-D: a batch of 3-D and of 1-D actions.
        for width in [3, 1] {
            let mut other = b.clone();
            other.actions = DMatrix::zeros(b.len(), width);
            every_learner_refuses(&p, &other, "batch actions", &width.to_string());
        }
        // One action row too few.
        let mut short = b.clone();
        short.actions = DMatrix::zeros(b.len() - 1, 2);
        every_learner_refuses(&p, &short, "batch", &format!("actions {}", b.len() - 1));
    }
}

#[test]
fn a_batch_option_beyond_k_is_a_typed_error() {
    for k in [1, 3] {
        let (p, mut b) = setup(k, 15);
        b.options[9] = k;
        every_learner_refuses(&p, &b, "batch options", &format!("option {k} at sample 9"));
    }
}

#[test]
fn an_infeasible_kl_bound_is_an_error() {
    let (p, b) = setup(1, 13);
    let reps = Algorithm::Reps(RepsConfig {
        epsilon: 10.0, // log 400 ≈ 6
        ..RepsConfig::default()
    });
    assert!(matches!(
        reps.update(&p, &b),
        Err(Error::InfeasibleBound {
            name: "epsilon",
            ..
        })
    ));
}

#[test]
fn an_alpha_at_log_k_is_an_error() {
    let (p, b) = setup(4, 14);
    let lhireps = Algorithm::Lhireps(LHiRepsConfig {
        alpha: Some(4f64.ln()),
        ..LHiRepsConfig::default()
    });
    assert!(matches!(
        lhireps.update(&p, &b),
        Err(Error::InfeasibleBound { name: "alpha", .. })
    ));
}

#[test]
fn updates_never_produce_non_finite_policies() {
    let (mut p, b) = setup(4, 15);
    for algo in ["hireps", "lhireps-em", "lhireps"] {
        let learner = Algorithm::from_label(algo).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        for _ in 0..8 {
            let batch = batch(&p, 300, &mut rng);
            p = learner.update(&p, &batch).unwrap().policy;
            for o in p.options() {
                assert!(
                    o.bias()
                        .iter()
                        .chain(o.covariance().iter())
                        .all(|v| v.is_finite()),
                    "{algo}"
                );
            }
            assert!(
                p.gating().parameters().iter().all(|v| v.is_finite()),
                "{algo}"
            );
        }
    }
    let _ = b;
}

#[test]
fn reps_rejects_a_mixture() {
    let (p, b) = setup(3, 16);
    let err = Algorithm::Reps(RepsConfig::default())
        .update(&p, &b)
        .unwrap_err();
    assert!(matches!(
        err,
        Error::UnsupportedPolicy {
            learner: "reps",
            ..
        }
    ));
}

/// The batch of `setup` with a behaviour descriptor of `width` values per sample.
fn with_behaviours(b: &Batch, width: usize, seed: u64) -> Batch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Batch {
        behaviours: Some(DMatrix::from_fn(b.len(), width, |_, _| {
            rng.random_range(-3.0..3.0)
        })),
        ..b.clone()
    }
}

#[test]
fn a_batch_whose_behaviours_do_not_fit_is_a_typed_error() {
    for k in [1, 3] {
        let (p, b) = setup(k, 18);
        let mut short = with_behaviours(&b, 2, 1);
        short.behaviours = Some(DMatrix::zeros(b.len() - 1, 2));
        every_learner_refuses(
            &p,
            &short,
            "batch behaviours",
            &format!("{} × 2", b.len() - 1),
        );
        let mut empty = b.clone();
        empty.behaviours = Some(DMatrix::zeros(b.len(), 0));
        every_learner_refuses(&p, &empty, "batch behaviours", &format!("{} × 0", b.len()));
        for bad in [f64::NAN, f64::INFINITY] {
            let mut odd = with_behaviours(&b, 2, 2);
            if let Some(rows) = odd.behaviours.as_mut() {
                rows[(7, 1)] = bad;
            }
            for algo in ["reps", "hireps", "lhireps-em", "lhireps", "lhireps-plus"] {
                if algo == "reps" && k != 1 {
                    continue;
                }
                let err = Algorithm::from_label(algo)
                    .unwrap()
                    .update(&p, &odd)
                    .unwrap_err();
                assert!(
                    matches!(
                        err,
                        Error::NonFinite {
                            what: "batch behaviours"
                        }
                    ),
                    "{algo}: {err}"
                );
            }
        }
    }
}

/// Only LHiREPS-plus reads the behaviours: every other learner gives the same bits with them.
#[test]
fn behaviours_change_no_other_learner() {
    for k in [1, 3] {
        let (p, b) = setup(k, 19);
        let described = with_behaviours(&b, 4, 3);
        for algo in [
            "reps",
            "hireps",
            "lhireps-em",
            "lhireps",
            "lhireps-exact",
            "reps-independent",
        ] {
            if algo == "reps" && k != 1 {
                continue;
            }
            let learner = Algorithm::from_label(algo).unwrap();
            let plain = learner.update(&p, &b).unwrap();
            let with = learner.update(&p, &described).unwrap();
            assert_eq!(
                serde_json::to_string(&plain.policy).unwrap(),
                serde_json::to_string(&with.policy).unwrap(),
                "{algo}, K = {k}"
            );
        }
    }
}
