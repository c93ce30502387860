//! Property-based fuzzing of the run configuration: any `RunConfig` and `GaussianTaskConfig`
//! that a user could write as JSON (odd numbers included: NaN, ±∞, 0, negatives, 1e-300,
//! 1e300) is either refused with a typed error, or trains without a panic and never leaves a
//! non-finite number in a policy.
//!
//! The default suite runs a few hundred cases (`PROPTEST_CASES` overrides). The documented long
//! run: `PROPTEST_CASES=100000 cargo test --release --test fuzz_run_config`.

use proptest::prelude::*;
use serde_json::{json, Value};
use versatile::experiment::{run_experiment, NoObserver, Output, RunConfig};
use versatile::policy::MixedOptions;
use versatile::task::{GaussianTask, GaussianTaskConfig};

/// Numbers a user might type, good and bad.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        200 => 0.01..2.0f64,
        5 => -10.0..10.0f64,
        1 => Just(0.0),
        1 => Just(-1.0),
        1 => Just(1e-300),
        1 => Just(1e-12),
        1 => Just(1e300),
        1 => Just(f64::MAX),
        1 => Just(-f64::MAX),
    ]
}

/// Non-finite values cannot be written in JSON; a library user can still set them.
fn non_finite() -> impl Strategy<Value = Option<f64>> {
    prop_oneof![
        17 => Just(None),
        1 => Just(Some(f64::NAN)),
        1 => Just(Some(f64::INFINITY)),
        1 => Just(Some(f64::NEG_INFINITY)),
    ]
}

/// A JSON number (the strategies make finite values only).
fn json_number(x: f64) -> Value {
    serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
}

fn fit() -> impl Strategy<Value = Value> {
    (number(), number()).prop_map(|(w, f)| {
        json!({"covariance_prior_weight": json_number(w), "covariance_floor": json_number(f)})
    })
}

fn algorithm() -> impl Strategy<Value = Value> {
    let reps = (number(), number(), fit()).prop_map(|(e, r, fit)| {
        json!({"algo": "reps", "epsilon": json_number(e), "baseline_ridge": json_number(r), "fit": fit})
    });
    let hireps =
        (number(), proptest::option::of(number()), number(), fit()).prop_map(|(e, k, r, fit)| {
            json!({"algo": "hireps", "epsilon": json_number(e),
                   "kappa": k.map(json_number), "baseline_ridge": json_number(r), "fit": fit})
        });
    let lhireps = (
        prop_oneof![Just("em"), Just("non-em")],
        number(),
        number(),
        proptest::option::of(number()),
        proptest::option::of(number()),
        prop_oneof![Just("exact"), Just("sampled")],
        0usize..12,
        number(),
        0usize..5,
        fit(),
    )
        .prop_map(
            |(variant, oe, ge, kappa, alpha, dual, it, tol, retries, fit)| {
                json!({"algo": "lhireps", "variant": variant,
                   "option_epsilon": json_number(oe), "gating_epsilon": json_number(ge),
                   "kappa": kappa.map(json_number), "alpha": alpha.map(json_number),
                   "gating_dual": dual, "non_em_iterations": it,
                   "non_em_tolerance": json_number(tol), "kappa_retries": retries,
                   "baseline_ridge": 1e-10, "fit": fit})
            },
        );
    prop_oneof![reps, hireps, lhireps]
}

fn run_config() -> impl Strategy<Value = Value> {
    (
        algorithm(),
        0usize..25,
        0usize..3,
        0usize..4,
        0usize..120,
        any::<bool>(),
        any::<u64>(),
    )
        .prop_map(
            |(algorithm, options, trials, iterations, samples, reuse, seed)| {
                json!({"algorithm": algorithm, "options": options, "trials": trials,
                   "iterations": iterations, "samples": samples,
                   "reuse_previous": reuse, "seed": seed})
            },
        )
}

fn task_config() -> impl Strategy<Value = Value> {
    (
        proptest::collection::vec(number(), 0..4),
        proptest::collection::vec(number(), 0..4),
        (number(), number()),
        number(),
    )
        .prop_map(|(means, heights, (lo, hi), std)| {
            json!({"means": means.into_iter().map(json_number).collect::<Vec<_>>(),
                   "heights": heights.into_iter().map(json_number).collect::<Vec<_>>(),
                   "initial_mean_range": [json_number(lo), json_number(hi)],
                   "initial_std": json_number(std)})
        })
}

/// Every parameter of the policy is finite.
fn finite_policy(policy: &MixedOptions) -> bool {
    let finite = |values: &[f64]| values.iter().all(|v| v.is_finite());
    finite(policy.gating().parameters().as_slice())
        && policy.options().iter().all(|o| {
            finite(o.bias().as_slice())
                && finite(o.gain().as_slice())
                && finite(o.covariance().as_slice())
                && o.log_det().is_finite()
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn any_config_is_refused_or_trains_to_a_finite_policy(
        config in run_config(),
        task_config in prop_oneof![3 => Just(serde_json::to_value(GaussianTaskConfig::default()).unwrap()), 1 => task_config()],
        change_task in any::<bool>(),
        bad_epsilon in non_finite(),
    ) {
        let task_config = if change_task { task_config } else {
            serde_json::to_value(GaussianTaskConfig::default()).unwrap()
        };
        let Ok(mut config) = serde_json::from_value::<RunConfig>(config) else {
            return Ok(()); // a typed serde error
        };
        if let Some(epsilon) = bad_epsilon {
            config.algorithm = config.algorithm.with_epsilon(epsilon);
            prop_assert!(config.validate().is_err(), "ε = {epsilon} accepted");
        }
        let Ok(parsed_task) = serde_json::from_value::<GaussianTaskConfig>(task_config.clone()) else {
            return Ok(());
        };
        let Ok(task) = GaussianTask::new(parsed_task) else {
            return Ok(());
        };
        if config.validate().is_err() {
            return Ok(());
        }
        match run_experiment(&task, &task_config, &config, &Output::default(), &NoObserver) {
            Ok(result) => {
                for trial in &result.trials {
                    prop_assert!(
                        finite_policy(&trial.policy),
                        "non-finite policy from {config:?}: {:?}",
                        trial.policy
                    );
                }
            }
            // Learner failures are survived (the policy is kept); what remains must be typed.
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}
